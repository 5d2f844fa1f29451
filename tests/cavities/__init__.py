"""Tests of dolfdens.cavities."""
