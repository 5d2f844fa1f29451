"""Tests of dolfdens.outputs."""
