"""The experiment layer: study files, seeds, backends, resume, refusals, figures and report.

Every study here is tiny (2 settings x 2 runs x 2 methods, T = 3, N = 60) so that the file runs
in well under a minute on two cores; the one built-in study that runs, runs its quick preset.
No assertion is on wall time, and none is statistical: backends and resumed runs must agree
exactly, because every task's randomness comes from its own seed path.
"""

from __future__ import annotations

import argparse
import logging
import os
import re
import shutil
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from matplotlib.text import Text

from smcmc import ScenarioConfig, filters, simulate, track
from smcmc.experiments import (
    QUICK_LABEL,
    builtin_studies,
    commands,
    load_results,
    load_study,
    parse_study,
    run_study,
    write_report,
)
from smcmc.experiments.plots import study_figure
from smcmc.experiments.runner import tasks_of
from smcmc.experiments.store import TASKS_DIR, read_study_json
from smcmc.experiments.summary import summary_table, sweep_rows
from smcmc.experiments.tasks import run_task, sampler_seed, scenario_seed
from smcmc.metrics import lost_track, nees

TINY = """
name = "tiny"
description = "two settings, two runs, two methods"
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
label = "high:4"
lambda_target = 40.0
lambda_clutter = 160.0
"""

#: Everything a task computes except its wall time, which no two runs share.
NUMBERS = [
    "setting_index",
    "setting",
    "run",
    "method",
    "mean_rmse",
    "subsample_fraction",
    "likelihood_evaluations",
    "gradient_evaluations",
    "acceptance_joint",
    "acceptance_refine",
]
ARRAYS = ["est_x", "est_y", "truth_x", "truth_y", "rmse", "n_points"]


def assert_same_numbers(a: pd.DataFrame, b: pd.DataFrame) -> None:
    """Bit-for-bit equality of everything but seconds."""
    assert len(a) == len(b) > 0
    pd.testing.assert_frame_equal(
        a[NUMBERS].reset_index(drop=True), b[NUMBERS].reset_index(drop=True), check_exact=True
    )
    for col in ARRAYS:
        for x, y in zip(a[col], b[col], strict=True):
            np.testing.assert_array_equal(x, y)


def one_line_error(excinfo: pytest.ExceptionInfo) -> str:
    msg = str(excinfo.value)
    assert "\n" not in msg and msg
    return msg


def experiment_args(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="smcmc experiment")
    commands.add_experiment_arguments(parser)
    return parser.parse_args(list(argv))


@pytest.fixture(scope="module")
def tiny():
    return parse_study(TINY, source="tiny")


@pytest.fixture(scope="module")
def serial_results(tiny, tmp_path_factory):
    out = tmp_path_factory.mktemp("serial")
    summary = run_study(tiny, out, backend="serial", progress=False)
    assert (summary.total, summary.skipped, summary.computed) == (8, 0, 8)
    return load_results(out)


# --- the studies as data -------------------------------------------------------------------


def test_builtin_studies_hold_the_papers_parameters():
    assert set(builtin_studies()) >= {"measurements", "ratio", "covariance"}
    for name in ("measurements", "ratio", "covariance"):
        study = load_study(name)
        assert study.runs == 50 and study.seed == 0
        assert [m.method for m in study.methods] == ["standard", "subsampled", "subsampled"]
        assert [m.label for m in study.methods] == ["standard", "paper", "fast"]
        for s in study.resolve():
            sc = s.scenario
            assert (s.n_iter, s.n_burn) == (500, 125)
            assert (sc["n_steps"], sc["dt"], sc["sigma_x"], sc["clutter_area"]) == (
                20,
                1.0,
                0.5,
                4.0e4,
            )
            for label in ("paper", "fast"):
                sub = s.options[label]
                assert (sub["gamma"], sub["delta"], sub["p"], sub["proposal_cov"]) == (
                    1.2,
                    0.1,
                    2.0,
                    0.01,
                )
            assert s.options["paper"]["variant"] == "paper"
            assert s.options["paper"]["bound"] == "taylor"
            assert "variant" not in s.options["fast"]  # the library's default
            assert s.options["standard"] == {"proposal_cov": 0.01}
    totals = [
        s.scenario["lambda_target"] + s.scenario["lambda_clutter"]
        for s in load_study("measurements").resolve()
    ]
    assert totals == [250, 500, 1000, 2500, 5000, 10000]
    for s in load_study("measurements").resolve():
        assert s.scenario["lambda_clutter"] == pytest.approx(4 * s.scenario["lambda_target"])
    ratio = load_study("ratio").resolve()
    assert [s.label for s in ratio] == ["1:1", "2:1", "4:1", "9:1", "24:1"]
    for s, c in zip(ratio, (1, 2, 4, 9, 24), strict=True):
        lt, lc = s.scenario["lambda_target"], s.scenario["lambda_clutter"]
        assert lt + lc == pytest.approx(2500.0) and lc / lt == pytest.approx(c)
    cov = load_study("covariance").resolve()
    for s, var in zip(cov, (0.25, 0.5, 1.0, 2.0, 4.0), strict=True):
        assert s.scenario["meas_cov"] == [[var, 0.0], [0.0, var]]
        assert s.scenario["lambda_target"] == 500.0 and s.scenario["lambda_clutter"] == 2000.0


