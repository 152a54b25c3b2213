"""Parameter scans: each point an independent job, run in parallel and resumable.

``run_scan(function, points, results_path)`` calls ``function(point)`` for every
parameter dict in ``points`` through an executor: local worker processes by
default, any ``concurrent.futures.Executor`` you pass, or a
``dask.distributed.Client`` (optional dependency, ``pip install
'openmm-kernelbd[dask]'``), so the same scan runs on a laptop or a cluster.

Each finished point is appended at once to ``results_path`` as one JSON line::

    {"point": {...}, "result": {...}}
    {"point": {...}, "error": "SimulationBlowUp: ...", "traceback": "..."}

Run the scan again with the same ``results_path`` (after a crash, Ctrl-C, or
with more points) and the points already in the file are not run again: a
point is matched on its canonical JSON (keys sorted), so ``{"dt": 1}`` and
``{"dt": 1.0}`` are different points. The return value holds every point's
record, old and new, in the order of ``points``.

An exception raised by ``function`` does not stop the scan: the point is
recorded with an ``error`` field (``"Type: message"``) and its traceback, and
a ``ScanWarning`` at the end lists the failed points. Failed points are not
retried on a restart unless ``retry_errors=True`` (a blow-up at a large time
step fails again). A failure of the executor itself (a worker process killed,
a broken pool) stops the scan with that exception; the points it did not
finish run when the scan is restarted. One scan writes one file at a time.
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import multiprocessing
import os
import pickle
import traceback
import warnings
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm


#: How every worker process of the package starts. Never 'fork': a process whose OpenMM or
#: numba threads have run can die in a forked child (OpenMM's thread pool, GNU OpenMP; seen as
#: ``BrokenProcessPool`` with ``terminate called after throwing ... std::system_error``).
#: 'spawn' starts each worker as a fresh interpreter that imports what it needs.
START_METHOD = "spawn"


def process_pool(max_workers: int | None = None) -> cf.ProcessPoolExecutor:
    """A ``ProcessPoolExecutor`` whose workers are spawned (``START_METHOD``), never forked.

    The one place the package, its examples and its benchmarks make a process pool.
    Functions sent to it must be importable by name (module level), as 'spawn' requires.
    """
    return cf.ProcessPoolExecutor(max_workers=max_workers, mp_context=multiprocessing.get_context(START_METHOD))


class ScanWarning(UserWarning):
    """Some points of a scan failed; their records carry an ``error`` field."""


def _jsonable(value):
    """``json.dumps`` fallback: numpy scalars and arrays as Python numbers and lists."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"{type(value).__name__} {value!r} is not JSON-serialisable")


def _canonical(point) -> str:
    """The key a point is matched on: its JSON with sorted keys."""
    return json.dumps(point, sort_keys=True, separators=(",", ":"), default=_jsonable)


def _call(function, point: dict) -> dict:
    """Run one point where the executor puts it; never raises for ``function``'s sake."""
    try:
        result = function(dict(point))
        if not isinstance(result, dict):
            raise TypeError(f"the scan function must return a dict, got {type(result).__name__}")
        return {"result": json.loads(json.dumps(result, default=_jsonable))}
    except Exception as error:  # recorded for the point, the scan goes on
        return {"error": f"{type(error).__name__}: {error}", "traceback": traceback.format_exc()}


def _read_records(path: Path) -> dict[str, dict]:
    """Records already in ``path`` by canonical point; the last one of a point wins.
    Unreadable lines (a run killed mid-write) are skipped with a warning."""
    records, bad = {}, 0
    if path.exists():
        for line in path.read_text().splitlines():
            if not line.strip():
                continue
            try:
                record = json.loads(line)
                key = _canonical(record["point"])
            except (ValueError, TypeError, KeyError):
                bad += 1
                continue
            records[key] = record
    if bad:
        warnings.warn(f"{path}: skipped {bad} unreadable line(s); those points run again", ScanWarning, stacklevel=3)
    return records


def _dask_as_completed():
    try:
        from dask.distributed import as_completed
    except ImportError as error:
        raise ImportError(
            "run_scan(client=...) needs dask.distributed: pip install 'openmm-kernelbd[dask]' "
            "(or pip install 'dask[distributed]')"
        ) from error
    return as_completed


def _through_executor(executor, function, todo):
    futures = {executor.submit(_call, function, point): index for index, point in todo}
    try:
        for future in cf.as_completed(futures):
            yield futures.pop(future), future.result()
    finally:
        for future in futures:
            future.cancel()


def _through_dask(client, function, todo):
    as_completed = _dask_as_completed()
    futures = {client.submit(_call, function, point, pure=False): index for index, point in todo}
    try:
        for future in as_completed(list(futures)):
            index = futures.pop(future)
            yield index, future.result()
            future.release()
    finally:
        if futures:
            client.cancel(list(futures))


