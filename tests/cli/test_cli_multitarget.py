"""``smcmc track`` on several targets: scenario archives of ``K`` targets, scans tables with a
``--prior`` table (one row per target), per-target model flags, truth tables of ``K`` targets,
and the one-line errors of every disagreement about ``K``.

Problems are tiny (3 scans of about 45 points, 50 MH iterations) so that the file stays fast;
the multi-target samplers' statistical quality is tested in ``test_multitarget_samplers.py``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from test_cli import assert_one_line_error, run, run_json

import smcmc
from smcmc.data.io import read_truth, write_truth

K = 2
RATES = ["--lambda-target", "10", "--lambda-clutter", "30"]
ITERS = ["--n-iter", "50", "--n-burn", "10"]
GOSPA_KEYS = {"distance", "localisation", "missed", "false", "c"}
PRIOR_HEAD = "x,y,vx,vy,var_x,var_y,var_vx,var_vy"


def _prior_rows(scenario: smcmc.Scenario) -> list[str]:
    return [
        ",".join(f"{x:.17g}" for x in [*m, *np.diag(c)])
        for m, c in zip(scenario.prior_mean, scenario.prior_cov, strict=True)
    ]


def _write(path: Path, lines: list[str]) -> str:
    path.write_text("\n".join(lines) + "\n")
    return str(path)


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, str]:
    """A two-target ``parallel`` scenario as an archive, and as scans + truth + prior tables
    (the archive's own prior), plus a three-row prior and one with a bad covariance."""
    d = tmp_path_factory.mktemp("cli_mt")
    base = ["simulate", "--preset", "parallel", "--targets", str(K), "--n-steps", "3", *RATES]
    out = {"npz": d / "par.npz", "csv": d / "par.csv", "truth": d / "truth.csv"}
    assert run([*base, "--out", str(out["npz"])]) == 0
    assert run([*base, "--out", str(out["csv"]), "--truth-out", str(out["truth"])]) == 0
    rows = _prior_rows(smcmc.load_scenario(out["npz"]))
    paths = {name: str(p) for name, p in out.items()}
    paths["prior"] = _write(d / "prior.csv", [PRIOR_HEAD, *rows])
    paths["prior3"] = _write(d / "prior3.csv", [PRIOR_HEAD, *rows, rows[0]])
    paths["prior1"] = _write(d / "prior1.csv", [PRIOR_HEAD, rows[0]])
    paths["prior_bad"] = _write(
        d / "prior_bad.csv", [PRIOR_HEAD, rows[0], "0,0,1,1,1,-1,0.1,0.1"]
    )
    return paths


def _check_multi(summary: dict) -> None:
    """The multi-target keys of a summary with truth."""
    assert summary["n_targets"] == K
    assert len(summary["assigned_rmse"]) == K
    assert set(summary["gospa"]) == GOSPA_KEYS
    assert np.isfinite(summary["gospa"]["distance"]) and summary["gospa"]["distance"] >= 0
    assert summary["label_swaps"] >= 0


# ----------------------------------------------------------------------------------------------
# Scenario archives of K targets


@pytest.mark.parametrize("method", ["standard", "delayed"])
def test_archive_json_has_gospa_and_k(files, capsys, method):
    summary = run_json(["track", "--scans", files["npz"], "--method", method, *ITERS], capsys)
    assert summary["method"] == method
    _check_multi(summary)


def test_archive_compare_without_index(files, capsys):
    argv = ["track", "--scans", files["npz"], "--compare", "delayed", "--no-index", *ITERS]
    summary = run_json(argv, capsys)
    _check_multi(summary)
    assert summary["options"]["index"] is False
    (other,) = summary["compare"]
    assert other["method"] == "delayed"
    _check_multi(other)


def test_archive_text_names_the_targets(files, capsys):
    assert run(["track", "--scans", files["npz"], *ITERS]) == 0
    out = capsys.readouterr().out
    assert f"{K} targets" in out.splitlines()[0]
    assert f"K = {K}, mean GOSPA" in out


def test_archive_plot_writes_a_png(files, tmp_path, capsys):
    fig = tmp_path / "fig.png"
    assert run(["track", "--scans", files["npz"], "--plot", str(fig), *ITERS]) == 0
    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "figure written" in capsys.readouterr().out


def test_archive_prior_table_replaces_its_prior(files, capsys):
    # The table holds the archive's own prior, so the run is the same.
    plain = run_json(["track", "--scans", files["npz"], *ITERS], capsys)
    with_prior = run_json(["track", "--scans", files["npz"], "--prior", files["prior"], *ITERS],
                          capsys)
    assert with_prior["gospa"] == plain["gospa"]


# ----------------------------------------------------------------------------------------------
# Scans table + prior table


def test_scans_and_prior_table_match_the_archive(files, capsys):
    from_archive = run_json(["track", "--scans", files["npz"], *ITERS], capsys)
    argv = ["track", "--scans", files["csv"], "--prior", files["prior"], "--truth", files["truth"]]
    summary = run_json([*argv, *RATES, *ITERS], capsys)
    _check_multi(summary)
    # Same scans, model, prior and truth: the same numbers.
    assert summary["gospa"] == from_archive["gospa"]
    assert summary["assigned_rmse"] == from_archive["assigned_rmse"]


def test_per_target_flags_take_k_values(files, capsys):
    base = ["track", "--scans", files["csv"], "--prior", files["prior"], "--truth", files["truth"],
            *ITERS]
    one = run_json([*base, *RATES, "--meas-cov", "1"], capsys)
    per = run_json(
        [*base, "--lambda-target", "10", "10", "--lambda-clutter", "30",
         "--meas-cov", "1", "1,0,1"],
        capsys,
    )
    _check_multi(per)
    # One value for every target, or the same value K times: the same model.
    assert per["gospa"] == one["gospa"] and per["assigned_rmse"] == one["assigned_rmse"]


def test_scans_and_prior_without_truth(files, capsys):
    argv = ["track", "--scans", files["csv"], "--prior", files["prior"], *RATES, *ITERS]
    assert run(argv) == 0
    out = capsys.readouterr().out
    assert f"K = {K}; no truth" in out


def test_one_row_prior_tracks_one_target(files, capsys):
    argv = ["track", "--scans", files["csv"], "--prior", files["prior1"], *RATES, *ITERS]
    summary = run_json([*argv, "--method", "subsampled"], capsys)
    assert summary.get("n_targets", 1) == 1


def test_truth_table_of_k_targets_round_trips(files, tmp_path):
    truth = read_truth(files["truth"])
    assert truth.shape == (3, K, 4)
    np.testing.assert_array_equal(truth, smcmc.load_scenario(files["npz"]).truth)
    # Rows in any order.
    shuffled = tmp_path / "shuffled.csv"
    pd.read_csv(files["truth"]).iloc[::-1].to_csv(shuffled, index=False)
    np.testing.assert_array_equal(read_truth(shuffled), truth)
    path = tmp_path / "t.parquet"
    write_truth(path, truth)
    np.testing.assert_array_equal(read_truth(path), truth)


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (lambda f: f.drop(columns="scan"), "no 'scan' column"),
        (lambda f: f.iloc[1:], "exactly once"),
        (lambda f: pd.concat([f.iloc[:1], f.iloc[:-1]]), "repeated pairs"),
        (lambda f: f.assign(target=f["target"] - 1), "non-negative integers"),
    ],
)
def test_bad_truth_table_of_k_targets(files, tmp_path, edit, match):
    path = tmp_path / "bad.csv"
    edit(pd.read_csv(files["truth"])).to_csv(path, index=False)
    with pytest.raises(ValueError, match=match) as info:
        read_truth(path, "--truth")
    assert str(info.value).startswith("--truth ")


