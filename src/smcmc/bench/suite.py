"""The benchmark suite behind ``smcmc bench``: every sampler configuration side by side.

For each mean total of points per scan (clutter : target = 4 : 1, the paper's default ratio)
and each seed, every configuration tracks the *same* simulated scenario with the *same* sampler
seed, one after the other in one process, so the ratios are paired. Each finished
(configuration, total, seed) row is written to ``raw.csv`` at once, atomically, and a rerun with
the same folder skips the rows already there.

Timing is wall time of :func:`smcmc.track` (compiled kernels loaded before anything is timed).
The audit of the subsampled decisions needs a full-data pass per decision, so it runs in a
second, untimed call on the first ``audit_seeds`` seeds.

:func:`run_study_suite` runs the cells of a study (``smcmc bench --suite regimes``) the same
way: the study's own tasks (same scenarios, same sampler seeds, same records as
``smcmc experiment``), but one after the other in this process, every method of a scenario
back to back, so that its time ratios are measured side by side.
"""

from __future__ import annotations

import json
import os
import platform
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np
import pandas as pd
from numba import njit

from smcmc import _validation as v
from smcmc import filters, limits, seeds
from smcmc.atomic import atomic_write
from smcmc.data.scenario import ScenarioConfig, simulate
from smcmc.kernels.likelihoods.measurement import loglik_sum
from smcmc.tracking.batch import track
from smcmc.tracking.result import to_jsonable

#: Mean points per scan of the suite (issue targets: 500 ... 50,000).
DEFAULT_TOTALS = (500, 2500, 10000, 50000)
#: Seeds per total: the accuracy criterion pairs RMSEs over at least 20 scenarios.
DEFAULT_SEEDS = 20
#: A configuration counts only if its mean RMSE is within this fraction of the standard's.
RMSE_TOLERANCE = 0.05
REFERENCE = "standard"
#: The second reference of the time ratios: the standard sampler without the index.
FULL_REFERENCE = "standard-full"
#: Name of the suite of :data:`CONFIGS` over :data:`DEFAULT_TOTALS` (``smcmc bench``'s default).
MAIN_SUITE = "main"


@dataclass(frozen=True)
class BenchConfig:
    """One configuration of the suite: a method, its options and what it isolates."""

    name: str
    method: str
    options: MappingProxyType = field(default_factory=lambda: MappingProxyType({}))
    doc: str = ""
    max_seeds: int | None = None  # the slow peers run on fewer seeds
    audit: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "options", MappingProxyType(dict(self.options)))
        check_options(self.method, dict(self.options), f"configuration {self.name!r}")


#: Options of the peers, which are not methods of :func:`smcmc.track`: the ``particles``
#: bootstrap filter takes the bootstrap filter's declared ``n_particles``.
PEER_OPTIONS = {"particles": "bootstrap"}


def check_options(method: str, options: dict[str, Any], where: str) -> None:
    """Check a configuration's options against its method's declaration (names and values):
    a configuration that ``track`` would refuse is refused when it is defined."""
    try:
        filters.resolve_options(PEER_OPTIONS.get(method, method), options)
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None


def _cfg(name, method, doc, max_seeds=None, audit=False, **options) -> BenchConfig:
    return BenchConfig(name, method, options, doc, max_seeds, audit)


#: The suite, in the order of the table.
CONFIGS: tuple[BenchConfig, ...] = (
    _cfg("standard", "standard", "full-data sequential MCMC (Algorithm 1), current terms cached, "
         "spatial index: the strongest exact sampler"),
    _cfg("standard-full", "standard", "the same without the index: every point summed",
         index=False),
    _cfg("laplace", "laplace", "iterated Gaussian (Laplace) filter: the cheap rival, no samples"),
    _cfg("bootstrap", "bootstrap", "our bootstrap particle filter, 500 particles",
         n_particles=500),
    _cfg("particles-bootstrap", "particles", "bootstrap PF of the `particles` library, 500 "
         "particles", max_seeds=5, n_particles=500),
    _cfg("paper", "subsampled", "the paper's Algorithms 2 and 3 (variant='paper')", audit=True,
         variant="paper"),
    _cfg("paper-nocache", "subsampled", "paper, without the current-state cache",
         max_seeds=5, variant="paper", cache=False),
    _cfg("delayed-exact", "delayed", "exact delayed acceptance: the second-order screen at the "
         "mode, the correction on the indexed points"),
    _cfg("fast-nostrata", "subsampled", "the screen, subsampled corrections with the global "
         "bound on every point", audit=True, strata=False),
    _cfg("fast", "subsampled", "default: the screen, subsampled corrections with strata",
         audit=True),
    _cfg("fast-first8", "subsampled", "default with a first batch of 8", first_batch=8),
    _cfg("fast-gamma2", "subsampled", "default with gamma = 2", gamma=2.0),
)


