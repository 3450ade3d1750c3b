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
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from smcmc import _validation as v
from smcmc import limits
from smcmc.atomic import atomic_write
from smcmc.data.scenario import Scenario, ScenarioConfig
from smcmc.models.base import STATE_DIM, ConstantVelocity, PoissonClutterLikelihood, TrackingModel
from smcmc.models.superposition import MultiTargetLikelihood

FORMATS = (".csv", ".parquet", ".npz")
REQUIRED_COLUMNS = ("scan", "x", "y")
#: Largest scan index accepted from a file: far beyond any real sequence, small enough that a
#: typo (``1e30``) is an error rather than a request for that many empty scans.
MAX_SCAN_INDEX = 10_000_000
#: Empty scans a table may imply without ``n_scans``: at most as many as the scans with points,
#: plus this allowance (see :func:`read_scans`).
EMPTY_SCAN_ALLOWANCE = 10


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

    The scans are ``0 .. max(scan)`` (or ``0 .. n_scans - 1``). A table cannot say that a scan
    without points exists, so the empty scans it implies are its gaps; when they outnumber the
    scans that hold points (beyond :data:`EMPTY_SCAN_ALLOWANCE`), a mistyped index is far more
    likely than a sensor that saw nothing most of the time, and the file is refused unless
    ``n_scans`` confirms the count (NPZ archives record it). One typo can thus at most double
    the scans tracked, instead of adding any number of them.

    Raises
    ------
    ValueError
        Missing file, unknown suffix, missing columns, non-numeric or non-finite values,
        negative or non-integral scan indices, a scan index that implies mostly empty scans,
        times that are not constant per scan and increasing, or a file too large for the memory
        limit (:mod:`smcmc.limits`). The message names the file and the column.
    """
    path = Path(path)
    fmt = _format(path)
    if not path.is_file():
        raise ValueError(f"scans file {str(path)!r} does not exist")
    where = f"scans file {str(path)!r}"
    if fmt == ".npz":
        limits.check_npz_file(path, where)
    else:
        limits.check_table_file(path, fmt, where)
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
        if val > MAX_SCAN_INDEX + 1:
            raise ValueError(f"{path}: n_scans holds {val:g}, above {MAX_SCAN_INDEX + 1}")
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
    if np.asarray(cols[name]).dtype.kind == "c":
        raise ValueError(f"{where}: column {name!r} must hold real numbers, not complex ones")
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
    order = np.argsort(idx, kind="stable")
    ordered = idx[order]
    if n_scans is not None:
        n = v.positive_int("n_scans", n_scans)
        if n > MAX_SCAN_INDEX + 1:
            raise ValueError(f"n_scans must be at most {MAX_SCAN_INDEX + 1}, got {n}")
        if n < t:
            raise ValueError(
                f"n_scans ({n}) is smaller than the file's largest scan index + 1 ({t})"
            )
        t = n
    elif t:
        with_points = 1 + int(np.count_nonzero(np.diff(ordered)))
        empty = t - with_points
        if empty > max(with_points, EMPTY_SCAN_ALLOWANCE):
            raise ValueError(
                f"{where}: column 'scan' holds {t - 1}, which makes {t:,} scans of which "
                f"{empty:,} have no points (only {with_points:,} do): a mistyped scan index? If "
                f"those empty scans are meant, pass n_scans={t} (--n-steps {t} on the command "
                "line)"
            )
    if t == 0:
        raise ValueError(f"{where}: holds no points; pass n_scans to track empty scans")
    limits.check_memory(
        f"reading {where}", [limits.Need("scan", f"{t:,} scans", t * READ_BYTES_PER_SCAN)]
    )
    bounds = np.searchsorted(ordered, np.arange(t + 1))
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


#: Memory of one scan read from a file (array objects and bounds; measured: 270 B).
READ_BYTES_PER_SCAN = 320.0


# Truth tables: columns x, y, vx, vy, one row per scan, optional 0-based scan column; with
# several targets one row per scan and target, columns scan, target, x, y, vx, vy.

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
    """Write ``(T, 4)`` true states as a table with columns ``scan, x, y, vx, vy``.

    ``(T, K, 4)`` states of ``K`` targets are written one row per scan and target, columns
    ``scan, target, x, y, vx, vy`` (``target`` 0-based), in scan order, then target order.
    """
    import pandas as pd

    path = Path(path)
    fmt = truth_format(path, flag)
    truth = np.asarray(truth, dtype=float)
    if truth.ndim == 3:
        t, k = truth.shape[:2]
        frame = pd.DataFrame(
            {"scan": np.repeat(np.arange(t), k), "target": np.tile(np.arange(k), t)}
        )
        truth = truth.reshape(t * k, truth.shape[2])
    else:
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
    ndarray, shape (T, 4) or (T, K, 4)
        Rows in scan order: sorted by the ``scan`` column if there is one, which must then hold
        each of ``0 .. T-1`` exactly once. A table with a ``target`` column (0-based) holds
        ``K`` targets, one row per scan and target, as :func:`write_truth` writes them: it
        needs the ``scan`` column, and the two must hold every pair of scan ``0 .. T-1`` and
        target ``0 .. K-1`` exactly once (in any row order).

    Raises
    ------
    ValueError
        Missing file, unknown suffix, missing, non-numeric or non-finite columns, a bad
        ``scan`` column, or a ``target`` column without a ``scan`` column or whose pairs with
        it are not complete and unique; the message starts with ``flag``.
    """
    import pandas as pd

    path = Path(path)
    fmt = truth_format(path, flag)
    where = f"{flag} {str(path)!r}"
    if not path.is_file():
        raise ValueError(f"{where}: file does not exist")
    limits.check_table_file(path, fmt, where)
    try:
        frame = pd.read_csv(path) if fmt == ".csv" else pd.read_parquet(path)
    except Exception as exc:  # parsers raise many types; all mean "malformed file"
        raise ValueError(f"{where}: could not be read: {exc}") from None
    cols = {str(c).strip().lower(): frame[c].to_numpy() for c in frame.columns}
    missing = [c for c in TRUTH_COLUMNS if c not in cols]
    if missing:
        raise ValueError(f"{where}: missing column(s) {', '.join(missing)}; need x, y, vx, vy")
    truth = np.column_stack([_numeric(cols, c, where) for c in TRUTH_COLUMNS])
    if "target" in cols:
        return _truth_of_targets(truth, cols, where)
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


