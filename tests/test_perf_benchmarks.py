"""The CPU-performance benchmarks' --quick modes run and write their tables (docs/benchmarks/roofline.md)."""

import csv
import os
import platform
import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def run(script, tmp_path, *extra):
    subprocess.run(
        [sys.executable, str(REPO / "benchmarks" / script), "--quick", "--out", str(tmp_path), *extra],
        check=True, capture_output=True, text=True, cwd=REPO, timeout=300,
    )  # fmt: skip


def test_pair_pass_quick(tmp_path):
    run("bench_pair_pass.py", tmp_path)
    rows = list(csv.DictReader(open(tmp_path / "pair_pass.csv")))
    assert {row["input"] for row in rows} == {"random order", "cell order"}
    for row in rows:
        assert float(row["pairs"]) > 0 and float(row["ns_per_pair_min"]) > 0
        assert float(row["cpu_min_ms"]) <= float(row["cpu_median_ms"])
    assert "ns/pair" in (tmp_path / "pair_pass.md").read_text()


def test_simd_pass_trial_quick(tmp_path):
    # The trial is only worth its timing if it computes the same thing: both are double
    # precision and differ in summation order only (~1e-16 per pair, ~1e2 terms per sum).
    run("bench_simd_pass.py", tmp_path)
    rows = list(csv.DictReader(open(tmp_path / "simd_pass.csv")))
    assert {row["variant"] for row in rows} == {"package (cache)", "trial (SIMD, no cache)"}
    for row in rows:
        assert float(row["energy_rel"]) < 1e-12 and float(row["force_rel"]) < 1e-12 and float(row["virial_rel"]) < 1e-12
        assert float(row["ns_per_pair_min"]) > 0
    table = (tmp_path / "simd_pass.md").read_text()
    sqrts = [int(n) for n in re.findall(r"pass \d (\d+)", table.split("vsqrtpd ymm` instructions:")[1].splitlines()[0])]
    assert len(sqrts) == 2 and min(sqrts) > 0  # both passes vectorised


def test_mixed_pass_quick(tmp_path):
    # The mixed backend computes the double one's result: rounding leaves ~1e-6 of the
    # largest density (the bound of docs/precision.md is ~1e-4), while one pair missed or
    # counted twice at half the range moves a density by w(rc/2)/n, about 3/Nc = 0.1 here.
    run("bench_mixed_pass.py", tmp_path)
    rows = list(csv.DictReader(open(tmp_path / "mixed_pass.csv")))
    assert [row["variant"] for row in rows] == ["numba (double)", "numba-mixed (float32, x-rows)"]
    mixed = rows[1]
    assert 0 < float(mixed["density_rel"]) < 1e-3 and float(mixed["force_rel"]) < 1e-3 and float(mixed["virial_rel"]) < 1e-3
    assert all(float(row["ns_per_pair_min"]) > 0 for row in rows)
    table = (tmp_path / "mixed_pass.md").read_text()
    counts = [int(n) for n in re.findall(r"ymm: (\d+)", table)]
    assert len(counts) == 2 and min(counts) > 0  # both passes' pair loops on 8 floats


def test_mixed_loops_quick(tmp_path):
    run("mixed_loops.py", tmp_path)
    table = (tmp_path / "loops.md").read_text()
    assert table.count("_density_pairs") == 3 and table.count("_force_pairs") == 3 and "float32 sqrt" in table
    slots = re.findall(r"\| 2000 \| \d+x\d+x\d+ \| ([\d.]+) \|", table)
    # every particle is gathered once by each of the 13 x-rows whose half stencil holds its row
    assert slots == ["13.0"]


def test_pressure_rounding_quick(tmp_path):
    run("pressure_rounding.py", tmp_path)
    rows = dict(re.findall(r"\| (numba|numba-mixed|customgb) \| ([-+.e\d]+) \|", (tmp_path / "pressure_rounding.md").read_text()))
    assert set(rows) == {"numba", "numba-mixed", "customgb"}
    # double precision: the central difference's truncation over a 1e-4 step (~1e-8) and round-off
    assert abs(float(rows["numba"])) < 1e-6


