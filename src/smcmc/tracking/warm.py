"""Warm-up: load (or compile) a method's kernels before a timed run.

One helper for the command line, the study runner and the benchmarks, so that numba's
compilation (or the loading of its cache) is never counted in a run's seconds. It tracks a tiny
simulated problem with :func:`smcmc.track`, which is why it lives above the filters and
:mod:`smcmc.tracking.batch`, not in the methods' registry.
"""

from __future__ import annotations

import dataclasses
import json
from typing import Any

from smcmc.data.scenario import ScenarioConfig, simulate
from smcmc.filters import registry
from smcmc.models.base import PoissonClutterLikelihood, TrackingModel
from smcmc.tracking.batch import track

_WARM: set[str] = set()


def warm_up(name: str, options: dict[str, Any] | None = None, measurement: Any = None) -> None:
    """Load (or compile) the kernels of method ``name`` with ``options`` on a tiny problem, so
    that numba's compilation (or cache loading) is not counted in the seconds of the next real
    run. Done once per process for each (method, options, measurement model class); methods
    without a compiled kernel (``kalman``) and unregistered names (the ``particles`` peer) are
    skipped.

    ``measurement``: the measurement model the timed runs will use (default: the uniform one).
    The kernels are compiled once per record type, so a model of another class (a clutter map)
    needs a warm-up of its own: the tiny problem is then tracked with the model class's
    ``warm_up_model(uniform)``, a model of that class standing for the tiny uniform one.
    """
    options = dict(options or {})
    if name == "kalman" or name not in registry.methods():
        return
    cls = None if measurement is None else type(measurement)
    if cls is PoissonClutterLikelihood:
        cls = None
    key = name + json.dumps(options, sort_keys=True, default=repr)
    if cls is not None:
        key += f"|{cls.__module__}.{cls.__qualname__}"
    if key in _WARM:
        return
    tiny = simulate(ScenarioConfig(n_steps=2, lambda_target=20.0, lambda_clutter=80.0), seed=0)
    if cls is not None:
        stand_in = cls.warm_up_model(tiny.model.measurement)
        tiny = dataclasses.replace(tiny, model=TrackingModel(tiny.model.motion, stand_in))
    track(tiny, method=name, seed=0, n_iter=10, n_burn=2, **options)
    _WARM.add(key)
