"""Resource limits: the memory a request will need, estimated before anything is allocated.

A rate, an iteration count, a particle count or a number of scans that is merely large (a typo,
``1e9`` for ``1e3``) would otherwise make the process allocate until the machine runs out of
memory, or stop with a ``MemoryError`` deep inside numpy. Every size a user controls is turned
here into an estimate of the bytes it implies, and compared with a limit:

* the limit is half of the machine's physical memory (:data:`PHYSICAL_FRACTION`, read with
  ``os.sysconf``; a cgroup memory limit counts as the machine's memory when it is lower), or
  the value of the environment variable ``SMCMC_MEMORY_LIMIT`` (bytes, or with a suffix ``K``,
  ``M``, ``G``, ``T``: ``SMCMC_MEMORY_LIMIT=40G``);
* whichever it is, it never exceeds what an address-space or data limit of the process
  (``ulimit -v``, ``RLIMIT_AS``, ``RLIMIT_DATA``) still leaves free, since beyond that every
  allocation fails.

The physical memory, not the memory free at the moment, is the basis, so that whether a request
is accepted does not depend on what else happens to run on the machine. The estimates are
measured peak costs (per point, per kept sample, per scan; the constants below say where they
come from), rounded up: a request within the limit runs, one beyond it is refused with a
:class:`ResourceLimitError` (a ``ValueError``) that names the parameter, its value, the estimate
and the limit.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: The environment variable that sets the memory limit explicitly.
ENV_VAR = "SMCMC_MEMORY_LIMIT"
#: Share of the physical memory one request may use when ``SMCMC_MEMORY_LIMIT`` is not set.
PHYSICAL_FRACTION = 0.5

# --- measured costs (peak bytes, rounded up; measured with ru_maxrss on 2M-point scenarios) --

#: Simulation: every point is kept as two float64 (16 B); drawing one scan needs about 48 B a
#: point of that scan on top (the target and clutter draws, the concatenation, the shuffle).
SIM_BYTES_PER_POINT = 16.0
SIM_BYTES_PER_SCAN_POINT = 64.0
#: Python objects and the truth row of one scan (measured: 240 B).
SIM_BYTES_PER_SCAN = 320.0
#: Writing the points (measured: NPZ 56, CSV 91, Parquet 129 B a point beyond the scans), and
#: the per-scan cost of a written scenario (measured: 380 B).
WRITE_BYTES_PER_POINT = {".npz": 64.0, ".csv": 112.0, ".parquet": 160.0}
WRITE_BYTES_PER_SCAN = 400.0
#: Reading a table (measured: CSV 148, Parquet 180, NPZ 88 B a row, all copies included).
READ_BYTES_PER_ROW = {".csv": 176.0, ".parquet": 208.0, ".npz": 112.0}
#: The fewest bytes a CSV row can take (``0,0,0`` and a newline): a file's size over this bounds
#: its rows without reading it.
CSV_MIN_ROW_BYTES = 6
#: Tracking: the validated copy of the points (16 B a point of every scan) and the work arrays
#: of the largest scan, per method (measured: the fast and delayed samplers' packed points and
#: buffers 120 B, the paper's variant 72, the Laplace filter's packed points 64; the others
#: hold only the 48 B of the copies made while validating).
TRACK_BYTES_PER_POINT = 16.0
TRACK_BYTES_PER_SCAN_POINT = {
    "standard": 48.0, "subsampled": 160.0, "paper": 96.0, "delayed": 160.0, "bootstrap": 48.0,
    "kalman": 48.0, "laplace": 96.0,
}
#: Per scan: the arrays and Python objects of the result and of the loop (measured: 1.9 KB for
#: the standard sampler, 3.7 KB for the fast one, with 4 iterations).
TRACK_BYTES_PER_SCAN = 4096.0
#: Per kept sample of every scan: the (T, N - N_burn, 4) float64 particles (32 B).
TRACK_BYTES_PER_KEPT = 32.0
#: Per iteration of every scan, the per-move records of the subsampling samplers: sample sizes
#: and looks (T, N, 2) int64, stacked, and their diagnostics (measured: 110 B per iteration
#: with the particles, delayed acceptance 94).
TRACK_BYTES_PER_ITER = {"subsampled": 112.0, "paper": 112.0, "delayed": 64.0}
#: Per iteration of one scan: the kernel's own kept samples and records (transient).
TRACK_BYTES_PER_SCAN_ITER = 160.0
#: The bootstrap filter: particles of every scan (32 B each) and its work arrays (measured:
#: 43 B per particle and scan over 10 scans).
BOOTSTRAP_BYTES_PER_PARTICLE = 32.0
BOOTSTRAP_BYTES_PER_SCAN_PARTICLE = 200.0
#: The figure of ``--plot``: matplotlib's copies of every point drawn (measured: 250 B).
PLOT_BYTES_PER_POINT = 320.0
#: One study task held in memory while a study is planned and run: the Task record with its
#: scenario and option dicts, its place in the pending lists and, later, its summary row.
TASK_BYTES = 8192.0


class ResourceLimitError(ValueError):
    """A request would need more memory than :func:`memory_limit` allows."""


@dataclass(frozen=True)
class Need:
    """One part of an estimate: the parameter responsible, what it asks for, and the bytes."""

    name: str
    detail: str
    nbytes: float


# --- the limit -------------------------------------------------------------------------------


def format_bytes(n: float) -> str:
    """``n`` bytes in binary units with three significant digits (``14.9 GiB``)."""
    if not math.isfinite(n):
        return "more than 10^308 bytes"
    for unit, scale in (("TiB", 2**40), ("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if n >= scale:
            return f"{n / scale:.3g} {unit}"
    return f"{n:.0f} B"


_SUFFIX = {"": 1, "b": 1, "k": 2**10, "m": 2**20, "g": 2**30, "t": 2**40}


def parse_bytes(text: str, name: str = ENV_VAR) -> int:
    """``"40G"``, ``"512M"``, ``"1e10"`` as bytes (binary suffixes, an optional ``iB``/``B``)."""
    m = re.fullmatch(r"\s*([0-9.eE+]+)\s*([kKmMgGtT]?)(?:i?[bB])?\s*", text)
    value = None
    if m:
        try:
            value = float(m.group(1)) * _SUFFIX[m.group(2).lower()]
        except ValueError:
            value = None
    if value is None or not math.isfinite(value) or value <= 0:
        raise ResourceLimitError(
            f"{name} must be a positive number of bytes, optionally with a suffix K, M, G or T "
            f"(e.g. 40G), got {text!r}"
        )
    return int(value)


def physical_memory() -> int | None:
    """The machine's memory in bytes (a lower cgroup limit wins), or ``None`` if unknown."""
    try:
        total = int(os.sysconf("SC_PHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, OSError, ValueError):
        total = None
    for path in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        try:
            text = Path(path).read_text().strip()
        except OSError:
            continue
        if text.isdigit() and (total is None or 0 < int(text) < total):
            total = int(text)
    return total if total and total > 0 else None


def _process_status(field: str) -> int | None:
    """A ``kB`` field of ``/proc/self/status`` in bytes (Linux), else ``None``."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(field + ":"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def _rlimit_headroom() -> tuple[int, str] | None:
    """What the address-space and data limits of this process still leave, if any is set."""
    try:
        import resource
    except ImportError:  # not on every platform
        return None
    best = None
    for limit, field, what in (
        ("RLIMIT_AS", "VmSize", "address-space limit (ulimit -v)"),
        ("RLIMIT_DATA", "VmData", "data-segment limit (ulimit -d)"),
    ):
        if not hasattr(resource, limit):
            continue
        soft, _ = resource.getrlimit(getattr(resource, limit))
        if soft == resource.RLIM_INFINITY or soft <= 0:
            continue
        used = _process_status(field) or 0
        free = max(soft - used, 0)
        if best is None or free < best[0]:
            best = (free, f"what the {what} of {format_bytes(soft)} leaves free")
    return best


def memory_limit() -> tuple[float, str]:
    """The memory one request may use, in bytes, and where that number comes from.

    ``SMCMC_MEMORY_LIMIT`` if set, else :data:`PHYSICAL_FRACTION` of :func:`physical_memory`
    (unlimited if that is unknown); in both cases at most what the process's address-space or
    data limit leaves free.
    """
    text = os.environ.get(ENV_VAR, "").strip()
    if text:
        limit, why = float(parse_bytes(text)), f"{ENV_VAR}={text}"
    else:
        total = physical_memory()
        if total is None:
            limit, why = math.inf, "no limit known"
        else:
            limit = PHYSICAL_FRACTION * total
            why = f"half of the {format_bytes(total)} of physical memory; set {ENV_VAR} to change"
    headroom = _rlimit_headroom()
    if headroom is not None and headroom[0] < limit:
        limit, why = float(headroom[0]), headroom[1]
    return limit, why


def check_memory(action: str, needs: Sequence[Need]) -> float:
    """Raise :class:`ResourceLimitError` if ``needs`` add up to more than :func:`memory_limit`.

    The message names the largest part's parameter and value, the whole estimate and the limit.
    Returns the estimate in bytes.
    """
    total = float(sum(n.nbytes for n in needs))
    if not needs or total <= 0.0:
        return total
    limit, why = memory_limit()
    if total > limit:
        worst = max(needs, key=lambda n: n.nbytes)
        raise ResourceLimitError(
            f"{worst.name}: {worst.detail}; {action} would need about {format_bytes(total)} of "
            f"memory, above the limit of {format_bytes(limit)} ({why})"
        )
    return total


# --- estimates -------------------------------------------------------------------------------


def _count(x: float) -> str:
    """A count for a message: ``2,500`` or ``1e+09``."""
    if not math.isfinite(x):
        return "inf"
    return f"{x:,.0f}" if abs(x) < 1e7 else f"{x:.4g}"


def _scans(t: float) -> str:
    return f"{_count(t)} scan" + ("" if t == 1 else "s")


def points_per_scan(rate: float) -> float:
    """An upper bound of the points of one Poisson(``rate``) scan: mean + 6 sds + 10."""
    return rate + 6.0 * math.sqrt(rate) + 10.0


def simulation_needs(config, write: str | None = None) -> list[Need]:
    """The memory of :func:`smcmc.simulate` on ``config``, and of writing it (a file suffix).

    ``config`` is a :class:`~smcmc.ScenarioConfig`; its rates and ``n_steps`` are the sizes.
    """
    t = float(config.n_steps)
    rates = (config.lambda_target, config.lambda_clutter, config.cluster_rate)
    rate = float(sum(rates))
    total = t * rate
    per_point = SIM_BYTES_PER_POINT + (WRITE_BYTES_PER_POINT.get(write, 0.0) if write else 0.0)
    per_scan = SIM_BYTES_PER_SCAN + (WRITE_BYTES_PER_SCAN if write else 0.0)
    names = ("lambda_target", "lambda_clutter", "cluster_rate")
    big = [n for n, r in zip(names, rates, strict=True) if r > 0] or ["lambda_target"]
    terms = " + ".join(f"{n} {r:g}" for n, r in zip(names, rates, strict=True) if r > 0)
    return [
        Need(
            "n_steps x " + " + ".join(big),
            f"{_scans(t)} x ({terms or '0'}) = {_count(total)} points",
            total * per_point + points_per_scan(rate) * SIM_BYTES_PER_SCAN_POINT,
        ),
        Need("n_steps", _scans(t), t * per_scan),
    ]


#: Per point of the largest scan and per target: the multi-target kernels' current and
#: proposed shares (two float64, :class:`smcmc.kernels.scans.standard.Cache`).
MULTI_BYTES_PER_POINT_TARGET = 16.0


def track_needs(
    n_points: Sequence[int] | np.ndarray, method: str, n_iter: int, n_burn: int, options: dict,
    label: str | None = None, n_targets: int = 1,
) -> list[Need]:
    """The memory of one :func:`smcmc.track` run over scans of ``n_points`` points each, for
    ``n_targets`` targets (the kept samples and the per-target shares grow with it)."""
    sizes = np.asarray(n_points, dtype=np.float64)
    t = float(sizes.size)
    total = float(sizes.sum()) if sizes.size else 0.0
    m_max = float(sizes.max()) if sizes.size else 0.0
    kind = "paper" if method == "subsampled" and options.get("variant") == "paper" else method
    label = label or kind
    needs = [
        Need(
            "scans",
            f"{_count(total)} points in {_count(t)} scans, up to {_count(m_max)} a scan",
            total * TRACK_BYTES_PER_POINT + m_max * TRACK_BYTES_PER_SCAN_POINT.get(kind, 160.0)
            + (m_max * n_targets * MULTI_BYTES_PER_POINT_TARGET if n_targets > 1 else 0.0),
        ),
        Need("scans", f"{_count(t)} scans", t * TRACK_BYTES_PER_SCAN),
    ]
    if kind == "bootstrap":
        n = float(options.get("n_particles", 0))
        needs.append(Need(
            "n_particles",
            f"{_count(n)} particles in each of {_count(t)} scans (method {label})",
            n * (t * BOOTSTRAP_BYTES_PER_PARTICLE + BOOTSTRAP_BYTES_PER_SCAN_PARTICLE),
        ))
    elif kind not in ("kalman", "laplace"):
        kept = float(max(n_iter - n_burn, 0))
        per_iter = TRACK_BYTES_PER_ITER.get(kind, 0.0)
        needs.append(Need(
            "n_iter",
            f"{_count(n_iter)} iterations ({_count(kept)} kept samples) in each of {_count(t)} "
            f"scans (method {label})",
            t * (kept * n_targets * TRACK_BYTES_PER_KEPT + n_iter * per_iter)
            + n_iter * TRACK_BYTES_PER_SCAN_ITER,
        ))
    return needs


def plot_needs(n_points: Sequence[int] | np.ndarray) -> list[Need]:
    """The memory of the ``--plot`` figure of scans of ``n_points`` points."""
    total = float(np.sum(np.asarray(n_points, dtype=np.float64)))
    return [Need("--plot", f"a figure of {_count(total)} points", total * PLOT_BYTES_PER_POINT)]


def read_needs(n_rows: float, suffix: str, where: str) -> list[Need]:
    """The memory of reading a table of ``n_rows`` rows (``suffix``: ``.csv``, ...)."""
    return [Need(where, f"{_count(n_rows)} rows", n_rows * READ_BYTES_PER_ROW.get(suffix, 176.0))]


def count_lines(path: str | os.PathLike, chunk: int = 1 << 20) -> int:
    """Newlines in a file, read in chunks of ``chunk`` bytes (no more memory than one chunk)."""
    n = 0
    last = b"\n"
    with open(path, "rb") as f:
        while block := f.read(chunk):
            n += block.count(b"\n")
            last = block[-1:]
    return n + (last != b"\n")


def check_table_file(path: Path, suffix: str, where: str) -> None:
    """Refuse a CSV or Parquet table too large to read, before reading it.

    A CSV file is first bounded by its size (:data:`CSV_MIN_ROW_BYTES` a row), and its lines
    are counted only when that bound exceeds the limit; a Parquet file states its row count in
    its footer. Files that cannot be inspected are left to the reader, which reports them.
    """
    try:
        size = path.stat().st_size
    except OSError:
        return
    if suffix == ".csv":
        rows = size / CSV_MIN_ROW_BYTES
        if rows * READ_BYTES_PER_ROW[".csv"] <= memory_limit()[0]:
            return
        try:
            rows = float(max(count_lines(path) - 1, 0))  # the header is no row
        except OSError:
            return
    elif suffix == ".parquet":
        try:
            import pyarrow.parquet as pq

            rows = float(pq.read_metadata(path).num_rows)
        except Exception:  # malformed: the reader says what is wrong
            return
    else:
        return
    check_memory("reading it", read_needs(rows, suffix, where))


def npz_member_bytes(path: Path) -> dict[str, float]:
    """The in-memory size of every array of an NPZ archive, from the array headers alone.

    ``np.load`` allocates an array from the shape in its header before reading its data, so a
    small archive can ask for any amount of memory; this reads the headers only. Members that
    cannot be parsed are left out (loading them reports the error).
    """
    import zipfile

    fmt = np.lib.format
    out: dict[str, float] = {}
    try:
        with zipfile.ZipFile(path) as zf:
            for info in zf.infolist():
                if not info.filename.endswith(".npy"):
                    continue
                try:
                    with zf.open(info) as fp:
                        version = fmt.read_magic(fp)
                        if version == (1, 0):
                            shape, _, dtype = fmt.read_array_header_1_0(fp)
                        elif version == (2, 0):
                            shape, _, dtype = fmt.read_array_header_2_0(fp)
                        else:
                            shape, _, dtype = fmt._read_array_header(fp, version)
                except Exception:  # malformed member: np.load reports it
                    continue
                n = float(np.prod([float(s) for s in shape])) if shape else 1.0
                out[info.filename[:-4]] = n * max(int(dtype.itemsize), 1)
    except (OSError, zipfile.BadZipFile, ValueError):
        return {}
    return out


def check_npz_file(path: Path, where: str) -> None:
    """Refuse an NPZ archive whose arrays would not fit in memory, before loading them."""
    sizes = npz_member_bytes(path)
    if not sizes:
        return
    raw = sum(sizes.values())
    # The columns are loaded and then converted and sorted: measured 88 B a row of 24 raw bytes.
    name = max(sizes, key=sizes.__getitem__)
    check_memory(
        "reading it",
        [Need(where, f"arrays of {format_bytes(raw)} (the largest, {name!r}, "
                     f"{format_bytes(sizes[name])})", raw * READ_BYTES_PER_ROW[".npz"] / 24.0)],
    )


#: The largest integer a float64 holds exactly: the batch schedule ``ceil(gamma S)`` of the
#: subsampling samplers is computed in floating point and converted to an integer.
MAX_EXACT_INTEGER = 2.0**53


def check_track(
    n_points: Sequence[int] | np.ndarray, method: str, n_iter: int, n_burn: int, options: dict,
    n_targets: int = 1,
) -> None:
    """The checks of :func:`smcmc.track` that depend on the data's size: memory, and a batch
    growth ``gamma`` whose schedule stays an integer (``gamma M_k <= 2^53``)."""
    sizes = np.asarray(n_points, dtype=np.float64)
    gamma = options.get("gamma")
    m_max = float(sizes.max()) if sizes.size else 0.0
    if gamma is not None and gamma * max(m_max, 1.0) > MAX_EXACT_INTEGER:
        raise ValueError(
            f"gamma must be at most 2^53 / M_k = {MAX_EXACT_INTEGER / max(m_max, 1.0):.4g} with "
            f"{_count(m_max)} points in the largest scan, got {gamma:g} (the batch schedule "
            f"ceil(gamma S) must stay an integer; any gamma >= M_k already takes every point "
            f"after the first batch)"
        )
    if "delta" in options and "p" in options and m_max > 0:
        _check_look_deltas(options["delta"], options["p"], float(options.get("gamma", 2.0)),
                           m_max)
    check_memory("tracking", track_needs(sizes, method, n_iter, n_burn, options,
                                         n_targets=n_targets))


#: ``log(3 / delta_w)`` must stay below this: ``delta_w`` then neither underflows to 0 nor
#: makes ``3 / delta_w`` overflow (``log`` of the largest float64 is 709.78).
MAX_LOG_INVERSE_DELTA = 700.0


def max_looks(m: float, gamma: float) -> float:
    """An upper bound of the looks of one subsampled decision over ``m`` points.

    The schedule ``S <- max(S + 1, ceil(gamma S))`` from ``S = 1`` grows by one while
    ``(gamma - 1) S < 1``, then geometrically.
    """
    linear = 1.0 / (gamma - 1.0) if gamma > 1.0 else m
    return min(m, linear + math.log(max(m, 1.0)) / math.log(gamma) + 2.0)


def _check_look_deltas(delta: float, p: float, gamma: float, m_max: float) -> None:
    """``delta_w = (p - 1) / (p w^p) delta`` must stay a positive float over every look."""
    w = max(max_looks(m_max, gamma), 1.0)
    spent = p * math.log(w) + math.log(p) - math.log(p - 1.0)
    need = spent - math.log(delta)
    if need <= MAX_LOG_INVERSE_DELTA:
        return
    culprit = "p" if spent > -math.log(delta) else "delta"
    raise ValueError(
        f"{culprit}: with delta {delta:g} and p {p:g}, delta_w = (p - 1) / (p w^p) delta "
        f"underflows in floating point before look w = {w:.0f}, which a scan of {m_max:,.0f} "
        "points can reach; raise delta or lower p"
    )
