"""Tests of dolfdens.solvers."""
