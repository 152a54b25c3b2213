"""The live copies of the numba computations: the objects a Context actually calls, found by a token.

OpenMM pickles a ``PythonForce``'s computation into every Context made from
the System, so the object the builder made never runs; the Context runs its
own copy. To read what a pass found during a step (its ``last_virial``, the
positions and box it saw) a reporter needs that copy. Every
``cell_pass.CellPairPass`` carries a token (a uuid) that its pickles keep, so
all copies of one built force share it; the first time OpenMM calls a copy it
adds itself here, weakly, under that token (``register``). A copy that is
only unpickled (``System.getForce``, a deepcopy) and never called is not
registered, and a copy goes when its Context does.

``copies(token)`` lists the registered copies of a token. One copy means one
Context evaluates that force; two or more mean the same System lives in
several Contexts (a reporter cannot tell which is its own, and should not
guess). ``slip_springs`` solves the reverse problem (the Context's copy finds
the builder's springs) the same way.
"""

from __future__ import annotations

import weakref

#: Token -> the copies of one built force that a Context has called.
_LIVE: dict[str, weakref.WeakSet] = {}


def register(computation) -> None:
    """Add ``computation`` (anything with a ``token``) to the copies of its token; repeated calls are free."""
    copies = _LIVE.get(computation.token)
    if copies is None:
        copies = _LIVE[computation.token] = weakref.WeakSet()
    copies.add(computation)


def copies(token: str) -> list:
    """The live copies registered under ``token`` (an empty list when none is)."""
    live = _LIVE.get(token)
    return [] if live is None else list(live)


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
