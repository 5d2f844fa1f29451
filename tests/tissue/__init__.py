"""Tests of dolfdens.tissue."""
