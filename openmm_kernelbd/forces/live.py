"""The live copies of the numba computations: the objects a Context actually calls, found by a token.

The object that ran a Context's force evaluation need not be the one the
builder made: a ``PythonForce`` keeps its computation as a pickle too, and a
copied System (or another OpenMM version) runs an unpickled copy. To read
what a pass found during a step (its ``last_virial``, the positions and box
it saw) a reporter needs the object that ran. Every
``cell_pass.CellPairPass`` carries a token (a uuid) that its pickles keep, so
all copies of one built force share it; each time OpenMM calls a copy it
registers itself here, weakly, under that token, stamped with a process-wide
evaluation count (``register``). A copy that is only unpickled and never
called is not registered.

In OpenMM 8.6 every Context made from one System calls that System's own
object; pickled copies appear where the System itself is copied
(``copy.deepcopy``, XmlSerializer), and OpenMM keeps them alive even after
their Context and System are deleted. So several copies of a token may be
registered. ``latest(token)`` is the one OpenMM called last: asked from
inside a Context's step (a reporter), that is the stepping Context's own,
since nothing else runs between a step's force evaluation and its reports.
``slip_springs`` solves the reverse problem (the Context's copy finds the
builder's springs) with a token the same way.
"""

from __future__ import annotations

import itertools
import weakref

#: Token -> the copies of one built force that a Context has called.
_LIVE: dict[str, weakref.WeakSet] = {}
#: Counts force evaluations across the process: which copy of a token ran last.
_EVALUATIONS = itertools.count()


def register(computation) -> None:
    """Record that OpenMM just called ``computation`` (anything with a ``token``): call it after each evaluation."""
    computation.live_order = next(_EVALUATIONS)
    copies = _LIVE.get(computation.token)
    if copies is None:
        copies = _LIVE[computation.token] = weakref.WeakSet()
    copies.add(computation)


def copies(token: str) -> list:
    """The live copies registered under ``token`` (an empty list when none is)."""
    live = _LIVE.get(token)
    return [] if live is None else list(live)


def latest(token: str):
    """The copy of ``token`` that OpenMM called last, or None when none was called."""
    return max(copies(token), key=lambda computation: computation.live_order, default=None)


def tag(force, computation):
    """Mark ``force`` (the Python object a factory returns) with its computation's token; returns it.

    The builder reads the tag (``token_of``) before the System takes the force
    and records it in the ``terms.Build`` (``live_tokens``): the System's own
    ``getForce`` hands back a new Python object without it.
    """
    force.kernelbd_live_token = computation.token
    return force


def token_of(force) -> str | None:
    """The token ``tag`` put on ``force``, or None."""
    return getattr(force, "kernelbd_live_token", None)
