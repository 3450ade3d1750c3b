"""The ``smcmc`` command line: file round trips, output formats, and one-line errors.

Problems are tiny (3 scans of ~70 points, 60 MH iterations) so that the suite stays fast; the
statistical quality of the filters is tested elsewhere.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import smcmc
from smcmc import cli
from smcmc.data.io import read_truth

SCENARIO = ["--n-steps", "3", "--lambda-target", "20", "--lambda-clutter", "50"]
ITERS = ["--n-iter", "60", "--n-burn", "10"]
SUMMARY_KEYS = {"method", "rmse", "subsample_fraction", "likelihood_evaluations", "seconds"}


def run(argv: list[str]) -> int:
    """``cli.main`` as the shell sees it: the exit code, whether returned or raised."""
    try:
        return cli.main(argv)
    except SystemExit as exc:
        return 0 if exc.code is None else int(exc.code)


def run_json(argv: list[str], capsys) -> dict:
    capsys.readouterr()
    assert run([*argv, "--json"]) == 0
    out = capsys.readouterr().out
    assert len(out.strip().splitlines()) == 1, out
    return json.loads(out)


def assert_one_line_error(capsys, code: int, *fragments: str) -> str:
    captured = capsys.readouterr()
    assert code == 2
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith("smcmc: error: "), lines[0]
    for frag in fragments:
        assert frag in lines[0], (frag, lines[0])
    assert captured.out == ""
    return lines[0]


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    """One scenario (seed 5) written as CSV + truth, Parquet + truth and a scenario NPZ."""
    d = tmp_path_factory.mktemp("cli")
    out = {
        "csv": d / "scans.csv",
        "csv_truth": d / "truth.csv",
        "parquet": d / "scans.parquet",
        "parquet_truth": d / "truth.parquet",
        "npz": d / "scenario.npz",
    }
    base = ["simulate", "--seed", "5", *SCENARIO]
    assert run([*base, "--out", str(out["csv"]), "--truth-out", str(out["csv_truth"])]) == 0
    assert run([*base, "--out", str(out["parquet"]), "--truth-out", str(out["parquet_truth"])]) == 0
    assert run([*base, "--out", str(out["npz"])]) == 0
    return out


# ----------------------------------------------------------------------------------------------
# simulate


def test_simulate_prints_one_line_and_writes_the_files(tmp_path, capsys):
    out, truth = tmp_path / "s.csv", tmp_path / "t.csv"
    assert run(["simulate", "--out", str(out), "--truth-out", str(truth), *SCENARIO]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("wrote") and str(out) in lines[0]
    data = smcmc.read_scans(out)
    expected = smcmc.simulate(
        smcmc.ScenarioConfig(n_steps=3, lambda_target=20, lambda_clutter=50), seed=0
    )
    assert len(data.scans) == 3
    for got, want in zip(data.scans, expected.scans, strict=True):
        np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(read_truth(truth), expected.truth)


def test_simulate_npz_holds_the_whole_scenario(files):
    scenario = smcmc.load_scenario(files["npz"])
    assert scenario.n_steps == 3
    assert scenario.truth is not None and scenario.truth.shape == (3, 4)
    assert scenario.config == smcmc.ScenarioConfig(n_steps=3, lambda_target=20, lambda_clutter=50)


def test_simulate_vector_options_with_negative_values(tmp_path):
    out = tmp_path / "s.npz"
    argv = ["simulate", "--out", str(out), *SCENARIO, "--meas-cov", "2,0.5,1"]
    assert run([*argv, "--initial-state", "-12,-8,1,0.5", "--prior-cov", "2,2,0.2,0.2"]) == 0
    config = smcmc.load_scenario(out).config
    np.testing.assert_array_equal(config.meas_cov, [[2.0, 0.5], [0.5, 1.0]])
    np.testing.assert_array_equal(config.initial_state, [-12.0, -8.0, 1.0, 0.5])
    np.testing.assert_array_equal(config.prior_cov, np.diag([2.0, 2.0, 0.2, 0.2]))


@pytest.mark.parametrize(
    ("text", "expected"),
    [("3", 3.0 * np.eye(2)), ("2,0.5,1", [[2.0, 0.5], [0.5, 1.0]]), ("2 0.5 0.5 1", None)],
)
def test_meas_cov_forms(tmp_path, text, expected):
    out = tmp_path / "s.npz"
    assert run(["simulate", "--out", str(out), *SCENARIO, f"--meas-cov={text}"]) == 0
    want = [[2.0, 0.5], [0.5, 1.0]] if expected is None else expected
    np.testing.assert_array_equal(smcmc.load_scenario(out).model.measurement.meas_cov, want)


# ----------------------------------------------------------------------------------------------
# track: inputs


@pytest.mark.parametrize("fmt", ["csv", "parquet"])
def test_track_scans_table_with_truth(files, capsys, fmt):
    scans, truth = str(files[fmt]), str(files[f"{fmt}_truth"])
    summary = run_json(["track", "--scans", scans, "--truth", truth, *SCENARIO, *ITERS], capsys)
    assert summary["method"] == "standard"
    assert summary["n_steps"] == 3
    assert summary["rmse"] is not None and 0.0 < summary["rmse"] < 5.0


def test_table_npz_and_scenario_npz_give_the_same_result(files, tmp_path, capsys):
    """Same scans, model and prior by both routes, so the same seed gives the same numbers."""
    archive = run_json(["track", "--scans", str(files["npz"]), *ITERS], capsys)
    plain = tmp_path / "plain.npz"
    smcmc.write_scans(plain, smcmc.load_scenario(files["npz"]).scans)
    table = run_json(
        ["track", "--scans", str(plain), "--truth", str(files["csv_truth"]), *SCENARIO, *ITERS],
        capsys,
    )
    csv, truth = str(files["csv"]), str(files["csv_truth"])
    from_csv = run_json(["track", "--scans", csv, "--truth", truth, *SCENARIO, *ITERS], capsys)
    assert archive["rmse"] == table["rmse"] == from_csv["rmse"]
    assert archive["likelihood_evaluations"] == from_csv["likelihood_evaluations"]


def test_track_without_scans_simulates(capsys):
    first = run_json(["track", *SCENARIO, *ITERS, "--scenario-seed", "3"], capsys)
    again = run_json(["track", *SCENARIO, *ITERS, "--scenario-seed", "3"], capsys)
    other = run_json(["track", *SCENARIO, *ITERS, "--scenario-seed", "4"], capsys)
    assert first["rmse"] == again["rmse"]
    assert first["mean_points_per_scan"] != other["mean_points_per_scan"]


def test_truth_rows_are_put_in_scan_order(files, tmp_path, capsys):
    import pandas as pd

    shuffled = tmp_path / "shuffled.csv"
    pd.read_csv(files["csv_truth"]).iloc[[2, 0, 1]].to_csv(shuffled, index=False)
    argv = ["track", "--scans", str(files["csv"]), *SCENARIO, *ITERS]
    ordered = run_json([*argv, "--truth", str(files["csv_truth"])], capsys)
    assert run_json([*argv, "--truth", str(shuffled)], capsys)["rmse"] == ordered["rmse"]


def test_track_without_truth_has_no_rmse(files, capsys):
    summary = run_json(["track", "--scans", str(files["csv"]), *SCENARIO, *ITERS], capsys)
    assert summary["rmse"] is None


def test_n_iter_alone_keeps_the_default_burn_in_proportion(capsys):
    assert run_json(["track", *SCENARIO, "--n-iter", "40"], capsys)["method"] == "standard"


# ----------------------------------------------------------------------------------------------
# track: methods and outputs


def test_json_has_the_summary_keys(capsys):
    summary = run_json(["track", *SCENARIO, *ITERS], capsys)
    assert SUMMARY_KEYS <= set(summary)
    assert "compare" not in summary


def test_every_registered_method_is_a_choice():
    parser = cli.build_parser()
    for name in smcmc.methods():
        assert parser.parse_args(["track", "--method", name]).method == name
        assert parser.parse_args(["track", "--compare", name]).compare == [name]


def test_method_options_go_only_to_their_method(capsys):
    extra = ["--n-particles", "40", "--proposal-var", "0.02"]
    both = ["--compare", "standard"]
    boot = run_json(["track", *SCENARIO, *ITERS, "--method", "bootstrap", *both, *extra], capsys)
    assert boot["options"] == {"n_particles": 40}
    std = boot["compare"][0]
    np.testing.assert_allclose(std["options"]["proposal_cov"], 0.02 * np.eye(4))
    assert "n_particles" not in std["options"]


@pytest.mark.parametrize(
    ("method", "flag"),
    [("bootstrap", ["--proposal-var", "0.02"]), ("standard", ["--n-particles", "40"]),
     ("standard", ["--no-strata"]), ("delayed", ["--no-strata"])],
)
def test_an_option_no_method_takes_is_an_error(capsys, method, flag):
    assert run(["track", *SCENARIO, *ITERS, "--method", method, *flag]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"smcmc: error: {flag[0]} does not apply") and err.count("\n") == 1


def test_compare_json(capsys):
    summary = run_json(
        ["track", *SCENARIO, *ITERS, "--compare", "bootstrap", "standard", "--n-particles", "50"],
        capsys,
    )
    assert summary["method"] == "standard"
    # The primary method is not repeated in the comparison.
    assert [s["method"] for s in summary["compare"]] == ["bootstrap"]
    assert SUMMARY_KEYS <= set(summary["compare"][0])


def test_compare_table(capsys):
    argv = ["track", *SCENARIO, *ITERS, "--lambda-clutter", "0"]
    assert run([*argv, "--compare", "kalman", "bootstrap", "--n-particles", "50"]) == 0
    out = capsys.readouterr().out
    assert "RMSE ratio" in out and "evals ratio" in out and "time ratio" in out
    rows = {line.split()[0]: line.split() for line in out.splitlines() if line.strip()}
    assert {"standard", "kalman", "bootstrap"} <= set(rows)
    assert rows["standard"][-3:] == ["1.00", "1.00", "1.00"]


def test_default_output_is_a_short_table(capsys):
    assert run(["track", *SCENARIO, *ITERS]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert 2 <= len(out) <= 4
    assert out[1].split()[0] == "method" and out[2].split()[0] == "standard"


def test_plot_writes_png(tmp_path, capsys):
    for method in ("standard", "kalman"):
        fig = tmp_path / "sub" / f"{method}.png"
        argv = ["track", *SCENARIO, *ITERS, "--lambda-clutter", "0", "--method", method]
        assert run([*argv, "--plot", str(fig)]) == 0
        data = fig.read_bytes()
        assert data.startswith(b"\x89PNG\r\n\x1a\n") and len(data) > 1000
    assert str(fig) in capsys.readouterr().out


def test_plot_with_json_keeps_stdout_pure(tmp_path, capsys):
    fig = tmp_path / "f.png"
    summary = run_json(["track", *SCENARIO, *ITERS, "--plot", str(fig)], capsys)
    assert summary["method"] == "standard" and fig.stat().st_size > 0


def test_progress_bar_only_on_a_terminal(monkeypatch, capsys):
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True)
    assert run(["track", *SCENARIO, *ITERS]) == 0
    assert "3/3" in capsys.readouterr().err
    assert run(["track", *SCENARIO, *ITERS, "--no-progress"]) == 0
    assert capsys.readouterr().err == ""
    run_json(["track", *SCENARIO, *ITERS], capsys)
    assert capsys.readouterr().err == ""


def test_a_subcommand_is_one_registration(monkeypatch, capsys):
    monkeypatch.setattr(cli, "COMMANDS", list(cli.COMMANDS))

    def add(parser):
        parser.add_argument("--value", type=int, required=True)

    def go(args):
        print(f"value {args.value}")
        return 0

    cli.register_command("echo", "Print a value.", add, go)
    assert run(["echo", "--value", "7"]) == 0
    assert capsys.readouterr().out == "value 7\n"
    with pytest.raises(ValueError, match="already registered"):
        cli.register_command("echo", "again", add, go)


def test_version(capsys):
    assert run(["--version"]) == 0
    assert smcmc.__version__ in capsys.readouterr().out


# ----------------------------------------------------------------------------------------------
# errors: exactly one line on stderr, exit code 2, naming the parameter


def write_text(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    ("content", "fragments"),
    [
        ("scan,x,y\n0,1.0,2.0\n0,nan,3.0\n", ("column 'x'", "NaN")),
        ("scan,x,y\n0,1.0,2.0\n0,,3.0\n", ("column 'x'", "missing")),
        ("scan,a,b\n0,1.0,2.0\n", ("missing column", "x, y")),
        ("scan,x,y\n0,abc,2.0\n", ("column 'x'", "numeric")),
        ("scan,x,y\n-1,1.0,2.0\n", ("column 'scan'",)),
        ("", ()),
        ("scan,x,y\n0,1.0,2.0\n0,1.0,2.0,3.0\n", ()),
    ],
    ids=["nan", "empty-cell", "wrong-columns", "non-numeric", "negative-scan", "empty", "ragged"],
)
def test_bad_scans_file(tmp_path, capsys, content, fragments):
    bad = write_text(tmp_path / "bad.csv", content)
    code = run(["track", "--scans", str(bad), *SCENARIO, *ITERS])
    assert_one_line_error(capsys, code, "bad.csv", *fragments)


def test_missing_scans_file(tmp_path, capsys):
    code = run(["track", "--scans", str(tmp_path / "nope.csv")])
    assert_one_line_error(capsys, code, "nope.csv", "does not exist")


@pytest.mark.parametrize(
    ("args", "fragments"),
    [
        (["--lambda-target", "-5"], ("lambda_target", "> 0")),
        (["--lambda-clutter", "-1"], ("lambda_clutter", ">= 0")),
        (["--clutter-area", "0"], ("clutter_area", "> 0")),
        (["--meas-cov", "1,2,1"], ("meas_cov", "positive definite")),
        (["--meas-cov", "1,0.5,0.2,1"], ("meas_cov", "symmetric")),
        (["--meas-cov", "1,2"], ("--meas-cov",)),
        (["--meas-cov", "1,x,1"], ("--meas-cov", "'x'")),
        (["--prior-cov", "1,1,1,-1"], ("prior_cov",)),
        (["--initial-state", "1,2,3"], ("--initial-state",)),
        (["--initial-state", "nan,0,1,1"], ("initial_state", "finite")),
        (["--n-iter", "60", "--n-burn", "60"], ("n_burn", "n_iter")),
        (["--n-iter", "60", "--n-burn", "-1"], ("n_burn",)),
        (["--n-iter", "0"], ("n_iter", "positive")),
        (["--n-iter", "-4"], ("n_iter", "positive")),
        (["--n-iter", "abc"], ("--n-iter",)),
        (["--dt", "0"], ("dt", "> 0")),
        (["--dt", "-1"], ("dt", "> 0")),
        (["--sigma-x", "0"], ("sigma_x", "> 0")),
        (["--sigma-x", "inf"], ("sigma_x", "finite")),
        (["--n-steps", "0"], ("n_steps",)),
        (["--proposal-var", "0"], ("proposal_cov",)),
        (["--method", "bootstrap", "--n-particles", "0"], ("n_particles",)),
        (["--method", "subsampled", "--guard", "2"], ("guard", "[0, 1]")),
        (["--method", "delayed", "--guard", "nan"], ("guard",)),
        (["--method", "standard", "--guard", "0.5"], ("--guard", "standard")),
        (["--method", "nope"], ("--method",)),
        (["--method", "kalman"], ("lambda_clutter",)),
        (["--seed", "-1"], ("--seed",)),
        (["--plot", "figure.xyz"], ("--plot",)),
        (["--unknown-option"], ("--unknown-option",)),
    ],
)
def test_bad_option(capsys, args, fragments):
    code = run(["track", *SCENARIO, *ITERS, *args])
    assert_one_line_error(capsys, code, *fragments)


def test_bad_options_of_simulate(tmp_path, capsys):
    out = str(tmp_path / "s.csv")
    assert_one_line_error(capsys, run(["simulate", "--out", out, "--dt", "0"]), "dt")
    assert_one_line_error(capsys, run(["simulate", "--out", str(tmp_path / "s.txt")]), "--out")
    assert_one_line_error(capsys, run(["simulate"]), "--out")
    code = run(["simulate", "--out", out, "--truth-out", str(tmp_path / "t.json")])
    assert_one_line_error(capsys, code, "--truth-out")
    assert not (tmp_path / "s.csv").exists()


def test_archive_rejects_model_options(files, capsys):
    code = run(["track", "--scans", str(files["npz"]), "--sigma-x", "2", *ITERS])
    assert_one_line_error(capsys, code, "--sigma-x", "archive")


def test_options_that_would_be_ignored_are_errors(files, capsys):
    code = run(["track", "--truth", str(files["csv_truth"]), *ITERS])
    assert_one_line_error(capsys, code, "--truth")
    code = run(["track", "--scans", str(files["csv"]), "--scenario-seed", "2", *ITERS])
    assert_one_line_error(capsys, code, "--scenario-seed")


def test_bad_truth_file(files, tmp_path, capsys):
    argv = ["track", "--scans", str(files["csv"]), *SCENARIO, *ITERS, "--truth"]
    assert_one_line_error(capsys, run([*argv, str(tmp_path / "none.csv")]), "--truth", "exist")
    wrong = write_text(tmp_path / "cols.csv", "x,y\n0,0\n1,1\n2,2\n")
    assert_one_line_error(capsys, run([*argv, str(wrong)]), "--truth", "vx")
    short = write_text(tmp_path / "short.csv", "x,y,vx,vy\n0,0,1,1\n1,1,1,1\n")
    assert_one_line_error(capsys, run([*argv, str(short)]), "truth", "shape")
    dup = write_text(tmp_path / "dup.csv", "scan,x,y,vx,vy\n0,0,0,1,1\n0,1,1,1,1\n2,2,2,1,1\n")
    assert_one_line_error(capsys, run([*argv, str(dup)]), "--truth", "'scan'")


def test_n_steps_shorter_than_the_file(files, capsys):
    code = run(["track", "--scans", str(files["csv"]), "--n-steps", "2", *ITERS])
    assert_one_line_error(capsys, code, "--n-steps")


#: One-line errors of the command line: name -> (argv, a fragment of the stderr line).
PROCESS_ERRORS = {
    "nan": (["track", "--scans", "nan.csv"], "NaN"),
    "missing": (["track", "--scans", "missing.parquet"], "does not exist"),
    "usage": (["track", "--n-iter", "ten"], "--n-iter"),
    "negative-lambda": (["simulate", "--out", "s.csv", "--lambda-target", "-1"], "lambda_target"),
}


@pytest.mark.parametrize("case", sorted(PROCESS_ERRORS))
def test_main_prints_one_line_and_exits_2(tmp_path, capsys, monkeypatch, case):
    args, fragment = PROCESS_ERRORS[case]
    write_text(tmp_path / "nan.csv", "scan,x,y\n0,1.0,nan\n")
    monkeypatch.chdir(tmp_path)
    code = run(args)
    captured = capsys.readouterr()
    assert code == 2
    assert "Traceback" not in captured.err
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("smcmc: error: ") and fragment in lines[0]
    assert captured.out == ""


def test_help_lists_the_subcommands(capsys):
    assert run(["--help"]) == 0
    out = capsys.readouterr().out
    assert "simulate" in out and "track" in out


# ----------------------------------------------------------------------------------------------
# the real process: `python -m smcmc`


def smcmc_process(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "smcmc", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=300,
    )


# Each process pays the import of numba and the rest (seconds): an error raised by the library
# and one by the argument parser stand for the others, which test_main_prints_one_line_and_exits_2
# runs in this process.
@pytest.mark.parametrize("case", ["nan", "usage"])
def test_process_prints_one_line_and_exits_2(tmp_path, case):
    args, fragment = PROCESS_ERRORS[case]
    write_text(tmp_path / "nan.csv", "scan,x,y\n0,1.0,nan\n")
    proc = smcmc_process(*args, cwd=tmp_path)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("smcmc: error: ") and fragment in lines[0]
    assert proc.stdout == ""
