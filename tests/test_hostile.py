"""Hostile input: sizes that exhaust memory, values that overflow, malformed archives, outputs
that cannot be written.

Each case is a command a careful user could type. The answer must be exit code 2 and exactly one
line ``smcmc: error: ...`` on stderr that names the culprit, never a traceback. The cases that
would allocate without bound run in a subprocess under an address-space limit
(:data:`MEMORY_LIMIT`; a normal run maps about 0.8-1 GiB, numba and LLVM included), so a
regression fails the test instead of taking the machine's memory: one process runs all of them
through ``smcmc.cli.main`` (:func:`limited`), and a legal large run is ``python -m smcmc``
itself; the others run ``smcmc.cli.main`` in this process.
"""

from __future__ import annotations

import errno
import io
import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import smcmc
from smcmc import atomic, cli, limits
from smcmc.bench import suite as b
from smcmc.cli import simulate as simulate_command

#: Address-space limit of the subprocess cases: 4 GiB, four times what a normal run maps.
MEMORY_LIMIT = 4 << 30
#: The source folder of the smcmc being tested, put first on the subprocesses' PYTHONPATH.
SRC = str(Path(smcmc.__file__).resolve().parents[1])
SMALL = ["--n-steps", "2", "--lambda-target", "20", "--lambda-clutter", "50"]
ITERS = ["--n-iter", "40", "--n-burn", "10"]

linux_only = pytest.mark.skipif(
    not sys.platform.startswith("linux"), reason="RLIMIT_AS is enforced on Linux"
)


# ----------------------------------------------------------------------------------------------
# helpers


def _limit_memory() -> None:
    import resource

    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT, MEMORY_LIMIT))


def smcmc_process(*args: str, cwd: Path, env: dict | None = None) -> subprocess.CompletedProcess:
    """``python -m smcmc ARGS`` under :data:`MEMORY_LIMIT`, with this smcmc on the path."""
    e = dict(os.environ)
    e["PYTHONPATH"] = os.pathsep.join([SRC, *filter(None, [e.get("PYTHONPATH")])])
    e.pop(limits.ENV_VAR, None)
    e.update(env or {})
    return subprocess.run(
        [sys.executable, "-m", "smcmc", *args],
        cwd=cwd, env=e, capture_output=True, text=True, timeout=300, preexec_fn=_limit_memory,
    )


#: Runs ``smcmc.cli.main`` on each case of the JSON list on stdin (``argv``, ``cwd``) and prints
#: what each would have given as a process: exit code, stdout and stderr, an exception that
#: escapes ``main`` printed as the interpreter prints it, with exit code 1.
_LIMITED_RUNNER = """
import contextlib, io, json, os, sys, traceback
from smcmc.cli import main
results = []
for case in json.load(sys.stdin):
    os.chdir(case["cwd"])
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(case["argv"])
        except SystemExit as exc:
            code = 0 if exc.code is None else exc.code
            if not isinstance(code, int):
                print(code, file=sys.stderr)
                code = 1
        except BaseException:
            traceback.print_exc()
            code = 1
    results.append({"returncode": code, "stdout": out.getvalue(), "stderr": err.getvalue()})
print(json.dumps(results))
"""


def _write_typo_csv(folder: Path) -> None:
    # One row with scan = 200000 among 3 real scans would silently track 200,001 scans.
    rows = [f"{k},{x},{x}" for k in (0, 1, 2) for x in (0.5, 1.5)] + ["200000,1.0,1.0"]
    (folder / "typo.csv").write_text("scan,x,y\n" + "\n".join(rows) + "\n")


def _write_bomb_npz(folder: Path) -> None:
    # np.load allocates from the header's shape before reading any data: 10^12 float64 here.
    with zipfile.ZipFile(folder / "bomb.npz", "w") as z:
        buf = io.BytesIO()
        np.lib.format.write_array_header_1_0(
            buf, {"descr": "<f8", "fortran_order": False, "shape": (10**12,)}
        )
        z.writestr("x.npy", buf.getvalue() + b"\0" * 64)
        for name in ("scan", "y"):
            col = io.BytesIO()
            np.save(col, np.zeros(3))
            z.writestr(f"{name}.npy", col.getvalue())


