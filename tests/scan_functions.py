"""Scan functions for tests/test_scan.py, at module level so that worker processes
(which import this module by name) can unpickle them."""

import os
import threading
import time

import numpy as np

#: Set by ``second`` to let ``first`` finish: fixes the completion order in threads.
SECOND_DONE = threading.Event()


def square(point):
    return {"y": point["x"] ** 2, "pid": os.getpid()}


def only_new(point):
    """``square``, but fails for the points a resumed scan must not run again."""
    if point["x"] in (1, 2):
        raise RuntimeError(f"point {point} was run again")
    return square(point)


def fail_on_negative(point):
    if point["x"] < 0:
        raise ValueError(f"x must be non-negative, got {point['x']}")
    return square(point)


def numpy_result(point):
    return {"mean": np.float32(point["x"]), "values": np.arange(3), "count": np.int64(3)}


def not_a_dict(point):
    return [point["x"]]


def first_waits_for_second(point):
    if point["order"] == "first":
        if not SECOND_DONE.wait(timeout=10):
            raise TimeoutError("the second point never finished")
        # "second" sets the event just before it returns: give its future time
        # to be marked done, or the two could complete in either order.
        time.sleep(0.5)
    else:
        SECOND_DONE.set()
    return {"order": point["order"]}


def free_msd(point):
    """A tiny OpenMM run: the MSD of 200 free particles after 20 steps, over Einstein's 6 D t."""
    import openmm
    import openmm.unit as u

    from openmm_kernelbd.integrators import make_integrator

    system = openmm.System()
    for _ in range(200):
        system.addParticle(10.0)
    integrator = make_integrator(point["integrator"], 300.0, 5.0, 0.01)
    integrator.setRandomNumberSeed(point["seed"])
    context = openmm.Context(system, integrator, openmm.Platform.getPlatformByName("Reference"))
    context.setPositions(np.zeros((200, 3)))
    integrator.step(20)
    x = context.getState(getPositions=True).getPositions(asNumpy=True).value_in_unit(u.nanometer)
    kT = (u.MOLAR_GAS_CONSTANT_R * 300 * u.kelvin).value_in_unit(u.kilojoule_per_mole)
    return {"msd_ratio": float(np.mean(np.sum(x**2, axis=1)) / (6 * kT / 50.0 * 0.2))}
