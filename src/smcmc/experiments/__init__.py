"""The paper's studies as data, a parallel resumable runner, figures and a report.

Typical use::

    from smcmc.experiments import load_study, run_study, write_report
    run_study(load_study("measurements"), "results/measurements-quick", quick=True, jobs=2)
    write_report("results/measurements-quick")

Modules: :mod:`~smcmc.experiments.study` (schema and validation), :mod:`.tasks` (one task and
its seeds), :mod:`.runner` (backends, resume), :mod:`.store` (results folder),
:mod:`.summary` (tables), :mod:`.plots`, :mod:`.report`, :mod:`.commands` (CLI glue),
:mod:`.baselines` (study methods outside :func:`smcmc.track`: ``cluster-track``).
"""

from smcmc.experiments.report import write_report
from smcmc.experiments.runner import RunSummary, run_study
from smcmc.experiments.store import load_results
from smcmc.experiments.study import (
    QUICK_LABEL,
    MethodSpec,
    Setting,
    Study,
    builtin_studies,
    load_study,
    parse_study,
    study_from_dict,
)

__all__ = [
    "QUICK_LABEL",
    "MethodSpec",
    "RunSummary",
    "Setting",
    "Study",
    "builtin_studies",
    "load_results",
    "load_study",
    "parse_study",
    "run_study",
    "study_from_dict",
    "write_report",
]
