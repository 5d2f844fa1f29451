"""Tests of dolfdens.native."""