def config_names() -> tuple[str, ...]:
    return tuple(c.name for c in CONFIGS)


def machine() -> dict[str, Any]:
    """Cores, CPU model and versions: printed with every table and stored with the CSV."""
    from smcmc.experiments.store import versions

    cpu = platform.processor() or "unknown"
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    v_ = versions()
    return {
        "cores": v_["cpu_count"], "cpu": cpu, "python": v_["python"], "numpy": v_["numpy"],
        "numba": v_["numba"],
    }


def compiled_floor_ns(repeats: int = 400) -> float:
    """Nanoseconds per term of the bare compiled loop ``sum_i l_i`` (the standard's floor).

    Timed on a scan of the paper's default scene (best of 5 rounds), at positions spread like
    the samplers' proposals, so that the share of points whose ``exp`` underflows is theirs.
    """
    sc = simulate(ScenarioConfig(n_steps=1), seed=0)
    z = sc.scans[0]
    zx, zy = np.ascontiguousarray(z[:, 0]), np.ascontiguousarray(z[:, 1])
    rec = sc.model.measurement.scan_record(zx, zy)
    x0, y0 = sc.truth[0, 0], sc.truth[0, 1]
    _repeat_sums(rec, zx, zy, x0, y0, 1)
    best = np.inf
    for _ in range(5):
        start = time.perf_counter()
        _repeat_sums(rec, zx, zy, x0, y0, repeats)
        best = min(best, (time.perf_counter() - start) / (repeats * len(zx)))
    return best * 1e9


@njit(cache=True)
def _repeat_sums(rec, zx, zy, x0, y0, repeats):
    """``repeats`` full sums in one compiled loop (no dispatch cost), at positions spread over
    about one measurement sd around ``(x0, y0)`` like the samplers' proposals."""
    acc = 0.0
    for r in range(repeats):
        acc += loglik_sum(rec, zx, zy, x0 + 0.7 * np.sin(r), y0 + 0.7 * np.cos(0.7 * r))
    return acc


def scenario_for(total: float, seed: int, index: int, n_steps: int = 20):
    """The scenario of row ``index`` at ``total`` points a scan (4:1), on its own stream."""
    cfg = ScenarioConfig(
        n_steps=n_steps, lambda_target=total / 5.0, lambda_clutter=4.0 * total / 5.0
    )
    ss = seeds.child(seeds.root(seed), seeds.SETTING, int(total), seeds.RUN, index)
    return simulate(cfg, seed=ss)


def _sampler_seed(seed: int, total: float, index: int) -> np.random.SeedSequence:
    return seeds.child(seeds.root(seed), seeds.SETTING, int(total), seeds.RUN, index, seeds.METHOD)


def _run_one(cfg: BenchConfig, scenario, sampler_seed) -> dict[str, Any]:
    n_scans = scenario.n_steps
    points = float(np.mean(scenario.n_points))
    if cfg.method == "particles":
        from smcmc.bench.peers import particles_bootstrap

        res = particles_bootstrap(scenario, seed=sampler_seed, **cfg.options)
        n_p = cfg.options.get("n_particles", 500)
        return {
            "seconds": res.seconds, "mean_rmse": res.mean_rmse,
            "evaluations_per_scan": n_p * points, "D": 1.0, "points_per_scan": points,
            "seconds_per_scan": res.seconds / n_scans,
        }
    res = track(scenario, method=cfg.method, seed=sampler_seed, **cfg.options)
    return {
        "seconds": res.seconds, "mean_rmse": res.mean_rmse,
        "evaluations_per_scan": res.likelihood_evaluations / n_scans,
        "D": res.subsample_fraction, "points_per_scan": points,
        "seconds_per_scan": res.seconds / n_scans,
    }


