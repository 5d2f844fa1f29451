"""Protocols of a densification run (docs/running.md): the run configuration, the P1–P3 set-up
of a tissue section, and the run loop that steps, records, checkpoints and resumes."""
