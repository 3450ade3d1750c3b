"""The data a filter runs on: simulated scenarios and their presets, and the files of scans.

- :mod:`smcmc.data.scenario`: the paper's scenario, :class:`~smcmc.data.scenario.ScenarioConfig`
  and :func:`~smcmc.data.scenario.simulate` (the truth and the scans, ``K`` targets, a clutter
  map or a clutter cluster);
- :mod:`smcmc.data.presets`: scenarios named for what they test (``crossing``, ``parallel``,
  ``swarm``);
- :mod:`smcmc.data.io`: scans, truth and prior tables (CSV, Parquet, NPZ) and scenario
  archives.

Every file is written atomically (:mod:`smcmc.atomic`). The package's top level re-exports the
names most programs need (:func:`smcmc.simulate`, :func:`smcmc.read_scans`, ...).
"""
