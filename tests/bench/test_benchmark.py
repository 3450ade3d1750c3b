"""The benchmark suite's bookkeeping: paired ratios, accuracy check, slopes, resume, CLI."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from smcmc.bench import suite as b
from smcmc.cli import main


def _exit_and_stderr(argv: list[str], capsys) -> tuple[int, str]:
    """``smcmc ARGV`` in this process, as the shell would see it: exit code and stderr."""
    capsys.readouterr()
    try:
        code = main(argv)
    except SystemExit as exc:
        code = 0 if exc.code is None else int(exc.code)
    return code, capsys.readouterr().err


def _raw(rows):
    base = {"method": "m", "evaluations_per_scan": 1.0, "D": 1.0, "audit": np.nan}
    return pd.DataFrame([{**base, **r} for r in rows])


def test_summary_pairs_seeds_and_checks_accuracy():
    rows = []
    for seed, (t_std, t_fast, e_std, e_fast) in enumerate(
        [(1.0, 0.1, 0.040, 0.041), (2.0, 0.1, 0.050, 0.049), (4.0, 0.1, 0.060, 0.063)]
    ):
        for name, t, e in (("standard", t_std, e_std), ("fast", t_fast, e_fast)):
            rows.append({"config": name, "total": 100.0, "seed": seed, "seconds": t,
                         "seconds_per_scan": t / 20, "mean_rmse": e, "points_per_scan": 100.0})
    s = b.summarise(_raw(rows)).set_index("config")
    # Per-seed ratios 0.1, 0.05, 0.025: the median of the pairs, not a ratio of medians.
    assert s.loc["fast", "ratio"] == pytest.approx(0.05)
    assert s.loc["fast", "rmse_rel"] == pytest.approx((0.001 - 0.001 + 0.003) / 3 / 0.05)
    diffs = np.array([0.001, -0.001, 0.003])
    assert s.loc["fast", "rmse_rel_se"] == pytest.approx(diffs.std(ddof=1) / np.sqrt(3) / 0.05)
    assert bool(s.loc["fast", "accurate"])
    rows[-1]["mean_rmse"] = 0.075  # now 10% worse on average
    assert not bool(b.summarise(_raw(rows)).set_index("config").loc["fast", "accurate"])


def test_slopes_fit_log_log():
    summary = pd.DataFrame(
        {"config": ["a"] * 3 + ["b"] * 3, "points_per_scan": [100.0, 1e3, 1e4] * 2,
         "seconds_per_scan": [1.0, 10.0, 100.0, 1.0, np.sqrt(10), 10.0]}
    )
    s = b.slopes(summary)
    assert s["a"] == pytest.approx(1.0) and s["b"] == pytest.approx(0.5)


def test_suite_resumes_and_refuses_other_settings(tmp_path):
    configs = [c for c in b.CONFIGS if c.name in ("standard", "fast")]
    said = []
    raw = b.run_suite(tmp_path, totals=[100], n_seeds=2, configs=configs, n_steps=2,
                      audit_seeds=1, progress=said.append)
    assert len(raw) == 4 and len(said) == 4
    assert raw.loc[raw["config"] == "fast", "audit"].notna().sum() == 1
    again = []
    raw2 = b.run_suite(tmp_path, totals=[100], n_seeds=2, configs=configs, n_steps=2,
                       audit_seeds=1, progress=again.append)
    assert again == []  # nothing recomputed
    pd.testing.assert_frame_equal(raw, raw2, check_dtype=False)
    with pytest.raises(ValueError, match="n_steps"):
        b.run_suite(tmp_path, totals=[100], n_seeds=2, configs=configs, n_steps=3)
    with pytest.raises(ValueError, match="seeds"):
        b.run_suite(tmp_path, totals=[100], n_seeds=0, configs=configs, n_steps=2)


def test_same_seed_same_numbers_in_another_process(tmp_path):
    configs = [c for c in b.CONFIGS if c.name in ("standard", "fast")]
    raw = b.run_suite(tmp_path / "a", totals=[100], n_seeds=1, configs=configs, n_steps=2,
                      audit_seeds=0)
    code = (
        "import sys; from smcmc.bench import suite as b; "
        "c = [x for x in b.CONFIGS if x.name in ('standard', 'fast')]; "
        "b.run_suite(sys.argv[1], totals=[100], n_seeds=1, configs=c, n_steps=2, audit_seeds=0)"
    )
    subprocess.run([sys.executable, "-c", code, str(tmp_path / "b")], check=True, timeout=300)
    other = pd.read_csv(tmp_path / "b" / "raw.csv")
    np.testing.assert_array_equal(raw["mean_rmse"].to_numpy(), other["mean_rmse"].to_numpy())
    np.testing.assert_array_equal(raw["D"].to_numpy(), other["D"].to_numpy())


def test_bench_command_prints_table_and_writes_results(tmp_path, capsys):
    out = tmp_path / "res"
    code = main(["bench", "--quick", "--totals", "150", "--seeds", "1", "--n-steps", "2",
                 "--out", str(out), "--no-progress"])
    assert code == 0
    text = capsys.readouterr().out
    assert "machine:" in text and "log-log slope" in text and "ns per term" in text
    for name in ("standard", "paper", "delayed-exact", "fast"):
        assert f" {name} " in text
    for f in ("raw.csv", "summary.csv", "slopes.csv", "time_per_scan.png", "params.json"):
        assert (out / f).stat().st_size > 0
    assert (out / "time_per_scan.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("argv", [["--seeds", "0"], ["--totals", "-5"], ["--configs", "nope"]])
def test_bench_command_bad_input_is_one_line_and_exit_2(tmp_path, capsys, argv):
    code, err = _exit_and_stderr(["bench", "--out", str(tmp_path), "--no-progress", *argv],
                                 capsys)
    assert code == 2
    assert err.startswith("smcmc: error:") and err.count("\n") == 1


# --- a study's cells side by side (smcmc bench --suite STUDY) ---------------------------------

CELLS_STUDY = """
name = "cells"
runs = 2
methods = ["standard", { method = "subsampled", label = "fast" }, "delayed"]

