"""Tests of dolfdens.homogenization."""