def _truth_of_targets(truth: np.ndarray, cols: dict, where: str) -> np.ndarray:
    """The ``(T, K, 4)`` truth of a table with ``scan`` and ``target`` columns."""
    if "scan" not in cols:
        raise ValueError(
            f"{where}: has a 'target' column (the truth of several targets) but no 'scan' "
            "column; give one row per scan and target with columns scan, target, x, y, vx, vy"
        )
    if truth.shape[0] == 0:
        raise ValueError(f"{where}: holds no rows")
    index = {}
    for name in ("scan", "target"):
        col = _numeric(cols, name, where)
        if np.any(col < 0) or np.any(col != np.round(col)):
            raise ValueError(f"{where}: column {name!r} must hold non-negative integers")
        if col.max() > MAX_SCAN_INDEX:
            raise ValueError(
                f"{where}: column {name!r} holds {col.max():g}, above {MAX_SCAN_INDEX}"
            )
        index[name] = col.astype(np.int64)
    t, k = int(index["scan"].max()) + 1, int(index["target"].max()) + 1
    key = index["scan"] * k + index["target"]
    if key.size != t * k or not np.array_equal(np.sort(key), np.arange(t * k)):
        raise ValueError(
            f"{where}: columns 'scan' and 'target' must hold every pair of a scan 0 .. {t - 1} "
            f"and a target 0 .. {k - 1} exactly once ({t * k} rows), got {key.size} rows"
            + ("" if key.size != t * k else " with repeated pairs")
        )
    return truth[np.argsort(key, kind="stable")].reshape(t, k, STATE_DIM)


# Prior tables: one row per target, the mean x, y, vx, vy then its covariance.

