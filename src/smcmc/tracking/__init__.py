"""Tracking: the problem a filter solves, :func:`smcmc.track`, the streaming tracker and what
is built around them.

- :mod:`smcmc.tracking.problem`: the validated scans, model and prior
  (:class:`~smcmc.tracking.problem.Problem`), what every method runs on;
- :mod:`smcmc.tracking.result`: :class:`~smcmc.tracking.result.TrackResult` and
  :func:`~smcmc.tracking.result.to_jsonable`;
- :mod:`smcmc.tracking.batch`: :func:`~smcmc.tracking.batch.track`, every scan of a recording
  at once;
- :mod:`smcmc.tracking.streaming`: :class:`~smcmc.tracking.streaming.Tracker`, one scan at a
  time, with the same numbers; :mod:`smcmc.tracking.checkpoint`: its checkpoints;
- :mod:`smcmc.tracking.warm`: :func:`~smcmc.tracking.warm.warm_up`, the kernels loaded before a
  timed run;
- :mod:`smcmc.tracking.inputs`: the ``track`` and ``simulate`` commands' inputs assembled from
  their arguments; :mod:`smcmc.tracking.follow`: ``smcmc track --follow``.

The methods (:mod:`smcmc.filters`) run on the problem and return what the result holds, and
:func:`~smcmc.tracking.batch.track` runs the methods: the problem and the result sit below the
filters, the rest above them. So this package's ``__init__`` imports none of its modules, and
the package's top level re-exports what most programs need (:func:`smcmc.track`,
:class:`smcmc.Tracker`, ...).
"""
