"""Exports of a model to other codes: ``lammps`` (pair_style eam/alloy tables, data and input files)."""
