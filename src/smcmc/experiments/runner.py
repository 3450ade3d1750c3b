"""Run a study's grid of (setting, run, method) tasks, resumably, serially or in parallel.

Workers only compute (:func:`~smcmc.experiments.tasks.run_task`); this process writes each
record the moment it arrives, so a Dask cluster's workers need no access to ``out_dir``, and
killing the runner loses only the tasks in flight. Running the same call again computes only
the tasks that have no verified file.

A run holds the folder's lock (:func:`~smcmc.experiments.store.lock_folder`) from before it
reads the folder until its last record is written: a second run into the same folder is
refused at once, or with ``wait`` queues behind the first and then computes only what is still
missing, so no task is computed twice and every invocation record is kept. Under the lock, the
run first moves damaged and misplaced task files aside (``damaged/``) and then recomputes them.

Failed tasks (a record with a non-finite summary) are kept and not retried by default: a
task's numbers depend only on its seeds, so a rerun reproduces the same record bit for bit.
``retry_failed=True`` moves them aside and computes them again (after a change of the code).

joblib workers watch their parent: when the runner dies, however it dies, they exit within a
second (loky's own workers would idle on for its five-minute timeout, finishing their task
first). Dask ``LocalCluster`` workers already exit with the process that started them.
"""

from __future__ import annotations

import contextlib
import logging
import os
import shlex
import sys
import threading
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from smcmc import limits
from smcmc.experiments import store
from smcmc.experiments.study import Study, load_study
from smcmc.experiments.tasks import Task, run_task

BACKENDS = ("joblib", "dask-local", "serial")
#: Seconds to wait for an existing Dask scheduler before calling it unreachable.
CONNECT_TIMEOUT = 5.0


@dataclass(frozen=True)
class RunSummary:
    """What :func:`run_study` did.

    Attributes
    ----------
    out_dir : Path
    study : Study
        The study as run (quick preset and run count applied).
    total : int
        Tasks in the grid.
    skipped : int
        Tasks already finished in ``out_dir`` before this call.
    computed : int
        Tasks computed and written by this call.
    seconds : float
    moved_aside : tuple of TaskProblem
        Damaged and misplaced task files this call moved into ``damaged/`` (and recomputed),
        and with ``retry_failed`` the failed ones.
    failed : tuple of TaskProblem
        Tasks of the folder whose records have non-finite summaries after this call (found
        there or computed now).
    """

    out_dir: Path
    study: Study
    total: int
    skipped: int
    computed: int
    seconds: float
    moved_aside: tuple[store.TaskProblem, ...] = ()
    failed: tuple[store.TaskProblem, ...] = ()


def tasks_of(study: Study) -> list[Task]:
    """Every task of the study's grid, in (setting, run, method) order; a method restricted
    to some settings (``MethodSpec.settings``) has tasks on those only."""
    resolved = study.resolve()
    per_run = sum(1 for s in resolved for m in study.methods if m.label in s.options)
    # The grid is built whole before anything runs: a mistyped --runs must fail here, by name.
    limits.check_memory("planning the study", [limits.Need(
        "runs", f"{study.runs:,} runs x {per_run} tasks a run", study.runs * per_run
        * limits.TASK_BYTES,
    )])
    several = study.several_targets
    out = []
    for s in resolved:
        for r in range(study.runs):
            for m in study.methods:
                if m.label not in s.options:
                    continue
                out.append(
                    Task(
                        study_hash=study.hash,
                        seed=study.seed,
                        setting_index=s.index,
                        setting_label=s.label,
                        run=r,
                        method_label=m.label,
                        method=m.method,
                        scenario=s.scenario,
                        n_iter=s.n_iter,
                        n_burn=s.n_burn,
                        options=s.options[m.label],
                        several_targets=several,
                    )
                )
    return out


