"""Label swaps and GOSPA in the `crossing` and `parallel` (2 sigma_z) presets: the standard
sampler, exact delayed acceptance and the cluster-then-track baseline, 10 seeds each.

Usage::

    python benchmarks/label_swaps.py
"""

from __future__ import annotations

import numpy as np

import smcmc
import smcmc.experiments.baselines as baselines
from smcmc import seeds
from smcmc.data.presets import preset

SEEDS = 10


def main() -> None:
    for name, cfg in (("crossing", preset("crossing")),
                      ("parallel", preset("parallel", separation=2.0))):
        out: dict[str, list] = {}
        for s in range(SEEDS):
            sc = smcmc.simulate(cfg, seed=s)
            for m in ("standard", "delayed"):
                r = smcmc.track(sc, method=m, seed=1000 + s)
                out.setdefault(m, []).append((r.label_swaps, r.gospa()["distance"].mean()))
            opts = baselines.resolve_options("cluster-track", {})
            r = baselines.run("cluster-track", sc, seeds.root(1000 + s), opts)
            out.setdefault("cluster-track", []).append((r.label_swaps,
                                                        r.gospa()["distance"].mean()))
        for m, v in out.items():
            a = np.array(v, dtype=float)
            print(f"{name} {m}: label swaps {int(a[:, 0].sum())} in {int((a[:, 0] > 0).sum())} "
                  f"of {len(a)} runs, mean GOSPA {a[:, 1].mean():.3f}")


if __name__ == "__main__":
    main()