#: The sizes whose memory is refused before allocating (tested in this order).
SIZE_CASES = {
    "simulate-rate": ["simulate", "--out", "x.npz", "--n-steps", "1", "--lambda-target", "1e9",
                      "--lambda-clutter", "0"],
    "simulate-scans": ["simulate", "--out", "x.npz", "--n-steps", "100000000",
                       "--lambda-target", "1", "--lambda-clutter", "0"],
    "track-rate": ["track", "--lambda-target", "1e9", "--lambda-clutter", "0", "--n-steps", "3"],
    "n-iter": ["track", *SMALL, "--n-iter", "100000000000"],
    "n-particles": ["track", *SMALL, "--method", "bootstrap", "--n-particles", "10000000000"],
    "compare-iters": ["track", *SMALL, "--method", "subsampled", "--compare", "standard",
                      "--n-iter", "3000000000"],
    "bench-seeds": ["bench", "--totals", "100", "--seeds", "1000000000", "--configs", "standard",
                    "--out", "b", "--no-progress"],
    "bench-totals": ["bench", "--totals", "1e12", "--seeds", "1", "--configs", "standard",
                     "--out", "b", "--no-progress"],
    "experiment-runs": ["experiment", "ratio", "--runs", "1000000000", "--out", "s",
                        "--no-progress"],
}
#: The commands that run under :data:`MEMORY_LIMIT`: name -> (argv, what writes the files it
#: reads into its folder first). Each runs in a folder of its own.
LIMITED_CASES = {
    **{name: (argv, None) for name, argv in SIZE_CASES.items()},
    "typo": (["track", "--scans", "typo.csv", *ITERS], _write_typo_csv),
    "bomb": (["track", "--scans", "bomb.npz", *ITERS], _write_bomb_npz),
    "huge-dt": (["simulate", "--out", "x.npz", "--dt", "1e308"], None),
    "bad-plot": (["track", *SMALL, *ITERS, "--json", "--plot", "/proc/fig.png"], None),
}


@pytest.fixture(scope="module")
def limited(tmp_path_factory) -> dict[str, tuple[subprocess.CompletedProcess, Path]]:
    """Every case of :data:`LIMITED_CASES` run in one process under :data:`MEMORY_LIMIT`
    (a process each would pay the import of numba and the rest a dozen times): its result as a
    process's, and its folder."""
    folders = {}
    for name, (_, write) in LIMITED_CASES.items():
        folders[name] = tmp_path_factory.mktemp(f"limited-{name}")
        if write is not None:
            write(folders[name])
    cases = [{"argv": argv, "cwd": str(folders[name])}
             for name, (argv, _) in LIMITED_CASES.items()]
    e = dict(os.environ)
    e["PYTHONPATH"] = os.pathsep.join([SRC, *filter(None, [e.get("PYTHONPATH")])])
    e.pop(limits.ENV_VAR, None)
    proc = subprocess.run(
        [sys.executable, "-c", _LIMITED_RUNNER], input=json.dumps(cases), env=e,
        capture_output=True, text=True, timeout=300, preexec_fn=_limit_memory,
    )
    assert proc.returncode == 0, proc.stderr
    results = json.loads(proc.stdout.strip().splitlines()[-1])
    return {
        name: (subprocess.CompletedProcess(argv, r["returncode"], r["stdout"], r["stderr"]),
               folders[name])
        for (name, (argv, _)), r in zip(LIMITED_CASES.items(), results, strict=True)
    }


def assert_process_error(proc: subprocess.CompletedProcess, *fragments: str) -> str:
    assert "Traceback" not in proc.stderr, proc.stderr
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("smcmc: error: "), lines[0]
    for frag in fragments:
        assert frag in lines[0], (frag, lines[0])
    return lines[0]


def run(argv: list[str]) -> int:
    try:
        return cli.main(argv)
    except SystemExit as exc:
        return 0 if exc.code is None else int(exc.code)