PRIOR_MEAN_COLUMNS = TRUTH_COLUMNS
#: The diagonal form of a prior table's covariance columns.
PRIOR_VAR_COLUMNS = ("var_x", "var_y", "var_vx", "var_vy")
#: The full form: ``c<i><j>`` is entry (i, j) of the 4 x 4 covariance, state order x, y, vx, vy.
PRIOR_COV_COLUMNS = tuple(f"c{i}{j}" for i in range(STATE_DIM) for j in range(STATE_DIM))


def read_prior(
    path: str | Path, n_targets: int | None = None, flag: str = "--prior"
) -> tuple[np.ndarray, np.ndarray]:
    """Read the prior of ``x_0`` of every target from a CSV table, one row per target.

    The header is required. Columns ``x, y, vx, vy`` (the mean), then the covariance either
    diagonal, ``var_x, var_y, var_vx, var_vy``, or full, the 16 columns ``c00 .. c33``
    (:data:`PRIOR_COV_COLUMNS`, symmetric). Names are case and space insensitive; other
    columns are an error.

    Parameters
    ----------
    path : str or Path
        A ``.csv`` file.
    n_targets : int, optional
        The number of targets ``K`` expected; the table must then have ``K`` rows.
    flag : str
        What the messages call the file (the command-line option that gives it).

    Returns
    -------
    means : ndarray, shape (K, 4)
    covs : ndarray, shape (K, 4, 4)
        Read-only; every covariance symmetric positive definite.

    Raises
    ------
    ValueError
        Missing file, not ``.csv``, no header or missing columns, both or neither covariance
        form, unknown columns, non-numeric or non-finite values, no rows, a row count other
        than ``n_targets`` (naming both), or a covariance that is not symmetric positive
        definite (naming its row). Every message starts with ``flag``.
    """
    import pandas as pd

    path = Path(path)
    where = f"{flag} {str(path)!r}"
    if path.suffix.lower() != ".csv":
        raise ValueError(f"{flag}: prior file must end in .csv; got {path.name!r}")
    if not path.is_file():
        raise ValueError(f"{where}: file does not exist")
    k_want = None if n_targets is None else v.positive_int("n_targets", n_targets)
    limits.check_table_file(path, ".csv", where)
    try:
        frame = pd.read_csv(path)
    except Exception as exc:  # parsers raise many types; all mean "malformed file"
        raise ValueError(f"{where}: could not be read: {exc}") from None
    cols = {str(c).strip().lower(): frame[c].to_numpy() for c in frame.columns}
    missing = [c for c in PRIOR_MEAN_COLUMNS if c not in cols]
    if missing:
        raise ValueError(
            f"{where}: missing column(s) {', '.join(missing)}; the header line must name "
            "x, y, vx, vy and then var_x, var_y, var_vx, var_vy or c00 .. c33"
        )
    diag = [c for c in PRIOR_VAR_COLUMNS if c in cols]
    full = [c for c in PRIOR_COV_COLUMNS if c in cols]
    if diag and full:
        raise ValueError(
            f"{where}: has both var_* and c<i><j> covariance columns; give one form"
        )
    form = PRIOR_VAR_COLUMNS if diag or not full else PRIOR_COV_COLUMNS
    missing = [c for c in form if c not in cols]
    if missing:
        raise ValueError(
            f"{where}: missing covariance column(s) {', '.join(missing)}; give "
            "var_x, var_y, var_vx, var_vy (diagonal) or all 16 of c00 .. c33"
        )
    unknown = sorted(set(cols) - set(PRIOR_MEAN_COLUMNS) - set(form))
    if unknown:
        raise ValueError(f"{where}: unknown column(s) {', '.join(unknown)}")
    means = np.column_stack([_numeric(cols, c, where) for c in PRIOR_MEAN_COLUMNS])
    k = means.shape[0]
    if k == 0:
        raise ValueError(f"{where}: holds no rows; one row per target is needed")
    if k_want is not None and k != k_want:
        raise ValueError(
            f"{where}: holds {k} row(s), one per target, but {k_want} target(s) are tracked "
            f"(K = {k} in the file, K = {k_want} expected)"
        )
    entries = np.column_stack([_numeric(cols, c, where) for c in form])
    if form is PRIOR_VAR_COLUMNS:
        raw = np.stack([np.diag(row) for row in entries])
    else:
        raw = entries.reshape(k, STATE_DIM, STATE_DIM)
    covs = np.empty_like(raw)
    for i in range(k):
        try:
            covs[i] = v.spd_matrix("covariance", raw[i], STATE_DIM)
            v.bounded_array("covariance", covs[i])
        except ValueError as exc:
            raise ValueError(f"{where}: row {i + 1} (target {i}): {exc}") from None
    v.bounded_array(f"{where}: the means", means)
    means.setflags(write=False)
    covs.setflags(write=False)
    return means, covs


