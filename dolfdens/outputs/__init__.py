"""Outputs of a run (SPEC §7): history tables, ParaView fields, plots and snapshots."""
