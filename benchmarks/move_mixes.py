"""The effect of the product-of-marginals approximation: the default move mix ("per-target")
against all-target draws from the stored joint particles ("joint") on two parallel targets.

Usage::

    python benchmarks/move_mixes.py

Prints per separation (1 and 2 sigma_z; lambda_X = 20 per target, 10 scans, N = 2000, 8 seeds)
the mean GOSPA of each mix with their paired difference, the two targets' posterior x-x
correlation and position sd at the last scan, and the label swaps.
"""

from __future__ import annotations

import numpy as np

import smcmc
from smcmc.data.presets import preset

SEEDS = 8


def main() -> None:
    for sep in (1.0, 2.0):
        rows = []
        for s in range(SEEDS):
            sc = smcmc.simulate(preset("parallel", separation=sep, lambda_target=20.0,
                                       n_steps=10), seed=s)
            row = []
            for mix in ("per-target", "joint"):
                r = smcmc.track(sc, method="standard", seed=100 + s, moves=mix, n_iter=2000,
                                n_burn=500)
                p = r.particles[-1][:, :, :2]
                row += [r.gospa()["distance"].mean(), np.corrcoef(p[:, 0, 0], p[:, 1, 0])[0, 1],
                        p.std(axis=0).mean(), r.label_swaps]
            rows.append(row)
        a = np.array(rows)
        diff = a[:, 0] - a[:, 4]
        print(f"separation {sep:g}: GOSPA per-target {a[:, 0].mean():.3f}, joint "
              f"{a[:, 4].mean():.3f}, paired difference {diff.mean():+.3f} ± "
              f"{diff.std(ddof=1) / np.sqrt(len(diff)):.3f}; last scan x-x correlation "
              f"{a[:, 1].mean():+.3f} / {a[:, 5].mean():+.3f}; position sd {a[:, 2].mean():.4f}"
              f" / {a[:, 6].mean():.4f}; label swaps {a[:, 3].sum():.0f} / {a[:, 7].sum():.0f}")


if __name__ == "__main__":
    main()