def _check_picklable(function) -> None:
    try:
        pickle.dumps(function)
    except Exception as error:
        raise TypeError(
            f"worker processes need a picklable scan function: define {function!r} at module level "
            f"(in an importable module, or a script guarded by if __name__ == '__main__') ({error})"
        ) from error


def run_scan(
    function,
    points,
    results_path,
    *,
    executor: cf.Executor | None = None,
    client=None,
    retry_errors: bool = False,
    progress: bool = True,
) -> list[dict]:
    """Run ``function(point)`` for each point not yet in ``results_path``, in parallel.

    Parameters
    ----------
    function : callable ``dict -> dict``
        One point's computation. Its result must be JSON-serialisable (numpy
        scalars and arrays are converted). For worker processes it must be
        picklable: a function defined at module level.
    points : list of dict
        The parameters of each point, JSON-serialisable, no two equal.
    results_path : path
        The JSON-lines file that records each finished point (created with
        its folder if missing; appended to, never rewritten).
    executor : concurrent.futures.Executor, optional
        Where to run the points; not shut down here. By default a
        ``ProcessPoolExecutor`` of up to ``os.cpu_count()`` 'spawn' workers
        (no state inherited from this process), closed at the end.
    client : dask.distributed.Client, optional
        Run the points on its cluster instead (``client.submit``).
    retry_errors : bool
        Run again the points recorded with an error.
    progress : bool
        Show a tqdm progress bar over all points.

    Returns
    -------
    list of dict
        One record per point, in the order of ``points``: ``{"point": ...,
        "result": ...}`` or ``{"point": ..., "error": ..., "traceback": ...}``,
        ``point`` as stored (its JSON round trip).
    """
    if executor is not None and client is not None:
        raise ValueError("give an executor or a dask client, not both")
    points = list(points)
    keys = []
    for index, point in enumerate(points):
        if not isinstance(point, dict):
            raise TypeError(f"each point must be a dict of parameters, point {index} is {point!r}")
        try:
            keys.append(_canonical(point))
        except (TypeError, ValueError) as error:
            raise TypeError(f"point {index} is not JSON-serialisable: {error}") from error
    seen = {}
    for index, key in enumerate(keys):
        if key in seen:
            raise ValueError(f"point {index} repeats point {seen[key]}: {key}")
        seen[key] = index

    path = Path(results_path)
    path.parent.mkdir(parents=True, exist_ok=True)
    done = _read_records(path)
    records = [None] * len(points)
    todo = []
    for index, key in enumerate(keys):
        old = done.get(key)
        if old is not None and not (retry_errors and "error" in old):
            records[index] = old
        else:
            todo.append((index, points[index]))

    if todo:
        own_pool = executor is None and client is None
        if own_pool:
            _check_picklable(function)
            workers = min(os.cpu_count() or 1, len(todo))
            executor = process_pool(workers)
        elif isinstance(executor, cf.ProcessPoolExecutor):
            _check_picklable(function)
        finished = _through_dask(client, function, todo) if client is not None else _through_executor(executor, function, todo)
        try:
            _append_as_finished(path, finished, keys, records, len(points) - len(todo), len(points), progress)
        finally:
            finished.close()  # cancels what has not run, if we stopped early
            if own_pool:
                executor.shutdown(wait=True, cancel_futures=True)

    failed = [record for record in records if "error" in record]
    if failed:
        listed = "; ".join(f"{_canonical(r['point'])} -> {r['error']}" for r in failed[:5])
        more = f"; and {len(failed) - 5} more" if len(failed) > 5 else ""
        warnings.warn(
            f"{len(failed)} of {len(points)} points failed (recorded with an 'error' field in {path}): {listed}{more}",
            ScanWarning,
            stacklevel=2,
        )
    return records


def _append_as_finished(path: Path, finished, keys, records, n_done: int, n_total: int, progress: bool) -> None:
    """Write each (index, outcome) from ``finished`` to ``path`` as soon as it comes."""
    with open(path, "a+b") as handle:
        handle.seek(0, os.SEEK_END)
        if handle.tell() > 0:
            handle.seek(-1, os.SEEK_END)
            if handle.read(1) != b"\n":  # a line cut short by a killed run: do not glue onto it
                handle.write(b"\n")
        errors = 0
        with tqdm(total=n_total, initial=n_done, desc="scan", unit="point", disable=not progress) as bar:
            for index, outcome in finished:
                record = {"point": json.loads(keys[index]), **outcome}
                handle.write((json.dumps(record) + "\n").encode())
                handle.flush()
                os.fsync(handle.fileno())
                records[index] = record
                errors += "error" in outcome
                if errors:
                    bar.set_postfix(errors=errors)
                bar.update(1)
