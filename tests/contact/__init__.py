"""Tests of dolfdens.contact."""