def _audit(cfg: BenchConfig, scenario, sampler_seed) -> float:
    res = track(scenario, method=cfg.method, seed=sampler_seed, audit=True, **cfg.options)
    return float(res.diagnostics["audit"]["disagreement_fraction"])


def warm_up(configs: Iterable[BenchConfig]) -> None:
    """Load (or compile) every kernel the configurations use, outside any timing
    (:func:`smcmc.tracking.warm.warm_up`; the ``particles`` peer has nothing to load)."""
    for cfg in configs:
        filters.warm_up(cfg.method, dict(cfg.options))
        if cfg.audit:
            filters.warm_up(cfg.method, {**cfg.options, "audit": True})


def run_suite(
    out_dir: str | os.PathLike,
    totals: Sequence[float] = DEFAULT_TOTALS,
    n_seeds: int = DEFAULT_SEEDS,
    configs: Sequence[BenchConfig] = CONFIGS,
    seed: int = 0,
    audit_seeds: int = 2,
    n_steps: int = 20,
    progress: Callable[[str], None] | None = None,
) -> pd.DataFrame:
    """Run (or resume) the suite into ``out_dir/raw.csv`` and return the raw rows.

    Parameters
    ----------
    out_dir : folder of ``raw.csv``; rows already there (same configuration, total and seed
        index) are kept, not recomputed.
    totals : mean points per scan.
    n_seeds : scenarios per total (each configuration's ``max_seeds`` caps its own).
    configs : configurations; :data:`REFERENCE` must be among them for the ratios.
    seed : root of every scenario and sampler seed.
    audit_seeds : seeds on which the audited configurations are rerun with ``audit=True``.
    n_steps : scans per scenario (the paper's 20).
    """
    n_seeds = v.positive_int("seeds", n_seeds)
    n_steps = v.positive_int("n_steps", n_steps)
    audit_seeds = v.nonnegative_int("audit_seeds", audit_seeds)
    totals = [v.positive_float("totals", t) for t in totals]
    if not totals:
        raise ValueError("totals must not be empty")
    _check_suite_memory(totals, n_seeds, n_steps, configs)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    _check_params(out, seed, n_steps, configs)
    path = out / "raw.csv"
    say = progress or (lambda s: None)
    rows = _read_raw(path, MAIN_KEYS, "seed", say)
    done = {(r["config"], float(r["total"]), int(r["seed"])) for r in rows}
    warm_up(configs)
    info = machine()
    for total in totals:
        for index in range(n_seeds):
            scenario = None
            for cfg in configs:
                if cfg.max_seeds is not None and index >= cfg.max_seeds:
                    continue
                if (cfg.name, float(total), index) in done:
                    continue
                if scenario is None:
                    scenario = scenario_for(total, seed, index, n_steps)
                sampler_seed = _sampler_seed(seed, total, index)
                row = {"config": cfg.name, "method": cfg.method, "total": float(total),
                       "seed": index}
                row.update(_run_one(cfg, scenario, sampler_seed))
                row["audit"] = (
                    _audit(cfg, scenario, sampler_seed)
                    if cfg.audit and index < audit_seeds else np.nan
                )
                row.update({f"machine_{k}": val for k, val in info.items()})
                rows.append(row)
                _write_csv(pd.DataFrame(rows), path)
                say(f"{cfg.name} total={total:g} seed={index}: {row['seconds']:.3f} s, "
                    f"RMSE {row['mean_rmse']:.4f}")
    return pd.DataFrame(rows)


#: Memory of one row of ``raw.csv`` while the suite runs: the row's dict, its share of the
#: frame rebuilt to write the file after every row, and the parsed file of a resumed run.
ROW_BYTES = 4096.0
#: Memory of one task of a study suite before it runs (``smcmc.experiments.runner.Task``).
TASK_BYTES = 1024.0
#: Columns every complete row of the main suite's ``raw.csv`` has (and the ``machine_*`` ones,
#: written last: a truncated row lacks them).
MAIN_KEYS = ("config", "method", "total", "seed", "seconds")
#: ... and of a study suite's.
STUDY_KEYS = ("setting", "method", "run", "seconds")


