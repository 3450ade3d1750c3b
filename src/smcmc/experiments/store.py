"""The results folder: ``study.json``, one Parquet file per finished task, and reading back.

Layout of ``out_dir``::

    study.json                 resolved parameters, their hash, commands and package versions
    tasks/s0000_r00000_<method>.parquet   one row per finished (setting, run, method) task
    figures/<study>.png        written by :mod:`smcmc.experiments.plots`
    report.md                  written by :mod:`smcmc.experiments.report`

Every file is written atomically (temporary file in the same folder, then ``os.replace``), so a
killed runner leaves only whole files behind, and a folder belongs to exactly one parameter set
(one :attr:`Study.hash`).
"""

from __future__ import annotations

import json
import os
import platform
import re
import sys
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path
from typing import Any

import pandas as pd

from smcmc.experiments.study import FORMAT_VERSION, Study
from smcmc.io import atomic_write

STUDY_FILE = "study.json"
TASKS_DIR = "tasks"
_TASK_FILE = re.compile(r"^s(\d+)_r(\d+)_(.+)\.parquet$")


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


def write_study_json(
    out_dir: str | Path, study: Study, command: str, invocation: dict[str, Any]
) -> dict[str, Any]:
    """Create or update ``study.json``: parameters and hash (fixed for the folder), the runs
    asked for so far (the largest), and this invocation (command, backend, versions)."""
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
    meta["invocations"].append({"started": now, "command": command, **invocation})
    text = json.dumps(meta, indent=2, sort_keys=False)
    atomic_write(out / STUDY_FILE, lambda tmp: tmp.write_text(text + "\n", encoding="utf-8"))
    return meta


def completed(out_dir: str | Path) -> set[tuple[int, int, str]]:
    """Keys ``(setting, run, method)`` of the tasks whose files exist."""
    folder = Path(out_dir) / TASKS_DIR
    if not folder.is_dir():
        return set()
    keys = set()
    for p in folder.iterdir():
        m = _TASK_FILE.match(p.name)
        if m and not p.name.startswith("."):
            keys.add((int(m.group(1)), int(m.group(2)), m.group(3)))
    return keys


def remove_temporaries(out_dir: str | Path) -> None:
    """Delete temporary files a killed writer may have left (they are never read)."""
    folder = Path(out_dir) / TASKS_DIR
    if folder.is_dir():
        for p in folder.iterdir():
            if p.name.startswith(".") and ".tmp" in p.name:
                p.unlink(missing_ok=True)


def write_task(out_dir: str | Path, record: dict[str, Any]) -> Path:
    """Write one task record as a one-row Parquet file, atomically."""
    path = (
        Path(out_dir)
        / TASKS_DIR
        / task_filename(record["setting_index"], record["run"], record["method"])
    )
    frame = pd.DataFrame([record])
    if frame["gradient_evaluations"].isna().all():
        frame["gradient_evaluations"] = frame["gradient_evaluations"].astype("Int64")
    atomic_write(path, lambda tmp: frame.to_parquet(tmp, index=False))
    return path


def load_results(out_dir: str | Path) -> pd.DataFrame:
    """All finished tasks of a results folder, one row each.

    Columns are those of :func:`smcmc.experiments.tasks.run_task`; rows are sorted by setting,
    run and method. Per-scan columns (``est_x``, ``truth_x``, ``rmse``, ...) hold arrays.

    Raises
    ------
    ValueError
        If ``out_dir`` is not a results folder, or holds task files of another parameter set.
    """
    meta = read_study_json(out_dir)
    folder = Path(out_dir) / TASKS_DIR
    files = (
        sorted(p for p in folder.iterdir() if _TASK_FILE.match(p.name) and p.name[0] != ".")
        if folder.is_dir()
        else []
    )
    if not files:
        return pd.DataFrame(
            columns=["study_hash", "setting_index", "setting", "run", "method", "mean_rmse"]
        )
    frames = [pd.read_parquet(p) for p in files]
    df = pd.concat(frames, ignore_index=True)
    foreign = df["study_hash"] != meta["hash"]
    if foreign.any():
        raise ValueError(
            f"{str(out_dir)!r} holds {int(foreign.sum())} task file(s) of another parameter "
            "set; pick another folder"
        )
    df["gradient_evaluations"] = df["gradient_evaluations"].astype("Int64")
    return df.sort_values(["setting_index", "run", "method"], ignore_index=True)