def test_npt_backends_quick(tmp_path):
    run("npt_backends.py", tmp_path)
    rows = re.findall(r"\| (numba|numba-mixed) \| 1 \| ([.\d]+) \| ([.\d]+) \|", (tmp_path / "npt_backends.md").read_text())
    assert [name for name, _, _ in rows] == ["numba", "numba-mixed"]
    for _, density, error in rows:  # an NPT run near the EoS density (the quick run is short: within 10 %)
        assert abs(float(density) - 1.0) < 0.1 and float(error) > 0
    # and the two backends' densities agree within three combined standard errors
    (_, n0, e0), (_, n1, e1) = rows
    assert abs(float(n1) - float(n0)) <= 3 * (float(e0) ** 2 + float(e1) ** 2) ** 0.5


def test_roofline_quick(tmp_path):
    run("roofline.py", tmp_path)
    rows = list(csv.DictReader(open(tmp_path / "roofline.csv")))
    assert {row["mode"] for row in rows} == {"scalar", "SIMD"}
    assert all(float(row["best"]) > 0 for row in rows)
    assert "GFLOP/s" in (tmp_path / "roofline_peaks.md").read_text()


@pytest.mark.filterwarnings("ignore")
def test_round_trip_quick(tmp_path):
    run("bench_round_trip.py", tmp_path)
    table = (tmp_path / "round_trip.md").read_text()
    assert "PythonForce, reads as the backend" in table and "| 500 |" in table


@pytest.mark.filterwarnings("ignore")
def test_lm_tax_quick(tmp_path):
    run("bench_lm_tax.py", tmp_path)
    rows = list(csv.DictReader(open(tmp_path / "lm_tax.csv")))
    assert [row["variant"] for row in rows] == ["euler", "leimkuhler-matthews", "LM CustomIntegrator",
                                                "BrownianIntegrator, zero force", "LM, zero force",
                                                "numpy: 3N Gaussians", "package: 3N keyed Gaussians",
                                                "noise force's call, no OpenMM"]  # fmt: skip
    for row in rows:
        assert 0 < float(row["cpu_ms_min"]) <= float(row["cpu_ms_median"])
    ratios = (tmp_path / "lm_tax.md").read_text().splitlines()[-1].split("|")
    euler, lm = float(rows[0]["cpu_ms_median"]), float(rows[1]["cpu_ms_median"])
    assert float(ratios[2]) == pytest.approx(lm / euler, abs=1e-3)  # the table's LM / Euler is the rows'
    custom = float(rows[2]["cpu_ms_median"])
    assert float(ratios[5]) == pytest.approx(custom / euler, abs=1e-3)


def test_compare_before_finds_the_committed_code_equal_to_rounding(tmp_path):
    # Against HEAD the two calls run the same code (or this tree's uncommitted edits): the
    # differences are rounding at most, far inside the 1e-12 that a reordering may cost.
    out = tmp_path / "agreement.md"
    subprocess.run([sys.executable, str(REPO / "benchmarks" / "compare_before.py"), "--quick", "--before", "HEAD",
                    "--out", str(out)], check=True, capture_output=True, text=True, cwd=REPO, timeout=300)  # fmt: skip
    row = out.read_text().splitlines()[-1].split("|")
    assert row[1].strip() == "600 / 32"
    assert all(float(cell) < 1e-12 for cell in row[2:5])


@pytest.mark.skipif(not (sys.platform == "linux" and platform.machine() == "x86_64"), reason="the tbb wheel is a dependency on Linux x86_64 only")
def test_threading_layer_quick(tmp_path):
    run("threading_layer.py", tmp_path)
    rows = list(csv.DictReader(open(tmp_path / "threading_layer.csv")))
    assert {row["layer"] for row in rows} == {"workqueue", "tbb"}
    assert all(row["layer_in_use"] == row["layer"] for row in rows)  # each worker ran on the layer it asked for
    assert {(row["what"], row["backend"], row["threads"]) for row in rows} == {
        (what, backend, threads) for what in ("force call", "step") for backend in ("numba", "numba-mixed") for threads in ("1", "2")
    }
    assert all(0 < float(row["wall_min_ms"]) <= float(row["wall_median_ms"]) and float(row["first_call_median_ms"]) > 0 for row in rows)
    assert all(int(row["steps_per_call"]) >= 1 for row in rows if row["what"] == "step")
    assert "efficiency, first calls" in (tmp_path / "threading_layer.md").read_text()


