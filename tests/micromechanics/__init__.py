"""Tests of dolfdens.micromechanics."""
