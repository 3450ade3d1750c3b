"""Reading and writing scans: CSV and Parquet tables with columns ``scan, x, y`` (optional
``time``), and NPZ archives that can also hold the truth, the prior and the scenario's config.

Table layout: one row per point; ``scan`` is a 0-based integer scan index. A scan with no rows
is an empty scan (``M_k = 0``); the number of scans is ``max(scan) + 1`` unless ``n_scans`` is
given. If a ``time`` column is present it must be constant within each scan and increasing from
scan to scan. A table cannot carry the time of a scan without rows, so CSV and Parquet files
with times need every scan to hold a point; NPZ archives store the scan times (``scan_times``)
and the scan count (``n_scans``) as arrays of their own and have no such limit.
"""

from __future__ import annotations

import json
import os
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from smcmc import _validation as v
from smcmc.models import ConstantVelocity, PoissonClutterLikelihood, TrackingModel
from smcmc.scenario import Scenario, ScenarioConfig

FORMATS = (".csv", ".parquet", ".npz")
REQUIRED_COLUMNS = ("scan", "x", "y")
#: Largest scan index accepted from a file: far beyond any real sequence, small enough that a
#: typo (``1e30``) is an error rather than a request for that many empty scans.
MAX_SCAN_INDEX = 10_000_000


@dataclass(frozen=True)
class ScanData:
    """Scans read from a file: the point arrays and, if the file had them, the scan times."""

    scans: tuple[np.ndarray, ...]
    times: np.ndarray | None = None


def _format(path: Path) -> str:
    suffix = path.suffix.lower()
    if suffix not in FORMATS:
        raise ValueError(f"scans file must end in one of {', '.join(FORMATS)}; got {path.name!r}")
    return suffix


def write_scans(
    path: str | Path, scans: Sequence[np.ndarray], times: np.ndarray | None = None
) -> None:
    """Write ``scans`` (a sequence of ``(M_k, 2)`` arrays) to CSV, Parquet or NPZ, atomically."""
    path = Path(path)
    fmt = _format(path)
    table = _to_columns(scans, times)
    if fmt == ".npz":
        extra = _npz_extras(len(scans), times)
        atomic_write(path, lambda tmp: np.savez_compressed(tmp, **table, **extra))
        return
    if times is not None and any(np.shape(s)[0] == 0 for s in scans):
        raise ValueError(
            f"times: scan {next(k for k, s in enumerate(scans) if np.shape(s)[0] == 0)} is empty, "
            f"and a {fmt} table has no row to carry its time; write an .npz file instead"
        )
    import pandas as pd

    frame = pd.DataFrame(table)
    if fmt == ".csv":
        atomic_write(path, lambda tmp: frame.to_csv(tmp, index=False, float_format="%.17g"))
    else:
        atomic_write(path, lambda tmp: frame.to_parquet(tmp, index=False))


def read_scans(path: str | Path, n_scans: int | None = None) -> ScanData:
    """Read scans written by :func:`write_scans` or by any tool producing the same columns.

    Raises
    ------
    ValueError
        Missing file, unknown suffix, missing columns, non-numeric or non-finite values,
        negative or non-integral scan indices, or times that are not constant per scan and
        increasing. The message names the file and the column.
    """
    path = Path(path)
    fmt = _format(path)
    if not path.is_file():
        raise ValueError(f"scans file {str(path)!r} does not exist")
    try:
        if fmt == ".npz":
            with np.load(path, allow_pickle=False) as f:
                cols = {k: np.asarray(f[k]) for k in f.files}
        else:
            import pandas as pd

            frame = pd.read_csv(path) if fmt == ".csv" else pd.read_parquet(path)
            cols = {str(c).strip().lower(): frame[c].to_numpy() for c in frame.columns}
    except Exception as exc:  # parsers raise many types; all mean "malformed file"
        raise ValueError(f"scans file {str(path)!r} could not be read: {exc}") from None
    recorded = cols.pop("n_scans", None)
    if n_scans is None and recorded is not None:
        # NPZ archives record the scan count, so trailing empty scans survive a round trip.
        arr = np.asarray(recorded)
        val = arr.item() if arr.size == 1 and arr.dtype.kind in "iuf" else None
        if val is None or not float(val).is_integer() or val < 1:
            raise ValueError(f"{path}: n_scans must be one positive integer, got {arr!r}")
        n_scans = int(val)
    scan_times = cols.pop("scan_times", None)
    if scan_times is not None:
        cols.pop("time", None)  # the per-row copy; scan_times also covers empty scans
    data = _from_columns(cols, str(path), n_scans)
    if scan_times is not None:
        t = _numeric({"scan_times": scan_times}, "scan_times", str(path))
        if t.size != len(data.scans) or np.any(np.diff(t) <= 0):
            raise ValueError(f"{path}: scan_times must hold one increasing time per scan")
        data = ScanData(data.scans, t)
    return data