# ----------------------------------------------------------------------------------------------
# Errors: one line, exit code 2, the flag named


@pytest.mark.parametrize(
    ("extra", "fragments"),
    [
        (["--method", "bootstrap"],
         ["--method bootstrap", "K = 2", "delayed, standard, subsampled"]),
        (["--method", "kalman"], ["--method kalman", "K = 2"]),
        (["--compare", "bootstrap"], ["--compare bootstrap", "K = 2"]),
    ],
)
def test_one_target_methods_are_refused(files, capsys, extra, fragments):
    for scans in (["--scans", files["npz"]],
                  ["--scans", files["csv"], "--prior", files["prior"], *RATES]):
        code = run(["track", *scans, *extra, *ITERS])
        assert_one_line_error(capsys, code, *fragments)


def test_prior_rows_disagree_with_the_archive(files, capsys):
    code = run(["track", "--scans", files["npz"], "--prior", files["prior3"], *ITERS])
    assert_one_line_error(capsys, code, "--prior", "3 row(s)", "K = 2")


def test_prior_rows_disagree_with_the_truth(files, capsys):
    argv = ["track", "--scans", files["csv"], "--prior", files["prior3"], "--truth", files["truth"]]
    assert_one_line_error(capsys, run([*argv, *RATES, *ITERS]), "--truth", "2 target(s)", "K = 3")