def save_scenario(path: str | Path, scenario: Scenario) -> None:
    """Write a whole scenario (scans, truth, prior, model, config) to an NPZ archive.

    Only scenarios of uniform clutter: the one-target model
    (:class:`~smcmc.models.PoissonClutterLikelihood`) or ``K`` targets
    (:class:`~smcmc.models.MultiTargetLikelihood` without a clutter map). One with a
    clutter map is refused with a ``ValueError``.

    The archive of one target is what it has always been. With ``K`` targets the model record
    holds :data:`MULTI_MODEL_FIELDS` (``lambda_targets`` ``(K,)``, ``meas_covs``
    ``(K, 2, 2)``), and ``prior_mean`` ``(K, 4)``, ``prior_cov`` ``(K, 4, 4)``, ``truth``
    ``(T, K, 4)``, ``n_target`` ``(T, K)``; shapes that disagree with the model's ``K`` are a
    ``ValueError`` naming the field, before anything is written.
    """
    path = Path(path)
    if path.suffix.lower() != ".npz":
        raise ValueError(f"scenario file must end in .npz; got {path.name!r}")
    meas = scenario.model.measurement
    multi = isinstance(meas, MultiTargetLikelihood) and meas.clutter_map is None
    if not isinstance(meas, PoissonClutterLikelihood) and not multi:
        # The archive's model record is the uniform model's, validated field by field on
        # reading; a clutter map is not part of it, and dropping it silently would change the
        # model the scans are tracked with.
        raise ValueError(
            f"scenario: its measurement model is a {type(meas).__name__}, and a scenario "
            "archive holds the uniform clutter model only; write the scans with write_scans "
            "(and a clutter map with ClutterMap.save) instead"
        )
    if multi:
        _check_target_shapes(scenario, meas.n_targets, f"scenario {str(path)!r}")
    model = model_to_record(scenario.model)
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


def model_to_record(model: TrackingModel) -> dict[str, Any]:
    """The model record of a scenario archive (:data:`MODEL_FIELDS`, or
    :data:`MULTI_MODEL_FIELDS` for a :class:`~smcmc.models.MultiTargetLikelihood`), JSON
    ready (floats written by ``repr`` read back exactly); :func:`model_from_record` is its
    inverse. A clutter map is not part of it: a model with one gives the record of its map's
    uniform equivalent (``lambda_clutter``, ``clutter_area``), and the map must be stored
    apart (:meth:`~smcmc.models.ClutterMap.to_dict`)."""
    meas = model.measurement
    if isinstance(meas, MultiTargetLikelihood):
        return {
            "dt": model.motion.dt,
            "sigma_x": model.motion.sigma_x,
            "lambda_targets": meas.lambda_targets.tolist(),
            "lambda_clutter": meas.lambda_clutter,
            "clutter_area": meas.clutter_area,
            "meas_covs": meas.meas_covs.tolist(),
        }
    return {
        "dt": model.motion.dt,
        "sigma_x": model.motion.sigma_x,
        "lambda_target": meas.lambda_target,
        "lambda_clutter": meas.lambda_clutter,
        "clutter_area": meas.clutter_area,
        "meas_cov": np.asarray(meas.meas_cov).tolist(),
    }


def model_from_record(record: Any, where: str) -> TrackingModel:
    """The model of a record of :func:`model_to_record`, every field checked; ``ValueError``
    naming ``where`` and the field otherwise."""
    return _model_record(record, where)


