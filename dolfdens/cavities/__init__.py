"""Fluid cavities in the lumens (docs/theory.md §6, P3): volume-controlled pressure as a follower load."""
from dolfdens.cavities.fluid import FluidCavities, HydraulicFluid

__all__ = ["FluidCavities", "HydraulicFluid"]
