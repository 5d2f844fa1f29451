"""Studies over many runs (SPEC §6 table, §7 "Studies"): parameter sweeps on MPI sub-communicators,
the study table, folding-pattern analytics, growth-ring profiles and the study's figures.

Modules: :mod:`~dolfdens.studies.sweep` (study files, grid expansion, scheduling, resume, study.csv),
:mod:`~dolfdens.studies.metrics` (work, stress and porosity at a strain, plateau),
:mod:`~dolfdens.studies.folding` (lumen collapse, compaction bands, localisation),
:mod:`~dolfdens.studies.ring` (tissues in series under a uniform pressure),
:mod:`~dolfdens.studies.figures` (matplotlib, headless). See docs/studies.md.
"""