def assert_error(capsys, argv: list[str], *fragments: str, stdout: bool = False) -> str:
    """``smcmc ARGV`` in this process: exit 2, one stderr line with every fragment."""
    capsys.readouterr()
    code = run(argv)
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err, captured.err
    assert code == 2, (code, captured.err)
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith("smcmc: error: "), lines[0]
    for frag in fragments:
        assert frag in lines[0], (frag, lines[0])
    if not stdout:
        assert captured.out == "", captured.out
    return lines[0]


@pytest.fixture(scope="module")
def archive(tmp_path_factory) -> Path:
    """A small scenario archive written by ``smcmc simulate``."""
    path = tmp_path_factory.mktemp("hostile") / "good.npz"
    assert run(["simulate", "--out", str(path), "--seed", "1", *SMALL]) == 0
    return path


def _archive_fields(path: Path) -> dict[str, np.ndarray]:
    with np.load(path) as f:
        return {k: f[k] for k in f.files}


# ----------------------------------------------------------------------------------------------
# 1. resource limits: sizes checked against the memory they imply, before allocating


@linux_only
@pytest.mark.parametrize(
    ("case", "fragments"),
    [
        ("simulate-rate", ["lambda_target", "1e+09", "memory", "limit"]),
        ("simulate-scans", ["n_steps", "1e+08", "memory"]),
        ("track-rate", ["lambda_target", "1e+09", "memory"]),
        ("n-iter", ["n_iter", "1e+11", "memory"]),
        ("n-particles", ["n_particles", "1e+10", "memory"]),
        ("compare-iters", ["n_iter", "memory"]),
        ("bench-seeds", ["seeds", "memory"]),
        ("bench-totals", ["totals", "1e+12", "memory"]),
        ("experiment-runs", ["runs", "1,000,000,000", "memory"]),
    ],
    ids=list(SIZE_CASES),
)
def test_sizes_beyond_memory_are_refused_before_allocating(limited, case, fragments):
    proc, folder = limited[case]
    assert_process_error(proc, *fragments)
    assert not (folder / "x.npz").exists()


@linux_only
def test_mistyped_scan_index_is_refused(limited):
    proc, _ = limited["typo"]
    line = assert_process_error(proc, "typo.csv", "'scan'", "200000", "--n-steps 200001")
    assert "200,001 scans" in line


@linux_only
def test_array_header_asking_for_terabytes_is_refused(limited):
    proc, _ = limited["bomb"]
    assert_process_error(proc, "bomb.npz", "'x'", "memory")