[base]
n_steps = 3
n_iter = 60
n_burn = 15
lambda_target = 20.0
lambda_clutter = 80.0

[[settings]]
label = "low"

[[settings]]
label = "decoy"
cluster_rate = 20.0
"""


@pytest.fixture
def cells_study(tmp_path):
    path = tmp_path / "cells.toml"
    path.write_text(CELLS_STUDY)
    return path


def test_study_suite_runs_the_studys_own_tasks_and_resumes(tmp_path, cells_study):
    from smcmc.experiments import load_results, load_study, run_study

    study = load_study(cells_study)
    said = []
    raw = b.run_study_suite(tmp_path / "bench", study, methods=["fast"], progress=said.append)
    assert len(raw) == len(said) == 2 * 2 * 2  # cells x seeds x (standard + fast)
    assert set(raw["method"]) == {"standard", "fast"}
    assert {"nees_mean", "coverage50", "coverage90", "lost", "seconds"} <= set(raw)
    # The same numbers as the study's records: same scenarios, same sampler seeds.
    run_study(study, tmp_path / "study", backend="serial", progress=False)
    ref = load_results(tmp_path / "study").set_index(["setting", "run", "method"])
    for _, row in raw.iterrows():
        rec = ref.loc[(row["setting"], row["run"], row["method"])]
        for col in ("mean_rmse", "nees_mean", "coverage90", "likelihood_evaluations"):
            assert row[col] == rec[col], col
    again = []
    raw2 = b.run_study_suite(tmp_path / "bench", study, methods=["fast"], progress=again.append)
    assert again == []
    pd.testing.assert_frame_equal(raw, raw2, check_dtype=False)
    # More methods and cells are added to the same folder; other parameters are refused.
    more = b.run_study_suite(tmp_path / "bench", study, cells=["decoy"], progress=again.append)
    assert len(again) == 2 and set(more["method"]) == {"standard", "fast", "delayed"}
    changed = load_study(cells_study).quick_preset()
    with pytest.raises(ValueError, match="quick preset"):
        b.run_study_suite(tmp_path / "bench", changed)
    with pytest.raises(ValueError, match="cells: unknown 'nope'"):
        b.run_study_suite(tmp_path / "bench", study, cells=["nope"])
    with pytest.raises(ValueError, match="configs: unknown 'paper'"):
        b.run_study_suite(tmp_path / "bench", study, methods=["paper"])
    with pytest.raises(ValueError, match="suite 'cells'"):
        b.run_suite(tmp_path / "bench", totals=[100], n_seeds=1, configs=b.CONFIGS[:1])


def test_bench_study_suite_command_prints_the_table(tmp_path, cells_study, capsys):
    out = tmp_path / "res"
    code = main(["bench", "--suite", str(cells_study), "--seeds", "1", "--cells", "decoy",
                 "--configs", "fast", "--out", str(out), "--no-progress"])
    assert code == 0
    text = capsys.readouterr().out
    assert "machine:" in text and "ΔRMSE vs standard %" in text and "cov90" in text
    lines = [line for line in text.splitlines() if line.startswith("decoy")]
    assert [line.split()[1] for line in lines] == ["standard", "fast"]
    for f in ("raw.csv", "summary.csv", "params.json"):
        assert (out / f).stat().st_size > 0


def test_bench_regimes_suite_reads_the_built_in_study(capsys):
    from smcmc.experiments import load_study

    study = load_study("regimes")
    assert "paper" in [s.label for s in study.resolve()]
    code, err = _exit_and_stderr(["bench", "--suite", "regimes", "--cells", "nope",
                                  "--no-progress"], capsys)
    assert code == 2 and err.count("\n") == 1
    assert "cells: unknown 'nope'" in err and "target=2" in err


@pytest.mark.parametrize("argv", [["--totals", "100"], ["--n-steps", "3"],
                                  ["--audit-seeds", "1"]])
def test_main_suite_flags_are_refused_for_a_study_suite(tmp_path, cells_study, capsys, argv):
    code, err = _exit_and_stderr(["bench", "--suite", str(cells_study), "--out", str(tmp_path),
                                  "--no-progress", *argv], capsys)
    assert code == 2 and err.startswith("smcmc: error: " + argv[0])
