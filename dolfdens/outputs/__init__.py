"""Outputs of a run (docs/running.md): the run folder's files and tables, ParaView fields, plots and
snapshots."""
