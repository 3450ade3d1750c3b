"""Run a study's grid of (setting, run, method) tasks, resumably, serially or in parallel.

Workers only compute (:func:`~smcmc.experiments.tasks.run_task`); this process writes each
record the moment it arrives, so a Dask cluster's workers need no access to ``out_dir``, and
killing the runner loses only the tasks in flight. Running the same call again computes only
the tasks whose files are missing.
"""

from __future__ import annotations

import contextlib
import logging
import shlex
import sys
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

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
    """

    out_dir: Path
    study: Study
    total: int
    skipped: int
    computed: int
    seconds: float


def tasks_of(study: Study) -> list[Task]:
    """Every task of the study's grid, in (setting, run, method) order; a method restricted
    to some settings (``MethodSpec.settings``) has tasks on those only."""
    out = []
    for s in study.resolve():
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

    Returns
    -------
    RunSummary

    Raises
    ------
    ValueError
        Bad arguments, a folder of another study, or an unreachable scheduler (one line).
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
    if quick:
        study = study.quick_preset()
    if runs is not None:
        study = study.replace(runs=runs)
    out = Path(out_dir)
    store.check_folder(out, study)  # refuse before connecting to anything or writing
    grid = tasks_of(study)
    done = store.completed(out)
    todo = [t for t in grid if t.key not in done]
    # Big tasks first: the pool's last minutes are then spent on small ones, not one straggler.
    todo.sort(key=lambda t: (-t.cost, t.key))
    where = f"scheduler {scheduler}" if scheduler else backend
    with _executor(backend, jobs, scheduler, connect_timeout, bool(todo)) as execute:
        invocation = {
            "backend": where,
            "jobs": jobs,
            "argv": list(sys.argv),
            "versions": store.versions(),
        }
        cmd = (
            command if command is not None else shlex.join([Path(sys.argv[0]).name, *sys.argv[1:]])
        )
        store.write_study_json(out, study, cmd, invocation)
        store.remove_temporaries(out)
        computed = 0
        with _progress(len(grid), len(grid) - len(todo), study.name, progress) as bar:
            for record in execute(todo):
                store.write_task(out, record)
                computed += 1
                bar.update(1)
    return RunSummary(
        out, study, len(grid), len(grid) - len(todo), computed, time.perf_counter() - start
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
def _executor(backend: str, jobs: int, scheduler: str | None, timeout: float, needed: bool):
    """Yield a function mapping tasks to an iterator of records in completion order."""
    if scheduler is not None:
        client = _connect(scheduler, timeout)
        try:
            yield lambda tasks: _dask_map(client, tasks)
        finally:
            client.close()
    elif backend == "dask-local" and needed:
        from distributed import Client, LocalCluster

        cluster = LocalCluster(
            n_workers=jobs,
            threads_per_worker=1,
            processes=True,
            dashboard_address=":0",
            silence_logs=logging.ERROR,
        )
        client = Client(cluster)
        try:
            yield lambda tasks: _dask_map(client, tasks)
        finally:
            client.close()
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

    parallel = Parallel(n_jobs=jobs, backend="loky", return_as="generator_unordered")
    yield from parallel(delayed(run_task)(t) for t in tasks)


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
