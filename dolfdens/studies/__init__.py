"""Studies over many runs (docs/studies.md): parameter sweeps on MPI sub-communicators, the study
table, folding-pattern analytics, growth-ring profiles and the study's figures.

Modules, each importing only those listed before it (and the layers below :mod:`dolfdens.studies`):
:mod:`~dolfdens.studies.metrics` (work, stress and porosity at a strain, plateau),
:mod:`~dolfdens.studies.runs` (the geometry and tissue type of a run folder),
:mod:`~dolfdens.studies.folding` (lumen collapse, compaction bands, localisation),
:mod:`~dolfdens.studies.ring` (tissues in series under a uniform pressure),
:mod:`~dolfdens.studies.study_table` (one row per run folder, study.csv),
:mod:`~dolfdens.studies.figures` (matplotlib, headless),
:mod:`~dolfdens.studies.records` (a run's record in a published study, put back for a lost folder),
:mod:`~dolfdens.studies.sweep` (study files, grid expansion, scheduling, resume).
The run folders themselves are read through :mod:`dolfdens.outputs.run_folder`.
"""