def _check_suite_memory(
    totals: Sequence[float], n_seeds: int, n_steps: int, configs: Sequence[BenchConfig]
) -> None:
    """Refuse totals or seeds whose scenarios, runs or rows would not fit in memory."""
    needs = []
    for total in totals:
        cfg = ScenarioConfig(
            n_steps=n_steps, lambda_target=total / 5.0, lambda_clutter=4.0 * total / 5.0
        )
        sim = sum(n.nbytes for n in limits.simulation_needs(cfg))
        rate = total
        n_points = np.full(n_steps, limits.points_per_scan(rate))
        runs = max(
            sum(n.nbytes for n in limits.track_needs(
                n_points, c.method, 500, 125, {"n_particles": 500, **c.options}
            ))
            for c in configs
        )
        needs.append(limits.Need(
            "totals", f"{total:g} points a scan over {n_steps} scans", sim + runs
        ))
    worst = max(needs, key=lambda n: n.nbytes)
    n_rows = float(len(totals)) * n_seeds * len(configs)
    rows = limits.Need(
        "seeds", f"{n_seeds:,} seeds x {len(totals)} totals x {len(configs)} configurations = "
        f"{n_rows:,.0f} rows", n_rows * ROW_BYTES,
    )
    limits.check_memory("the suite", [worst, rows])


def _read_raw(
    path: Path, keys: Sequence[str], int_column: str, say: Callable[[str], None],
    dtype: dict | None = None,
) -> list[dict[str, Any]]:
    """The complete rows of ``raw.csv`` (none if it does not exist).

    A row that lacks one of ``keys`` or of the ``machine_*`` columns, written last, is
    incomplete (a file truncated by a crash or a full disk): it is dropped, and so recomputed.
    A file that cannot be parsed, or lacks the key columns, is an error naming it.
    """
    if not path.exists():
        return []
    try:
        frame = pd.read_csv(path, dtype=dtype)
    except pd.errors.EmptyDataError:
        return []
    except (ValueError, UnicodeDecodeError, OSError) as exc:
        reason = " ".join(str(exc).split())
        raise ValueError(
            f"{path} could not be read ({reason}): move it away to start the suite afresh"
        ) from None
    missing = [k for k in keys if k not in frame.columns]
    if missing:
        raise ValueError(
            f"{path} lacks column(s) {', '.join(missing)}: not the raw.csv of a suite; move it "
            "away or use another folder"
        )
    needed = [*keys, *(c for c in frame.columns if str(c).startswith("machine_"))]
    complete = frame[needed].notna().all(axis=1)
    good = frame[complete].copy()
    try:
        good[int_column] = good[int_column].astype(np.int64)
    except (TypeError, ValueError):
        raise ValueError(
            f"{path}: column {int_column!r} must hold integers: move the file away to start "
            "the suite afresh"
        ) from None
    if not complete.all():
        say(f"{path}: {int((~complete).sum())} incomplete row(s) dropped, to be recomputed")
        _write_csv(good, path)
    return good.to_dict("records")


def _definition(cfg: BenchConfig) -> dict[str, Any]:
    return {"method": cfg.method, "options": to_jsonable(dict(cfg.options))}


def _check_params(out: Path, seed: int, n_steps: int, configs: Sequence[BenchConfig]) -> None:
    """Refuse a folder whose rows were computed with other settings; record ours."""
    path = out / "params.json"
    mine = {
        "suite": MAIN_SUITE, "seed": seed, "n_steps": n_steps,
        "configs": {c.name: _definition(c) for c in configs},
    }
    if path.exists():
        old = json.loads(path.read_text())
        if old.get("suite", MAIN_SUITE) != MAIN_SUITE:
            raise ValueError(
                f"{out} holds a run of suite {old['suite']!r}, not {MAIN_SUITE!r}: "
                "use another folder"
            )
        for key in ("seed", "n_steps"):
            if old.get(key) != mine[key]:
                raise ValueError(
                    f"{out} holds a suite run with {key}={old.get(key)!r}, not {mine[key]!r}: "
                    "use another folder"
                )
        for name, d in mine["configs"].items():
            if name in old.get("configs", {}) and old["configs"][name] != d:
                raise ValueError(
                    f"{out} holds configuration {name!r} with other options: use another folder"
                )
        mine["configs"] = {**old.get("configs", {}), **mine["configs"]}
    atomic_write(path, lambda tmp: tmp.write_text(json.dumps(mine, indent=1, sort_keys=True)))


def _write_csv(df: pd.DataFrame, path: Path) -> None:
    atomic_write(path, lambda tmp: df.to_csv(tmp, index=False))


