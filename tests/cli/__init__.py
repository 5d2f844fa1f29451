"""Tests of dolfdens.cli."""