def _check_target_shapes(scenario: Scenario, k: int, where: str) -> None:
    """The per-target arrays of a ``K``-target scenario have ``K`` rows, or ``ValueError``."""
    t = len(scenario.scans)
    for name, shape in (
        ("prior_mean", (k, STATE_DIM)),
        ("prior_cov", (k, STATE_DIM, STATE_DIM)),
        ("truth", (t, k, STATE_DIM)),
        ("n_target", (t, k)),
    ):
        val = getattr(scenario, name)
        if val is not None and np.shape(val) != shape:
            raise ValueError(
                f"{where}: {name} must have shape {shape} for the model's {k} targets and "
                f"{t} scans, got {np.shape(val)}"
            )


#: The fields of an archive's model record, in the order :func:`save_scenario` writes them.
MODEL_FIELDS = ("dt", "sigma_x", "lambda_target", "lambda_clutter", "clutter_area", "meas_cov")
#: The model record of ``K`` targets (:class:`~smcmc.models.MultiTargetLikelihood`).
MULTI_MODEL_FIELDS = (
    "dt", "sigma_x", "lambda_targets", "lambda_clutter", "clutter_area", "meas_covs",
)


def load_scenario(path: str | Path) -> Scenario:
    """Read an archive written by :func:`save_scenario`.

    Every field is checked before it is used: the model record (a JSON object with exactly
    :data:`MODEL_FIELDS`), ``prior_mean`` (4,), ``prior_cov`` (4, 4), and the optional
    ``truth`` (T, 4), ``n_target`` (T,) and ``config`` record. A model record of ``K`` targets
    (exactly :data:`MULTI_MODEL_FIELDS`) needs ``prior_mean`` (K, 4), ``prior_cov``
    (K, 4, 4), ``truth`` (T, K, 4), ``n_target`` (T, K) and a config of ``K`` targets. A
    missing or mistyped field, or one whose ``K`` disagrees with the model's, is a
    ``ValueError`` naming the file and the field.
    """
    path = Path(path)
    if path.suffix.lower() != ".npz" or not path.is_file():
        raise ValueError(f"scenario file {str(path)!r} must be an existing .npz file")
    data = read_scans(path)
    where = str(path)
    try:
        with np.load(path, allow_pickle=False) as f:
            fields = {k: np.asarray(f[k]) for k in f.files}
    except Exception as exc:  # read_scans has read it: this is a race or a broken member
        raise ValueError(f"scenario file {where!r} could not be read: {exc}") from None
    missing = [k for k in ("model", "prior_mean", "prior_cov") if k not in fields]
    if missing:
        raise ValueError(
            f"{where}: not a scenario archive (missing field(s) {', '.join(map(repr, missing))})"
        )
    t = len(data.scans)
    model = _model_record(_json_field(fields, "model", where), where)
    meas = model.measurement
    k = meas.n_targets if isinstance(meas, MultiTargetLikelihood) else None
    # Per-target fields have a leading K axis (after the scan axis) with several targets.
    kk: tuple[int, ...] = () if k is None else (k,)
    of_k = "" if k is None else f" (the model record has {k} targets)"
    prior_mean = _array_field(fields, "prior_mean", (*kk, 4), where, note=of_k)
    prior_cov = _array_field(fields, "prior_cov", (*kk, 4, 4), where, note=of_k)
    try:
        if k is None:
            prior_cov = v.spd_matrix("prior_cov", prior_cov, 4)
        else:
            prior_cov = np.stack(
                [v.spd_matrix(f"prior_cov[{j}]", prior_cov[j], 4) for j in range(k)]
            )
            prior_cov.setflags(write=False)
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None
    truth = None
    if "truth" in fields:
        truth = _array_field(fields, "truth", (t, *kk, 4), where, note=of_k)
    n_target = None
    if "n_target" in fields:
        n_target = _array_field(fields, "n_target", (t, *kk), where, kinds="iu", note=of_k)
        if np.any(n_target < 0):
            raise ValueError(f"{where}: field 'n_target' must hold non-negative counts")
        n_target = n_target.astype(np.int64)
    config = None
    if "config" in fields:
        record = _json_field(fields, "config", where)
        if not isinstance(record, dict):
            raise ValueError(
                f"{where}: field 'config' must hold a record (a JSON object of scenario "
                f"parameters), got {type(record).__name__}"
            )
        try:
            config = ScenarioConfig.from_dict(record)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{where}: config record: {exc}") from None
        if config.n_targets != (1 if k is None else k):
            raise ValueError(
                f"{where}: field 'config' describes {config.n_targets} target(s), the model "
                f"record {1 if k is None else k}"
            )
    return Scenario(
        model=model,
        scans=data.scans,
        prior_mean=prior_mean,
        prior_cov=prior_cov,
        truth=truth,
        times=data.times,
        n_target=n_target,
        config=config,
    )


