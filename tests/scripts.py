"""Import an example or benchmark script as a module: by name, from its folder put on sys.path.

By name, so that scripts importing their neighbours (bench_lammps imports bench_force) work, and so
that spawned scan workers, which inherit sys.path, can unpickle the script's functions.
"""

import importlib
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def load_script(folder: str, name: str):
    """The module ``name`` of the repository's ``folder`` ('examples' or 'benchmarks')."""
    path = str(ROOT / folder)
    if path not in sys.path:
        sys.path.insert(0, path)
    return importlib.import_module(name)