def summarise(raw: pd.DataFrame, tolerance: float = RMSE_TOLERANCE) -> pd.DataFrame:
    """One row per (configuration, total): medians, paired ratios and the accuracy check.

    ``ratio`` is the median over seeds of the per-seed time ratio to :data:`REFERENCE` (and
    ``ratio_full`` to :data:`FULL_REFERENCE`, when it ran);
    ``rmse_rel`` is the paired mean RMSE ratio minus 1, with its standard error
    ``rmse_rel_se`` from the per-seed differences; ``accurate`` says whether
    ``|rmse_rel| <= tolerance``.
    """
    ref = raw[raw["config"] == REFERENCE].set_index(["total", "seed"])
    full = raw[raw["config"] == FULL_REFERENCE].set_index(["total", "seed"])
    order = {name: i for i, name in enumerate(dict.fromkeys(raw["config"]))}
    out = []
    for (name, total), g in raw.groupby(["config", "total"], sort=False):
        g = g.set_index("seed")
        r = ref.loc[total] if total in ref.index.get_level_values(0) else None
        row: dict[str, Any] = {
            "config": name, "method": g["method"].iloc[0], "total": total,
            "points_per_scan": g["points_per_scan"].mean(), "seeds": len(g),
            "seconds_per_scan": g["seconds_per_scan"].median(),
            "evaluations_per_scan": g["evaluations_per_scan"].median(),
            "D": g["D"].mean(), "rmse": g["mean_rmse"].mean(),
            "rmse_se": g["mean_rmse"].std(ddof=1) / np.sqrt(len(g)) if len(g) > 1 else np.nan,
            "audit": g["audit"].max() if g["audit"].notna().any() else np.nan,
        }
        if r is not None:
            common = g.index.intersection(r.index)
            ratio = g.loc[common, "seconds"] / r.loc[common, "seconds"]
            diff = g.loc[common, "mean_rmse"] - r.loc[common, "mean_rmse"]
            base = r.loc[common, "mean_rmse"].mean()
            row["ratio"] = float(ratio.median())
            row["rmse_rel"] = float(diff.mean() / base)
            row["rmse_rel_se"] = (
                float(diff.std(ddof=1) / np.sqrt(len(common)) / base) if len(common) > 1
                else np.nan
            )
            row["accurate"] = bool(abs(row["rmse_rel"]) <= tolerance)
        if total in full.index.get_level_values(0):
            f = full.loc[total]
            common = g.index.intersection(f.index)
            per_seed = g.loc[common, "seconds"] / f.loc[common, "seconds"]
            row["ratio_full"] = float(per_seed.median())
        out.append(row)
    df = pd.DataFrame(out)
    df["_o"] = df["config"].map(order)
    return df.sort_values(["total", "_o"]).drop(columns="_o").reset_index(drop=True)


def slopes(summary: pd.DataFrame) -> pd.Series:
    """Least-squares slope of log(seconds per scan) on log(points per scan), per config."""
    out = {}
    for name, g in summary.groupby("config", sort=False):
        if len(g) >= 2:
            x, y = np.log(g["points_per_scan"]), np.log(g["seconds_per_scan"])
            out[name] = float(np.polyfit(x, y, 1)[0])
    return pd.Series(out, name="slope")


def format_table(summary: pd.DataFrame, info: dict[str, Any] | None = None) -> str:
    """The printed table: one line per (total, configuration)."""
    head = (
        f"{'total':>6} {'config':<20} {'s/scan':>9} {'evals/scan':>11} {'D':>7} "
        f"{'RMSE':>16} {'vs std':>15} {'audit':>7} {'ratio':>7} {'vs full':>7}"
    )
    lines = []
    if info:
        lines.append(
            f"machine: {info['cores']} cores, {info['cpu']}, Python {info['python']}, "
            f"numpy {info['numpy']}, numba {info['numba']}"
        )
    lines += [head, "-" * len(head)]
    for _, r in summary.iterrows():
        rel = (
            f"{100 * r['rmse_rel']:+.1f}±{100 * r['rmse_rel_se']:.1f}%"
            if "rmse_rel" in r and pd.notna(r.get("rmse_rel")) else "-"
        )
        audit = f"{r['audit']:.4f}" if pd.notna(r["audit"]) else "-"
        ratio = f"{r['ratio']:.3f}" if pd.notna(r.get("ratio", np.nan)) else "-"
        vs_full = f"{r['ratio_full']:.3f}" if pd.notna(r.get("ratio_full", np.nan)) else "-"
        lines.append(
            f"{int(r['total']):>6} {r['config']:<20} {r['seconds_per_scan']:>9.5f} "
            f"{r['evaluations_per_scan']:>11.4g} {r['D']:>7.4f} "
            f"{r['rmse']:>8.4f}±{r['rmse_se']:.4f} {rel:>15} {audit:>7} {ratio:>7} {vs_full:>7}"
        )
    return "\n".join(lines)


