"""Tests of dolfdens.protocols."""
