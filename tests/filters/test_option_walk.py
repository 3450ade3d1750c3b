"""Every declared option of every method is honoured or refused, for one target and for K.

The walk gives each option a value other than its default, on three small problems: a one-target
model, a K-target model with K = 1 and one with K = 3. The option must then either change the
run (its estimates, samples, counts or diagnostics) or be refused with a ``ValueError`` that
names it. The values are chosen so that the option bites on a short run (a guard of 0 keeps the
screen on where the default switches it off). The context of a value (other options, a longer
run) is given to both runs compared.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json

import numpy as np
import pytest

import smcmc
from smcmc import filters
from smcmc.data.presets import preset
from smcmc.data.scenario import Scenario, ScenarioConfig, simulate
from smcmc.models import TrackingModel
from smcmc.models.superposition import MultiTargetLikelihood
from smcmc.tracking.result import to_jsonable

RUN = {"seed": 1, "n_iter": 60, "n_burn": 20}

#: A value per option that acts on a 3-scan run, and the options it needs beside it to act.
ALTERNATIVE: dict[str, tuple[object, dict]] = {
    # With the guided joint draw (the screened samplers' default) only a target without a guide
    # refines: one with 5 points a scan, under the guard's GUARD_MIN_TARGET = 10.
    "proposal_cov": (0.02, {"lambda_target": 5.0}),
    "index": (False, {}),
    "moves": ("joint", {}),
    "n_particles": (200, {}),
    "variant": ("paper", {}),
    "delta": (0.3, {}),
    "gamma": (1.9, {}),
    "p": (2.7, {}),
    "bound": ("data-free", {"variant": "paper"}),
    "cache": (False, {}),
    "audit": (True, {}),
    "first_batch": (5, {}),
    "newton": (0, {}),
    "strata": (False, {}),
    "draw": ("prior", {}),
    # The swarm's targets lie far apart and are never exchanged: three targets side by side
    # 1 sd apart are (K = 3 only; one target has no pair).
    "exchange": (True, {"side_by_side": True}),
    # With 5 target points a scan, below the guard's GUARD_MIN_TARGET = 10, the default guard
    # switches the screen off and guard=0 keeps it on (at 30 points the surrogate is so good
    # that no guard fires).
    "guard": (0.0, {"lambda_target": 5.0}),
}


#: Target points a scan of the walk's problems.
RATE = 30.0


def _one_target(rate: float = RATE) -> Scenario:
    return simulate(ScenarioConfig(n_steps=3, lambda_target=rate, lambda_clutter=200.0), seed=3)


def _k_target_one(rate: float = RATE) -> Scenario:
    """The one-target scenario with its model as a K-target model of K = 1."""
    sc = _one_target(rate)
    one = sc.model.measurement
    meas = MultiTargetLikelihood(
        [one.lambda_target], one.meas_cov, one.lambda_clutter, one.clutter_area
    )
    return dataclasses.replace(
        sc, model=TrackingModel(sc.model.motion, meas), prior_mean=sc.prior_mean[None],
        prior_cov=sc.prior_cov[None], truth=None if sc.truth is None else sc.truth[:, None],
    )


def _k_target_three(rate: float = RATE) -> Scenario:
    return simulate(
        preset("swarm", n_targets=3, n_steps=3, lambda_target=rate, lambda_clutter=200.0), seed=3
    )


PROBLEMS = {"one-target": _one_target, "K=1": _k_target_one, "K=3": _k_target_three}


class Problems(dict):
    """The walk's problems by form (:data:`PROBLEMS`) and, on demand, at another rate."""

    def at(self, form: str, rate: float) -> Scenario:
        if (form, rate) not in self:
            self[form, rate] = PROBLEMS[form](rate)
        return self[form, rate]


@pytest.fixture(scope="module")
def problems() -> Problems:
    out = Problems()
    for form, make in PROBLEMS.items():
        out[form] = out[form, RATE] = make()
    return out


def fingerprint(result) -> str:
    """Everything a run reports but its wall time."""
    h = hashlib.sha256()
    for a in (result.estimates, result.covariances, result.particles):
        if a is not None:
            h.update(np.ascontiguousarray(a).tobytes())
    record = {
        "evaluations": result.likelihood_evaluations,
        "fraction": result.subsample_fraction,
        "acceptance": result.acceptance,
        "diagnostics": to_jsonable(result.diagnostics),
    }
    h.update(json.dumps(record, sort_keys=True, default=str).encode())
    return h.hexdigest()