def run_study(
    study: Study | str | Path,
    out_dir: str | Path,
    runs: int | None = None,
    jobs: int = 1,
    backend: str = "joblib",
    scheduler: str | None = None,
    quick: bool = False,
    progress: bool = True,
    *,
    command: str | None = None,
    connect_timeout: float = CONNECT_TIMEOUT,
    wait: float = 0.0,
    retry_failed: bool = False,
) -> RunSummary:
    """Run (or resume) a study, writing one Parquet file per finished task under ``out_dir``.

    Parameters
    ----------
    study : Study, str or Path
        A study, or a built-in study name / study file for :func:`load_study`.
    out_dir : str or Path
        Results folder; created if missing. A folder holding results of another study or
        parameter set is refused.
    runs : int, optional
        Runs per setting (default: the study's, or the quick preset's: 3 unless the study's
        ``[quick]`` table says otherwise). More runs can be added to an existing folder
        later: run ``r``'s numbers do not depend on this.
    jobs : int
        Worker processes for ``"joblib"`` and ``"dask-local"``.
    backend : {"joblib", "dask-local", "serial"}
        joblib (loky) processes, a ``distributed.LocalCluster`` of ``jobs`` single-threaded
        worker processes, or this process.
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://host:8786``) to use instead of
        ``backend``; its workers must have this version of smcmc installed.
    quick : bool
        Use :meth:`Study.quick_preset`: a smoke test, not the paper's parameters.
    progress : bool
        Show a progress bar (tasks done, rate, time left) on stderr.
    command : str, optional
        The command line to record in ``study.json`` (default: this process's ``sys.argv``).
    connect_timeout : float
        Seconds to wait for ``scheduler``.
    wait : float
        Seconds to wait for another run that holds the folder (``math.inf``: until it ends);
        0 (the default) refuses at once.
    retry_failed : bool
        Move the failed tasks' files aside and compute them again (by default they are kept:
        rerunning reproduces them exactly).

    Returns
    -------
    RunSummary

    Raises
    ------
    ValueError
        Bad arguments, a folder of another study, or an unreachable scheduler (one line);
        :class:`~smcmc.experiments.store.FolderBusyError` if another run holds the folder.
    """
    start = time.perf_counter()
    if not isinstance(study, Study):
        study = load_study(study)
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ValueError(f"jobs must be a positive integer, got {jobs!r}")
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {', '.join(BACKENDS)}; got {backend!r}")
    if scheduler is not None:
        if not isinstance(scheduler, str) or not scheduler.strip():
            raise ValueError(
                f"scheduler must be an address like tcp://host:8786, got {scheduler!r}"
            )
        if backend != "joblib":
            raise ValueError(f"scheduler: give either a scheduler address or backend={backend!r}")
    if isinstance(wait, bool) or not isinstance(wait, int | float) or not wait >= 0:
        raise ValueError(f"wait must be a number of seconds >= 0, got {wait!r}")
    if quick:
        study = study.quick_preset()
    if runs is not None:
        study = study.replace(runs=runs)
    out = Path(out_dir)
    store.check_folder(out, study)  # refuse before connecting to anything or writing
    cmd = command if command is not None else shlex.join([Path(sys.argv[0]).name, *sys.argv[1:]])
    where = f"scheduler {scheduler}" if scheduler else backend
    client = _connect(scheduler, connect_timeout) if scheduler is not None else None
    try:
        with store.lock_folder(out, wait=wait, command=cmd):
            return _run_locked(
                study, out, backend, jobs, client, where, cmd, progress, retry_failed, start
            )
    finally:
        if client is not None:
            client.close()


def _run_locked(
    study: Study,
    out: Path,
    backend: str,
    jobs: int,
    client,
    where: str,
    cmd: str,
    progress: bool,
    retry_failed: bool,
    start: float,
) -> RunSummary:
    """The part of :func:`run_study` that reads and writes the folder, under its lock."""
    store.check_folder(out, study)  # again: another run may have made it while we waited
    store.remove_temporaries(out)
    scan = store.scan_tasks(out, study.parameters(), study.hash, records=False)
    retried = scan.failed if retry_failed else ()
    moves = store.quarantine(out, [*scan.problems, *retried])
    moved = {m["file"] for m in moves}
    moved_aside = tuple(
        p for p in (*scan.problems, *retried) if f"{store.TASKS_DIR}/{p.name}" in moved
    )
    done = scan.keys - {p.key for p in moved_aside}
    kept_failed = [p for p in scan.failed if p not in moved_aside]
    grid = tasks_of(study)
    todo = [t for t in grid if t.key not in done]
    # Big tasks first: the pool's last minutes are then spent on small ones, not one straggler.
    todo.sort(key=lambda t: (-t.cost, t.key))
    invocation = {
        "backend": where,
        "jobs": jobs,
        "argv": list(sys.argv),
        "versions": store.versions(),
    }
    if moves:
        invocation["moved_aside"] = moves
    meta = store.write_study_json(out, study, cmd, invocation)
    invocation_id = meta["invocations"][-1]["id"]
    computed = 0
    new_failed: list[store.TaskProblem] = []
    try:
        with _executor(backend, jobs, client, bool(todo)) as execute:
            with _progress(len(grid), len(grid) - len(todo), study.name, progress) as bar:
                for record in execute(todo):
                    path = store.write_task(out, record)
                    computed += 1
                    bad = store.non_finite(record)
                    if bad:
                        key = (record["setting_index"], record["run"], record["method"])
                        new_failed.append(store.TaskProblem(
                            path.name, "failed", "non-finite " + ", ".join(bad), key
                        ))
                    bar.update(1)
    finally:
        failed = sorted([*kept_failed, *new_failed], key=lambda p: p.name)
        store.finish_invocation(
            out,
            invocation_id,
            computed=computed,
            complete=computed == len(todo),
            failed=[p.name for p in failed],
        )
    return RunSummary(
        out,
        study,
        len(grid),
        len(grid) - len(todo),
        computed,
        time.perf_counter() - start,
        moved_aside=moved_aside,
        failed=tuple(failed),
    )


