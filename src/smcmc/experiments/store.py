"""The results folder: ``study.json``, one Parquet file per finished task, and reading back.

Layout of ``out_dir``::

    study.json                 resolved parameters, their hash, commands and package versions
    tasks/s0000_r00000_<method>.parquet   one row per finished (setting, run, method) task
    damaged/<time>_<name>      task files found damaged or misplaced, moved aside (never deleted)
    figures/<study>.png        written by :mod:`smcmc.experiments.plots`
    report.md                  written by :mod:`smcmc.experiments.report`
    .smcmc.lock                held (``flock``) by the run writing into the folder

Every file is written atomically (temporary file in the same folder, then ``os.replace``), so a
killed runner leaves only whole files behind, and a folder belongs to exactly one parameter set
(one :attr:`Study.hash`).

Integrity
---------
A task file carries its identity twice: in its record's columns (``study_hash``,
``setting_index``, ``setting``, ``run``, ``method``; every record ever written has them) and in
an identity stamp in the Parquet footer's key-value metadata (key ``smcmc.task``), with page
checksums on its data pages. :func:`scan_tasks` reads every task file whole and sorts it into
*verified* (readable, one row, stamp and columns agree, identity matching its file name, the
folder's hash, the setting's label and a method that runs on that setting), *damaged*
(unreadable, truncated, not one task record, stamp contradicting the record) or *misplaced*
(a whole record under another task's name, or of another parameter set). Damaged and misplaced
files are never counted; :func:`quarantine` moves them into ``damaged/`` and the runner
recomputes their tasks. A verified record whose summaries are not finite
(:data:`~smcmc.experiments.summary.FINITE_SUMMARIES`) is a *failed* task: kept, counted and
reported, left out of every statistic. Files written before the stamp existed (*legacy*) are
verified through their columns alone, without page checksums.

Concurrency
-----------
:func:`lock_folder` takes an exclusive ``fcntl.flock`` on ``.smcmc.lock`` for the whole of a
run, so a second run into the same folder waits or is refused (:class:`FolderBusyError`); the
operating system drops the lock when its holder dies, however it dies. Everything that changes
the folder (``study.json`` and its invocation records, task files, moves into ``damaged/``)
happens under that lock; readers (:func:`load_results`, the report) take no lock: every file
they read is whole, and one that disappears while they read is skipped.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import platform
import re
import socket
import sys
import time
import uuid
import warnings
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path
from typing import Any

import pandas as pd

from smcmc.atomic import atomic_write
from smcmc.experiments.study import FORMAT_VERSION, Study
from smcmc.experiments.summary import FINITE_SUMMARIES

try:  # POSIX; elsewhere runs go unlocked (see lock_folder)
    import fcntl
except ImportError:  # pragma: no cover - not on the platforms this package is tested on
    fcntl = None  # type: ignore[assignment]

STUDY_FILE = "study.json"
TASKS_DIR = "tasks"
DAMAGED_DIR = "damaged"
LOCK_FILE = ".smcmc.lock"
#: Log of the moves into ``damaged/``, one JSON object a line.
DAMAGED_LOG = "moved.jsonl"
#: Key of a task file's identity stamp in its Parquet key-value metadata.
IDENTITY_KEY = b"smcmc.task"
#: Version of the identity stamp.
IDENTITY_FORMAT = 1
#: Record columns that name a task: (study hash, setting index and label, run, method label).
IDENTITY_COLUMNS = ("study_hash", "setting_index", "setting", "run", "method")
_TASK_FILE = re.compile(r"^s(\d+)_r(\d+)_(.+)\.parquet$")
#: Seconds between two attempts to take a busy lock when waiting for it.
_LOCK_POLL = 0.2


class FolderBusyError(ValueError):
    """Another run holds the results folder's lock (a one-line message naming it)."""


