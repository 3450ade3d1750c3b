"""Figures and animations of a tracking run (matplotlib, the Agg canvas only).

- :mod:`smcmc.figures.plotting`: a run's figure (scan points, true and estimated trajectories,
  the last particle cloud; per target and with the GOSPA for several), and the benchmark's
  log-log figure;
- :mod:`smcmc.figures.animation`: a run as an animated GIF, a frame per scan.

This package's ``__init__`` imports neither, so that nothing loads matplotlib before a figure is
asked for.
"""