def _npz_extras(n_scans: int, times: np.ndarray | None) -> dict[str, np.ndarray]:
    extra = {"n_scans": np.array(n_scans)}
    if times is not None:
        extra["scan_times"] = np.asarray(times, dtype=float)
    return extra


def _to_columns(scans: Sequence[np.ndarray], times: np.ndarray | None) -> dict[str, np.ndarray]:
    pts = [v.points_array(f"scans[{k}]", s) for k, s in enumerate(scans)]
    idx = np.concatenate(
        [np.full(p.shape[0], k, dtype=np.int64) for k, p in enumerate(pts)]
        or [np.empty(0, np.int64)]
    )
    xy = np.concatenate(pts) if pts else np.empty((0, 2))
    out = {"scan": idx, "x": xy[:, 0], "y": xy[:, 1]}
    if times is not None:
        t = v.finite_array("times", times, (len(pts),))
        out["time"] = t[idx]
    return out


def _numeric(cols: dict, name: str, where: str) -> np.ndarray:
    try:
        arr = np.asarray(cols[name], dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{where}: column {name!r} must be numeric") from None
    if arr.ndim != 1:
        raise ValueError(f"{where}: column {name!r} must be one-dimensional")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{where}: column {name!r} holds NaN, infinite or missing values")
    return arr


def _from_columns(cols: dict, where: str, n_scans: int | None) -> ScanData:
    missing = [c for c in REQUIRED_COLUMNS if c not in cols]
    if missing:
        raise ValueError(f"{where}: missing column(s) {', '.join(missing)}; need scan, x, y")
    scan = _numeric(cols, "scan", where)
    x = _numeric(cols, "x", where)
    y = _numeric(cols, "y", where)
    if not (scan.size == x.size == y.size):
        raise ValueError(f"{where}: columns scan, x, y must have the same length")
    if np.any(scan < 0) or np.any(scan != np.round(scan)):
        raise ValueError(f"{where}: column 'scan' must hold non-negative integers")
    if scan.size and scan.max() > MAX_SCAN_INDEX:
        raise ValueError(f"{where}: column 'scan' holds {scan.max():g}, above {MAX_SCAN_INDEX}")
    idx = scan.astype(np.int64)
    t = int(idx.max()) + 1 if idx.size else 0
    if n_scans is not None:
        n = v.positive_int("n_scans", n_scans)
        if n < t:
            raise ValueError(
                f"n_scans ({n}) is smaller than the file's largest scan index + 1 ({t})"
            )
        t = n
    if t == 0:
        raise ValueError(f"{where}: holds no points; pass n_scans to track empty scans")
    order = np.argsort(idx, kind="stable")
    bounds = np.searchsorted(idx[order], np.arange(t + 1))
    xy = np.column_stack([x, y])[order]
    scans = []
    for k in range(t):
        s = np.ascontiguousarray(xy[bounds[k] : bounds[k + 1]])
        s.setflags(write=False)
        scans.append(s)
    times = None
    if "time" in cols:
        tt = _numeric(cols, "time", where)[order]
        times = np.empty(t)
        for k in range(t):
            seg = tt[bounds[k] : bounds[k + 1]]
            if seg.size == 0:
                raise ValueError(f"{where}: scan {k} has no points, so its 'time' is unknown")
            if np.any(seg != seg[0]):
                raise ValueError(f"{where}: column 'time' must be constant within scan {k}")
            times[k] = seg[0]
        if np.any(np.diff(times) <= 0):
            raise ValueError(f"{where}: column 'time' must increase from scan to scan")
    return ScanData(tuple(scans), times)


# Truth tables: columns x, y, vx, vy, one row per scan, optional 0-based scan column.

TRUTH_COLUMNS = ("x", "y", "vx", "vy")
TRUTH_FORMATS = (".csv", ".parquet")


def truth_format(path: Path, flag: str) -> str:
    suffix = path.suffix.lower()
    if suffix not in TRUTH_FORMATS:
        raise ValueError(
            f"{flag}: truth file must end in one of {', '.join(TRUTH_FORMATS)}; got {path.name!r}"
        )
    return suffix


def write_truth(path: str | Path, truth: np.ndarray, flag: str = "truth") -> None:
    """Write ``(T, 4)`` true states as a table with columns ``scan, x, y, vx, vy``."""
    import pandas as pd

    path = Path(path)
    fmt = truth_format(path, flag)
    truth = np.asarray(truth, dtype=float)
    frame = pd.DataFrame({"scan": np.arange(truth.shape[0])})
    for j, name in enumerate(TRUTH_COLUMNS):
        frame[name] = truth[:, j]
    if fmt == ".csv":
        atomic_write(path, lambda tmp: frame.to_csv(tmp, index=False, float_format="%.17g"))
    else:
        atomic_write(path, lambda tmp: frame.to_parquet(tmp, index=False))


def read_truth(path: str | Path, flag: str = "truth") -> np.ndarray:
    """Read a truth table written by :func:`write_truth` (or any with the same columns).

    Returns
    -------
    ndarray, shape (T, 4)
        Rows in scan order: sorted by the ``scan`` column if there is one, which must then hold
        each of ``0 .. T-1`` exactly once.

    Raises
    ------
    ValueError
        Missing file, unknown suffix, missing, non-numeric or non-finite columns, or a bad
        ``scan`` column; the message starts with ``flag``.
    """
    import pandas as pd

    path = Path(path)
    fmt = truth_format(path, flag)
    where = f"{flag} {str(path)!r}"
    if not path.is_file():
        raise ValueError(f"{where}: file does not exist")
    try:
        frame = pd.read_csv(path) if fmt == ".csv" else pd.read_parquet(path)
    except Exception as exc:  # parsers raise many types; all mean "malformed file"
        raise ValueError(f"{where}: could not be read: {exc}") from None
    cols = {str(c).strip().lower(): frame[c].to_numpy() for c in frame.columns}
    missing = [c for c in TRUTH_COLUMNS if c not in cols]
    if missing:
        raise ValueError(f"{where}: missing column(s) {', '.join(missing)}; need x, y, vx, vy")

    truth = np.column_stack([_numeric(cols, c, where) for c in TRUTH_COLUMNS])
    if "scan" in cols:
        scan = _numeric(cols, "scan", where)
        if not np.array_equal(np.sort(scan), np.arange(scan.size)):
            raise ValueError(
                f"{where}: column 'scan' must hold each of 0 .. {scan.size - 1} exactly once"
            )
        truth = truth[np.argsort(scan, kind="stable")]
    if truth.shape[0] == 0:
        raise ValueError(f"{where}: holds no rows")
    return truth


def save_scenario(path: str | Path, scenario: Scenario) -> None:
    """Write a whole scenario (scans, truth, prior, model, config) to an NPZ archive."""
    path = Path(path)
    if path.suffix.lower() != ".npz":
        raise ValueError(f"scenario file must end in .npz; got {path.name!r}")
    meas = scenario.model.measurement
    model = {
        "dt": scenario.model.motion.dt,
        "sigma_x": scenario.model.motion.sigma_x,
        "lambda_target": meas.lambda_target,
        "lambda_clutter": meas.lambda_clutter,
        "clutter_area": meas.clutter_area,
        "meas_cov": meas.meas_cov.tolist(),
    }
    extra: dict[str, np.ndarray] = {
        "prior_mean": scenario.prior_mean,
        "prior_cov": scenario.prior_cov,
        "model": np.array(json.dumps(model)),
    }
    if scenario.truth is not None:
        extra["truth"] = scenario.truth
    if scenario.n_target is not None:
        extra["n_target"] = scenario.n_target
    if scenario.config is not None:
        extra["config"] = np.array(json.dumps(scenario.config.to_dict()))
    table = _to_columns(scenario.scans, scenario.times)
    extra.update(_npz_extras(len(scenario.scans), scenario.times))
    atomic_write(path, lambda tmp: np.savez_compressed(tmp, **table, **extra))


def load_scenario(path: str | Path) -> Scenario:
    """Read an archive written by :func:`save_scenario`."""
    path = Path(path)
    if path.suffix.lower() != ".npz" or not path.is_file():
        raise ValueError(f"scenario file {str(path)!r} must be an existing .npz file")
    data = read_scans(path)
    try:
        with np.load(path, allow_pickle=False) as f:
            model = json.loads(str(f["model"]))
            prior_mean, prior_cov = f["prior_mean"], f["prior_cov"]
            truth = f["truth"] if "truth" in f.files else None
            n_target = f["n_target"] if "n_target" in f.files else None
            config = (
                ScenarioConfig.from_dict(json.loads(str(f["config"])))
                if "config" in f.files
                else None
            )
    except KeyError as exc:
        raise ValueError(f"{path}: not a scenario archive (missing {exc})") from None
    tm = TrackingModel(
        ConstantVelocity(model["dt"], model["sigma_x"]),
        PoissonClutterLikelihood(
            model["lambda_target"],
            model["lambda_clutter"],
            model["clutter_area"],
            model["meas_cov"],
        ),
    )
    return Scenario(
        model=tm,
        scans=data.scans,
        prior_mean=v.finite_array("prior_mean", prior_mean, (4,)),
        prior_cov=v.spd_matrix("prior_cov", prior_cov, 4),
        truth=None if truth is None else v.finite_array("truth", truth, (len(data.scans), 4)),
        times=data.times,
        n_target=n_target,
        config=config,
    )


def atomic_write(path: str | Path, write: Callable[[Path], object]) -> None:
    """Write to a temporary file in the same folder, then rename: no reader sees half a file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # A name unique to this writer, so that concurrent writers of one folder never collide;
    # the suffix is kept because some writers (np.savez) choose the format by it.
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp{path.suffix}")
    try:
        write(tmp)
        tmp.replace(path)
    finally:
        if tmp.exists():
            tmp.unlink()
