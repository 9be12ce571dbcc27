"""Studies: sweeps and optimisations over scenario keys (``exo-mj sweep``, ``exo-mj optimize``).

Modules: :mod:`~exo_mj.study.spec` (the study file), :mod:`~exo_mj.study.sampling` (grid, Sobol', Latin
hypercube), :mod:`~exo_mj.study.engine` (parallel runs on local processes or Dask; also used by ``exo-mj paper``),
:mod:`~exo_mj.study.results` (records, metrics, CSV), :mod:`~exo_mj.study.sweep`, :mod:`~exo_mj.study.optimize`.
Design and file formats: docs/design-study.md.
"""
