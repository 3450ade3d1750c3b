"""The kernels' measurement-model interface (src/smcmc/kernels/likelihoods/measurement.py):
registration, dispatch by record type, and a new model as one module plus its registration."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import types
from pathlib import Path
from typing import NamedTuple

import numba
import numpy as np
import pytest

from smcmc.kernels.likelihoods import measurement
from smcmc.kernels.likelihoods import uniform as lk
from smcmc.models import PoissonClutterLikelihood, TrackingModel

SRC = Path(__file__).resolve().parents[2] / "src"


def test_a_module_missing_a_function_is_refused_by_name():
    module = types.ModuleType("half_a_model")
    for name in measurement.FUNCTIONS[:-1]:
        setattr(module, name, getattr(lk, name))
    with pytest.raises(TypeError, match="does not implement precision"):
        measurement.register(tuple, module)


def test_an_unregistered_record_is_refused_by_name():
    class Stranger(NamedTuple):
        p00: float

    with pytest.raises(TypeError, match="rec: Stranger is not a registered"):
        measurement.loglik_sum(Stranger(1.0), np.zeros(1), np.zeros(1), 0.0, 0.0)


def test_a_measurement_model_of_an_unknown_kind_is_refused_by_name():
    with pytest.raises(ValueError, match="measurement must be one of the registered"):
        TrackingModel(measurement=object())


def test_python_calls_dispatch_to_the_registered_module():
    rec = PoissonClutterLikelihood().kernel_record
    zx, zy = np.array([0.3, 40.0]), np.array([-0.2, 7.0])
    assert measurement.loglik_sum(rec, zx, zy, 0.0, 0.0) == lk.loglik_sum(rec, zx, zy, 0.0, 0.0)
    assert measurement.precision(rec) == (1.0, 0.0, 1.0)


# --- a new model is one module and its registration -------------------------------------------

_TOY_RUN = """
import json, numpy as np, smcmc, toy_model
from smcmc.models import PoissonClutterLikelihood, TrackingModel
sc = smcmc.simulate(smcmc.ScenarioConfig(n_steps=3, lambda_target=20.0, lambda_clutter=80.0),
                    seed=4)
model = TrackingModel(motion=sc.model.motion, measurement=toy_model.DoubledLikelihood(
    lambda_target=20.0, lambda_clutter=80.0))
twice = TrackingModel(motion=sc.model.motion, measurement=PoissonClutterLikelihood(
    lambda_target=20.0, lambda_clutter=80.0))
z, pos = sc.scans[1], sc.truth[1]
kw = dict(prior_mean=sc.prior_mean, prior_cov=sc.prior_cov, method="standard", seed=1,
          n_iter=60, n_burn=10)
refused = {}
for method, extra in (("standard", {}), ("delayed", {}), ("subsampled", {})):
    try:
        smcmc.track(scans=sc.scans, model=model, **{**kw, "method": method, **extra})
    except ValueError as err:
        refused[method] = str(err)
kw["index"] = False
a = smcmc.track(scans=sc.scans, model=model, **kw)
b = smcmc.track(scans=[np.vstack([s, s]) for s in sc.scans], model=twice, **kw)
print(json.dumps({
    "terms": bool(np.array_equal(model.log_terms(z, pos), 2.0 * twice.log_terms(z, pos))),
    "gradients": bool(np.array_equal(model.gradients(z, pos), 2.0 * twice.gradients(z, pos))),
    "sum": model.log_likelihood(z, pos) == 2.0 * twice.log_likelihood(z, pos),
    "estimates": float(np.abs(a.estimates - b.estimates).max()),
    "refused": refused,
}))
"""


def _toy_cache(root: Path) -> Path:
    """The numba cache of the toy model's processes, named by what their compiled code is
    built from: numba checks only each kernel's own source file, and the toy model's functions
    are inlined into kernels whose files do not change with it."""
    toy = Path(__file__).resolve().parents[1] / "toy_model.py"
    digest = hashlib.sha256(f"{numba.__version__} {sys.version}".encode())
    kernels = SRC / "smcmc" / "kernels"
    for path in [*sorted(kernels.rglob("*.py")), toy]:
        name = path.relative_to(kernels) if path.is_relative_to(kernels) else path.name
        digest.update(f"{name}\0".encode() + path.read_bytes())
    return root / f"toy-model-{digest.hexdigest()[:16]}"


def test_a_new_model_is_one_module_and_reaches_the_samplers(numba_test_cache):
    """``tests/toy_model.py`` counts every point twice: the same posterior as a scan with every
    point given twice, so the standard sampler must see the same log-likelihood ratios (to the
    rounding of the sums' order) and, with the same seed, give the same estimates.

    It runs in a process with a numba cache of its own: numba's cache index pickles the record
    types a kernel was compiled for, and an index naming a test-only module would break every
    later process that cannot import it. That cache is kept between runs (compiling the
    sampler afresh takes most of a minute), under a name that changes with the kernels.
    """
    env = {**os.environ, "NUMBA_CACHE_DIR": str(_toy_cache(numba_test_cache)),
           "PYTHONPATH": os.pathsep.join([str(Path(__file__).resolve().parents[1]), str(SRC)])}
    out = subprocess.run([sys.executable, "-c", _TOY_RUN], env=env, capture_output=True,
                         text=True, check=True, timeout=600)
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got["terms"] and got["gradients"] and got["sum"]
    # The index and the screened samplers rest on the superposition likelihood: a model with
    # formulas of its own is refused by name, never run silently without them.
    assert got["refused"]["standard"].startswith("index: ")
    assert "superposition kernels" in got["refused"]["delayed"]
    assert "superposition kernels" in got["refused"]["subsampled"]
    # Same proposals and decisions: equal up to the sums' rounding, or far apart if one flipped.
    assert got["estimates"] < 1e-9


def test_a_record_defined_in_a_script_is_refused():
    """A record class of ``__main__`` would enter numba's cache index and break every other
    process that loads it."""
    script = types.SimpleNamespace(__name__="__main__")
    cls = type("Local", (tuple,), {"__module__": script.__name__})
    with pytest.raises(TypeError, match="importable module"):
        measurement.register(cls, lk)
