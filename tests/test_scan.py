"""Tests of openmm_kernelbd.workflows.scan: a two-point scan through local processes, a thread
pool and a local dask.distributed cluster; resuming; failed points; the file format.

The scan functions live in tests/scan_functions.py so that worker processes can import
them by name.
"""

import json
import os
import sys
from concurrent.futures import ThreadPoolExecutor

import pytest

import scan_functions as sf
from openmm_kernelbd.workflows.scan import ScanWarning, run_scan

TWO_POINTS = [{"x": 2}, {"x": 3}]


@pytest.fixture
def one_thread():
    with ThreadPoolExecutor(max_workers=1) as pool:
        yield pool


def read_lines(path):
    return [json.loads(line) for line in path.read_text().splitlines()]


def test_two_point_scan_through_local_processes(tmp_path):
    path = tmp_path / "scan.jsonl"
    records = run_scan(sf.square, TWO_POINTS, path, progress=False)
    assert [r["point"] for r in records] == TWO_POINTS
    assert [r["result"]["y"] for r in records] == [4, 9]
    assert all(r["result"]["pid"] != os.getpid() for r in records)  # ran in worker processes
    assert sorted(json.dumps(r, sort_keys=True) for r in read_lines(path)) == sorted(
        json.dumps(r, sort_keys=True) for r in records
    )


def test_two_point_scan_through_a_local_dask_cluster(tmp_path):
    distributed = pytest.importorskip("dask.distributed", reason="dask[distributed] is not installed (pip install 'dask[distributed]')")
    path = tmp_path / "scan.jsonl"
    with distributed.LocalCluster(
        n_workers=1, processes=True, threads_per_worker=1, dashboard_address=None
    ) as cluster, distributed.Client(cluster) as client:
        records = run_scan(sf.square, TWO_POINTS, path, client=client, progress=False)
    assert [r["result"]["y"] for r in records] == [4, 9]
    assert all(r["result"]["pid"] != os.getpid() for r in records)  # in the cluster's worker process
    assert len(read_lines(path)) == 2


def test_a_tiny_openmm_scan_through_a_user_executor(tmp_path, one_thread):
    # One thread: the Reference platform's random generator is shared by all its Contexts.
    points = [{"integrator": name, "seed": 1} for name in ("euler", "leimkuhler-matthews")]
    records = run_scan(sf.free_msd, points, tmp_path / "msd.jsonl", executor=one_thread, progress=False)
    # 200 particles: relative std sqrt(2/600) = 5.8 %; LM's exact ratio is 1 - 1/40.
    assert records[0]["result"]["msd_ratio"] == pytest.approx(1.0, abs=4 * 0.058)
    assert records[1]["result"]["msd_ratio"] == pytest.approx(0.975, abs=4 * 0.058)


def test_resume_runs_only_the_new_points(tmp_path, one_thread):
    path = tmp_path / "scan.jsonl"
    run_scan(sf.square, [{"x": 1}, {"x": 2}], path, executor=one_thread, progress=False)
    # only_new raises for x = 1 and 2: a clean run proves they were not run again.
    points = [{"x": 3}, {"x": 2}, {"x": 1}]
    records = run_scan(sf.only_new, points, path, progress=False)
    assert [r["point"]["x"] for r in records] == [3, 2, 1]
    assert [r["result"]["y"] for r in records] == [9, 4, 1]
    assert not any("error" in r for r in records)
    assert [r["point"]["x"] for r in read_lines(path)] == [1, 2, 3]


def test_points_match_on_canonical_json_whatever_the_key_order(tmp_path, one_thread):
    path = tmp_path / "scan.jsonl"
    run_scan(sf.square, [{"x": 2, "tag": "a"}], path, executor=one_thread, progress=False)
    (record,) = run_scan(sf.only_new, [{"tag": "a", "x": 2}], path, progress=False)
    assert record["result"]["y"] == 4