@dataclass(frozen=True)
class TaskProblem:
    """A task file that is not counted as it stands, and why.

    Attributes
    ----------
    name : str
        File name under ``tasks/``.
    kind : {"damaged", "misplaced", "failed"}
        ``damaged``: unreadable or not one whole task record; ``misplaced``: a whole record of
        another task or parameter set; ``failed``: a verified record of this task whose
        summaries are not finite.
    reason : str
        One line.
    key : tuple or None
        ``(setting, run, method)`` the file's name claims, ``None`` if it claims none.
    """

    name: str
    kind: str
    reason: str
    key: tuple[int, int, str] | None = None

    def line(self) -> str:
        """``tasks/<name>: <kind>: <reason>``."""
        return f"{TASKS_DIR}/{self.name}: {self.kind}: {self.reason}"


@dataclass(frozen=True)
class FolderScan:
    """What :func:`scan_tasks` found under ``tasks/``.

    Attributes
    ----------
    records : DataFrame
        The verified records (failed ones included), one row per task, sorted by setting, run
        and method; empty when the scan was asked for keys only.
    keys : frozenset of tuple
        ``(setting, run, method)`` of every verified file.
    problems : tuple of TaskProblem
        Damaged and misplaced files: not in ``records``.
    failed : tuple of TaskProblem
        Verified records with a non-finite summary (in ``records``).
    legacy : int
        Verified files without an identity stamp (written before it existed).
    """

    records: pd.DataFrame
    keys: frozenset[tuple[int, int, str]]
    problems: tuple[TaskProblem, ...]
    failed: tuple[TaskProblem, ...]
    legacy: int


def task_filename(setting: int, run: int, method: str) -> str:
    """Name of the file of task ``(setting, run, method)``."""
    return f"s{setting:04d}_r{run:05d}_{method}.parquet"


