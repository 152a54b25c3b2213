"""The model's forces, and the registry of EoS-force backends that the builder asks.

Each backend builds the same kernel-density EoS energy (docs/theory.md eqs 2.5, 3.1):

===========  ===========================================  ==================
backend      implementation                               platforms
===========  ===========================================  ==================
customgb     ``openmm.CustomGBForce`` (``customgb.py``)   every platform
numba        compiled cell-list passes in an              every platform, but
             ``openmm.PythonForce`` (``numba_eos.py``)    runs on the host
numba-mixed  the same in mixed precision: float32 pairs,  as numba
             float64 sums (``numba_mixed.py``,
             docs/precision.md), 2.3-2.7x faster
             (docs/benchmarks/mixed_pass/, session 15)
===========  ===========================================  ==================

The opt-in terms live beside them, one module each, every one a
``terms.Term`` (the protocol of ``terms.py``): the square gradient
(``square_gradient.py``), chi (``chi.py``, with its numba pass in
``chi_numba.py``) and the flat wall (``wall.py``); chain springs are
``chains.ChainSprings``. ``TERMS`` registers the ``KernelBDModel`` keyword
that makes each one; it is the only place that names them. ``cell_pass.py``
is the pair pass the three numba forces share; ``live.py`` finds the copy of
a numba computation that a Context runs (its last virial, for
``running.stress``). numba is imported only when
a numba force or term is built.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import openmm

from .customgb import CW, kernel_density_force


@dataclass(frozen=True)
class Backend:
    """One implementation of the EoS force: ``build(model, n_particles, threads)`` returns the force."""

    name: str
    build: Callable[..., openmm.Force]
    takes_threads: bool  #: numba's: the terms with a numba twin (chi) use it on this backend


def _build_customgb(model, n_particles: int, threads) -> openmm.Force:
    force = kernel_density_force(model.fluid, model.kernel, model.rc, model.cw)
    for _ in range(n_particles):
        force.addParticle([])
    return force


def _build_numba(model, n_particles: int, threads) -> openmm.Force:
    from .numba_eos import kernel_density_python_force  # numba only when asked for

    return kernel_density_python_force(model.fluid, model.kernel, model.rc, model.cw, threads)


def _build_numba_mixed(model, n_particles: int, threads) -> openmm.Force:
    from .numba_mixed import mixed_precision_python_force

    return mixed_precision_python_force(model.fluid, model.kernel, model.rc, model.cw, threads)


#: The EoS-force implementations ``KernelBDModel.create_system(backend=...)`` knows.
BACKENDS = {
    "customgb": Backend("customgb", _build_customgb, takes_threads=False),
    "numba": Backend("numba", _build_numba, takes_threads=True),
    "numba-mixed": Backend("numba-mixed", _build_numba_mixed, takes_threads=True),
}


@dataclass(frozen=True)
class TermKeyword:
    """A ``KernelBDModel`` keyword that makes a term: ``kind.from_keyword(value)`` returns the Term or None."""

    module: str  #: the module holding the term's class, relative to ``forces``
    name: str  #: the term's class there
    absent: object = None  #: what ``model.<keyword>`` reads when the model has no such term

    @property
    def kind(self) -> type:
        from importlib import import_module

        return getattr(import_module(self.module, __name__), self.name)

    def term(self, value):
        return self.kind.from_keyword(value)


#: The term keywords of ``KernelBDModel`` (``KernelBDModel(fluid, ..., chi=0.1)``). Adding a
#: term is one module and one line here.
TERMS = {
    "square_gradient": TermKeyword(".square_gradient", "SquareGradient"),
    "chi": TermKeyword(".chi", "Chi", absent=0.0),
    "wall": TermKeyword(".wall", "FlatWall"),
    "slip_springs": TermKeyword(".slip_springs", "SlipSprings"),
}


def numba_available() -> bool:
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


def default_backend(platform: str) -> str:
    """'numba' on OpenMM's CPU platform when numba imports (faster there: docs/benchmarks/bench_force.md), 'customgb' elsewhere."""
    return "numba" if platform == "CPU" and numba_available() else "customgb"


def backend(name: str) -> Backend:
    if name not in BACKENDS:
        raise ValueError(f"unknown backend {name!r}; choose one of {', '.join(map(repr, BACKENDS))}")
    return BACKENDS[name]


__all__ = ["BACKENDS", "Backend", "CW", "TERMS", "TermKeyword", "backend", "default_backend", "kernel_density_force", "numba_available"]