# --- a study's cells, side by side ------------------------------------------------------------

#: Columns of a study task record that are not per-run scalars (per-scan arrays, options, the
#: hash of the whole study; with several targets the per-scan GOSPA and the per-target RMSE):
#: left out of ``raw.csv``.
_NON_SCALAR = (
    "study_hash", "est_x", "est_y", "truth_x", "truth_y", "rmse", "n_points", "nees", "options",
    "gospa_scan", "assigned_rmse",
)


def run_study_suite(
    out_dir: str | os.PathLike,
    study,
    cells: Sequence[str] | None = None,
    methods: Sequence[str] | None = None,
    progress: Callable[[str], None] | None = None,
) -> pd.DataFrame:
    """Run (or resume) the cells of a study side by side into ``out_dir/raw.csv``.

    Every task is the study's own (:func:`smcmc.experiments.runner.tasks_of`): the same
    scenario and sampler seeds as ``smcmc experiment``, and the record of
    :func:`smcmc.experiments.tasks.run_task`, so the numbers other than ``seconds`` are the
    study's. Tasks run one after the other in this process, in (cell, run, method) order, so
    that the methods of one scenario are timed back to back (compilation is excluded: each
    method is warmed up before its first timed run).

    Parameters
    ----------
    out_dir : str or path
        Folder of ``raw.csv`` (one row per finished task, written as it goes, atomically) and
        ``params.json``. Rows already there are kept, not recomputed; a folder whose rows
        were computed with another definition of a (cell, method) is refused.
    study : Study
        The study (its ``runs`` are the seeds; apply ``quick_preset`` or ``replace(runs=...)``
        before).
    cells : sequence of str, optional
        Setting labels to run (default: all of the study's).
    methods : sequence of str, optional
        Method labels to run (default: all); the study's reference is always added.
    progress : callable, optional
        Called with one line per finished task.

    Returns
    -------
    DataFrame
        The raw rows of the cells and methods asked for (also those of earlier calls).
    """
    from smcmc.experiments.runner import tasks_of
    from smcmc.experiments.tasks import run_task

    resolved = study.resolve()
    all_cells = [s.label for s in resolved]
    all_methods = [m.label for m in study.methods]
    cells = list(all_cells if cells is None else cells)
    methods = list(all_methods if methods is None else methods)
    for name, asked, known in (("cells", cells, all_cells), ("configs", methods, all_methods)):
        unknown = [x for x in asked if x not in known]
        if unknown or not asked:
            raise ValueError(
                f"{name}: {'unknown ' + repr(unknown[0]) if unknown else 'none given'} "
                f"(study {study.name!r} has: {', '.join(known)})"
            )
    if study.reference not in methods:
        methods.insert(0, study.reference)
    n_tasks = float(len(all_cells)) * study.runs * len(all_methods)
    limits.check_memory("the suite", [limits.Need(
        "runs", f"{study.runs:,} runs x {len(all_cells)} cells x {len(all_methods)} methods = "
        f"{n_tasks:,.0f} tasks", n_tasks * (TASK_BYTES + ROW_BYTES),
    )])
    tasks = [
        t for t in tasks_of(study) if t.setting_label in cells and t.method_label in methods
    ]
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    _check_study_params(out, study, tasks)
    path = out / "raw.csv"
    # Labels stay strings ("250", "1e3" and "4:1" are labels, not numbers).
    labels = {"setting": str, "method": str}
    say = progress or (lambda s: None)
    rows = _read_raw(path, STUDY_KEYS, "run", say, dtype=labels)
    done = {(r["setting"], r["method"], int(r["run"])) for r in rows}
    info = machine()
    for t in tasks:
        if (t.setting_label, t.method_label, t.run) in done:
            continue
        record = run_task(t)
        row = {k: val for k, val in record.items() if k not in _NON_SCALAR}
        row.update({f"machine_{k}": val for k, val in info.items()})
        rows.append(row)
        _write_csv(pd.DataFrame(rows), path)
        gospa = f", GOSPA {row['gospa']:.4f}" if "gospa" in row else ""
        say(
            f"{t.setting_label} {t.method_label} seed={t.run}: {row['seconds']:.3f} s, "
            f"RMSE {row['mean_rmse']:.4f}{gospa}, NEES {row['nees_mean']:.2f}"
        )
    # Read back what was written, so that a fresh and a resumed call return the same types.
    raw = pd.read_csv(path, dtype=labels)
    keep = raw["setting"].isin(cells) & raw["method"].isin(methods)
    return raw[keep & (raw["run"] < study.runs)].reset_index(drop=True)