def test_a_failing_point_is_recorded_and_reported_not_fatal(tmp_path):
    path = tmp_path / "scan.jsonl"
    points = [{"x": 1}, {"x": -1}, {"x": 2}]
    with pytest.warns(ScanWarning, match=r"1 of 3 points failed .*\{\"x\":-1\} -> ValueError: x must be non-negative"):
        records = run_scan(sf.fail_on_negative, points, path, progress=False)
    assert [r.get("result", {}).get("y") for r in records] == [1, None, 4]
    assert records[1]["error"] == "ValueError: x must be non-negative, got -1"
    assert "fail_on_negative" in records[1]["traceback"]
    (on_file,) = [r for r in read_lines(path) if "error" in r]
    assert on_file["point"] == {"x": -1}
    # A restart does not retry it (only_new would fail on x = 1, 2; square would succeed) ...
    with pytest.warns(ScanWarning, match="1 of 3 points failed"):
        again = run_scan(sf.only_new, points, path, progress=False)
    assert again[1]["error"] == records[1]["error"]
    # ... unless asked to; the new record then supersedes the old one.
    retried = run_scan(sf.square, points, path, retry_errors=True, progress=False)
    assert retried[1]["result"]["y"] == 1
    assert run_scan(sf.only_new, points, path, progress=False)[1]["result"]["y"] == 1


def test_results_come_in_points_order_not_completion_order(tmp_path):
    path = tmp_path / "scan.jsonl"
    sf.SECOND_DONE.clear()
    points = [{"order": "first"}, {"order": "second"}]
    with ThreadPoolExecutor(max_workers=2) as pool:
        records = run_scan(sf.first_waits_for_second, points, path, executor=pool, progress=False)
    assert [r["result"]["order"] for r in records] == ["first", "second"]
    assert [r["point"]["order"] for r in read_lines(path)] == ["second", "first"]  # as they finished


def test_results_are_made_json_or_recorded_as_errors(tmp_path, one_thread):
    (record,) = run_scan(sf.numpy_result, [{"x": 1.5}], tmp_path / "a.jsonl", executor=one_thread, progress=False)
    assert record["result"] == {"mean": 1.5, "values": [0, 1, 2], "count": 3}
    with pytest.warns(ScanWarning):
        (bad,) = run_scan(sf.not_a_dict, [{"x": 1}], tmp_path / "b.jsonl", executor=one_thread, progress=False)
    assert bad["error"] == "TypeError: the scan function must return a dict, got list"


def test_a_line_cut_short_by_a_killed_run_is_run_again(tmp_path, one_thread):
    path = tmp_path / "scan.jsonl"
    path.write_text(json.dumps({"point": {"x": 2}, "result": {"y": 4}}) + "\n" + '{"point": {"x": 3}, "resu')
    with pytest.warns(ScanWarning, match="skipped 1 unreadable line"):
        records = run_scan(sf.only_new, [{"x": 2}, {"x": 3}], path, executor=one_thread, progress=False)
    assert [r["result"]["y"] for r in records] == [4, 9]
    lines = path.read_text().splitlines()
    assert json.loads(lines[-1])["point"] == {"x": 3}  # on a line of its own


def test_bad_input_is_refused_before_anything_runs(tmp_path, one_thread):
    path = tmp_path / "scan.jsonl"
    with pytest.raises(TypeError, match="picklable scan function: define .* at module level"):
        run_scan(lambda point: point, TWO_POINTS, path, progress=False)
    with pytest.raises(ValueError, match="point 2 repeats point 0"):
        run_scan(sf.square, [{"x": 1}, {"x": 2}, {"x": 1}], path, progress=False)
    with pytest.raises(TypeError, match="point 1 is 3"):
        run_scan(sf.square, [{"x": 1}, 3], path, progress=False)
    with pytest.raises(TypeError, match="point 0 is not JSON-serialisable"):
        run_scan(sf.square, [{"x": object()}], path, progress=False)
    with pytest.raises(ValueError, match="not both"):
        run_scan(sf.square, TWO_POINTS, path, executor=one_thread, client=object(), progress=False)
    assert not path.exists()


def test_a_client_without_dask_installed_says_what_to_install(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "dask.distributed", None)  # import fails as if absent
    with pytest.raises(ImportError, match=r"pip install 'openmm-kernelbd\[dask\]'"):
        run_scan(sf.square, TWO_POINTS, tmp_path / "scan.jsonl", client=object(), progress=False)
