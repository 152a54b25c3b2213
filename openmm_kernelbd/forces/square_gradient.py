"""The square-gradient (SG) term of the free energy, an opt-in ``openmm.PythonForce``.

docs/theory.md section 9.1 (eq 9.1), discretised on the particles::

    n_k    = Cw (w(0) + sum_{j != k} w(r_jk))                  density, self term included
    g_k    = Cw sum_{j != k} w'(r_jk) (r_k - r_j)/r_jk          grad n_k (the self term has none)
    A_SG   = sum_k V_k (kappa_SG/2) |g_k|^2,   V_k = 1/n_k

with the same kernel, range rc and renormalisation Cw as the EoS force
(``customgb.py``). The forces follow by the chain rule. Write ``d = r_i - r_j``,
``u(d) = w'(r) d/r`` and its Jacobian, the kernel Hessian
``H(d) = w'' dhat dhat + (w'/r)(I - dhat dhat)``; with the per-particle
derivatives ``c_k = dA/dg_k = kappa g_k/n_k`` (a vector) and
``s_k = dA/dn_k = -(kappa/2) |g_k|^2/n_k^2``, the force on i from j is::

    F_ij = -Cw H(d) (c_i - c_j) - Cw (s_i + s_j) (w'(r)/r) d,    F_i = sum_j F_ij

``F_ji = -F_ij`` (so the total force is zero), but ``F_ij`` is not along d:
the SG term is a sum of pair terms that are not central. Because the energy
depends on the positions only through the pair vectors d_ij, the virial
``sum_{i<j} d_ij (x) F_ij`` is still the exact response of the energy to an
affine deformation of the box (``square_gradient_virial``; the tests check it
against finite differences of the energy under box scaling).

Computation: one compiled pass over a cell list (``cell_pass``'s pass 1,
reused, caching each pair's displacement d and w'/r), then a pass for the
gradients and one for the forces and the virial ``sum_pairs d_a F_ij,b``
(``last_virial`` [kJ/mol]) over that cache, all in double precision with numba,
in fixed-order per-chunk buffers (results do not depend on the thread count).

Why not a CustomGBForce: ``g_k`` is a vector per particle and
``|g_k|^2 = sum_{j,l} u(d_kj).u(d_kl)`` is a three-body sum. A CustomGBForce
computed value is a scalar, and only the first computed value may be a pair
sum (later ones are single-particle functions of it), so it can hold ``n_k``
but not ``g_k``. A CustomManyParticleForce would need the triplets explicitly
(Nc^2 per particle), and a CustomCVForce cannot express per-particle vectors.

Platforms: an ``openmm.PythonForce`` works with every platform (Reference,
CPU, OpenCL and CUDA; the tests compare CPU and OpenCL with Reference, CUDA
was not available to test), but it always runs on the host in Python/numba,
in double precision: on GPU platforms positions come to the host and forces
go back on every step, which costs the transfers and leaves the GPU waiting
for this force.

Units: ``kappa_sg`` is an ``openmm.unit`` Quantity of [energy * length^5]
(the paper's J m^5, per molecule, or molar kJ/mol nm^5 as inside the package);
n is the model's particle number density, so at fixed physics kappa_SG
scales with Nm^2. Inside: nm, kJ/mol, kJ/mol/nm.

Order of building: the force must be in the System before a Context is made
from it. ``add_square_gradient(system, model, kappa_sg)`` appends it to a
System from ``model.create_system(...)``; for a ready ``Simulation`` add it to
``simulation.system`` and then call
``simulation.context.reinitialize(preserveState=True)``, which rebuilds the
Context with the new force and keeps positions, box and parameters.

Global parameter: the force declares ``Cw`` (``force.CW``) like the EoS force.
OpenMM accepts one global parameter declared by several forces of a System
(one value, shared by both: ``context.setParameter("Cw", ...)`` changes both)
as long as their default values agree; ``add_square_gradient`` takes the
default from the force already in the System.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import openmm
import openmm.unit as u

from .. import units
from ..density import periodic_pairs
from ..kernels import PolynomialKernel
from . import live
from .cell_pass import CellPairPass, all_finite, horner, jit, run_chunks, sort_into_cells, unsort_forces
from ..terms import Term
from .customgb import CW

#: Internal unit of kappa_SG: kJ/mol nm^5 (molar), the SG energy per unit |grad n|^2 and volume.
KAPPA_UNIT = units.ENERGY * units.LENGTH**5

#: Name of the force in the System.
FORCE_NAME = "SquareGradient"


def kappa_sg_value(kappa_sg, name: str = "kappa_sg") -> float:
    """kappa_SG in kJ/mol nm^5 from a Quantity [energy length^5] (J m^5 per molecule or molar); >= 0."""
    value = units._in(kappa_sg, name, KAPPA_UNIT, u.joule * u.meter**5)
    if not (math.isfinite(value) and value >= 0):
        raise ValueError(f"{name} must be zero or positive and finite, got {kappa_sg!r}")
    return float(value)


def _sg_coefficients(kernel: PolynomialKernel, cutoff: float):
    """Power-series coefficients in r of ``w'(r)/r`` and of ``w''(r) - w'(r)/r``.

    With ``w = sum_k a_k r^k``: ``w'/r = sum_{k>=2} k a_k r^(k-2)`` and
    ``w'' - w'/r = sum_{k>=2} k (k-2) a_k r^(k-2)``. A kernel with a linear
    term (a cusp at r = 0) has no finite density gradient there: refused.
    """
    a = [kernel.normalization * c / cutoff ** (3 + k) for k, c in enumerate(kernel.coefficients)]
    if len(a) > 1 and a[1] != 0.0:
        raise ValueError(f"the {kernel.name} kernel has a cusp at r = 0 (a linear term): the square gradient needs w'(0) = 0")
    g = tuple(float(k * a[k]) for k in range(2, len(a))) or (0.0,)
    t = tuple(float(k * (k - 2) * a[k]) for k in range(2, len(a))) or (0.0,)
    return g, t


# -- compiled passes over the pair cache (d = r_i - r_j and w'(r)/r per pair) -------------


@jit()
def _gradient_chunk(c, chunk_first, pair_first, pair_last, pair_j, pair_v, grads):
    """``grads[c]`` = chunk c's share of ``sum_j (w'(r)/r) (r_i - r_j)`` per particle (sorted order)."""
    buffer = grads[c]
    buffer[:, :] = 0.0
    cj, cv = pair_j[c], pair_v[c]
    for i in range(chunk_first[c], chunk_first[c + 1]):
        gx = 0.0
        gy = 0.0
        gz = 0.0
        for p in range(pair_first[i], pair_last[i]):
            j = cj[p]
            g = cv[p, 3]
            ux, uy, uz = g * cv[p, 0], g * cv[p, 1], g * cv[p, 2]
            gx += ux
            gy += uy
            gz += uz
            buffer[j, 0] -= ux
            buffer[j, 1] -= uy
            buffer[j, 2] -= uz
        buffer[i, 0] += gx
        buffer[i, 1] += gy
        buffer[i, 2] += gz


@jit(parallel=True)
def _gradient_pass(chunk_first, pair_first, pair_last, pair_j, pair_v, grads):
    """``_gradient_chunk`` for every chunk, in parallel."""
    for c in numba.prange(chunk_first.shape[0] - 1):
        _gradient_chunk(c, chunk_first, pair_first, pair_last, pair_j, pair_v, grads)


@jit()
def _sg_force_chunk(c, chunk_first, pair_first, pair_last, pair_j, pair_v, t_coefficients, cw, dadg, dadn, forces, virials):
    """``forces[c]``: chunk c's share of ``F_ij = -Cw H(d)(c_i - c_j) - Cw (s_i + s_j)(w'/r) d``,
    and ``virials[c, a, b]``: its share of ``sum_pairs d_a F_ij,b`` (not symmetric: F_ij is not along d)."""
    buffer = forces[c]
    buffer[:, :] = 0.0
    cj, cv = pair_j[c], pair_v[c]
    w = np.zeros((3, 3))
    for i in range(chunk_first[c], chunk_first[c + 1]):
        fx = 0.0
        fy = 0.0
        fz = 0.0
        for p in range(pair_first[i], pair_last[i]):
            j = cj[p]
            dx, dy, dz = cv[p, 0], cv[p, 1], cv[p, 2]
            r2 = dx * dx + dy * dy + dz * dz
            g = cv[p, 3]  # w'/r
            vx = dadg[i, 0] - dadg[j, 0]
            vy = dadg[i, 1] - dadg[j, 1]
            vz = dadg[i, 2] - dadg[j, 2]
            # H v = (w'/r) v + (w'' - w'/r) dhat (dhat . v); the second part vanishes at r = 0.
            radial = 0.0
            if r2 > 0.0:
                radial = horner(t_coefficients, math.sqrt(r2)) * (dx * vx + dy * vy + dz * vz) / r2
            scalar = (dadn[i] + dadn[j]) * g + radial
            px = -cw * (g * vx + scalar * dx)
            py = -cw * (g * vy + scalar * dy)
            pz = -cw * (g * vz + scalar * dz)
            fx += px
            fy += py
            fz += pz
            buffer[j, 0] -= px
            buffer[j, 1] -= py
            buffer[j, 2] -= pz
            w[0, 0] += dx * px
            w[0, 1] += dx * py
            w[0, 2] += dx * pz
            w[1, 0] += dy * px
            w[1, 1] += dy * py
            w[1, 2] += dy * pz
            w[2, 0] += dz * px
            w[2, 1] += dz * py
            w[2, 2] += dz * pz
        buffer[i, 0] += fx
        buffer[i, 1] += fy
        buffer[i, 2] += fz
    virials[c] = w


@jit(parallel=True)
def _sg_force_pass(chunk_first, pair_first, pair_last, pair_j, pair_v, t_coefficients, cw, dadg, dadn, forces, virials):
    """``_sg_force_chunk`` for every chunk, in parallel."""
    for c in numba.prange(chunk_first.shape[0] - 1):
        _sg_force_chunk(c, chunk_first, pair_first, pair_last, pair_j, pair_v, t_coefficients, cw, dadg, dadn, forces, virials)


# -- the computation -----------------------------------------------------------------


class SquareGradientComputation(CellPairPass):
    """The PythonForce computation of A_SG: a State in, (energy [kJ/mol], forces [kJ/mol/nm]) out.

    Parameters
    ----------
    kernel : PolynomialKernel
        Must be smooth at r = 0 (no linear term), as Lucy's kernel is.
    cutoff : float [nm]
        The kernel range rc; every box edge must stay above 2 rc.
    kappa_sg : float [kJ/mol nm^5]
        The SG coefficient, >= 0 (use ``kappa_sg_value`` to convert a Quantity).
    threads : int or None
        numba threads per call, as in ``numba_eos.KernelDensityComputation``.
    """

    def __init__(self, kernel: PolynomialKernel, cutoff: float, kappa_sg: float, threads: int | None = None):
        if u.is_quantity(kappa_sg) or not (isinstance(kappa_sg, (int, float)) and math.isfinite(kappa_sg) and kappa_sg >= 0):
            raise ValueError(f"kappa_sg is a float in kJ/mol nm^5, >= 0 (see kappa_sg_value), got {kappa_sg!r}")
        super().__init__(kernel, cutoff, threads)
        self.kappa_sg = float(kappa_sg)
        # w'/r comes from the pair cache; (w'' - w'/r) per pair from these coefficients.
        _, self._t = _sg_coefficients(kernel, self.cutoff)

    def _settings(self):
        return {"kernel": self.kernel, "cutoff": self.cutoff, "kappa_sg": self.kappa_sg, "threads": self.threads}

    def __call__(self, state):
        positions, edges = self._read(state)
        parameters = state.getParameters()
        result = self.energy_and_forces(positions, edges, parameters[CW])
        self._remember(state, positions, edges, parameters)
        return result

    def energy_and_forces(self, positions, box_lengths, cw: float):
        """A_SG [kJ/mol] and its forces (N, 3) [kJ/mol/nm] for ``positions`` [nm] in an orthorhombic box [nm]."""
        positions, box = self._inputs(positions, box_lengths)
        if not all_finite(positions):
            self.last_virial = np.full((3, 3), math.nan)
            return math.nan, np.full(positions.shape, math.nan)
        n_cells = self._cells(box)
        with self._numba_threads():
            xs, ys, zs, order, cell_start = sort_into_cells(positions, box, n_cells)
            nsum, chunk_first, pair_first, pair_last = self._pair_pass((xs, ys, zs), cell_start, box, n_cells)
            n = cw * (nsum + self._self_value)
            grads = np.empty((self._n_chunks, len(n), 3))
            run_chunks(_gradient_pass, _gradient_chunk, self._n_chunks, chunk_first, pair_first, pair_last, self._pair_j, self._pair_v, grads)
            grad = cw * grads.sum(axis=0)  # fixed order over chunks
            square = np.einsum("ka,ka->k", grad, grad)
            energy = 0.5 * self.kappa_sg * float(np.sum(square / n))
            dadg = np.ascontiguousarray(self.kappa_sg * grad / n[:, None])
            dadn = -0.5 * self.kappa_sg * square / n**2
            forces = np.empty((self._n_chunks, len(n), 3))
            virials = np.empty((self._n_chunks, 3, 3))
            run_chunks(_sg_force_pass, _sg_force_chunk, self._n_chunks, chunk_first, pair_first, pair_last, self._pair_j, self._pair_v,
                       self._t, float(cw), dadg, dadn, forces, virials)
            self.last_virial = virials.sum(axis=0)  # fixed order over chunks
            forces = unsort_forces(forces, order)
        return energy, forces


def square_gradient_force(kernel: PolynomialKernel, cutoff: float, kappa_sg, cw: float = 1.0, threads: int | None = None) -> openmm.PythonForce:
    """An ``openmm.PythonForce`` named "SquareGradient" computing A_SG (module docstring).

    ``kappa_sg`` is a Quantity [energy length^5], > 0; ``cutoff`` rc [nm];
    ``cw`` the default of the shared global parameter ``Cw``.
    """
    kappa = kappa_sg_value(kappa_sg)
    if kappa == 0:
        raise ValueError("kappa_sg = 0 has no square-gradient force: add none (add_square_gradient does that)")
    if not (isinstance(cw, (int, float)) and math.isfinite(cw) and cw > 0):
        raise ValueError(f"cw must be a positive number, got {cw!r}")
    computation = SquareGradientComputation(kernel, cutoff, kappa, threads)
    force = live.tag(openmm.PythonForce(computation, {CW: float(cw)}), computation)
    force.setName(FORCE_NAME)
    force.setUsesPeriodicBoundaryConditions(True)
    return force


def _cw_default(system: openmm.System, fallback: float) -> float:
    """The default value of ``Cw`` already declared by a force of the System (else ``fallback``)."""
    for force in system.getForces():
        if isinstance(force, openmm.PythonForce):
            parameters = force.getGlobalParameters()
            if CW in parameters:
                return float(parameters[CW])
        elif hasattr(force, "getNumGlobalParameters"):
            for k in range(force.getNumGlobalParameters()):
                if force.getGlobalParameterName(k) == CW:
                    return float(force.getGlobalParameterDefaultValue(k))
    return fallback


def add_square_gradient(system: openmm.System, model, kappa_sg, threads: int | None = None):
    """Append the SG force of ``model`` (its kernel, rc, Cw) to ``system``; return the force index.

    ``kappa_sg`` is a Quantity [energy length^5] >= 0; zero adds nothing and
    returns None (the model holds no more than the scene asks for). Call it
    before making a Context from ``system``, or rebuild the Context after
    (``simulation.context.reinitialize(preserveState=True)``).
    """
    kappa = kappa_sg_value(kappa_sg)
    if kappa == 0:
        return None
    if system.getNumParticles() == 0:
        raise ValueError("the System has no particles: build it with model.create_system(...) first")
    cw = _cw_default(system, model.cw)
    return system.addForce(square_gradient_force(model.kernel, model.rc, kappa * KAPPA_UNIT, cw, threads))


# -- numpy analysis: per-particle gradients and the pressure tensor ------------------------


def _checked(model, positions, box_lengths):
    positions = np.asarray(positions, dtype=float)
    box = np.asarray(box_lengths, dtype=float).reshape(3)
    if np.any(model.rc >= 0.5 * box):
        raise ValueError(f"the kernel cutoff {model.rc:.4g} nm must be below half the box {box}")
    return positions, box


def _pair_gradients(kernel, rc, cw, positions, box):
    """By a periodic k-d tree: pairs (i, j), d = r_i - r_j, ``w'/r`` and ``(w'' - w'/r)/r^2`` per pair, n_k and grad n_k."""
    i, j, d, r = periodic_pairs(positions, box, rc)
    n = np.full(len(positions), kernel.self_value(rc))
    w = kernel.value(r, rc)
    np.add.at(n, i, w)
    np.add.at(n, j, w)
    with np.errstate(invalid="ignore", divide="ignore"):
        g = np.where(r > 0, kernel.derivative(r, rc) / r, kernel.second_derivative(0.0, rc))
        t = np.where(r > 0, (kernel.second_derivative(r, rc) - g) / r**2, 0.0)
    u_pair = g[:, None] * d
    grad = np.zeros_like(positions)
    np.add.at(grad, i, u_pair)
    np.add.at(grad, j, -u_pair)
    return i, j, d, g, t, cw * n, cw * grad


def kernel_density_gradients(model, positions, box_lengths, cw: float | None = None):
    """Per-particle kernel densities n_k [nm^-3] and gradients grad n_k [nm^-4], (N,) and (N, 3), numpy.

    For analysis (the SG energy of particle k is ``kappa |grad n_k|^2/(2 n_k)``);
    ``cw`` defaults to ``model.cw``; positions [nm], orthorhombic box [nm].
    """
    positions, box = _checked(model, positions, box_lengths)
    *_, n, grad = _pair_gradients(model.kernel, model.rc, model.cw if cw is None else cw, positions, box)
    return n, grad


def square_gradient_virial(model, kappa_sg, positions, box_lengths, cw: float | None = None) -> np.ndarray:
    """The SG part of the pressure tensor [kJ/mol/nm^3], (3, 3), ``(1/V) sum_{i<j} d_ij (x) F_ij``.

    Add it to ``pressure.virial_pressure(model, ...)`` (the EoS part and the
    ideal ``N kT/V``) for the full tensor. Exact although ``F_ij`` is not
    central: A_SG depends on positions only through the pair vectors, so this
    is ``-(1/V) dA_SG/d(strain)`` (``P_aa = -(1/V) dA/d ln L_a``). ``positions`` [nm],
    ``box_lengths`` [nm] (orthorhombic), ``kappa_sg`` a Quantity; ``cw``
    defaults to ``model.cw``. Zero for kappa_SG = 0.
    """
    kappa = kappa_sg_value(kappa_sg)
    if kappa == 0:
        return np.zeros((3, 3))
    positions, box = _checked(model, positions, box_lengths)
    cw = model.cw if cw is None else cw
    i, j, d, g, t, n, grad = _pair_gradients(model.kernel, model.rc, cw, positions, box)
    dadg = kappa * grad / n[:, None]
    dadn = -0.5 * kappa * np.einsum("ka,ka->k", grad, grad) / n**2
    v = dadg[i] - dadg[j]
    scalar = (dadn[i] + dadn[j]) * g + t * np.einsum("pa,pa->p", d, v)
    pair_force = -cw * (g[:, None] * v + scalar[:, None] * d)  # F_ij, module docstring
    return np.einsum("pa,pb->ab", d, pair_force) / float(np.prod(box))


# -- the term ------------------------------------------------------------------------------


class SquareGradient(Term):
    """The square-gradient term as a ``terms.Term``: ``KernelBDModel(..., square_gradient=kappa_SG)``.

    ``kappa_sg`` is a Quantity [energy length^5] > 0 (per molecule, J m^5, or
    molar, kJ/mol nm^5). The force is the numba ``PythonForce`` on every
    backend and platform (it runs on the host).
    """

    name = "square-gradient term (square_gradient=kappa_SG)"

    def __init__(self, kappa_sg):
        self.kappa = kappa_sg_value(kappa_sg, "square_gradient")  # kJ/mol nm^5
        if self.kappa == 0:
            raise ValueError("kappa_SG = 0 is no square-gradient term: leave square_gradient out")
        self.keyword_value = kappa_sg

    @classmethod
    def from_keyword(cls, value):
        """The term for ``square_gradient=value``; None for None or 0 (no force is built)."""
        if value is None or kappa_sg_value(value, "square_gradient") == 0:
            return None
        return cls(value)

    def forces(self, build):
        model = build.model
        return [square_gradient_force(model.kernel, model.rc, self.kappa * KAPPA_UNIT, model.cw, build.threads)]

    def mode_stiffness(self, model, number_density, k, w_hat):
        # a density wave of wave number k costs kappa_SG k^2 |Cw w^ rho_k|^2 / 2 on top of the EoS (docs/theory.md)
        return self.kappa * model.cw**2 * number_density * k**4 * w_hat**2

    def stiffness_bound(self, model, number_density, k, w_hat):
        # at Cw = 1, like the EoS part of the estimate (stability.estimate)
        return self.kappa * number_density * k**4 * w_hat**2, 0.0

    def virial(self, build, positions, box, cw):
        return square_gradient_virial(build.model, self.kappa * KAPPA_UNIT, positions, box, cw)

    def describe(self):
        return f"kappa_SG={self.kappa:.6g} kJ/mol nm^5"