def test_truth_of_k_targets_disagrees_with_the_archive(files, tmp_path, capsys):
    one = tmp_path / "one.csv"
    write_truth(one, read_truth(files["truth"])[:, 0])
    code = run(["track", "--scans", files["npz"], "--truth", str(one), *ITERS])
    assert_one_line_error(capsys, code, "--truth", "1 target(s)", "K = 2")


def test_truth_of_k_targets_without_prior(files, capsys):
    code = run(["track", "--scans", files["csv"], "--truth", files["truth"], *RATES, *ITERS])
    assert_one_line_error(capsys, code, "--truth", "2 target(s)", "--prior")


def test_prior_rows_disagree_with_the_rates(files, capsys):
    argv = ["track", "--scans", files["csv"], "--prior", files["prior3"], *ITERS]
    code = run([*argv, "--lambda-target", "10", "10", "--lambda-clutter", "30"])
    assert_one_line_error(capsys, code, "--lambda-target", "2 values", "K = 3")


def test_prior_row_not_positive_definite(files, capsys):
    code = run(["track", "--scans", files["csv"], "--prior", files["prior_bad"], *RATES, *ITERS])
    assert_one_line_error(capsys, code, "--prior", "row 2", "positive definite")


@pytest.mark.parametrize(
    ("extra", "flag"),
    [
        (["--prior-mean", "0,0,1,1"], "--prior-mean"),
        (["--prior-cov", "1,1,0.1,0.1"], "--prior-cov"),
        (["--initial-state", "0,0,1,1"], "--initial-state"),
    ],
)
def test_prior_table_with_one_target_prior_flags(files, capsys, extra, flag):
    argv = ["track", "--scans", files["csv"], "--prior", files["prior"], *extra, *ITERS]
    assert_one_line_error(capsys, run(argv), flag, "--prior")


@pytest.mark.parametrize(
    ("extra", "fragments"),
    [
        (["--lambda-target", "10", "10", "10"], ["--lambda-target", "3 values", "K = 2"]),
        (["--meas-cov", "1", "1", "1"], ["--meas-cov", "3 values", "K = 2"]),
        (["--lambda-target", "10", "-1"], ["--lambda-target", "lambda_target[1]"]),
        (["--meas-cov", "1", "1,2,3,4"], ["--meas-cov", "meas_cov[1]"]),
    ],
)
def test_per_target_flags_of_the_wrong_length_or_value(files, capsys, extra, fragments):
    argv = ["track", "--scans", files["csv"], "--prior", files["prior"], *extra, *ITERS]
    assert_one_line_error(capsys, run(argv), *fragments)


def test_per_target_flags_need_a_prior_table(files, capsys):
    code = run(["track", "--scans", files["csv"], "--lambda-target", "10", "10", *ITERS])
    assert_one_line_error(capsys, code, "--lambda-target", "2 values", "--prior")
    code = run(["track", "--n-steps", "2", "--lambda-target", "10", "10", *ITERS])
    assert_one_line_error(capsys, code, "--lambda-target", "simulated scenario has one target")


def test_prior_table_of_k_targets_on_a_simulated_scenario(files, capsys):
    code = run(["track", "--n-steps", "2", "--prior", files["prior"], *ITERS])
    assert_one_line_error(capsys, code, "--prior", "2 row(s)", "one target")


def test_archive_refuses_per_target_flags(files, capsys):
    code = run(["track", "--scans", files["npz"], "--lambda-target", "10", "10", *ITERS])
    assert_one_line_error(capsys, code, "--lambda-target", "scenario archive")
