"""The pressure tensor of the Context's own last force evaluation, from the numba passes' virials.

The numba passes (EoS, square gradient, chi) sum W_ab = sum d_a F_b while they
compute the forces (``last_virial``), and the copy a Context runs keeps its
last evaluations with the positions, box and parameters they saw
(``forces.cell_pass.Evaluation``), found through ``forces.live``. The full
tensor of that configuration is then

    P_ab = (N kT delta_ab + sum over passes W_ab) / V + sum over the other terms virial_ab

where the other terms are those with a cheap numpy ``virial`` (chain springs,
slip-springs, the wall: ``Term.cheap_virial``), evaluated at the same
positions, box and Cw. This is ``pressure.pressure_tensor`` of that
configuration, without its pair search.

Which configuration: the Euler (``BrownianIntegrator``) and
Leimkuhler-Matthews integrators evaluate the forces once per step, before
they move, so after ``step`` the last evaluation is at the positions the
last step started from, one step back, unless something evaluated the
Context since (another reporter's ``getState(getEnergy=True)``, at the
current positions). ``tensor(step)`` asks for the evaluation at one given
step count; the passes keep their last two steps' evaluations, so a report
at step s finds step s - 1 in both cases, and a reporter that asks for
s - 1 every time keeps its samples evenly spaced. The last evaluation at a
step count is the one the integrator moved from: under a MonteCarloBarostat
the barostat's own evaluations (the trial box) come before it in the step,
and the configuration is then the one after the barostat's move, in the new
box (tests/test_stress_fast.py checks both ensembles).

``LiveVirial(build, platform)`` says why it cannot serve a System
(``reason``, None when it can): an EoS force with no numba pass (the
customgb backend), a term with neither a pass nor a cheap virial (the chi
term's CustomNonbondedForce), or a platform other than CPU and Reference
(where OpenMM may hand a PythonForce wrapped positions, which the chain
springs' virial cannot take). ``tensor`` returns None, with ``miss`` saying
why, when the live copy holds no evaluation of the step asked for.

Which copy: ``forces.live.latest``, the copy of the force OpenMM called
last (the System's own object, or a pickled copy of a copied System): asked
from inside a step, that is the stepping Context's, since nothing else runs
between a step's force evaluation and its reports; ``tensor`` refuses one
whose last evaluation is not at the step asked for or the one after (a
reporter that evaluated another Context). What it cannot see: another
Context of the same System that evaluated at the very step asked for between
two ``step`` calls of a Leimkuhler-Matthews run that then reused that
evaluation's cached forces instead of evaluating its own.
"""

from __future__ import annotations

import numpy as np

from ..forces import CW, live

#: Platforms whose PythonForce States hold the Context's own (unwrapped) positions, checked by
#: tests/test_stress_fast.py; elsewhere OpenMM may translate them by box vectors.
PLATFORMS = ("CPU", "Reference")


class LiveVirial:
    """The fast pressure tensor of one built System (module docstring)."""

    def __init__(self, build, platform: str):
        self.build = build
        self.reason = None
        self.miss = None
        #: tokens of the live passes, the EoS's first
        self.tokens = []
        #: terms whose numpy virial is added at the evaluation's positions
        self.numpy_terms = []
        term_tokens = {}
        for index, term in build.force_terms.items():
            token = build.live_tokens.get(index)
            if term is None:
                if token is None:
                    self.reason = f"the {build.backend} backend's EoS force sums no virial in its force loop"
                else:
                    self.tokens.insert(0, token)
            else:
                term_tokens.setdefault(id(term), []).append(token)
        for term in build.terms:
            made = term_tokens.get(id(term), [])
            if made and all(token is not None for token in made):
                self.tokens += made
            elif not made:
                continue  # the term built no force (chi on one species): no energy, no virial
            elif term.cheap_virial:
                self.numpy_terms.append(term)
            elif self.reason is None:
                self.reason = f"the model's {term.name} has no numba virial on the {build.backend} backend"
        if self.reason is None and platform not in PLATFORMS:
            self.reason = f"the {platform} platform may pass a PythonForce wrapped positions (fast route: {', '.join(PLATFORMS)})"

    def tensor(self, step: int):
        """``(step, time [ps], P (3, 3) [kJ/mol/nm^3])`` of the live evaluation at step count ``step``, or None (``miss``)."""
        evaluations = []
        for token in self.tokens:
            found = live.latest(token)
            if found is None:
                self.miss = "no Context has evaluated this System's numba forces"
                return None
            # Asked from inside the Context's step, the last evaluation is the Context's own (at
            # step, or at step + 1 by another reporter's getState); one at another step came from
            # elsewhere (another Context evaluated between this step and its report).
            if found.latest_step not in (step, step + 1):
                self.miss = f"the last force evaluation is at step {found.latest_step}, not {step} or {step + 1}"
                return None
            evaluation = found.evaluation_at(step)
            if evaluation is None:
                self.miss = f"no force evaluation at step {step} is kept"
                return None
            evaluations.append(evaluation)
        first = evaluations[0]
        for other in evaluations[1:]:
            if not (np.array_equal(other.positions, first.positions) and np.array_equal(other.edges, first.edges)):
                self.miss = f"the numba passes' last evaluations at step {step} saw different positions"
                return None
        positions, edges = first.positions, np.asarray(first.edges, dtype=float)
        volume = float(np.prod(edges))
        work = np.eye(3) * len(positions) * self.build.model.fluid.kT
        for evaluation in evaluations:
            work = work + evaluation.virial
        tensor = work / volume
        for term in self.numpy_terms:
            tensor = tensor + term.virial(self.build, positions, edges, first.parameters[CW])
        self.miss = None
        return first.step, first.time, tensor
