"""Tests of dolfdens.model."""