@contextlib.contextmanager
def _progress(total: int, initial: int, name: str, enabled: bool):
    from tqdm.auto import tqdm

    bar = tqdm(
        total=total,
        initial=initial,
        desc=name,
        unit="task",
        disable=not enabled,
        dynamic_ncols=True,
        file=sys.stderr,
    )
    try:
        yield bar
    finally:
        bar.close()


@contextlib.contextmanager
def _executor(backend: str, jobs: int, client, needed: bool):
    """Yield a function mapping tasks to an iterator of records in completion order."""
    if client is not None:
        yield lambda tasks: _dask_map(client, tasks)
    elif backend == "dask-local" and needed:
        from distributed import Client, LocalCluster

        cluster = LocalCluster(
            n_workers=jobs,
            threads_per_worker=1,
            processes=True,
            dashboard_address=":0",
            silence_logs=logging.ERROR,
        )
        local = Client(cluster)
        try:
            yield lambda tasks: _dask_map(local, tasks)
        finally:
            local.close()
            cluster.close()
    elif backend == "joblib" and jobs > 1 and needed:
        yield lambda tasks: _joblib_map(tasks, jobs)
    else:
        yield _serial_map


def _serial_map(tasks: Iterable[Task]) -> Iterator[dict[str, Any]]:
    for t in tasks:
        yield run_task(t)


def _joblib_map(tasks: list[Task], jobs: int) -> Iterator[dict[str, Any]]:
    from joblib import Parallel, delayed

    parallel = Parallel(
        n_jobs=jobs,
        backend="loky",
        return_as="generator_unordered",
        initializer=exit_with_parent,
        initargs=(os.getpid(),),
    )
    yield from parallel(delayed(run_task)(t) for t in tasks)


#: Seconds between two looks of a worker at its parent (see :func:`exit_with_parent`).
PARENT_POLL = 0.25


def exit_with_parent(parent_pid: int, interval: float = PARENT_POLL) -> None:
    """Worker initializer: a daemon thread ends this process (``os._exit``) as soon as the
    process ``parent_pid`` that started it is gone.

    A loky worker otherwise outlives a killed parent: it finishes its task, then idles until
    loky's timeout (300 s). Here it exits within ``interval`` plus the longest stretch of
    compiled code that holds the GIL (one scan of one task). The test is ``os.getppid()``
    changing (the orphan is re-parented), which no reuse of the parent's pid can fool; if the
    worker's parent is not ``parent_pid`` to begin with, ``parent_pid``'s liveness is polled
    instead.
    """
    direct = os.getppid() == parent_pid

    def gone() -> bool:
        if direct:
            return os.getppid() != parent_pid
        try:
            os.kill(parent_pid, 0)
        except ProcessLookupError:
            return True
        except PermissionError:
            return False
        return False

    def watch() -> None:
        while not gone():
            time.sleep(interval)
        os._exit(1)

    threading.Thread(target=watch, name="smcmc-exit-with-parent", daemon=True).start()


def _dask_map(client, tasks: list[Task]) -> Iterator[dict[str, Any]]:
    from distributed import as_completed

    if not tasks:
        return
    futures = client.map(run_task, tasks, pure=False)
    try:
        for fut in as_completed(futures):
            yield fut.result()
    finally:
        client.cancel(futures)


def _connect(address: str, timeout: float):
    from distributed import Client

    try:
        return Client(address, timeout=timeout)
    except (OSError, TimeoutError):
        raise ValueError(
            f"scheduler {address!r} is unreachable (no answer within {timeout:g} s); "
            "check the address, or use --dask-local for a cluster on this machine"
        ) from None
    except ValueError as exc:
        raise ValueError(f"scheduler {address!r}: {' '.join(str(exc).split())}") from None
