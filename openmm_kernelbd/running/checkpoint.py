"""Checkpoints that survive a kill, verify before they are used, and resuming a run's files from one.

``save_checkpoint`` writes ``Simulation.saveCheckpoint`` (positions, box,
step count, and the integrator's and barostat's random-number state) and,
beside it, a small manifest (``CHECKPOINT.json``: its step, size, SHA-256
checksum and a record of the Simulation that wrote it). Both go to temporary
files in the same folder, are synced, read back and checked, and only then
renamed over the old ones, so a run killed at any moment leaves whole files.
The checkpoint they replace, when it still matches its manifest, is kept as
``CHECKPOINT.prev`` (with ``CHECKPOINT.prev.json``): a checkpoint damaged
later (a truncated copy, a flipped bit) still leaves one good one.

OpenMM loads whatever bytes it is given (half a checkpoint resumes from a
scrambled state without a word), so ``load_checkpoint`` and ``resume`` first
check the file against its manifest and raise ``CheckpointError`` naming the
check that failed (and, for ``resume``, offering the previous checkpoint
when that one verifies).

Terms with state of their own (``Term.state()``, e.g. the slip-springs'
pairs and random generator) go to a sidecar ``CHECKPOINT.terms`` (a pickle),
written, verified (its size and checksum are in the manifest) and kept as
``.prev`` together with the checkpoint; ``load_checkpoint`` restores them, so
a resumed run is bit for bit.

A killed run has usually gone on past its last checkpoint, so its state.csv
and trajectory.dcd hold rows and frames the resumed run will write again.
``resume`` loads the checkpoint and cuts both files back to its step:
CSV rows with a larger step (and a half-written last line) go; DCD frames
after the step go and the header's frame count and last step are rewritten,
so OpenMM's ``DCDReporter(append=True)`` (which reads the count from the
header and writes at the file's end) continues the trajectory frame for frame.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import pickle
import struct
import warnings
from pathlib import Path

import openmm

from ..integrators import integration_scheme, noise_force

#: Version of the manifest's layout.
MANIFEST_FORMAT = 1


class CheckpointError(ValueError):
    """A checkpoint that does not match its manifest, or was written by another kind of Simulation."""


def manifest_path(path) -> Path:
    """The manifest beside checkpoint ``path``: ``path`` + '.json'."""
    path = Path(path)
    return path.with_name(path.name + ".json")


def previous_path(path) -> Path:
    """Where the checkpoint before ``path``'s latest one is kept: ``path`` + '.prev'."""
    path = Path(path)
    return path.with_name(path.name + ".prev")


def terms_path(path) -> Path:
    """The sidecar beside checkpoint ``path`` holding the terms' own state: ``path`` + '.terms'."""
    path = Path(path)
    return path.with_name(path.name + ".terms")


def _stateful_terms(simulation) -> list:
    build = getattr(simulation.system, "kernelbd_build", None)
    return [term for term in (build.terms if build is not None else ()) if term.state(build) is not None]


def _scheme(simulation) -> str:
    """The integration scheme, so that an Euler checkpoint does not resume into LM's 0 K BrownianIntegrator."""
    try:
        return integration_scheme(simulation)
    except ValueError:
        return type(simulation.integrator).__name__  # a user's own integrator: its type is all there is


def simulation_record(simulation) -> dict:
    """What a checkpoint must be resumed into: particle count, integrator, step, temperature, barostat, platform."""
    integrator = simulation.integrator
    record = {
        "particles": simulation.system.getNumParticles(),
        "integrator": type(integrator).__name__,
        "scheme": _scheme(simulation),
        "timestep_ps": repr(integrator.getStepSize().value_in_unit(openmm.unit.picosecond)),
        "platform": simulation.context.getPlatform().getName(),
        "openmm": openmm.version.version,
        "barostat": None,
    }
    if hasattr(integrator, "getTemperature"):
        record["temperature_k"] = repr(integrator.getTemperature().value_in_unit(openmm.unit.kelvin))
    if noise_force(simulation.system) is not None:  # LM's noise, drawn by the package
        from ..gaussians import GENERATOR  # here, so that importing the package does not load numba

        record["noise"] = GENERATOR
    for force in simulation.system.getForces():
        if isinstance(force, openmm.MonteCarloBarostat):
            record["barostat"] = {"pressure_bar": repr(force.getDefaultPressure().value_in_unit(openmm.unit.bar)),
                                  "interval": force.getFrequency()}
    return record


def _write_synced(path: Path, data: bytes) -> None:
    with open(path, "wb") as handle:
        handle.write(data)
        handle.flush()
        os.fsync(handle.fileno())


def _sync_folder(folder: Path) -> None:
    """Make the renames in ``folder`` durable (a no-op where folders cannot be opened)."""
    try:
        descriptor = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(descriptor)
    finally:
        os.close(descriptor)