@linux_only
def test_large_but_legal_scans_still_run(tmp_path):
    # Two scans of about a million points each: ~0.6 GiB, well inside the limit.
    sim = smcmc_process(
        "simulate", "--out", "big.npz", "--n-steps", "2", "--lambda-target", "2e5",
        "--lambda-clutter", "8e5", "--seed", "1", cwd=tmp_path,
    )
    assert sim.returncode == 0, sim.stderr
    proc = smcmc_process("track", "--scans", "big.npz", "--method", "subsampled", "--json",
                         cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["n_steps"] == 2 and out["mean_points_per_scan"] > 9e5
    assert out["rmse"] < 1.0


def test_the_limit_follows_the_environment(tmp_path, capsys, monkeypatch):
    out = str(tmp_path / "s.npz")
    monkeypatch.setenv(limits.ENV_VAR, "1M")
    line = assert_error(capsys, ["simulate", "--out", out, "--n-steps", "30"], "n_steps",
                        "lambda_clutter", "1 MiB", "SMCMC_MEMORY_LIMIT=1M")
    assert "above the limit" in line
    monkeypatch.setenv(limits.ENV_VAR, "lots")
    assert_error(capsys, ["simulate", "--out", out, *SMALL], "SMCMC_MEMORY_LIMIT", "'lots'")
    monkeypatch.setenv(limits.ENV_VAR, "64G")
    assert run(["simulate", "--out", out, *SMALL]) == 0


def test_tables_too_large_to_read_are_refused_unread(tmp_path, capsys, monkeypatch):
    csv = tmp_path / "many.csv"
    csv.write_text("scan,x,y\n" + "0,1.0,2.0\n" * 20_000)
    frame = pd.DataFrame({"scan": np.zeros(20_000, int), "x": 1.0, "y": 2.0})
    frame.to_parquet(tmp_path / "many.parquet")
    truth = tmp_path / "truth.csv"
    truth.write_text("x,y,vx,vy\n" + "0,0,0,0\n" * 20_000)
    monkeypatch.setenv(limits.ENV_VAR, "1M")
    assert_error(capsys, ["track", "--scans", str(csv)], "many.csv", "20,000 rows", "memory")
    assert_error(capsys, ["track", "--scans", str(tmp_path / "many.parquet")], "many.parquet",
                 "20,000 rows")
    assert_error(capsys, ["track", *SMALL, "--truth", str(truth)], "--truth", "20,000 rows")


def test_an_allocation_that_fails_anyway_is_one_line(tmp_path, capsys, monkeypatch):
    def no_memory(*args, **kwargs):
        raise MemoryError("Unable to allocate 14.9 GiB for an array")

    monkeypatch.setattr(simulate_command, "simulate", no_memory)
    assert_error(capsys, ["simulate", "--out", str(tmp_path / "x.npz"), *SMALL],
                 "out of memory", "14.9 GiB", "SMCMC_MEMORY_LIMIT")


def test_empty_scans_are_accepted_when_confirmed_or_few(tmp_path):
    path = tmp_path / "gaps.csv"
    # 3 scans with points, 2 without: fewer empty scans than full ones, read as before.
    path.write_text("scan,x,y\n0,1,1\n2,1,1\n4,1,1\n")
    assert [len(s) for s in smcmc.read_scans(path).scans] == [1, 0, 1, 0, 1]
    # 1 scan with points and 10 without: inside the allowance of 10.
    path.write_text("scan,x,y\n10,1,1\n")
    assert len(smcmc.read_scans(path).scans) == 11
    # Beyond both, only n_scans confirms the count ...
    path.write_text("scan,x,y\n0,1,1\n50,1,1\n")
    with pytest.raises(ValueError, match=r"'scan' holds 50.*n_scans=51"):
        smcmc.read_scans(path)
    assert len(smcmc.read_scans(path, n_scans=51).scans) == 51
    # ... which an NPZ archive records, so its round trip keeps every empty scan.
    scans = [np.ones((1, 2))] + [np.empty((0, 2))] * 30 + [np.ones((2, 2))]
    smcmc.write_scans(tmp_path / "gaps.npz", scans)
    assert len(smcmc.read_scans(tmp_path / "gaps.npz").scans) == 32


def test_library_calls_name_the_size_too(monkeypatch):
    monkeypatch.setenv(limits.ENV_VAR, "1G")
    with pytest.raises(limits.ResourceLimitError, match=r"lambda_clutter"):
        smcmc.simulate(smcmc.ScenarioConfig(n_steps=10, lambda_clutter=1e9))
    sc = smcmc.simulate(smcmc.ScenarioConfig(n_steps=2, lambda_target=5, lambda_clutter=5))
    with pytest.raises(ValueError, match=r"n_iter: 1e\+10 iterations"):
        smcmc.track(sc, n_iter=10**10, n_burn=10)
    with pytest.raises(ValueError, match=r"n_particles"):
        smcmc.track(sc, method="bootstrap", n_particles=10**10)
    # Methods that take no iterations are not limited by n_iter.
    assert smcmc.track(sc, method="laplace", n_iter=10**10, n_burn=10).estimates.shape == (2, 4)


# ----------------------------------------------------------------------------------------------
# 2. values whose derived constants overflow: refused, naming the parameter


@linux_only
def test_huge_interval_is_one_line_not_an_overflow_traceback(limited):
    proc, _ = limited["huge-dt"]
    assert_process_error(proc, "dt", "1e+308")


@pytest.mark.parametrize(
    ("options", "fragments"),
    [
        (["--dt", "1e-300"], ["dt", "1e-300"]),
        (["--sigma-x", "1e200"], ["sigma_x", "1e+200"]),
        (["--sigma-x", "1e-200"], ["sigma_x", "1e-200"]),
        (["--dt", "1e40", "--sigma-x", "1e40"], ["dt and sigma_x"]),
        (["--meas-cov", "1e-200"], ["meas_cov", "determinant"]),
        (["--meas-cov", "1e200"], ["meas_cov", "determinant"]),
        (["--meas-cov", "1e-210,0,1e200"], ["meas_cov", "inverse"]),
        (["--lambda-clutter", "1e300", "--clutter-area", "1e-300"],
         ["lambda_clutter / clutter_area", "overflows"]),
        (["--lambda-clutter", "1e-300", "--clutter-area", "1e300"],
         ["lambda_clutter / clutter_area", "underflows"]),
        (["--lambda-target", "1e300", "--meas-cov", "1e-150", "--n-steps", "1"],
         ["lambda_target", "overflows"]),
        (["--meas-cov", "1e6"], ["meas_cov", "clutter_area"]),
        (["--clutter-area", "1e-300"], ["meas_cov", "clutter_area 1e-300"]),
        (["--n-steps", str(10**30)], ["n_steps", "2^63"]),
        (["--dt", "1e-90"], ["dt", "1e-150 .. 1e150"]),
        (["--meas-cov", "1e-160"], ["meas_cov", "eigenvalues"]),
        (["--initial-state", "1e300,0,0,0"], ["initial_state", "1e+300"]),
        (["--prior-cov", "1e308,1,1,1"], ["prior_cov", "1e+308"]),
        (["--clutter-center", "1e308,0"], ["clutter_center"]),
    ],
    ids=["dt-tiny", "sigma-huge", "sigma-tiny", "dt-and-sigma", "cov-tiny", "cov-huge",
         "cov-skewed", "c-overflow", "c-underflow", "peak-overflow", "no-room", "area-tiny",
         "n-steps-int64", "dt-products", "cov-eigenvalue", "state-huge", "prior-cov-huge",
         "centre-huge"],
)
def test_simulate_names_the_parameter_whose_constants_overflow(tmp_path, capsys, options,
                                                               fragments):
    assert_error(capsys, ["simulate", "--out", str(tmp_path / "x.npz"), *options], *fragments)
    assert not (tmp_path / "x.npz").exists()


@pytest.mark.parametrize(
    ("options", "fragments"),
    [
        (["--dt", "1e308"], ["dt"]),
        (["--method", "subsampled", "--gamma", "1e300"], ["gamma", "2^53"]),
        (["--method", "subsampled", "--variant", "paper", "--gamma", "1e300"], ["gamma"]),
        (["--method", "laplace", "--newton", str(10**20)], ["newton", "2^63"]),
        (["--method", "subsampled", "--first-batch", str(10**20)], ["first_batch", "2^63"]),
        (["--n-burn", str(10**20)], ["n_burn"]),
        (["--method", "subsampled", "--p", "1e308"], ["p", "delta_w", "underflows"]),
        (["--method", "subsampled", "--variant", "paper", "--delta", "1e-320"],
         ["delta", "delta_w"]),
        (["--prior-mean", "1e308,0,0,0"], ["prior_mean", "1e+308"]),
        (["--method", "laplace", "--prior-mean", "0,0,1e200,0"], ["prior_mean"]),
    ],
    ids=["dt", "gamma", "gamma-paper", "newton", "first-batch", "n-burn", "p-huge",
         "delta-tiny", "prior-mean-huge", "prior-velocity-huge"],
)
def test_track_names_the_parameter(capsys, options, fragments):
    assert_error(capsys, ["track", *SMALL, *ITERS, *options], *fragments)


def test_time_gaps_that_overflow_name_times(tmp_path, capsys):
    path = tmp_path / "timed.csv"
    path.write_text("scan,x,y,time\n0,1,1,0\n1,1,1,1e200\n")
    assert_error(capsys, ["track", "--scans", str(path), *ITERS], "times", "1e+200")


def test_library_objects_raise_value_errors_naming_the_field():
    with pytest.raises(ValueError, match=r"^dt"):
        smcmc.ScenarioConfig(dt=1e308)
    with pytest.raises(ValueError, match=r"^dt"):
        smcmc.ConstantVelocity().noise_covariance(1e200)
    with pytest.raises(ValueError, match=r"^sigma_x"):
        smcmc.ConstantVelocity(sigma_x=1e155)
    with pytest.raises(ValueError, match=r"^meas_cov"):
        smcmc.PoissonClutterLikelihood(meas_cov=np.diag([1e-320, 1.0]))
    # A covariance near the largest float: symmetrising it must not overflow to inf (and as a
    # prior it is refused by name, not carried as inf).
    from smcmc import _validation

    big = _validation.spd_matrix("prior_cov", np.diag([1e308, 1.0, 1.0, 1.0]), 4)
    assert np.all(np.isfinite(big)) and big[0, 0] == 1e308
    with pytest.raises(ValueError, match=r"^prior_cov"):
        smcmc.ScenarioConfig(prior_cov=big)
    sc = smcmc.simulate(smcmc.ScenarioConfig(n_steps=2, lambda_target=5, lambda_clutter=5))
    with pytest.raises(ValueError, match=r"^times"):
        smcmc.track(scans=sc.scans, model=sc.model, prior_mean=sc.prior_mean,
                    prior_cov=sc.prior_cov, times=[0.0, 1e-300])


# ----------------------------------------------------------------------------------------------
# 3. malformed archives: every field checked, the one at fault named


def _model(archive: Path) -> dict:
    return json.loads(str(_archive_fields(archive)["model"]))


ARCHIVE_FAULTS = {
    # name: (changes to the archive's fields, None = drop; fragments of the message)
    "model-lacks-dt": (lambda m: {"model": np.array(json.dumps(
        {k: v for k, v in m.items() if k != "dt"}))}, ["model record lacks", "dt"]),
    "model-is-a-number": (lambda m: {"model": np.array(1.5)}, ["'model'", "float64"]),
    "model-is-a-list": (lambda m: {"model": np.array("[1, 2]")}, ["'model'", "list"]),
    "model-not-json": (lambda m: {"model": np.array("{dt: 1")}, ["'model'", "JSON"]),
    "dt-is-text": (lambda m: {"model": np.array(json.dumps({**m, "dt": "1"}))},
                   ["model record", "'dt'", "number"]),
    "dt-is-null": (lambda m: {"model": np.array(json.dumps({**m, "dt": None}))},
                   ["model record", "'dt'"]),
    "dt-overflows": (lambda m: {"model": np.array(json.dumps({**m, "dt": 1e308}))},
                     ["model record", "dt"]),
    "meas-cov-is-text": (lambda m: {"model": np.array(json.dumps({**m, "meas_cov": "eye"}))},
                         ["model record", "meas_cov"]),
    "model-unknown-field": (lambda m: {"model": np.array(json.dumps({**m, "typo": 1}))},
                            ["model record", "typo"]),
    "no-prior-mean": (lambda m: {"prior_mean": None}, ["prior_mean"]),
    "prior-mean-shape": (lambda m: {"prior_mean": np.zeros(3)}, ["prior_mean", "shape"]),
    "prior-cov-text": (lambda m: {"prior_cov": np.full((4, 4), "a")}, ["prior_cov", "numbers"]),
    "prior-cov-not-spd": (lambda m: {"prior_cov": -np.eye(4)}, ["prior_cov", "positive"]),
    "truth-shape": (lambda m: {"truth": np.zeros((1, 4))}, ["truth", "shape"]),
    "n-target-float": (lambda m: {"n_target": np.array([1.5, 2.0])}, ["n_target", "integers"]),
    "config-is-a-number": (lambda m: {"config": np.array(3)}, ["'config'"]),
    "config-is-a-list": (lambda m: {"config": np.array("[1]")}, ["'config'", "list"]),
    "config-bad-field": (lambda m: {"config": np.array(json.dumps({"n_steps": "x"}))},
                         ["config record", "n_steps"]),
    "scan-times-short": (lambda m: {"scan_times": np.array([0.0])}, ["scan_times"]),
}


@pytest.mark.parametrize("fault", sorted(ARCHIVE_FAULTS))
def test_malformed_archive_names_the_field(archive, tmp_path, capsys, fault):
    change, fragments = ARCHIVE_FAULTS[fault]
    fields = _archive_fields(archive)
    for key, val in change(_model(archive)).items():
        if val is None:
            fields.pop(key)
        else:
            fields[key] = val
    path = tmp_path / f"{fault}.npz"
    np.savez(path, **fields)
    assert_error(capsys, ["track", "--scans", str(path), *ITERS], f"{fault}.npz", *fragments)
    # The library says the same, as a ValueError (never KeyError or TypeError).
    if "model" in fields and "prior_mean" in fields and "prior_cov" in fields:
        with pytest.raises(ValueError, match=fragments[-1].strip("'")):
            smcmc.load_scenario(path)


SCAN_COLUMNS = {"scan": np.array([0, 0, 1]), "x": np.ones(3), "y": np.ones(3)}
COLUMN_FAULTS = {
    "complex-x": ({"x": np.ones(3) + 1j}, ["'x'", "complex"]),
    "n-scans-huge": ({"n_scans": np.array(10**15)}, ["n_scans", "1e+15"]),
    "n-scans-text": ({"n_scans": np.array("3")}, ["n_scans"]),
    "scan-times-nan": ({"scan_times": np.array([0.0, np.nan])}, ["scan_times"]),
    "scan-2d": ({"scan": np.zeros((3, 2))}, ["'scan'", "one-dimensional"]),
    "x-object": ({"x": np.array([1, "a", None], dtype=object)}, ["could not be read"]),
}


@pytest.mark.parametrize("fault", sorted(COLUMN_FAULTS))
def test_malformed_scan_columns_name_the_column(tmp_path, capsys, fault):
    change, fragments = COLUMN_FAULTS[fault]
    path = tmp_path / f"{fault}.npz"
    np.savez(path, **{**SCAN_COLUMNS, **change})
    assert_error(capsys, ["track", "--scans", str(path), *ITERS], f"{fault}.npz", *fragments)


def test_the_good_archive_loads_and_tracks(archive, capsys):
    assert run(["track", "--scans", str(archive), *ITERS, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["n_steps"] == 2


# ----------------------------------------------------------------------------------------------
# 5. outputs: checked before the work, written atomically, results never lost to a figure


def test_unwritable_outputs_are_refused_before_the_work(tmp_path, capsys):
    a_file = tmp_path / "file.txt"
    a_file.write_text("x")
    for flag, target in (("--out", "/proc/x.npz"), ("--out", f"{a_file}/sub/x.npz"),
                         ("--out", str(tmp_path))):
        line = assert_error(capsys, ["simulate", *SMALL, flag, target], flag)
        assert ".tmp" not in line
    line = assert_error(capsys, ["simulate", *SMALL, "--out", str(tmp_path / "s.npz"),
                                 "--truth-out", "/proc/t.csv"], "--truth-out", "/proc/t.csv")
    assert not (tmp_path / "s.npz").exists()  # nothing written when one output cannot be
    for target in ("/proc/x.png", f"{a_file}/x.png"):
        line = assert_error(capsys, ["track", *SMALL, *ITERS, "--json", "--plot", target],
                            "--plot", target)
        assert ".tmp" not in line


@linux_only
def test_json_with_a_bad_plot_path_fails_at_once_naming_plot(limited):
    proc, _ = limited["bad-plot"]
    assert_process_error(proc, "--plot", "/proc/fig.png")
    assert proc.stdout == ""


@pytest.mark.parametrize("as_json", [True, False], ids=["json", "table"])
def test_a_figure_that_fails_after_the_work_keeps_the_results(tmp_path, capsys, monkeypatch,
                                                              as_json):
    from smcmc.figures import plotting

    def disk_full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(plotting, "plot_result", disk_full)
    fig = tmp_path / "fig.png"
    argv = ["track", *SMALL, *ITERS, "--plot", str(fig), *(["--json"] if as_json else [])]
    line = assert_error(capsys, argv, "--plot", str(fig), "No space left", stdout=True)
    assert "results above" in line
    capsys.readouterr()
    run(argv)
    out = capsys.readouterr().out
    if as_json:
        assert json.loads(out)["method"] == "standard"
    else:
        assert "mean RMSE" in out and "figure written" not in out


def test_write_errors_name_the_target_not_the_temporary_file(tmp_path):
    target = tmp_path / "out" / "summary.csv"

    def disk_full(tmp):
        raise OSError(errno.ENOSPC, "No space left on device", str(tmp))

    with pytest.raises(OSError, match=r"summary.csv") as info:
        atomic.atomic_write(target, disk_full)
    assert info.value.errno == errno.ENOSPC and ".tmp" not in str(info.value)
    assert list(target.parent.iterdir()) == []  # no temporary file left behind
    blocker = tmp_path / "file.txt"
    blocker.write_text("x")
    with pytest.raises(OSError, match=r"x.npz") as info:
        atomic.atomic_write(blocker / "x.npz", lambda tmp: tmp.write_text("y"))
    assert ".tmp" not in str(info.value)


BENCH = ["bench", "--totals", "100", "--seeds", "1", "--n-steps", "2", "--configs", "standard",
         "--no-progress"]


def test_bench_outputs_are_atomic_and_a_failed_one_keeps_the_table(tmp_path, capsys,
                                                                   monkeypatch):
    from smcmc.bench import command as benchmark_command

    written = []

    def recording(path, write):
        written.append(Path(path).name)
        atomic.atomic_write(path, write)

    monkeypatch.setattr(benchmark_command, "atomic_write", recording)
    out = tmp_path / "res"
    (out / "slopes.csv").mkdir(parents=True)  # a folder where a file must go: the write fails
    line = assert_error(capsys, [*BENCH, "--out", str(out)], "slopes.csv", stdout=True)
    assert "results above" in line
    assert written == ["summary.csv", "slopes.csv"]  # both through the atomic writer
    assert (out / "summary.csv").is_file() and (out / "time_per_scan.png").is_file()
    assert not [p for p in out.iterdir() if ".tmp" in p.name]
    capsys.readouterr()
    assert run([*BENCH, "--out", str(out / "other")]) == 0
    assert "machine:" in capsys.readouterr().out
    # An unwritable folder is refused before the suite runs.
    assert_error(capsys, [*BENCH, "--out", "/proc/bench"], "--out", "/proc/bench")


def test_bench_recomputes_a_truncated_row(tmp_path):
    configs = [c for c in b.CONFIGS if c.name == "standard"]
    kwargs = {"totals": [100], "n_seeds": 2, "configs": configs, "n_steps": 2, "audit_seeds": 0}
    fresh = b.run_suite(tmp_path / "fresh", **kwargs)
    b.run_suite(tmp_path / "cut", **kwargs)
    raw = tmp_path / "cut" / "raw.csv"
    text = raw.read_text()
    raw.write_text(text[: len(text) - 60])  # the last row loses its trailing columns
    said: list[str] = []
    again = b.run_suite(tmp_path / "cut", progress=said.append, **kwargs)
    assert any("incomplete" in s for s in said) and any("seed=1" in s for s in said)
    assert len(again) == 2 and again["machine_cpu"].notna().all()
    np.testing.assert_array_equal(again["mean_rmse"], fresh["mean_rmse"])
    # A file that is not a raw.csv at all is an error naming it.
    raw.write_bytes(b"\x00\xff garbage\n\x00")
    with pytest.raises(ValueError, match=r"raw.csv"):
        b.run_suite(tmp_path / "cut", **kwargs)


TINY_STUDY = """
name = "tiny"
runs = 2
methods = ["standard"]

[base]
n_steps = 2
n_iter = 30
n_burn = 5
lambda_target = 20.0
lambda_clutter = 40.0

[[settings]]
label = "only"
"""


def test_study_suite_recomputes_a_truncated_row(tmp_path):
    from smcmc.experiments.study import load_study

    (tmp_path / "tiny.toml").write_text(TINY_STUDY)
    study = load_study(str(tmp_path / "tiny.toml"))
    fresh = b.run_study_suite(tmp_path / "fresh", study)
    b.run_study_suite(tmp_path / "cut", study)
    raw = tmp_path / "cut" / "raw.csv"
    text = raw.read_text()
    raw.write_text(text[: len(text) - 40])
    said: list[str] = []
    again = b.run_study_suite(tmp_path / "cut", study, progress=said.append)
    assert any("incomplete" in s for s in said)
    assert len(again) == 2 and again.filter(like="machine_").notna().all().all()
    np.testing.assert_array_equal(again["mean_rmse"], fresh["mean_rmse"])