def test_quick_preset_is_a_different_parameter_set():
    study = load_study("measurements")
    quick = study.quick_preset()
    assert quick.quick and quick.runs == 3 and quick.hash != study.hash
    s = quick.resolve()[0]
    assert (s.n_iter, s.n_burn, s.scenario["n_steps"]) == (100, 25, 5)
    # runs and description are not part of a parameter set; the seed is
    assert study.replace(runs=7).hash == study.hash
    assert study.replace(seed=1).hash != study.hash


def test_user_study_file_with_method_options(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text(
        textwrap.dedent(
            """
            name = "mine"
            runs = 1
            [[methods]]
            method = "standard"
            [[methods]]
            method = "subsampled"
            label = "sub-df"
            options = { bound = "data-free" }
            [base]
            bound = "taylor"
            [[settings]]
            label = "only"
            delta = 0.2
            """
        )
    )
    study = load_study(path)
    opts = study.resolve()[0].options
    assert opts["sub-df"]["bound"] == "data-free" and opts["sub-df"]["delta"] == 0.2
    assert opts["standard"] == {}
    assert study.reference == "standard"


# --- seeds ----------------------------------------------------------------------------------


def test_methods_share_scenarios_but_not_sampler_streams(serial_results):
    df = serial_results
    for _, group in df.groupby(["setting_index", "run"]):
        assert len(group) == 2
        first, second = group.iloc[0], group.iloc[1]
        np.testing.assert_array_equal(first["truth_x"], second["truth_x"])
        np.testing.assert_array_equal(first["n_points"], second["n_points"])
    runs = df[(df["setting_index"] == 0) & (df["method"] == "standard")]
    assert not np.array_equal(runs.iloc[0]["truth_x"], runs.iloc[1]["truth_x"])
    a = sampler_seed(0, 0, 0, "standard").generate_state(2)
    b = sampler_seed(0, 0, 0, "subsampled").generate_state(2)
    c = scenario_seed(0, 0, 0).generate_state(2)
    assert not np.array_equal(a, b) and not np.array_equal(a, c)


# --- backends agree ------------------------------------------------------------------------


def test_joblib_matches_serial(tiny, serial_results, tmp_path):
    run_study(tiny, tmp_path, jobs=2, backend="joblib", progress=False)
    assert_same_numbers(load_results(tmp_path), serial_results)


def test_dask_scheduler_matches_serial(tiny, serial_results, tmp_path):
    distributed = pytest.importorskip("distributed")
    with (
        distributed.LocalCluster(
            n_workers=2,
            threads_per_worker=1,
            processes=True,
            dashboard_address=":0",
            silence_logs=logging.ERROR,
        ) as cluster,
    ):
        run_study(tiny, tmp_path, scheduler=cluster.scheduler_address, progress=False)
    assert_same_numbers(load_results(tmp_path), serial_results)


def test_dask_local_backend_matches_serial(tiny, serial_results, tmp_path):
    run_study(tiny, tmp_path, jobs=1, backend="dask-local", progress=False)
    assert_same_numbers(load_results(tmp_path), serial_results)


# --- resume ---------------------------------------------------------------------------------

# Runs the study serially with every task slowed down, so that the parent can kill it part-way.
_SLOW_RUNNER = """
import sys, time
import smcmc.experiments.runner as runner
real = runner.run_task
def slow(task):
    record = real(task)
    time.sleep(0.3)
    return record
runner.run_task = slow
runner.run_study(sys.argv[1], sys.argv[2], backend="serial", progress=False)
"""


def test_killed_run_resumes_without_recomputing(tmp_path):
    study_file = tmp_path / "tiny.toml"
    study_file.write_text(TINY.replace("runs = 2", "runs = 4"))  # 16 tasks
    out = tmp_path / "interrupted"
    tasks = out / TASKS_DIR
    proc = subprocess.Popen([sys.executable, "-c", _SLOW_RUNNER, str(study_file), str(out)])
    try:
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline and proc.poll() is None:
            if tasks.is_dir() and len(list(tasks.glob("s*.parquet"))) >= 3:
                break
            time.sleep(0.02)
        assert proc.poll() is None, "the runner ended before it could be interrupted"
    finally:
        proc.kill()
        proc.wait()
    before = {p.name: p.stat().st_mtime_ns for p in tasks.glob("s*.parquet")}
    assert 3 <= len(before) < 16

    summary = run_study(study_file, out, backend="serial", progress=False)
    assert (summary.skipped, summary.computed) == (len(before), 16 - len(before))
    after = {p.name: p.stat().st_mtime_ns for p in tasks.glob("s*.parquet")}
    assert len(after) == 16 and all(after[n] == t for n, t in before.items())
    assert not [p for p in tasks.iterdir() if p.name.startswith(".")]
    again = run_study(study_file, out, backend="serial", progress=False)
    assert again.computed == 0

    run_study(study_file, tmp_path / "straight", backend="serial", progress=False)
    assert_same_numbers(load_results(out), load_results(tmp_path / "straight"))


def test_more_runs_extend_a_folder(tiny, serial_results, tmp_path):
    first = run_study(tiny, tmp_path, runs=1, backend="serial", progress=False)
    second = run_study(tiny, tmp_path, runs=2, backend="serial", progress=False)
    assert (first.computed, second.skipped, second.computed) == (4, 4, 4)
    assert read_study_json(tmp_path)["runs"] == 2
    assert_same_numbers(load_results(tmp_path), serial_results)


# --- clear one-line errors ------------------------------------------------------------------


@pytest.mark.parametrize(
    ("edit", "needle"),
    [
        (lambda t: t.replace("runs = 2", 'runs = 2\ncolour = "red"'), "colour"),
        (lambda t: t.replace("n_iter = 60", 'n_iter = "60"'), "base.n_iter"),
        (lambda t: t.replace("n_iter = 60", "n_itre = 60"), "base.n_itre"),
        (lambda t: t.replace("delta = 0.1", "delta = 1.5"), "delta"),
        (lambda t: t.replace("n_burn = 15", "n_burn = 60"), "n_burn"),
        (lambda t: t.replace('label = "low"', 'label = "high:4"'), "duplicate"),
        (lambda t: t.replace('label = "low"', ""), "settings[0].label"),
        (lambda t: t.replace("lambda_target = 40.0", "lambda_target = -1.0"), "lambda_target"),
        (lambda t: t.replace('"subsampled"]', '"subsampled", "gibbs"]'), "methods[2].method"),
        (lambda t: t.replace("delta = 0.1", "n_particles = 10"), "n_particles"),
        (lambda t: t.split("[[settings]]")[0] + "settings = []", "settings"),
        (lambda t: t.replace("[base]", "[base"), "TOML"),
        (lambda t: t.replace("runs = 2\n", ""), "runs"),
    ],
)
def test_malformed_study_file_names_file_and_key(tmp_path, edit, needle):
    path = tmp_path / "broken.toml"
    path.write_text(edit(TINY))
    with pytest.raises(ValueError) as excinfo:
        load_study(path)
    msg = one_line_error(excinfo)
    assert str(path) in msg and needle in msg


def test_unknown_study_name():
    with pytest.raises(ValueError, match="unknown study 'nonesuch'") as excinfo:
        load_study("nonesuch")
    assert "measurements" in one_line_error(excinfo)
    with pytest.raises(ValueError, match="unknown study"):
        commands.run_experiment(experiment_args("nonesuch", "--no-progress"))
    with pytest.raises(ValueError, match="does not exist"):
        load_study("missing/study.toml")


def test_unreachable_scheduler(tiny, tmp_path):
    out = tmp_path / "never"
    with pytest.raises(ValueError, match="unreachable") as excinfo:
        run_study(tiny, out, scheduler="tcp://127.0.0.1:1", connect_timeout=1.0, progress=False)
    one_line_error(excinfo)
    args = experiment_args(
        "measurements", "--quick", "--scheduler", "tcp://127.0.0.1:1", "--out", str(out)
    )
    with pytest.raises(ValueError, match=re.escape("tcp://127.0.0.1:1")) as excinfo:
        commands.run_experiment(args)
    one_line_error(excinfo)
    assert not out.exists()


def test_folder_of_another_parameter_set_is_refused(tiny, tmp_path):
    run_study(tiny, tmp_path, runs=1, backend="serial", progress=False)
    changed = parse_study(TINY.replace("lambda_target = 40.0", "lambda_target = 41.0"))
    for other, kwargs in (
        (changed, {}),
        (tiny, {"quick": True}),
        (tiny.replace(seed=5), {}),
    ):
        with pytest.raises(ValueError, match="pick another output folder") as excinfo:
            run_study(other, tmp_path, runs=1, backend="serial", progress=False, **kwargs)
        one_line_error(excinfo)
    with pytest.raises(ValueError, match="study 'tiny'") as excinfo:
        commands.run_experiment(experiment_args("ratio", "--quick", "--out", str(tmp_path)))
    one_line_error(excinfo)
    assert len(list((tmp_path / TASKS_DIR).iterdir())) == 4  # nothing was added or removed


def test_bad_runner_arguments(tiny, tmp_path):
    for kwargs, needle in (
        ({"jobs": 0}, "jobs"),
        ({"backend": "spark"}, "backend"),
        ({"runs": 0}, "runs"),
        ({"backend": "serial", "scheduler": "tcp://127.0.0.1:1"}, "scheduler"),
    ):
        with pytest.raises(ValueError, match=needle) as excinfo:
            run_study(tiny, tmp_path / "x", progress=False, **kwargs)
        one_line_error(excinfo)
    with pytest.raises(ValueError, match="not a results folder"):
        write_report(tmp_path / "nothing-here")


# --- figures and report ---------------------------------------------------------------------


def test_quick_run_writes_labelled_figures_and_report(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert commands.run_experiment(experiment_args("measurements", "--quick", "--no-progress")) == 0
    out = tmp_path / "results" / "measurements-quick"  # stored apart from full results
    report = (out / "report.md").read_text()
    figure = out / "figures" / "measurements.png"
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "figures/measurements.png" in report
    labels = [s.label for s in load_study("measurements").settings]
    for label in labels:
        assert f"| {label} |" in report
    assert QUICK_LABEL in report
    assert "smcmc experiment measurements --jobs 1 --out results/measurements-quick" in report
    for key in ("numpy", "numba", "scipy", "python", "cpu_count"):
        assert f"| {key} |" in report

    df = load_results(out)
    assert len(df) == 6 * 3 * 3  # settings x runs x methods (standard, paper, fast)
    assert df["subsample_fraction"].between(0.0, 1.0).all()
    texts = " ".join(t.get_text() for t in study_figure(df, read_study_json(out)).findobj(Text))
    assert QUICK_LABEL in texts
    for label in labels:
        assert label in texts

    figure.unlink()
    parser = argparse.ArgumentParser()
    commands.add_report_arguments(parser)
    assert commands.run_report(parser.parse_args([str(out)])) == 0
    assert figure.is_file()
    assert os.path.getsize(out / "report.md") > 0


def test_unknown_study_prints_one_line_error_and_exits_2(capsys):
    # In this process: tests/cli/test_cli.py runs the module entry point itself.
    from smcmc.cli import main

    capsys.readouterr()
    try:
        code = main(["experiment", "nonesuch"])
    except SystemExit as exc:
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith("smcmc: error: unknown study 'nonesuch'")
    assert err.count("\n") == 1


# --- the regime sweep, restricted and optional methods, the [quick] table ---------------------

REGIMES_TOML = (
    Path(__file__).parents[2] / "src" / "smcmc" / "experiments" / "studies" / "regimes.toml"
)


def test_regimes_study_cells():
    study = load_study("regimes")
    assert study.runs >= 20 and study.reference == "standard"
    cells = {s.label: s for s in study.resolve()}
    assert len(cells) == 18
    base = cells["paper"]
    sc = base.scenario
    assert (sc["lambda_target"], sc["lambda_clutter"], sc["sigma_x"], sc["n_steps"]) == (
        500.0, 2000.0, 0.5, 20,
    )
    assert sc["meas_cov"] == [[1.0, 0.0], [0.0, 1.0]] and (base.n_iter, base.n_burn) == (500, 125)

    def changed(label):
        s = cells[label]
        diff = {k: v for k, v in s.scenario.items() if base.scenario.get(k) != v}
        if (s.n_iter, s.n_burn) != (base.n_iter, base.n_burn):
            diff.update(n_iter=s.n_iter, n_burn=s.n_burn)
        return diff

    for lam in (2, 5, 20, 100, 2000, 10000):
        assert changed(f"target={lam}") == {"lambda_target": float(lam)}
    for c in (1, 100, 400):
        d = changed(f"ratio={c}:1")
        lt = d.get("lambda_target", 500.0)
        lc = d.get("lambda_clutter", 2000.0)
        assert lt + lc == pytest.approx(2500.0) and lc / lt == pytest.approx(c)
    for var in (0.25, 4.0):
        assert changed(f"noise={var:g}") == {"meas_cov": [[var, 0.0], [0.0, var]]}
    for sx in (0.1, 1.0, 2.0):
        assert changed(f"sigma_x={sx:g}") == {"sigma_x": sx}
    assert changed("N=200") == {"n_iter": 200, "n_burn": 50}
    assert changed("N=2000") == {"n_iter": 2000, "n_burn": 500}
    cluster = changed("cluster")
    assert cluster["cluster_rate"] == 100.0 and cluster["cluster_offset"] == 3.0

    labels = [m.label for m in study.methods]
    want = ["standard", "fast", "delayed", "paper"]
    if "laplace" in filters.methods():
        want.append("laplace")
    else:
        assert study.omitted == ("laplace",)
    assert labels == [*want, "bootstrap"]
    assert cells["paper"].options["paper"]["variant"] == "paper"
    assert "variant" not in cells["paper"].options["fast"]
    # The reference posterior only where it is affordable: target rates of 20 and less.
    with_pf = [s.label for s in cells.values() if "bootstrap" in s.options]
    assert with_pf == [s for s in cells if cells[s].scenario["lambda_target"] <= 20.0]
    assert all(cells[s].options["bootstrap"] == {"n_particles": 20000} for s in with_pf)


def test_regimes_quick_preset_keeps_indices_and_seeds():
    study = load_study("regimes")
    quick = study.quick_preset()
    full = {s.label: s.index for s in study.resolve()}
    kept = quick.resolve()
    assert quick.quick and quick.runs == 2 and 0 < len(kept) < len(full)
    for s in kept:
        assert s.index == full[s.label]  # so its scenarios are the full study's
        assert (s.n_iter, s.scenario["n_steps"]) == (100, 5)
        if "bootstrap" in s.options:
            assert s.options["bootstrap"] == {"n_particles": 2000}
    grid = tasks_of(quick)
    assert len(grid) == quick.runs * sum(len(s.options) for s in kept)


def test_regimes_without_the_optional_method_loads():
    text = REGIMES_TOML.read_text()
    lines = [line for line in text.splitlines() if 'method = "laplace"' not in line]
    assert len(lines) == len(text.splitlines()) - 1
    study = parse_study("\n".join(lines), source="regimes-no-laplace")
    assert "laplace" not in [m.label for m in study.methods] and study.omitted == ()
    # An optional method this installation lacks is left out and named; a required one is an
    # error naming it.
    optional = text.replace('method = "laplace"', 'method = "nonesuch"')
    assert parse_study(optional).omitted == ("nonesuch",)
    with pytest.raises(ValueError, match=r"methods\[4\].method"):
        parse_study(optional.replace(", optional = true", ""))


RESTRICTED = TINY.replace(
    'methods = ["standard", "subsampled"]',
    'methods = ["standard", { method = "bootstrap", settings = ["low"], '
    "options = { n_particles = 200 } }]",
).replace("delta = 0.1\n", "")


@pytest.mark.parametrize(
    ("edit", "needle"),
    [
        (lambda t: t.replace('settings = ["low"]', 'settings = ["nope"]'), "methods[1].settings"),
        (lambda t: t.replace('settings = ["low"]', "settings = []"), "methods[1].settings"),
        (lambda t: t.replace('"standard", {', '{ method = "standard", settings = ["low"] }, {'),
         "methods[0].settings"),
        (lambda t: t.replace("settings = [", "optional = 1, settings = ["), "methods[1].optional"),
        (lambda t: t + '\n[quick]\nsettings = ["nope"]\n', "quick.settings"),
        (lambda t: t + "\n[quick]\nruns = 0\n", "quick.runs"),
        (lambda t: t + "\n[quick]\nn_particles = 10\n", "quick.n_particles"),
        (lambda t: t + "\n[quick]\nbogus = 1\n", "quick.bogus"),
        (lambda t: t.replace("n_burn = 15", "n_burn = 15\ncluster_rate = -1.0"),
         "cluster_rate"),
        (lambda t: t.replace("n_burn = 15", 'n_burn = 15\ncluster_angle = "north"'),
         "base.cluster_angle"),
    ],
)
def test_restricted_and_quick_schema_errors(tmp_path, edit, needle):
    path = tmp_path / "broken.toml"
    path.write_text(edit(RESTRICTED))
    with pytest.raises(ValueError) as excinfo:
        load_study(path)
    msg = one_line_error(excinfo)
    assert str(path) in msg and needle in msg


@pytest.fixture(scope="module")
def restricted_results(tmp_path_factory):
    study = parse_study(RESTRICTED, source="restricted")
    out = tmp_path_factory.mktemp("restricted")
    summary = run_study(study, out, backend="serial", progress=False)
    assert summary.total == 2 * (2 + 1)  # standard on both settings, bootstrap on "low"
    return study, out


def test_task_record_carries_the_calibration_metrics(restricted_results):
    study, out = restricted_results
    df = load_results(out)
    assert set(df.loc[df["setting"] == "high:4", "method"]) == {"standard"}
    for col in ("nees_mean", "coverage50", "coverage90"):
        assert df[col].notna().all()
    assert df["lost"].dtype == bool
    assert df["coverage50"].between(0, 1).all() and df["coverage90"].between(0, 1).all()
    # The record's numbers are those of the metric functions on the same run.
    task = next(t for t in tasks_of(study) if t.method_label == "standard")
    record = run_task(task)
    scenario = simulate(ScenarioConfig.from_dict(task.scenario), seed=scenario_seed(0, 0, 0))
    res = track(scenario, method="standard", seed=sampler_seed(0, 0, 0, "standard"),
                n_iter=task.n_iter, n_burn=task.n_burn, **task.options)
    np.testing.assert_array_equal(record["nees"], nees(res.estimates, res.covariances,
                                                       scenario.truth))
    assert record["nees_mean"] == pytest.approx(np.mean(record["nees"]))
    assert record["lost"] == lost_track(res.estimates, scenario.truth, scenario.model.measurement
                                        .meas_cov)
    row = df[(df["setting_index"] == 0) & (df["run"] == 0) & (df["method"] == "standard")]
    assert row["nees_mean"].iloc[0] == record["nees_mean"]


def test_report_has_the_calibration_table(restricted_results):
    _, out = restricted_results
    text = write_report(out).read_text()
    assert "Finished tasks: 6 of 6" in text and "## Calibration and robustness" in text
    assert "| ΔRMSE vs standard % |" in text.replace("| setting | method | runs | RMSE ", "| ")
    assert "| low | bootstrap | 2 |" in text and "| high:4 | bootstrap" not in text
    assert "settings low only" in text


def test_old_task_records_without_calibration_still_load_and_report(restricted_results, tmp_path):
    """Result folders written before the calibration metrics: their columns show as missing."""
    _, src = restricted_results
    out = tmp_path / "old"
    shutil.copytree(src, out)
    for p in (out / TASKS_DIR).glob("*.parquet"):
        frame = pd.read_parquet(p)
        frame.drop(columns=["nees", "nees_mean", "coverage50", "coverage90", "lost"]).to_parquet(p)
    df = load_results(out)
    assert "nees_mean" not in df
    table = summary_table(df, ["standard", "bootstrap"], "standard")
    assert table["rmse"].notna().all()
    for col in ("nees", "coverage50", "coverage90", "lost_rate"):
        assert table[col].isna().all()
    assert table.loc[table["method"] == "bootstrap", "rmse_diff_pct"].notna().all()
    _, rows = sweep_rows(table, "standard")
    assert all(r[5:9] == ["—"] * 4 for r in rows)
    assert "| low | standard | 2 |" in write_report(out).read_text()


def test_summary_paired_and_calibration_columns():
    rows = []
    for run, (r_std, r_new, lost, e) in enumerate(
        [(0.10, 0.11, False, 4.0), (0.20, 0.19, False, 5.0), (0.30, 0.36, True, 9.0)]
    ):
        for m, rmse, t in (("standard", r_std, 1.0), ("new", r_new, 0.1 * (run + 1))):
            rows.append({
                "setting_index": 0, "setting": "a", "run": run, "method": m,
                "mean_rmse": rmse, "subsample_fraction": 1.0, "likelihood_evaluations": 10,
                "seconds": t, "nees_mean": e if m == "new" else 4.0,
                "coverage50": 0.5, "coverage90": 0.9, "lost": lost and m == "new",
            })
    table = summary_table(pd.DataFrame(rows), ["standard", "new"], "standard")
    new = table.set_index("method").loc["new"]
    d = np.array([0.01, -0.01, 0.06])
    assert new["rmse_diff_pct"] == pytest.approx(100 * d.mean() / 0.2)
    assert new["rmse_diff_pct_se"] == pytest.approx(100 * d.std(ddof=1) / np.sqrt(3) / 0.2)
    assert new["lost_rate"] == pytest.approx(1 / 3)
    assert new["lost_rate_se"] == pytest.approx(np.sqrt(1 / 3 * 2 / 3 / 3))
    assert new["nees"] == pytest.approx(6.0) and new["time_ratio_median"] == pytest.approx(0.2)
    ref = table.set_index("method").loc["standard"]
    assert np.isnan(ref["rmse_diff_pct"]) and ref["lost_rate"] == 0.0
    head, cells = sweep_rows(table, "standard")
    assert head[4] == "ΔRMSE vs standard %" and cells[1][5] == "1/3"
    assert cells[0][4] == "(reference)" and cells[1][4].startswith("+10.0 ±")


@pytest.mark.parametrize(
    ("extra", "where"),
    [
        ('\n[[settings]]\nlabel = "b"\ndelta = 0.2\n', "settings[2].delta"),
        ('\n[quick]\ndelta = 0.2\n', "quick.delta"),
    ],
)
def test_a_parameter_set_in_two_places_is_refused(tmp_path, extra, where):
    text = TINY.replace(
        'methods = ["standard", "subsampled"]',
        'methods = ["standard", { method = "subsampled", options = { delta = 0.3 } }]',
    ).replace("delta = 0.1\n", "")
    path = tmp_path / "two.toml"
    path.write_text(text + extra)
    with pytest.raises(ValueError, match=re.escape(where) + ".*one place"):
        load_study(path)
