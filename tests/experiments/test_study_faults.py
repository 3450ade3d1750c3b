"""A damaged results folder heals: fault injection into a tiny study's folder.

Fault classes: a damaged task file (truncated, emptied, bit-flipped, not Parquet), a misplaced
one (a valid record under another task's name, a record of another parameter set, a stamp that
contradicts its record, a wrong setting label), a task with a non-finite summary, two runs into
one folder at once, and a runner killed with its workers alive.

Each healing run must give the numbers of an undamaged run exactly: every task's randomness
comes from its own seed path, and the wall time, the one number no two runs share, is replaced
by a function of the task's key (:func:`fixed_seconds`), so reports compare as text.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
import zlib
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

import smcmc.experiments.runner as runner
from smcmc.cli import main as cli_main
from smcmc.experiments import commands, load_results, parse_study, run_study, write_report
from smcmc.experiments.runner import tasks_of
from smcmc.experiments.store import (
    DAMAGED_DIR,
    DAMAGED_LOG,
    IDENTITY_KEY,
    TASKS_DIR,
    FolderBusyError,
    lock_folder,
    read_study_json,
    scan_tasks,
    task_filename,
    write_task,
)
from smcmc.experiments.summary import summary_table

TINY = """
name = "tiny-faults"
runs = 2
methods = ["standard", "subsampled"]

[base]
n_steps = 3
n_iter = 60
n_burn = 15
lambda_target = 20.0
lambda_clutter = 80.0
delta = 0.1

[[settings]]
label = "low"

[[settings]]
label = "high"
lambda_target = 40.0
lambda_clutter = 160.0
"""

#: Everything a record holds but its wall time and its options text.
NUMBERS = [
    "study_hash", "setting_index", "setting", "run", "method", "mean_rmse",
    "subsample_fraction", "likelihood_evaluations", "gradient_evaluations", "nees_mean",
    "coverage50", "coverage90", "lost",
]
ARRAYS = ["est_x", "est_y", "truth_x", "truth_y", "rmse", "n_points", "nees"]
REAL_RUN_TASK = runner.run_task


def fixed_seconds(record: dict) -> float:
    """A wall time that depends on the task only, so that reports compare as text."""
    m = zlib.crc32(record["method"].encode()) % 7
    return 0.01 * (1 + record["setting_index"]) * (1 + record["run"]) * (1 + m)


def timed_fixed(task):
    record = REAL_RUN_TASK(task)
    record["seconds"] = fixed_seconds(record)
    return record


@contextmanager
def patched_run_task(fn=timed_fixed):
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(runner, "run_task", fn)
        yield


def run(study, out, **kwargs):
    """A serial run whose records have fixed wall times."""
    with patched_run_task():
        return run_study(study, out, backend="serial", progress=False, **kwargs)


def results_text(out: Path) -> str:
    """The report's numbers: from "## Results" up to "## Parameters"."""
    text = write_report(out).read_text()
    return text[text.index("## Results"):text.index("## Parameters")]


def assert_same_numbers(a: pd.DataFrame, b: pd.DataFrame) -> None:
    assert len(a) == len(b) > 0
    pd.testing.assert_frame_equal(
        a[NUMBERS].reset_index(drop=True), b[NUMBERS].reset_index(drop=True), check_exact=True
    )
    for col in ARRAYS:
        for x, y in zip(a[col], b[col], strict=True):
            np.testing.assert_array_equal(x, y)


def report_args(out: Path) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    commands.add_report_arguments(parser)
    return parser.parse_args([str(out)])


@pytest.fixture(scope="module")
def tiny():
    return parse_study(TINY, source="tiny-faults")


@pytest.fixture(scope="module")
def clean(tiny, tmp_path_factory):
    """An undamaged folder: 2 settings x 2 runs x 2 methods, and its report's numbers."""
    out = tmp_path_factory.mktemp("clean") / "out"
    summary = run(tiny, out)
    assert (summary.computed, summary.moved_aside, summary.failed) == (8, (), ())
    return out, load_results(out), results_text(out)


@pytest.fixture
def folder(clean, tmp_path):
    """A fresh copy of the undamaged folder to damage."""
    out = tmp_path / "out"
    shutil.copytree(clean[0], out)
    return out


# --- what a task file carries -------------------------------------------------------------


