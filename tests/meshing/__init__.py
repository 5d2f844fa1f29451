"""Tests of dolfdens.meshing."""
