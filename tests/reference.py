"""A brute-force numpy twin of the model, written from docs/theory.md, not from the package.

All pairs by minimum image, Lucy's kernel in its closed form (eq 69), the EoS
free energies and pressures as printed in docs/theory.md section 4. Units: nm,
kJ/mol, dalton, K, as in OpenMM.
"""

import numpy as np

R_KJ = 8.31446261815324e-3  # kJ/mol/K
AVOGADRO = 6.02214076e23
# 1 kg/m^3 in dalton/nm^3: (1e3 g/kg * N_A / mol) / (1e27 nm^3/m^3)
KG_M3 = 1e3 * AVOGADRO / 1e27
# 1 Pa in kJ/mol/nm^3: (1e-3 kJ/J * N_A) / (1e27 nm^3/m^3)
PASCAL = 1e-3 * AVOGADRO / 1e27


def lucy(r, rc):
    x = r / rc
    return np.where(x < 1, 105.0 / (16 * np.pi * rc**3) * (1 + 3 * x) * (1 - x) ** 3, 0.0)


def lucy_d1(r, rc):
    x = r / rc
    return np.where(x < 1, -315.0 / (4 * np.pi * rc**5) * r * (1 - x) ** 2, 0.0)


def lucy_d2(r, rc):
    x = r / rc
    return np.where(x < 1, -315.0 / (4 * np.pi * rc**5) * (1 - x) * (1 - 3 * x), 0.0)


class HelfandTwin:
    """a_ex = (n/nr - 1)^2/(2 kappa_r), per particle f = a_ex/n, P_ex = ((n/nr)^2 - 1)/(2 kappa_r)."""

    def __init__(self, number_density_r, kappa_r):
        self.nr, self.kappa = number_density_r, kappa_r

    def f(self, n):
        return (n / self.nr - 1) ** 2 / (2 * self.kappa * n)

    def p(self, n):
        return ((n / self.nr) ** 2 - 1) / (2 * self.kappa)


class SanchezLacombeTwin:
    """Per particle f = (P*/n*)(-rt + Tt (1/rt - 1) ln(1 - rt)), P_ex = P*(-rt^2 - Tt (ln(1-rt) + rt))."""

    def __init__(self, n_star, p_star, tt):
        self.n_star, self.p_star, self.tt = n_star, p_star, tt

    def f(self, n):
        rt = n / self.n_star
        return self.p_star / self.n_star * (-rt + self.tt * (1 / rt - 1) * np.log(1 - rt))

    def p(self, n):
        rt = n / self.n_star
        return self.p_star * (-(rt**2) - self.tt * (np.log(1 - rt) + rt))


def pair_geometry(positions, box):
    """All i<j pairs: indices, minimum-image separation vectors r_i - r_j and distances."""
    i, j = np.triu_indices(len(positions), k=1)
    d = positions[i] - positions[j]
    d -= box * np.round(d / box)
    return i, j, d, np.linalg.norm(d, axis=1)


def densities(positions, box, rc, cw):
    """n_k = Cw sum_j w(r_jk), self term included (eq 13)."""
    i, j, _, r = pair_geometry(positions, box)
    w = lucy(r, rc)
    n = np.full(len(positions), float(lucy(np.array(0.0), rc)))
    np.add.at(n, i, w)
    np.add.at(n, j, w)
    return cw * n


def energy_and_forces(positions, box, rc, cw, eos):
    """Energy sum_k f(n_k) [kJ/mol] and the symmetric force of docs/theory.md eq 3.3 [kJ/mol/nm]."""
    n = densities(positions, box, rc, cw)
    i, j, d, r = pair_geometry(positions, box)
    fprime = eos.p(n) / n**2  # df/dn = P_ex/n^2
    with np.errstate(invalid="ignore", divide="ignore"):
        scalar = np.where(r > 0, -cw * (fprime[i] + fprime[j]) * lucy_d1(r, rc) / r, 0.0)
    pair_force = scalar[:, None] * d
    forces = np.zeros_like(positions)
    np.add.at(forces, i, pair_force)
    np.add.at(forces, j, -pair_force)
    return float(np.sum(eos.f(n))), forces
