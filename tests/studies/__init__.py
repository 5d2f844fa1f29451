"""Tests of dolfdens.studies."""
