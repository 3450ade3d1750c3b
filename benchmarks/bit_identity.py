"""Fingerprints of every method's numbers (one target, and several), to check a refactor
changes no bit.

Usage::

    python benchmarks/bit_identity.py write FILE   # record the fingerprints of this checkout
    python benchmarks/bit_identity.py check FILE   # recompute and compare; exit 1 on a change

Each case tracks a fixed simulated scenario with a fixed seed and hashes (SHA-256) the raw bytes
of the estimates, covariances and particles and every field of ``TrackResult.summary()`` but
``seconds``. Run ``make clean-cache`` first on both sides: numba's on-disk cache does not notice
a changed dependency, and a stale kernel would hide a difference.
"""

from __future__ import annotations

import hashlib
import json
import sys
from typing import Any

import numpy as np

import smcmc
from smcmc.data.presets import preset

#: (label, scenario config, track keywords). Small enough to run in well under a minute, and
#: covering every method, both variants, the guard's paths, empty scans and irregular times.
CASES: tuple[tuple[str, dict[str, Any], dict[str, Any]], ...] = (
    ("standard", {}, {"method": "standard"}),
    ("fast", {}, {"method": "subsampled", "audit": True}),
    ("fast-nostrata", {}, {"method": "subsampled", "strata": False}),
    ("fast-lowrate", {"lambda_target": 5.0}, {"method": "subsampled"}),
    ("fast-manoeuvre", {"sigma_x": 2.0}, {"method": "subsampled"}),
    ("paper", {}, {"method": "subsampled", "variant": "paper", "audit": True}),
    ("paper-tighter", {}, {"method": "subsampled", "variant": "paper", "bound": "tighter"}),
    ("delayed", {}, {"method": "delayed"}),
    ("bootstrap", {}, {"method": "bootstrap"}),
    ("laplace", {}, {"method": "laplace"}),
    ("laplace-lowrate", {"lambda_target": 5.0}, {"method": "laplace"}),
    ("kalman", {"lambda_clutter": 0.0}, {"method": "kalman"}),
    ("standard-noclutter", {"lambda_clutter": 0.0}, {"method": "standard"}),
    ("standard-full", {}, {"method": "standard", "index": False}),
    ("standard-k2", {"preset": "parallel", "lambda_target": 100.0}, {"method": "standard"}),
    ("standard-k2-joint", {"preset": "parallel", "lambda_target": 100.0},
     {"method": "standard", "moves": "joint"}),
    ("delayed-k2", {"preset": "crossing", "lambda_target": 100.0}, {"method": "delayed"}),
    ("standard-k3-full", {"preset": "swarm", "n_targets": 3, "lambda_target": 100.0},
     {"method": "standard", "index": False}),
    # New cases go last: a case's scenario and track seeds are its position in this list.
    ("fast-k3", {"preset": "swarm", "n_targets": 3, "lambda_target": 100.0},
     {"method": "subsampled", "audit": True}),
)
N_STEPS = 6
N_ITER, N_BURN = 200, 50


def _digest(value: Any) -> str:
    h = hashlib.sha256()
    if isinstance(value, np.ndarray):
        h.update(str(value.dtype).encode())
        h.update(str(value.shape).encode())
        h.update(np.ascontiguousarray(value).tobytes())
    else:
        h.update(json.dumps(value, sort_keys=True, default=str).encode())
    return h.hexdigest()[:16]


def fingerprints() -> dict[str, dict[str, str]]:
    out = {}
    for i, (label, config, kwargs) in enumerate(CASES):
        if "preset" in config:
            params = {k: v for k, v in config.items() if k != "preset"}
            cfg = preset(config["preset"], n_steps=N_STEPS, **params)
        else:
            cfg = smcmc.ScenarioConfig(n_steps=N_STEPS, **config)
        sc = smcmc.simulate(cfg, seed=100 + i)
        # An irregular time grid and an empty scan exercise the interval and empty-scan paths.
        times = np.cumsum(np.r_[1.0, np.linspace(0.5, 1.5, N_STEPS - 1)])
        scans = [s.copy() for s in sc.scans]
        scans[2] = scans[2][:0]
        r = smcmc.track(
            scans=scans, model=sc.model, prior_mean=sc.prior_mean, prior_cov=sc.prior_cov,
            truth=sc.truth, times=times, seed=i, n_iter=N_ITER, n_burn=N_BURN, **kwargs,
        )
        summary = {k: v for k, v in r.summary().items() if k != "seconds"}
        out[label] = {
            "estimates": _digest(r.estimates),
            "covariances": _digest(r.covariances),
            "particles": _digest(r.particles) if r.particles is not None else "none",
            "summary": _digest(summary),
        }
    return out


def main(argv: list[str]) -> int:
    if len(argv) != 2 or argv[0] not in ("write", "check"):
        print(__doc__)
        return 2
    mode, path = argv
    now = fingerprints()
    if mode == "write":
        with open(path, "w") as fh:
            json.dump(now, fh, indent=1, sort_keys=True)
            fh.write("\n")
        print(f"wrote {len(now)} fingerprints to {path}")
        return 0
    with open(path) as fh:
        then = json.load(fh)
    changed = [
        f"{label}.{field}"
        for label in sorted(set(then) | set(now))
        for field in sorted(set(then.get(label, {})) | set(now.get(label, {})))
        if then.get(label, {}).get(field) != now.get(label, {}).get(field)
    ]
    for name in changed:
        print(f"changed: {name}")
    print(f"{len(now)} cases, {len(changed)} fields changed")
    return 1 if changed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