def _task_definition(task) -> dict[str, Any]:
    return to_jsonable({
        "seed": task.seed, "setting_index": task.setting_index, "method": task.method,
        "scenario": task.scenario, "n_iter": task.n_iter, "n_burn": task.n_burn,
        "options": task.options,
    })


def _check_study_params(out: Path, study, tasks) -> None:
    """Refuse a folder of another suite, or whose (cell, method) rows had other parameters."""
    path = out / "params.json"
    mine = {f"{t.setting_label}/{t.method_label}": _task_definition(t) for t in tasks}
    old_tasks: dict[str, Any] = {}
    if path.exists():
        old = json.loads(path.read_text())
        if old.get("suite", MAIN_SUITE) != study.name:
            raise ValueError(
                f"{out} holds a run of suite {old.get('suite', MAIN_SUITE)!r}, not "
                f"{study.name!r}: use another folder"
            )
        old_tasks = old.get("tasks", {})
        for key, d in mine.items():
            if key in old_tasks and old_tasks[key] != d:
                what = "the quick preset's" if study.quick else "the study's"
                raise ValueError(
                    f"{out} holds cell/method {key!r} computed with other parameters than "
                    f"{what}: use another folder"
                )
    record = {"suite": study.name, "tasks": {**old_tasks, **mine}}
    atomic_write(path, lambda tmp: tmp.write_text(json.dumps(record, indent=1, sort_keys=True)))


def format_study_table(
    summary: pd.DataFrame, reference: str, info: dict[str, Any] | None = None
) -> str:
    """The printed table of :func:`run_study_suite`: one line per (cell, method).

    A study of several targets (a summary with GOSPA columns) adds a second table
    (:func:`smcmc.experiments.summary.targets_rows`: GOSPA paired with the reference, its
    parts, label swaps, D, time ratio), what its columns are, and where the cells hold two or
    more values of ``K`` the log-log slope of seconds per scan against ``K`` per method.
    """
    from smcmc.experiments.summary import (
        TARGETS_NOTE,
        slope_lines,
        sweep_rows,
        targets_rows,
    )

    lines = []
    if info:
        lines.append(
            f"machine: {info['cores']} cores, {info['cpu']}, Python {info['python']}, "
            f"numpy {info['numpy']}, numba {info['numba']}"
        )
    lines += _aligned(*sweep_rows(summary, reference))
    if "gospa" in summary:
        lines += ["", "several targets:"]
        lines += _aligned(*targets_rows(summary, reference))
        lines += ["", TARGETS_NOTE.format(ref=reference)]
        slopes = slope_lines(summary)
        if slopes:
            lines += ["", *slopes]
    return "\n".join(lines)


def _aligned(head: list[str], rows: list[list[str]]) -> list[str]:
    """A text table: the first two columns left-aligned, the others right-aligned, a blank
    line between cells."""
    widths = [max(len(h), *(len(r[j]) for r in rows)) for j, h in enumerate(head)]

    def line(cells: list[str]) -> str:
        first = [c.ljust(w) for c, w in zip(cells[:2], widths[:2], strict=True)]
        rest = [c.rjust(w) for c, w in zip(cells[2:], widths[2:], strict=True)]
        return "  ".join(first + rest)

    lines = [line(head), "-" * len(line(head))]
    previous = None
    for r in rows:
        if previous is not None and r[0] != previous:
            lines.append("")
        lines.append(line(r))
        previous = r[0]
    return lines
