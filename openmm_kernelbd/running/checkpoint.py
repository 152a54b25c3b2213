"""Checkpoints that survive a kill, and resuming a run's output files from one.

``save_checkpoint`` writes ``Simulation.saveCheckpoint`` (positions, box,
step count, and the integrator's and barostat's random-number state) to a
temporary file in the same folder, syncs it and renames it over the old one,
so a run killed at any moment leaves either the old or the new checkpoint,
never a half-written one. Terms with state of their own (``Term.state()``,
e.g. the slip-springs' pairs and random generator) go to a sidecar file
``<checkpoint>.terms`` (a pickle, written the same way before the checkpoint),
and ``load_checkpoint`` restores them, so a resumed run is bit for bit.

A killed run has usually gone on past its last checkpoint, so its state.csv
and trajectory.dcd hold rows and frames the resumed run will write again.
``resume`` loads the checkpoint and cuts both files back to its step:
CSV rows with a larger step (and a half-written last line) go; DCD frames
after the step go and the header's frame count and last step are rewritten,
so OpenMM's ``DCDReporter(append=True)`` (which reads the count from the
header and writes at the file's end) continues the trajectory frame for frame.
"""

from __future__ import annotations

import os
import pickle
import struct
from pathlib import Path


def _stateful_terms(simulation) -> list:
    build = getattr(simulation.system, "kernelbd_build", None)
    return [t for t in (build.terms if build is not None else ()) if t.state() is not None]


def terms_path(path) -> Path:
    """The sidecar file beside checkpoint ``path`` that holds the terms' own state."""
    return Path(path).with_name(Path(path).name + ".terms")


def _write_atomically(path: Path, write) -> None:
    temporary = path.with_name(path.name + ".tmp")
    with open(temporary, "wb") as handle:
        write(handle)
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(temporary, path)


def save_checkpoint(simulation, path) -> None:
    """Write ``simulation``'s checkpoint to ``path`` atomically (temporary file, fsync, rename), terms' state beside it."""
    path = Path(path)
    terms = _stateful_terms(simulation)
    if terms:  # first, so that a checkpoint never has an older sidecar than itself
        states = {"step": simulation.currentStep, "states": [(t.name, t.state()) for t in terms]}
        _write_atomically(terms_path(path), lambda handle: pickle.dump(states, handle))
    _write_atomically(path, simulation.saveCheckpoint)


def load_checkpoint(simulation, path) -> int:
    """Load ``path`` into ``simulation`` (and its terms' state from the sidecar); returns the step it was saved at."""
    with open(path, "rb") as handle:
        simulation.loadCheckpoint(handle)
    terms = _stateful_terms(simulation)
    if terms:
        sidecar = terms_path(path)
        if not sidecar.exists():
            raise FileNotFoundError(f"{sidecar} is missing: the model's {terms[0].name} keeps its state there, "
                                    "and without it the resumed run cannot continue the same trajectory")
        with open(sidecar, "rb") as handle:
            saved = pickle.load(handle)
        if saved["step"] != simulation.currentStep:
            raise ValueError(f"{sidecar} was saved at step {saved['step']}, the checkpoint at {simulation.currentStep}")
        by_name = dict(saved["states"])
        for term in terms:
            term.restore(by_name[term.name])
    return simulation.currentStep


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


def resume(simulation, checkpoint, state_csv=None, dcd=None) -> int:
    """Load ``checkpoint`` and cut ``state_csv`` and ``dcd`` (where given and present) back to its step."""
    step = load_checkpoint(simulation, checkpoint)
    if state_csv is not None and Path(state_csv).exists():
        truncate_csv(state_csv, step)
    if dcd is not None and Path(dcd).exists() and os.path.getsize(dcd) > 0:
        truncate_dcd(dcd, step)
    return step