def test_task_file_carries_its_identity_and_reads_back_as_before(tiny, clean, tmp_path):
    out, df, _ = clean
    path = out / TASKS_DIR / task_filename(1, 0, "subsampled")
    stamp = json.loads(pq.read_schema(path).metadata[IDENTITY_KEY])
    assert stamp == {
        "format": 1, "study_hash": df["study_hash"][0], "setting_index": 1, "setting": "high",
        "run": 0, "method": "subsampled",
    }
    # The stamped, checksummed file reads back exactly as the plain to_parquet file did.
    for task in tasks_of(tiny)[:2]:
        record = timed_fixed(task)
        frame = pd.DataFrame([record])
        frame["gradient_evaluations"] = frame["gradient_evaluations"].astype("Int64")
        plain = tmp_path / "plain.parquet"
        frame.to_parquet(plain, index=False)  # what write_task wrote before the stamp
        stamped = write_task(tmp_path, record)
        pd.testing.assert_frame_equal(pd.read_parquet(plain), pd.read_parquet(stamped))
        pd.testing.assert_frame_equal(pd.read_parquet(stamped), pd.read_parquet(
            out / TASKS_DIR / stamped.name))


# --- damaged: unreadable files ----------------------------------------------------------------


def _truncate(p: Path) -> None:
    p.write_bytes(p.read_bytes()[: p.stat().st_size // 2])


def _flip_middle(p: Path) -> None:
    import pyarrow.parquet as pq

    # A byte in the middle of the largest column chunk's pages, found from the footer: a fixed
    # offset in the file can fall between chunks (the page index), which no reader looks at.
    md = pq.ParquetFile(p).metadata
    chunks = [md.row_group(0).column(c) for c in range(md.num_columns)]
    big = max(chunks, key=lambda c: c.total_compressed_size)
    start = big.dictionary_page_offset if big.has_dictionary_page else big.data_page_offset
    data = bytearray(p.read_bytes())
    data[start + big.total_compressed_size // 2] ^= 0xFF  # its page checksum no longer matches
    p.write_bytes(bytes(data))


DAMAGE = {
    "truncated": _truncate,
    "empty": lambda p: p.write_bytes(b""),
    "bit-flipped": _flip_middle,
    "not-parquet": lambda p: p.write_text("setting,run\n0,1\n"),
}


@pytest.mark.parametrize("damage", sorted(DAMAGE))
def test_damaged_task_file_is_reported_then_moved_aside_and_recomputed(
    damage, tiny, clean, folder, capsys
):
    _, clean_df, clean_text = clean
    name = task_filename(0, 1, "standard")
    DAMAGE[damage](folder / TASKS_DIR / name)

    # The report neither crashes nor counts it: it names it, on stderr and in report.md.
    assert commands.run_report(report_args(folder)) == 0
    err = capsys.readouterr().err
    assert f"{TASKS_DIR}/{name}: damaged:" in err and err.count("\n") == 2
    report = (folder / "report.md").read_text()
    assert "Finished tasks: 7 of 8" in report and "1 task file(s) damaged" in report
    assert f"- `{TASKS_DIR}/{name}`: damaged:" in report
    with pytest.warns(UserWarning, match=name):
        assert len(load_results(folder)) == 7
    assert (folder / TASKS_DIR / name).exists()  # reading never moves anything

    summary = run(tiny, folder)
    assert (summary.computed, summary.skipped) == (1, 7)
    assert [(p.name, p.kind) for p in summary.moved_aside] == [(name, "damaged")]
    moved = list((folder / DAMAGED_DIR).glob(f"*_{name}"))
    assert len(moved) == 1 and moved[0].name.endswith("Z_" + name)  # UTC time, then the name
    log = [json.loads(line) for line in (folder / DAMAGED_DIR / DAMAGED_LOG).open()]
    assert [e["file"] for e in log] == [f"{TASKS_DIR}/{name}"]
    last = read_study_json(folder)["invocations"][-1]
    assert last["moved_aside"][0]["moved_to"] == f"{DAMAGED_DIR}/{moved[0].name}"
    assert last["computed"] == 1 and last["complete"] is True

    assert_same_numbers(load_results(folder), clean_df)
    assert results_text(folder) == clean_text
    assert run(tiny, folder).computed == 0


# --- misplaced: whole records in the wrong place ----------------------------------------------


def _copy_under_other_name(folder: Path, _clean: Path) -> str:
    src, dst = task_filename(0, 0, "standard"), task_filename(0, 1, "standard")
    shutil.copyfile(folder / TASKS_DIR / src, folder / TASKS_DIR / dst)
    return dst


def _other_parameter_set(folder: Path, clean: Path) -> str:
    other = clean.parent / "other-seed"
    if not other.exists():
        run(parse_study(TINY.replace("runs = 2", "runs = 1\nseed = 9")), other)
    name = task_filename(1, 0, "subsampled")
    shutil.copyfile(other / TASKS_DIR / name, folder / TASKS_DIR / name)
    return name


def _stamp_of_another_task(folder: Path, _clean: Path) -> str:
    name = task_filename(1, 1, "standard")
    path = folder / TASKS_DIR / name
    table = pq.read_table(path)
    stamp = json.loads(table.schema.metadata[IDENTITY_KEY])
    stamp["run"] = 0
    meta = {**table.schema.metadata, IDENTITY_KEY: json.dumps(stamp).encode()}
    pq.write_table(table.replace_schema_metadata(meta), path)
    return name


def _wrong_setting_label(folder: Path, _clean: Path) -> str:
    name = task_filename(1, 0, "standard")
    path = folder / TASKS_DIR / name
    frame = pd.read_parquet(path)
    frame["setting"] = "low"
    frame.to_parquet(path, index=False)  # no stamp: a legacy writer
    return name


MISPLACED = {
    "copied-under-another-name": (_copy_under_other_name, "misplaced", "holds task s0000_r00000"),
    "other-parameter-set": (_other_parameter_set, "misplaced", "another parameter set"),
    "stamp-contradicts-record": (_stamp_of_another_task, "damaged", "stamp disagrees"),
    "wrong-setting-label": (_wrong_setting_label, "misplaced", "setting label 'low'"),
}


@pytest.mark.parametrize("fault", sorted(MISPLACED))
def test_misplaced_task_file_is_detected_moved_aside_and_recomputed(
    fault, tiny, clean, folder, capsys
):
    _, clean_df, clean_text = clean
    make, kind, needle = MISPLACED[fault]
    name = make(folder, clean[0])

    assert commands.run_report(report_args(folder)) == 0
    err = capsys.readouterr().err
    assert f"{TASKS_DIR}/{name}: {kind}: " in err and needle in err
    assert "Finished tasks: 7 of 8" in (folder / "report.md").read_text()

    summary = run(tiny, folder)
    assert [(p.name, p.kind) for p in summary.moved_aside] == [(name, kind)]
    assert summary.computed == 1
    assert len(list((folder / DAMAGED_DIR).glob(f"*_{name}"))) == 1
    assert_same_numbers(load_results(folder), clean_df)
    assert results_text(folder) == clean_text


def test_legacy_task_files_load_report_and_are_still_checked(tiny, clean, folder):
    """Files without the identity stamp (older smcmc): read, verified through their columns,
    and said so; the numbers are those of stamped files."""
    _, clean_df, clean_text = clean
    for p in (folder / TASKS_DIR).glob("*.parquet"):
        pd.read_parquet(p).to_parquet(p, index=False)
        assert IDENTITY_KEY not in (pq.read_schema(p).metadata or {})
    assert_same_numbers(load_results(folder), clean_df)
    assert results_text(folder) == clean_text
    assert "8 task file(s) predate identity stamps" in (folder / "report.md").read_text()

    name = _copy_under_other_name(folder, clean[0])
    scan = scan_tasks(folder, read_study_json(folder)["parameters"], tiny.hash)
    assert [(p.name, p.kind) for p in scan.problems] == [(name, "misplaced")]
    assert scan.legacy == 7
    assert run(tiny, folder).computed == 1
    assert_same_numbers(load_results(folder), clean_df)


# --- failed: non-finite summaries --------------------------------------------------------------

FAILING = (1, 0, "subsampled")


def nan_for_one_task(task):
    record = timed_fixed(task)
    if task.key == FAILING:
        record["mean_rmse"] = float("nan")
    return record


def test_nan_summary_is_a_counted_reported_failure(tiny, clean, tmp_path, capsys):
    _, clean_df, clean_text = clean
    out = tmp_path / "out"
    name = task_filename(*FAILING)
    study_file = tmp_path / "tiny.toml"
    study_file.write_text(TINY)
    parser = argparse.ArgumentParser()
    commands.add_experiment_arguments(parser)
    with patched_run_task(nan_for_one_task):
        args = parser.parse_args([str(study_file), "--out", str(out), "--no-progress"])
        assert commands.run_experiment(args) == 0
    captured = capsys.readouterr()
    assert f"{TASKS_DIR}/{name}: failed: non-finite mean_rmse = nan" in captured.err
    assert "8 task(s) computed, 0 already done, of 8, 1 failed" in captured.out

    report = (out / "report.md").read_text()
    assert "**1 task(s) failed**" in report and f"- `{TASKS_DIR}/{name}`: failed:" in report
    assert "| high | 1 (+1 failed) |" in report  # results table: runs behind the numbers
    assert "| high | subsampled | 1 (+1 failed) |" in report  # calibration table
    df = load_results(out)
    assert len(df) == 8 and df["mean_rmse"].isna().sum() == 1
    table = summary_table(df, ["standard", "subsampled"], "standard").set_index(
        ["setting", "method"]
    )
    row = table.loc[("high", "subsampled")]
    assert (row["runs"], row["failed"]) == (1, 1)
    kept = clean_df[(clean_df["setting"] == "high") & (clean_df["method"] == "subsampled")]
    assert row["rmse"] == kept.loc[kept["run"] == 1, "mean_rmse"].item()
    # The paired comparisons leave the failed run's scenario out for both methods.
    ref = clean_df.query("setting == 'high' and method == 'standard' and run == 1")
    ref_rmse = ref["mean_rmse"].item()
    assert row["rmse_diff_pct"] == pytest.approx(100 * (row["rmse"] - ref_rmse) / ref_rmse)
    assert table.loc[("low", "standard"), "failed"] == 0

    # Not retried: the same seeds give the same record. Still counted on every later run.
    again = run(tiny, out)
    assert again.computed == 0 and [p.name for p in again.failed] == [name]
    assert read_study_json(out)["invocations"][-1]["failed"] == [name]
    # Retried on request (after a fix): moved aside, recomputed, the undamaged numbers.
    retried = run(tiny, out, retry_failed=True)
    assert retried.computed == 1 and retried.failed == ()
    assert [(p.name, p.kind) for p in retried.moved_aside] == [(name, "failed")]
    assert len(list((out / DAMAGED_DIR).glob(f"*_{name}"))) == 1
    assert_same_numbers(load_results(out), clean_df)
    assert results_text(out) == clean_text


def test_summary_table_counts_infinite_and_all_failed_cells():
    rows = [
        {"setting_index": 0, "setting": "a", "run": r, "method": m, "mean_rmse": v,
         "subsample_fraction": 1.0, "likelihood_evaluations": 10, "seconds": 1.0}
        for r, (m, v) in enumerate([("ref", 0.1), ("ref", 0.2), ("new", math.inf)])
    ]
    rows.append({**rows[0], "run": 3, "method": "new", "seconds": math.nan})
    table = summary_table(pd.DataFrame(rows), ["ref", "new"], "ref").set_index("method")
    assert (table.loc["ref", "runs"], table.loc["ref", "failed"]) == (2, 0)
    assert (table.loc["new", "runs"], table.loc["new", "failed"]) == (0, 2)
    assert math.isnan(table.loc["new", "rmse"])


# --- two runs at once --------------------------------------------------------------------------

# A serial run whose every task takes 0.3 s longer, so that others can meet it at work. Prints
# its summary as JSON: computed, skipped.
_SLOW_RUNNER = """
import json, sys, time
import smcmc.experiments.runner as runner
real = runner.run_task
def slow(task):
    record = real(task)
    time.sleep(0.3)
    return record
runner.run_task = slow
s = runner.run_study(sys.argv[1], sys.argv[2], backend="serial", progress=False,
                     command=sys.argv[3], wait=float(sys.argv[4]))
print(json.dumps({"computed": s.computed, "skipped": s.skipped}))
"""


def _start_slow(study_file: Path, out: Path, command: str, wait: float = 0.0):
    return subprocess.Popen(
        [sys.executable, "-c", _SLOW_RUNNER, str(study_file), str(out), command, str(wait)],
        stdout=subprocess.PIPE,
        text=True,
    )


def _wait_for_tasks(out: Path, n: int, proc, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.poll() is None:
        if len(list((out / TASKS_DIR).glob("s*.parquet"))) >= n:
            return
        time.sleep(0.02)
    raise AssertionError("the first run ended (or hung) before the second could meet it")


def test_second_run_is_refused_or_waits_and_no_task_is_computed_twice(tmp_path, capsys):
    study_file = tmp_path / "tiny.toml"
    study_file.write_text(TINY.replace("runs = 2", "runs = 4"))  # 16 tasks
    out = tmp_path / "out"
    first = _start_slow(study_file, out, "first")
    second = None
    try:
        _wait_for_tasks(out, 2, first)
        # Refused at once, in one line naming the holder: from the API and from the CLI.
        with pytest.raises(FolderBusyError, match=f"pid {first.pid} .*: first\\)") as exc:
            run_study(study_file, out, backend="serial", progress=False)
        assert "\n" not in str(exc.value)
        assert cli_main(["experiment", str(study_file), "--out", str(out), "--no-progress"]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("smcmc: error: ") and "in use by another smcmc run" in err
        assert "\n" not in err
        # Queued behind the first: it waits, then finds nothing left to compute.
        second = _start_slow(study_file, out, "second", wait=120.0)
        a, _ = first.communicate(timeout=120)
        b, _ = second.communicate(timeout=120)
    finally:
        for p in (first, second):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()
    assert first.returncode == 0 and second.returncode == 0
    a, b = json.loads(a), json.loads(b)
    assert (a["computed"], b["computed"], b["skipped"]) == (16, 0, 16)
    invocations = read_study_json(out)["invocations"]
    assert [i["command"] for i in invocations] == ["first", "second"]  # both records kept
    assert [i["computed"] for i in invocations] == [16, 0]
    assert all("finished" in i for i in invocations)
    assert len(list((out / TASKS_DIR).glob("*.parquet"))) == 16
    assert not [p for p in (out / TASKS_DIR).iterdir() if p.name.startswith(".")]


def test_killed_run_leaves_no_lock_behind(tmp_path):
    study_file = tmp_path / "tiny.toml"
    study_file.write_text(TINY.replace("runs = 2", "runs = 4"))
    out = tmp_path / "out"
    first = _start_slow(study_file, out, "killed")
    try:
        _wait_for_tasks(out, 2, first)
    finally:
        first.kill()
        first.wait()
    done = len(list((out / TASKS_DIR).glob("*.parquet")))
    summary = run_study(study_file, out, backend="serial", progress=False)  # no wait needed
    assert summary.computed == 16 - done
    first_record, ours = read_study_json(out)["invocations"]
    assert "finished" not in first_record and ours["complete"] is True


def test_lock_in_one_process(tmp_path):
    with lock_folder(tmp_path, command="holder"):
        with pytest.raises(FolderBusyError, match="holder"):
            with lock_folder(tmp_path):
                pass
        t0 = time.monotonic()
        with pytest.raises(FolderBusyError, match=r"waited 0\.3 s"):
            with lock_folder(tmp_path, wait=0.3):
                pass
        assert time.monotonic() - t0 >= 0.3
    with lock_folder(tmp_path):  # released on leaving
        pass
    with pytest.raises(ValueError, match="wait"):
        run_study(parse_study(TINY), tmp_path / "x", wait=-1, progress=False)


# --- orphan workers ----------------------------------------------------------------------------

# A parallel run whose workers write their pid to PIDS/<pid> and then sleep for a minute.
_PARALLEL_RUNNER = """
import os, sys, time
from pathlib import Path
import smcmc.experiments.runner as runner
real = runner.run_task
pids = Path(sys.argv[3])
def slow(task):
    record = real(task)
    (pids / str(os.getpid())).touch()
    time.sleep(60)
    return record
runner.run_task = slow
runner.run_study(sys.argv[1], sys.argv[2], backend=sys.argv[4], jobs=2, progress=False)
"""


def _descendants(root: int) -> set[int]:
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            children.setdefault(ppid, []).append(int(entry.name))
    out, todo = set(), [root]
    while todo:
        for c in children.get(todo.pop(), []):
            out.add(c)
            todo.append(c)
    return out


def _alive(pid: int) -> bool:
    """Running, not a zombie waiting for a reaper that this container may lack."""
    try:
        state = (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state != "Z"


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc (Linux)")
@pytest.mark.parametrize("backend", ["joblib", "dask-local"])
def test_workers_exit_within_seconds_of_a_killed_runner(backend, tmp_path):
    study_file = tmp_path / "tiny.toml"
    study_file.write_text(TINY)
    pids_dir = tmp_path / "pids"
    pids_dir.mkdir()
    proc = subprocess.Popen(
        [sys.executable, "-c", _PARALLEL_RUNNER, str(study_file), str(tmp_path / "out"),
         str(pids_dir), backend],
        stderr=subprocess.DEVNULL,
    )
    family: set[int] = set()
    try:
        deadline = time.monotonic() + 90.0
        while time.monotonic() < deadline and len(list(pids_dir.iterdir())) < 2:
            assert proc.poll() is None, "the runner ended before its workers were busy"
            time.sleep(0.05)
        workers = {int(p.name) for p in pids_dir.iterdir()}
        assert len(workers) == 2
        family = _descendants(proc.pid) | workers
        assert workers <= family
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and any(_alive(p) for p in family):
            time.sleep(0.1)
        left = sorted(p for p in family if _alive(p))
        assert not left, f"still running {time.monotonic() - deadline + 10:.1f} s after: {left}"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for p in family:
            if _alive(p):
                os.kill(p, signal.SIGKILL)
    # The lock died with its holder: the folder takes the next run at once.
    with lock_folder(tmp_path / "out"):
        pass