def _json_field(fields: dict[str, np.ndarray], key: str, where: str) -> Any:
    """The JSON record stored in field ``key`` as a 0-d string array."""
    arr = fields[key]
    if arr.ndim != 0 or arr.dtype.kind not in "US":
        raise ValueError(
            f"{where}: field {key!r} must hold a record (JSON text), got a {arr.dtype} array "
            f"of shape {arr.shape}"
        )
    text = arr.item()
    if isinstance(text, bytes):
        text = text.decode("utf-8", errors="replace")
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(
            f"{where}: field {key!r} is not valid JSON ({exc.msg} at character {exc.pos})"
        ) from None


def _model_record(record: Any, where: str) -> TrackingModel:
    if not isinstance(record, dict):
        raise ValueError(
            f"{where}: field 'model' must hold a record (a JSON object of "
            f"{', '.join(MODEL_FIELDS)}), got {type(record).__name__} {str(record)[:40]!r}"
        )
    # A record of several targets is told by its per-target rates.
    multi = "lambda_targets" in record
    names = MULTI_MODEL_FIELDS if multi else MODEL_FIELDS
    missing = [k for k in names if k not in record]
    if missing:
        raise ValueError(f"{where}: model record lacks field(s) {', '.join(missing)}")
    unknown = sorted(set(record) - set(names))
    if unknown:
        raise ValueError(f"{where}: model record has unknown field(s) {', '.join(unknown)}")
    for key in names[:-1]:
        val = record[key]
        if multi and key == "lambda_targets":
            ok = isinstance(val, list) and val and all(
                not isinstance(x, bool) and isinstance(x, (int, float)) for x in val
            )
            if not ok:
                raise ValueError(
                    f"{where}: model record: field 'lambda_targets' must be a list of numbers, "
                    f"one per target, got {str(val)[:40]}"
                )
            continue
        if isinstance(val, bool) or not isinstance(val, (int, float)):
            raise ValueError(
                f"{where}: model record: field {key!r} must be a number, got {val!r}"
            )
    try:
        motion = ConstantVelocity(record["dt"], record["sigma_x"])
        if multi:
            covs = np.asarray(record["meas_covs"], dtype=float)
            k = len(record["lambda_targets"])
            if covs.shape != (k, 2, 2):
                raise ValueError(
                    f"field 'meas_covs' must have shape ({k}, 2, 2), one per target of "
                    f"'lambda_targets', got {covs.shape}"
                )
            meas: Any = MultiTargetLikelihood(
                record["lambda_targets"], covs, record["lambda_clutter"], record["clutter_area"]
            )
        else:
            meas = PoissonClutterLikelihood(
                record["lambda_target"],
                record["lambda_clutter"],
                record["clutter_area"],
                record["meas_cov"],
            )
        return TrackingModel(motion, meas)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{where}: model record: {exc}") from None


def _array_field(
    fields: dict[str, np.ndarray], key: str, shape: tuple[int, ...], where: str,
    kinds: str = "iuf", note: str = "",
) -> np.ndarray:
    arr = fields[key]
    if arr.dtype.kind not in kinds:
        want = "integers" if kinds == "iu" else "numbers"
        raise ValueError(f"{where}: field {key!r} must hold {want}, got dtype {arr.dtype}")
    try:
        return v.finite_array(key, arr, shape)
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}{note}") from None