def test_pair_pass_compares_in_fresh_processes(tmp_path):
    # --mixed --before loads the earlier numba_mixed too, with its imports pointed at the earlier modules
    subprocess.run([sys.executable, str(REPO / "benchmarks" / "bench_pair_pass.py"), "--sizes", "600", "--nc", "32", "--repeats", "3",
                    "--mixed", "--before", "HEAD", "--processes", "2", "--out", str(tmp_path)],
                   check=True, capture_output=True, text=True, cwd=REPO, timeout=300)  # fmt: skip
    rows = list(csv.DictReader(open(tmp_path / "pair_pass.csv")))
    assert [(row["n"], row["threads"], row["process"]) for row in rows] == [("600", "1", "1"), ("600", "1", "2")]
    assert all(0 < float(row["ratio"]) < 10 for row in rows)
    # each process wrote its own comparison, with both variants
    for k in (1, 2):
        variants = {row["variant"] for row in csv.DictReader(open(tmp_path / f"process_{k}" / "pair_pass.csv"))}
        assert variants == {"before (HEAD)", "this tree"}


def test_fixed_costs_quick(tmp_path):
    run("fixed_costs.py", tmp_path)
    rows = list(csv.DictReader(open(tmp_path / "fixed_costs.csv")))
    assert {row["piece"] for row in rows} == {"cell sort", "force sum into particle order", "finite check", "numba thread setting", "EoS step"}
    assert all(0 < float(row["min_us"]) <= float(row["median_us"]) for row in rows)
    # the forms the package replaced compute the same results as the current ones
    assert {row["same_result"] for row in rows if row["piece"] in ("cell sort", "force sum into particle order", "finite check")} == {"True"}
    # the compiled EoS step: f' to the bit, the energy summed in another order
    eos = [row["same_result"] for row in rows if row["piece"] == "EoS step"]
    assert all(note.startswith("f' the same bits; energy ") for note in eos)
    assert float(eos[0].split("energy ")[1].split()[0]) < 1e-12


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="pinning a process to a CPU needs os.sched_setaffinity")
def test_vcpu_speed_quick(tmp_path):
    run("vcpu_speed.py", tmp_path)
    rows = list(csv.DictReader(open(tmp_path / "vcpu_speed.csv")))
    cpus = sorted(os.sched_getaffinity(0))
    assert [int(row["cpu"]) for row in rows] == cpus * 3  # every CPU in every round, in turn
    assert all(float(row["wall_ms"]) > 0 for row in rows)
    assert "| CPU | median ms |" in (tmp_path / "vcpu_speed.md").read_text()


def test_pass_in_situ_quick(tmp_path):
    # --quick: 3 rounds of 3 steps per backend and 2 calls per route alone. OpenMM's Brownian step
    # evaluates the force once, so the timer must see exactly one call per step: the first of
    # each round apart, the other two in the simulation route.
    run("bench_pass_in_situ.py", tmp_path)
    rows = list(csv.DictReader(open(tmp_path / "in_situ.csv")))
    calls = {(row["backend"], row["route"]): int(row["calls"]) for row in rows}
    for backend in ("numba", "numba-mixed"):
        assert calls[(backend, "first of a round")] == 3
        assert calls[(backend, "in a simulation")] == 3 * 2
        assert calls[(backend, "alone, alternating backends")] == calls[(backend, "alone, back to back")] == 3 * 2
    for row in rows:
        assert int(row["pairs"]) > 0
        assert 0 < float(row["ns_per_pair_min"]) <= float(row["ns_per_pair_median"])
        assert float(row["per_round_ratio_q1"]) <= float(row["per_round_ratio_median"]) <= float(row["per_round_ratio_q3"])
        if row["route"] == "alone, back to back":  # the reference of the per-round ratios
            assert float(row["per_round_ratio_median"]) == 1.0