def versions() -> dict[str, Any]:
    """Versions of what produced the numbers, and the machine's core count."""
    out: dict[str, Any] = {}
    for pkg in ("smcmc", "numpy", "numba", "scipy", "pandas", "pyarrow", "joblib", "distributed"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = None
    out["python"] = sys.version.split()[0]
    out["platform"] = platform.platform()
    out["machine"] = platform.machine()
    out["cpu_count"] = os.cpu_count()
    return out


def read_study_json(out_dir: str | Path) -> dict[str, Any]:
    """The ``study.json`` of a results folder.

    Raises
    ------
    ValueError
        If the folder has none, or it is not one this package wrote.
    """
    path = Path(out_dir) / STUDY_FILE
    if not path.is_file():
        raise ValueError(f"{str(out_dir)!r} is not a results folder (no {STUDY_FILE})")
    try:
        meta = json.loads(path.read_text(encoding="utf-8"))
        if not isinstance(meta, dict) or "hash" not in meta or "parameters" not in meta:
            raise ValueError("not a study record")
    except (OSError, ValueError, KeyError, TypeError):
        raise ValueError(
            f"{str(path)!r} is not a smcmc study record; pick another folder"
        ) from None
    return meta


def check_folder(out_dir: str | Path, study: Study) -> dict[str, Any] | None:
    """Refuse a folder that holds results of another study or parameter set.

    Returns the existing ``study.json`` (or ``None`` for a new folder) without writing.
    """
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ValueError(f"output folder {str(out)!r} is a file; pick another folder")
    if not (out / STUDY_FILE).exists():
        if (out / TASKS_DIR).exists() and any((out / TASKS_DIR).iterdir()):
            raise ValueError(
                f"{str(out)!r} holds task results but no {STUDY_FILE}; pick another folder"
            )
        return None
    meta = read_study_json(out)
    if meta.get("format") != FORMAT_VERSION or meta["hash"] != study.hash:
        old = meta.get("parameters", {})
        quick = " (quick preset)" if old.get("quick") else ""
        raise ValueError(
            f"{str(out)!r} holds results of study {old.get('name')!r}{quick} with other "
            f"parameters than this run (hash {str(meta['hash'])[:12]}, now {study.hash[:12]}); "
            "pick another output folder (--out) or delete that one"
        )
    return meta


# --- the lock -------------------------------------------------------------------------------


@contextlib.contextmanager
def lock_folder(
    out_dir: str | Path, wait: float = 0.0, command: str = ""
) -> Iterator[None]:
    """Hold the folder's exclusive lock for the duration of the ``with`` block.

    ``fcntl.flock`` on ``out_dir/.smcmc.lock`` (created, with ``out_dir``, if missing), held
    through an open file descriptor: the operating system releases it when the holder exits
    or is killed, so no stale lock survives its process. Worker processes never hold it
    (Python opens files non-inheritable). The file records the holder (pid, host, start,
    command) for the message a refused run prints; it is never removed (removing a lock file
    lets two runs lock two different files). Linux also honours ``flock`` on NFS (as a POSIX
    lock); on platforms without ``fcntl`` runs are not locked.

    Parameters
    ----------
    wait : float
        Seconds to wait for a busy lock (``math.inf``: as long as it takes); 0 refuses at once.
    command : str
        The holder's command line, for others' messages.

    Raises
    ------
    FolderBusyError
        If another process holds the lock after ``wait`` seconds.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if fcntl is None:  # pragma: no cover
        yield
        return
    fd = os.open(out / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        deadline = time.monotonic() + wait
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if time.monotonic() >= deadline:
                    raise FolderBusyError(_busy_message(out, fd, wait)) from None
                time.sleep(min(_LOCK_POLL, max(0.0, deadline - time.monotonic())))
        holder = {
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "started": datetime.now(UTC).isoformat(timespec="seconds"),
            "command": " ".join(command.split()),
        }
        os.ftruncate(fd, 0)
        os.pwrite(fd, (json.dumps(holder) + "\n").encode(), 0)
        try:
            yield
        finally:
            os.ftruncate(fd, 0)
    finally:
        os.close(fd)  # releases the lock


def _busy_message(out: Path, fd: int, wait: float) -> str:
    try:
        holder = json.loads(os.pread(fd, 65536, 0).decode() or "{}")
    except (OSError, ValueError):
        holder = {}
    who = "another smcmc run"
    if holder.get("pid"):
        who += f" (pid {holder['pid']} on {holder.get('host', '?')}, since "
        who += f"{holder.get('started', '?')}: {holder.get('command') or '?'})"
    waited = f" (waited {wait:g} s)" if wait > 0 else ""
    return (
        f"results folder {str(out)!r} is in use by {who}{waited}; let it finish, or pass "
        "--wait SECONDS to run after it (it computes only what is still missing)"
    )


# --- study.json ------------------------------------------------------------------------------


def write_study_json(
    out_dir: str | Path, study: Study, command: str, invocation: dict[str, Any]
) -> dict[str, Any]:
    """Create or update ``study.json``: parameters and hash (fixed for the folder), the runs
    asked for so far (the largest), and this invocation (command, backend, versions), which
    gets an ``id`` unless it has one (see :func:`finish_invocation`).

    Call it under :func:`lock_folder`: it reads, changes and rewrites the file, and two
    writers outside the lock would lose one of their invocation records.
    """
    out = Path(out_dir)
    meta = check_folder(out, study)
    now = datetime.now(UTC).isoformat(timespec="seconds")
    if meta is None:
        meta = {
            "format": FORMAT_VERSION,
            "hash": study.hash,
            "name": study.name,
            "description": study.description,
            "quick": study.quick,
            "source": study.source,
            "created": now,
            "runs": study.runs,
            "study": study.to_dict(),
            "parameters": study.parameters(),
            "invocations": [],
        }
    if study.omitted:
        meta["omitted_methods"] = list(study.omitted)
    meta["runs"] = max(int(meta.get("runs", 0)), study.runs)
    meta["updated"] = now
    meta["command"] = command
    meta["versions"] = invocation.get("versions", versions())
    entry = {"started": now, "command": command, **invocation}
    entry.setdefault("id", uuid.uuid4().hex)
    meta.setdefault("invocations", []).append(entry)
    _write_json(out / STUDY_FILE, meta)
    return meta


def finish_invocation(out_dir: str | Path, invocation_id: str, **fields: Any) -> None:
    """Add ``fields`` and a ``finished`` time to the invocation record ``invocation_id`` of
    ``study.json`` (under :func:`lock_folder`, like :func:`write_study_json`)."""
    path = Path(out_dir) / STUDY_FILE
    meta = read_study_json(out_dir)
    for entry in meta.get("invocations", []):
        if entry.get("id") == invocation_id:
            entry["finished"] = datetime.now(UTC).isoformat(timespec="seconds")
            entry.update(fields)
            break
    _write_json(path, meta)


def _write_json(path: Path, meta: Mapping[str, Any]) -> None:
    text = json.dumps(meta, indent=2, sort_keys=False)
    atomic_write(path, lambda tmp: tmp.write_text(text + "\n", encoding="utf-8"))


# --- task files --------------------------------------------------------------------------------


def completed(out_dir: str | Path) -> set[tuple[int, int, str]]:
    """Keys ``(setting, run, method)`` that the names of the task files claim (unverified:
    :func:`scan_tasks` reads and checks them)."""
    folder = Path(out_dir) / TASKS_DIR
    if not folder.is_dir():
        return set()
    keys = set()
    for p in folder.iterdir():
        key = _name_key(p.name)
        if key is not None:
            keys.add(key)
    return keys


def remove_temporaries(out_dir: str | Path) -> None:
    """Delete temporary files a killed writer may have left (they are never read). Call it
    under :func:`lock_folder`: outside it, it could delete a live writer's temporary file."""
    folder = Path(out_dir) / TASKS_DIR
    if folder.is_dir():
        for p in folder.iterdir():
            if p.name.startswith(".") and ".tmp" in p.name:
                p.unlink(missing_ok=True)


def identity(record: Mapping[str, Any]) -> dict[str, Any]:
    """The identity stamp of a task record: format, study hash, setting index and label, run,
    method label."""
    return {
        "format": IDENTITY_FORMAT,
        "study_hash": str(record["study_hash"]),
        "setting_index": int(record["setting_index"]),
        "setting": str(record["setting"]),
        "run": int(record["run"]),
        "method": str(record["method"]),
    }


def write_task(out_dir: str | Path, record: dict[str, Any]) -> Path:
    """Write one task record as a one-row Parquet file, atomically, with its identity stamp
    in the footer and page checksums on its data."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = (
        Path(out_dir)
        / TASKS_DIR
        / task_filename(record["setting_index"], record["run"], record["method"])
    )
    frame = pd.DataFrame([record])
    if frame["gradient_evaluations"].isna().all():
        frame["gradient_evaluations"] = frame["gradient_evaluations"].astype("Int64")
    # What DataFrame.to_parquet(index=False) writes, plus the stamp and the checksums, less the
    # min/max statistics: of a one-row file they repeat every value in page headers, which no
    # checksum covers and no reader of a whole file needs.
    table = pa.Table.from_pandas(frame, preserve_index=False)
    stamp = json.dumps(identity(record), sort_keys=True).encode()
    table = table.replace_schema_metadata({**(table.schema.metadata or {}), IDENTITY_KEY: stamp})
    atomic_write(
        path,
        lambda tmp: pq.write_table(table, tmp, compression="snappy", write_page_checksum=True,
                                   write_statistics=False),
    )
    return path


def non_finite(record: Mapping[str, Any]) -> list[str]:
    """``name = value`` of every summary of ``record`` in
    :data:`~smcmc.experiments.summary.FINITE_SUMMARIES` that is missing or not finite."""
    bad = []
    for col in FINITE_SUMMARIES:
        val = record.get(col)
        try:
            ok = val is not None and math.isfinite(float(val))
        except (TypeError, ValueError):
            ok = False
        if not ok:
            bad.append(f"{col} = {val}")
    return bad


def expected_settings(parameters: Mapping[str, Any]) -> dict[int, tuple[str, frozenset[str]]]:
    """Setting index -> (label, labels of the methods that run on it), from a study's
    :meth:`~smcmc.experiments.study.Study.parameters` (``study.json``'s ``parameters``)."""
    return {
        int(s["index"]): (str(s["label"]), frozenset(s["options"]))
        for s in parameters["settings"]
    }


def scan_tasks(
    out_dir: str | Path,
    parameters: Mapping[str, Any],
    study_hash: str,
    *,
    records: bool = True,
) -> FolderScan:
    """Read and verify every task file of ``out_dir/tasks`` (see the module's "Integrity").

    Parameters
    ----------
    parameters : mapping
        The folder's parameters (``study.json``'s, or :meth:`Study.parameters` of the study
        whose hash the folder holds).
    study_hash : str
        The folder's hash.
    records : bool
        Also return the verified records as a DataFrame (the runner needs only their keys).
    """
    folder = Path(out_dir) / TASKS_DIR
    names = sorted(p.name for p in folder.iterdir()) if folder.is_dir() else []
    settings = expected_settings(parameters)
    frames, keys, problems, failed, legacy = [], set(), [], [], 0
    for name in names:
        key = _name_key(name)
        if key is None:
            continue
        result = _verify_task(folder / name, key, settings, study_hash)
        if isinstance(result, TaskProblem):
            problems.append(result)
            continue
        if result is None:  # vanished while we read: moved aside or replaced meanwhile
            continue
        summaries, stamped = result
        if records:
            try:
                frames.append(pd.read_parquet(folder / name))
            except FileNotFoundError:
                continue
        keys.add(key)
        legacy += not stamped
        bad = non_finite(summaries)
        if bad:
            failed.append(TaskProblem(name, "failed", "non-finite " + ", ".join(bad), key))
    if frames:
        df = pd.concat(frames, ignore_index=True)
        if "gradient_evaluations" in df:
            df["gradient_evaluations"] = df["gradient_evaluations"].astype("Int64")
        df = df.sort_values(["setting_index", "run", "method"], ignore_index=True)
    else:
        df = pd.DataFrame(
            columns=["study_hash", "setting_index", "setting", "run", "method", "mean_rmse"]
        )
    return FolderScan(df, frozenset(keys), tuple(problems), tuple(failed), legacy)


def _name_key(name: str) -> tuple[int, int, str] | None:
    m = _TASK_FILE.match(name)
    if m is None or name.startswith("."):
        return None
    return int(m.group(1)), int(m.group(2)), m.group(3)


def _verify_task(
    path: Path,
    key: tuple[int, int, str],
    settings: Mapping[int, tuple[str, frozenset[str]]],
    study_hash: str,
) -> tuple[dict[str, Any], bool] | TaskProblem | None:
    """``(summaries, stamped)`` for a verified file, its problem otherwise, ``None`` for a
    file that disappeared. The whole file is read (every page's checksum, where it has them)."""
    import pyarrow.parquet as pq

    name = path.name

    def damaged(reason: str) -> TaskProblem:
        return TaskProblem(name, "damaged", reason, key)

    def misplaced(reason: str) -> TaskProblem:
        return TaskProblem(name, "misplaced", reason, key)

    try:
        pf = pq.ParquetFile(path, page_checksum_verification=True)
        table = pf.read()
        raw = (pf.schema_arrow.metadata or {}).get(IDENTITY_KEY)
    except FileNotFoundError:
        return None
    except Exception as exc:  # any reader error means the file is damaged
        return damaged(f"unreadable ({_one_line(exc)})")
    if table.num_rows != 1:
        return damaged(f"holds {table.num_rows} rows, not one task record")
    missing = [c for c in (*IDENTITY_COLUMNS, *FINITE_SUMMARIES) if c not in table.column_names]
    if missing:
        return damaged(f"not a task record (no column {', '.join(missing)})")
    row = {c: table.column(c)[0].as_py() for c in (*IDENTITY_COLUMNS, *FINITE_SUMMARIES)}
    try:
        ident = identity(row)
    except (TypeError, ValueError) as exc:
        return damaged(f"not a task record ({_one_line(exc)})")
    if raw is not None:
        try:
            stamp = json.loads(raw)
        except ValueError:
            return damaged("its identity stamp is not JSON")
        if stamp != ident:
            return damaged("its identity stamp disagrees with its record")
    if ident["study_hash"] != study_hash:
        return misplaced(
            f"a task of another parameter set (study hash {ident['study_hash'][:12]}, this "
            f"folder's {study_hash[:12]})"
        )
    own = (ident["setting_index"], ident["run"], ident["method"])
    if own != key:
        return misplaced(
            f"holds task {task_filename(*own)[:-len('.parquet')]} (setting "
            f"{ident['setting']!r}, run {ident['run']}, method {ident['method']!r}), not the "
            "one its name says"
        )
    if ident["setting_index"] not in settings:
        return misplaced(f"setting index {ident['setting_index']} is not one of this study's")
    label, methods = settings[ident["setting_index"]]
    if ident["setting"] != label:
        return misplaced(
            f"setting label {ident['setting']!r}, but setting {ident['setting_index']} of this "
            f"study is {label!r}"
        )
    if ident["method"] not in methods:
        return misplaced(f"method {ident['method']!r} does not run on setting {label!r}")
    return {c: row[c] for c in FINITE_SUMMARIES}, raw is not None


def quarantine(out_dir: str | Path, problems: Sequence[TaskProblem]) -> list[dict[str, str]]:
    """Move the files of ``problems`` from ``tasks/`` into ``damaged/<UTC time>_<name>``
    (never overwriting, never deleting), log each move to ``damaged/moved.jsonl``, and
    return the moves (``file``, ``kind``, ``reason``, ``moved_to``, relative to ``out_dir``).
    Call it under :func:`lock_folder`."""
    out = Path(out_dir)
    moves: list[dict[str, str]] = []
    if not problems:
        return moves
    dest_dir = out / DAMAGED_DIR
    dest_dir.mkdir(parents=True, exist_ok=True)
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
    for p in problems:
        src = out / TASKS_DIR / p.name
        dest = dest_dir / f"{stamp}_{p.name}"
        n = 1
        while dest.exists():
            dest = dest_dir / f"{stamp}-{n}_{p.name}"
            n += 1
        try:
            os.replace(src, dest)
        except FileNotFoundError:
            continue
        moves.append({
            "file": f"{TASKS_DIR}/{p.name}",
            "kind": p.kind,
            "reason": p.reason,
            "moved_to": dest.relative_to(out).as_posix(),
        })
    with open(dest_dir / DAMAGED_LOG, "a", encoding="utf-8") as log:
        for m in moves:
            log.write(json.dumps({"time": stamp, **m}) + "\n")
    return moves


def load_results(out_dir: str | Path) -> pd.DataFrame:
    """All verified task records of a results folder, one row each.

    Columns are those of :func:`smcmc.experiments.tasks.run_task`; rows are sorted by setting,
    run and method. Per-scan columns (``est_x``, ``truth_x``, ``rmse``, ...) hold arrays.
    Failed tasks (non-finite summaries) are included; damaged and misplaced files are left
    out with a warning that names them (see :func:`scan_tasks`; the next run moves them
    aside and recomputes them).

    Raises
    ------
    ValueError
        If ``out_dir`` is not a results folder.
    """
    meta = read_study_json(out_dir)
    scan = scan_tasks(out_dir, meta["parameters"], meta["hash"])
    if scan.problems:
        warnings.warn(problem_summary(out_dir, scan.problems), UserWarning, stacklevel=2)
    return scan.records


def problem_summary(out_dir: str | Path, problems: Sequence[TaskProblem], limit: int = 5) -> str:
    """One line: how many task files are not counted, and the first ``limit`` of them."""
    shown = "; ".join(p.line() for p in problems[:limit])
    more = f"; and {len(problems) - limit} more" if len(problems) > limit else ""
    return (
        f"{str(out_dir)!r}: {len(problems)} task file(s) damaged or misplaced, not counted "
        f"(the next run moves them into {DAMAGED_DIR}/ and recomputes them): {shown}{more}"
    )


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if len(text) <= 200 else text[:197] + "..."
