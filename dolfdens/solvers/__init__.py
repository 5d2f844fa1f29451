"""Solvers (docs/theory.md §4): the explicit central-difference stepper and the implicit static solvers."""
