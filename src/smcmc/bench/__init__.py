"""What the samplers are measured against, and the suite that measures them.

- :mod:`smcmc.bench.suite`: the benchmark suite behind ``smcmc bench`` (every configuration
  side by side in one process, the compiled-loop floor, the machine);
- :mod:`smcmc.bench.command`: the ``smcmc bench`` command;
- :mod:`smcmc.bench.peers`: the ``particles`` library's bootstrap filter on our model, a peer;
- :mod:`smcmc.bench.cluster_track`: the cluster-then-track baseline (clustering, then Kalman
  filters with global nearest-neighbour assignment), which studies run through
  :mod:`smcmc.experiments.baselines`.

The rivals live here, beside the suite, rather than among the filters: they are not methods of
:func:`smcmc.track` (no sampler of the Poisson likelihood, none of its options), and they are
what the speed and accuracy figures are quoted against. This package's ``__init__`` imports none
of its modules (the suite and the peers import optional and heavy libraries).
"""
