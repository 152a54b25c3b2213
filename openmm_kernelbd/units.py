"""Unit handling at the public boundary.

Every public function takes and returns ``openmm.unit`` quantities; inside the
package all numbers are plain floats in OpenMM's unit system:

==================  =====================================================
length              nm
time                ps
mass (per particle) dalton (g/mol, OpenMM's molar mass convention)
energy              kJ/mol
temperature         K
number density      nm^-3
mass density        dalton/nm^3
pressure            kJ/mol/nm^3
compressibility     nm^3 mol/kJ
friction (zeta)     dalton/ps  (OpenMM's gamma is zeta/m, in 1/ps)
==================  =====================================================

A bare float where a dimensioned value is expected is an error, never a guess:
the classic failure of this kind of code is a silent nm/Angstrom mix-up.
"""

from __future__ import annotations

import math

import openmm.unit as u

#: Molar gas constant in kJ/mol/K, so that kT is in kJ/mol.
R_KJ = u.MOLAR_GAS_CONSTANT_R.value_in_unit(u.kilojoule_per_mole / u.kelvin)

_NA = u.AVOGADRO_CONSTANT_NA

#: OpenMM molar units of each internal quantity.
LENGTH = u.nanometer
TIME = u.picosecond
MASS = u.dalton
TEMPERATURE = u.kelvin
ENERGY = u.kilojoule_per_mole
NUMBER_DENSITY = u.nanometer**-3
MASS_DENSITY = u.dalton / u.nanometer**3
PRESSURE = u.kilojoule_per_mole / u.nanometer**3
COMPRESSIBILITY = PRESSURE**-1
FRICTION = u.dalton / u.picosecond


def _require_quantity(value, name):
    if not u.is_quantity(value):
        raise TypeError(
            f"{name} must be an openmm.unit Quantity (for example "
            f"{name}=1.0*unit.<something>), got the bare value {value!r}"
        )


def _in(value, name, molar_unit, absolute_unit=None, avogadro_power=1):
    """Value of ``value`` in ``molar_unit``.

    ``absolute_unit`` is the same dimension per molecule rather than per mole
    (kg vs g/mol, Pa vs kJ/mol/nm^3); quantities in it are multiplied by
    Avogadro's number to the ``avogadro_power``, so both conventions work.
    """
    _require_quantity(value, name)
    if value.unit.is_compatible(molar_unit):
        return value.value_in_unit(molar_unit)
    if absolute_unit is not None and value.unit.is_compatible(absolute_unit):
        return (value * _NA**avogadro_power).value_in_unit(molar_unit)
    raise TypeError(f"{name} has unit {value.unit}, which is not a {molar_unit.get_name()!r}-like unit")


def positive(value, name, convert=None, what=None):
    """``convert(value, name)``, checked positive and finite; the error quotes ``value`` as the user gave it.

    Without ``convert`` the value is a plain (dimensionless or internal-unit) number.
    """
    number = float(value) if convert is None else convert(value, name)
    if not (math.isfinite(number) and number > 0):
        raise ValueError(f"{what or name} must be positive and finite, got {value}")
    return number


def length(value, name="length"):
    return _in(value, name, LENGTH)


def time(value, name="time"):
    return _in(value, name, TIME)


def temperature(value, name="temperature"):
    return _in(value, name, TEMPERATURE)


def mass(value, name="mass"):
    """Particle mass in dalton; accepts g/mol-like or kg-like units."""
    return _in(value, name, MASS, u.kilogram)


def mass_density(value, name="density"):
    """Mass density in dalton/nm^3; accepts kg/m^3 (or g/cm^3, ...)."""
    return _in(value, name, MASS_DENSITY, u.kilogram / u.meter**3)


def pressure(value, name="pressure"):
    """Pressure in kJ/mol/nm^3; accepts bar, atm, Pa, GPa or kJ/mol/nm^3."""
    return _in(value, name, PRESSURE, u.pascal)


def compressibility(value, name="compressibility"):
    """Compressibility in nm^3 mol/kJ; accepts 1/GPa, 1/bar, 1/atm, ..."""
    return _in(value, name, COMPRESSIBILITY, u.pascal**-1, avogadro_power=-1)


def friction(value, name="friction"):
    """Particle friction coefficient zeta in dalton/ps; accepts kg/s."""
    return _in(value, name, FRICTION, u.kilogram / u.second)


def number_density(value, name="number density"):
    return _in(value, name, NUMBER_DENSITY)


def as_mass_density(value):
    """Internal mass density -> Quantity in kg/m^3."""
    return (value * MASS_DENSITY / _NA).in_units_of(u.kilogram / u.meter**3)


def as_pressure(value):
    """Internal pressure -> Quantity in bar."""
    return (value * PRESSURE / _NA).in_units_of(u.bar)


def as_compressibility(value):
    """Internal compressibility -> Quantity in 1/GPa."""
    return (value * COMPRESSIBILITY * _NA).in_units_of(u.gigapascal**-1)
