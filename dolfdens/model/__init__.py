"""The mechanical model (SPEC §4): cell-wall materials as UFL forms, and the lumped mass."""