def verdict(scenario: Scenario, method: str, name: str, value, context: dict) -> str:
    """``"refused"``, ``"changes"`` or ``"ignored"``: what ``name=value`` does to ``method``."""
    try:
        smcmc.track(scenario, method=method, **RUN, **{name: value})
    except ValueError as err:
        assert name in str(err), f"{method}: {name}={value!r} refused without naming it: {err}"
        return "refused"
    run = {**RUN, **context}
    base = smcmc.track(scenario, method=method, **run)
    other = smcmc.track(scenario, method=method, **run, **{name: value})
    return "ignored" if fingerprint(base) == fingerprint(other) else "changes"


def _cases():
    for method in filters.methods():
        for opt in filters.declared_options(method):
            for problem in PROBLEMS:
                yield pytest.param(method, opt.name, problem, id=f"{method}-{opt.name}-{problem}")


def test_every_option_is_walked():
    declared = {o.name for m in filters.methods() for o in filters.declared_options(m)}
    assert declared <= set(ALTERNATIVE), f"no walk value for {sorted(declared - set(ALTERNATIVE))}"


@pytest.mark.parametrize(("method", "name", "problem"), list(_cases()))
def test_option_is_honoured_or_refused(problems, method, name, problem):
    scenario = problems[problem]
    try:
        smcmc.track(scenario, method=method, **RUN)
    except ValueError:
        pytest.skip(f"{method} does not track this problem (refused whole, by its own test)")
    value, context = ALTERNATIVE[name]
    context = dict(context)
    if "lambda_target" in context:
        scenario = problems.at(problem, context.pop("lambda_target"))
    if context.pop("side_by_side", False) and problem == "K=3":
        scenario = simulate(preset("parallel", n_targets=3, separation=1.0, n_steps=3,
                                   lambda_target=RATE, lambda_clutter=200.0), seed=3)
    assert verdict(scenario, method, name, value, context) != "ignored"


@pytest.mark.parametrize("problem", list(PROBLEMS))
def test_the_walk_sees_an_ignored_value(problems, problem):
    """Negative control: a value that cannot act (the default, given explicitly) is seen as
    ignored, so a ``changes`` verdict is the option's doing and not the runs' noise."""
    for method in ("standard", "subsampled", "delayed"):
        assert verdict(problems[problem], method, "proposal_cov", 0.01, {}) == "ignored"


@pytest.mark.parametrize(
    ("method", "options", "problem", "words"),
    [
        ("delayed", {"order": 1}, "K=3", "retired"),
        ("delayed", {"newton": 0}, "K=1", "retired"),
        ("subsampled", {"cache": False}, "one-target", "variant='fast'"),
        ("subsampled", {"settle": True}, "one-target", "retired"),
        ("standard", {"moves": "joint"}, "one-target", "several targets"),
        ("subsampled", {"moves": "joint"}, "K=1", "several targets"),
    ],
)
def test_refusals_say_where_the_option_acts(problems, method, options, problem, words):
    with pytest.raises(ValueError, match=words) as err:
        smcmc.track(problems[problem], method=method, **RUN, **options)
    assert next(iter(options)) in str(err.value)


def test_the_default_given_outside_its_scope_is_accepted(problems):
    """The value the kernels use anyway is no conflict: a study can pass it to every cell."""
    smcmc.track(problems["one-target"], method="subsampled", **RUN, moves="per-target")
    smcmc.track(problems["K=1"], method="delayed", **RUN, moves="per-target")


def test_the_tracker_refuses_as_track_does(problems):
    sc = problems["K=3"]
    with pytest.raises(ValueError, match="newton"):
        smcmc.Tracker(sc.model, sc.prior_mean, sc.prior_cov, method="delayed", newton=3, seed=1)
    one = problems["one-target"]
    with pytest.raises(ValueError, match="moves"):
        smcmc.Tracker(one.model, one.prior_mean, one.prior_cov, method="delayed",
                      moves="joint", seed=1)
