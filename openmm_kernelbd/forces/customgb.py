"""The two-pass kernel-density EoS force as one ``openmm.CustomGBForce``.

Pass 1 (ParticlePair computed value) sums the kernel over neighbours; a
SingleParticle computed value adds the self term ``w(0)`` (OpenMM leaves the
i == j pair out, docs/theory.md eq 2.5 keeps it) and applies the renormalisation Cw;
the energy is the EoS free energy of each particle's density::

    nsum_k = sum_{j != k} w(r_jk)                  [ParticlePair]
    n_k    = Cw * (nsum_k + w(0))                  [SingleParticle]
    E      = sum_k f_ex(n_k)                       [SingleParticle energy]

OpenMM differentiates this through both passes, which gives the symmetric
force of docs/theory.md section 3. ``Cw`` is a global parameter so that calibration
can change it in a live Context.

Two particles at exactly the same position get NaN forces: OpenMM's chain
rule forms w'(0) * (0/0) although the limit is zero. Brownian noise makes that
an event of probability zero; the stability guard reports it if it happens.
"""

from __future__ import annotations

import openmm

from ..fluid import Fluid
from ..kernels import PolynomialKernel

#: Name of the global parameter that renormalises the kernel (eq 27).
CW = "Cw"

#: Name of the global parameter holding the chi term's chi (``chi.py``, both of its backends).
CHI = "chi"


def kernel_density_force(fluid: Fluid, kernel: PolynomialKernel, cutoff: float, cw: float = 1.0) -> openmm.CustomGBForce:
    """A CustomGBForce for ``fluid`` with ``kernel`` of range ``cutoff`` [nm].

    The returned force has no particles; the builder adds them.
    """
    force = openmm.CustomGBForce()
    force.setName("KernelDensityEoS")
    force.addGlobalParameter(CW, float(cw))
    force.addComputedValue("nsum", kernel.expression("r", cutoff), openmm.CustomGBForce.ParticlePair)
    force.addComputedValue(
        "n", f"{CW}*(nsum + {kernel.self_value(cutoff)!r})", openmm.CustomGBForce.SingleParticle
    )
    force.addEnergyTerm(fluid.f_ex_expression("n"), openmm.CustomGBForce.SingleParticle)
    force.setNonbondedMethod(openmm.CustomGBForce.CutoffPeriodic)
    force.setCutoffDistance(float(cutoff))
    return force