def read_verified(path) -> tuple[bytes, dict]:
    """The bytes of checkpoint ``path`` and its manifest, after checking one against the other.

    Raises ``CheckpointError`` naming the failed check: the file or its
    manifest missing or unreadable, the size, or the checksum.
    """
    path = Path(path)
    manifest = manifest_path(path)
    if not path.exists():
        raise CheckpointError(f"the checkpoint {path} does not exist")
    if not manifest.exists():
        raise CheckpointError(f"{path} has no manifest {manifest.name}, so it cannot be verified "
                              f"(its save was cut off, or it was written before manifests)")
    try:
        record = json.loads(manifest.read_text())
        expected_size, expected_sum, step = int(record["bytes"]), str(record["sha256"]), int(record["step"])
    except (ValueError, KeyError, TypeError) as error:
        raise CheckpointError(f"the manifest {manifest} is unreadable ({error})") from error
    data = path.read_bytes()
    if len(data) != expected_size:
        raise CheckpointError(f"{path} failed the size check: it is {len(data)} bytes, its manifest says "
                              f"{expected_size} (truncated or overwritten)")
    if hashlib.sha256(data).hexdigest() != expected_sum:
        raise CheckpointError(f"{path} failed the checksum check: its SHA-256 differs from its manifest's "
                              f"(the file is damaged)")
    return data, record


def _verifies(path) -> dict | None:
    try:
        return read_verified(path)[1]
    except (CheckpointError, OSError):
        return None


def save_checkpoint(simulation, path) -> None:
    """Write ``simulation``'s checkpoint and its manifest to ``path`` atomically.

    Both are written to temporary files, synced, read back and checked; the
    checkpoint they replace is kept as ``previous_path(path)`` when it
    verifies (a damaged one is not kept over a good previous one). On any
    error (a full disk) the old files are left as they were.
    """
    path = Path(path)
    buffer = io.BytesIO()
    simulation.saveCheckpoint(buffer)
    data = buffer.getvalue()
    record = {"format": MANIFEST_FORMAT, "step": simulation.currentStep, "bytes": len(data),
              "sha256": hashlib.sha256(data).hexdigest(), "simulation": simulation_record(simulation)}
    terms = _stateful_terms(simulation)
    term_data = pickle.dumps([(term.name, term.state(simulation.system.kernelbd_build)) for term in terms]) if terms else None
    if term_data is not None:
        record["terms"] = {"bytes": len(term_data), "sha256": hashlib.sha256(term_data).hexdigest()}
    temporary, temporary_manifest = path.with_name(path.name + ".tmp"), path.with_name(path.name + ".json.tmp")
    temporary_terms = path.with_name(path.name + ".terms.tmp")
    try:
        _write_synced(temporary, data)
        if term_data is not None:
            _write_synced(temporary_terms, term_data)
        _write_synced(temporary_manifest, (json.dumps(record, indent=1) + "\n").encode())
        if temporary.read_bytes() != data:
            raise CheckpointError(f"the checkpoint written to {temporary} does not read back as written")
    except BaseException:
        for leftover in (temporary, temporary_manifest, temporary_terms):
            leftover.unlink(missing_ok=True)
        raise
    if _verifies(path) is not None:  # keep the last good one until the new one is in place
        os.replace(path, previous_path(path))
        os.replace(manifest_path(path), manifest_path(previous_path(path)))
        if terms_path(path).exists():
            os.replace(terms_path(path), terms_path(previous_path(path)))
    os.replace(temporary, path)
    if term_data is not None:
        os.replace(temporary_terms, terms_path(path))
    os.replace(temporary_manifest, manifest_path(path))
    _sync_folder(path.parent)


def load_checkpoint(simulation, path) -> int:
    """Load ``path`` into ``simulation`` after checking it against its manifest; returns its step.

    Raises ``CheckpointError`` when the file fails a check (``read_verified``)
    or does not hold the step its manifest names.
    """
    data, record = read_verified(path)
    terms = _stateful_terms(simulation)
    states = _read_term_states(path, record) if terms else {}
    simulation.loadCheckpoint(io.BytesIO(data))
    if simulation.currentStep != int(record["step"]):
        raise CheckpointError(f"{path} holds step {simulation.currentStep}, its manifest says {record['step']}")
    for term in terms:
        if term.name not in states:
            raise CheckpointError(f"{path} holds no state of the model's {term.name} (it was written without the term)")
        term.restore(simulation.system.kernelbd_build, states[term.name])
    return simulation.currentStep


def _read_term_states(path, record: dict) -> dict:
    """The terms' states saved beside checkpoint ``path``, checked against its manifest: {term name: state}."""
    sidecar, expected = terms_path(path), record.get("terms")
    if expected is None:
        raise CheckpointError(f"{path} was written without the terms' state that this model keeps ({sidecar.name})")
    if not sidecar.exists():
        raise CheckpointError(f"{sidecar} is missing: the model's terms keep their state there")
    data = sidecar.read_bytes()
    if len(data) != int(expected["bytes"]) or hashlib.sha256(data).hexdigest() != expected["sha256"]:
        raise CheckpointError(f"{sidecar} failed the size or checksum check against {manifest_path(path).name}")
    return dict(pickle.loads(data))


