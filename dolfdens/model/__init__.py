"""The mechanical model (docs/theory.md §4): cell-wall materials as UFL forms, and the lumped mass."""