def check_record(simulation, path) -> None:
    """Refuse to resume ``path`` into a Simulation unlike the one that wrote it (OpenMM checks only the particle count)."""
    _, record = read_verified(path)
    written, now = record.get("simulation", {}), simulation_record(simulation)
    changed = [f"{key} {now.get(key)} (was {value})" for key, value in written.items() if key != "openmm" and now.get(key) != value]
    if changed:
        raise CheckpointError(f"{path} was written by another kind of Simulation; changed: {', '.join(changed)}")
    if "noise" in now and "noise" not in written:
        # written before the record named the generator: LM's noise then came from numpy's PCG64
        warnings.warn(f"{path} was written when LM's noise was drawn by numpy's PCG64; it resumes with "
                      f"{now['noise']}: the run continues correctly in law, but not with the numbers the "
                      "earlier version would have drawn", RuntimeWarning, stacklevel=2)


def truncate_csv(path, step: int) -> int:
    """Keep the header and the complete rows of ``path`` whose first column (the step) is <= ``step``.

    Returns the number of data rows kept. A row cut short by a kill (no final
    newline, or a step that does not parse) is dropped.
    """
    path = Path(path)
    lines = path.read_text().splitlines(keepends=True)
    if not lines:
        raise ValueError(f"{path} is empty: no header to continue")
    kept = [lines[0]]
    for line in lines[1:]:
        if not line.endswith("\n"):
            break
        try:
            row_step = int(line.split(",", 1)[0])
        except ValueError:
            break
        if row_step > step:
            break
        kept.append(line)
    temporary = path.with_name(path.name + ".tmp")
    temporary.write_text("".join(kept))
    os.replace(temporary, path)
    return len(kept) - 1


#: Byte offsets in OpenMM's (CHARMM) DCD header: frame count, first step, interval, last step.
_NSET, _FIRST, _INTERVAL, _LAST = 8, 12, 16, 20


def dcd_layout(path) -> dict:
    """Header size, frame size, frame count, first step and interval of an OpenMM DCD file."""
    with open(path, "rb") as handle:
        head = handle.read(100)
        if len(head) < 100 or head[4:8] != b"CORD" or struct.unpack("<i", head[:4])[0] != 84:
            raise ValueError(f"{path} is not a DCD file written by OpenMM")
        n_frames, first, interval = struct.unpack("<3i", head[_NSET : _NSET + 12])
        has_box = struct.unpack("<i", head[48:52])[0] == 1
        handle.seek(92)
        comments = struct.unpack("<i", handle.read(4))[0]
        handle.seek(104 + comments)
        n_atoms = struct.unpack("<i", handle.read(4))[0]
    header = 108 + comments + 4  # ... n_atoms, closing record marker
    frame = (56 if has_box else 0) + 3 * (8 + 4 * n_atoms)
    return {"header": header, "frame": frame, "frames": n_frames, "first_step": first, "interval": interval, "atoms": n_atoms}


def truncate_dcd(path, step: int) -> int:
    """Drop the frames of ``path`` written after ``step`` (and a half-written last frame); returns frames kept."""
    layout = dcd_layout(path)
    size = os.path.getsize(path)
    complete = (size - layout["header"]) // layout["frame"]
    if step < layout["first_step"]:
        keep = 0
    else:
        keep = (step - layout["first_step"]) // layout["interval"] + 1
    keep = min(keep, complete, layout["frames"])
    with open(path, "r+b") as handle:
        handle.truncate(layout["header"] + keep * layout["frame"])
        handle.seek(_NSET)
        handle.write(struct.pack("<i", keep))
        handle.seek(_LAST)
        handle.write(struct.pack("<i", layout["first_step"] + max(keep - 1, 0) * layout["interval"]))
        handle.flush()
        os.fsync(handle.fileno())
    return keep


def resume(simulation, checkpoint, state_csv=None, dcd=None, *, previous: bool = False) -> int | None:
    """Load ``checkpoint`` (or, with ``previous``, the one before it) and cut ``state_csv`` and ``dcd``
    (where given and present) back to its step; returns the step.

    Returns None, changing nothing, when there is no checkpoint at all (neither
    the latest nor a previous one): the run starts at step 0. Raises
    ``CheckpointError`` when the checkpoint fails a check or was written by
    another kind of Simulation; the message offers the previous checkpoint
    when that one verifies.
    """
    checkpoint = Path(checkpoint)
    chosen = previous_path(checkpoint) if previous else checkpoint
    if not previous and not checkpoint.exists() and not manifest_path(checkpoint).exists() and not previous_path(checkpoint).exists():
        return None
    try:
        check_record(simulation, chosen)
        step = load_checkpoint(simulation, chosen)
    except CheckpointError as error:
        fallback = None if previous else _verifies(previous_path(checkpoint))
        offer = "" if fallback is None else (
            f". The previous checkpoint {previous_path(checkpoint).name} (step {fallback['step']}) verifies: "
            f"resume from it with `kernelbd run ... --resume previous` (Python: resume(..., previous=True))")
        raise CheckpointError(f"cannot resume: {error}{offer}") from error
    if state_csv is not None and Path(state_csv).exists():
        truncate_csv(state_csv, step)
    if dcd is not None and Path(dcd).exists() and os.path.getsize(dcd) > 0:
        truncate_dcd(dcd, step)
    return step
