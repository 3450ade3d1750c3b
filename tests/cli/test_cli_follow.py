"""``smcmc track --follow``: one JSON line per finished scan with the numbers of ``track``, from
a file, a growing file or stdin; checkpoints that resume where a run stopped; one-line errors."""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import smcmc
from smcmc import cli

MODEL = ["--lambda-target", "30", "--lambda-clutter", "100"]
ITERS = ["--n-iter", "60", "--n-burn", "10"]
N_ITER, N_BURN = 60, 10
TIMES = [10.0, 10.5, 11.25, 12.0, 13.5, 14.0]
ENV = {**os.environ, "PYTHONPATH": str(Path(smcmc.__file__).parents[1])}


def run(argv: list[str]) -> int:
    try:
        return cli.main(argv)
    except SystemExit as exc:
        return 0 if exc.code is None else int(exc.code)


@pytest.fixture(scope="module")
def scans() -> list[np.ndarray]:
    sc = smcmc.simulate(smcmc.ScenarioConfig(n_steps=len(TIMES), lambda_target=30.0,
                                             lambda_clutter=100.0), seed=8)
    out = list(sc.scans)
    out[2] = out[2][:0]  # an empty scan
    return out


def lines_of(scans, times=None, header=True) -> list[str]:
    """The input text: ``scan,x,y[,time]`` lines, an empty scan as ``k,,`` (``k,,,t``)."""
    out = [("scan,x,y,time" if times is not None else "scan,x,y")] if header else []
    for k, s in enumerate(scans):
        tail = "" if times is None else f",{times[k]!r}"
        if s.shape[0] == 0:
            out.append(f"{k},,{tail}")
        out += [f"{k},{float(x)!r},{float(y)!r}{tail}" for x, y in s]
    return [line + "\n" for line in out]


def write(path: Path, lines: list[str]) -> Path:
    path.write_text("".join(lines))
    return path


def reference(scans, times, method="standard", seed=0):
    """What ``track`` gives on the same scans, with the command line's model and prior."""
    config = smcmc.ScenarioConfig(lambda_target=30.0, lambda_clutter=100.0)
    return smcmc.track(
        scans=scans, model=config.model, prior_mean=config.prior_mean,
        prior_cov=config.prior_cov, times=times, method=method, seed=seed, n_iter=N_ITER,
        n_burn=N_BURN,
    )


def parse(out: str) -> list[dict]:
    return [json.loads(line) for line in out.strip().splitlines() if line]


def without_seconds(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k != "seconds"} for r in rows]


def follow(capsys, argv: list[str], stdin: str | None = None, monkeypatch=None) -> list[dict]:
    capsys.readouterr()
    if stdin is not None:
        monkeypatch.setattr(sys, "stdin", io.StringIO(stdin))
    assert run(["track", *MODEL, *ITERS, *argv]) == 0, capsys.readouterr().err
    return parse(capsys.readouterr().out)


@pytest.mark.parametrize("method", ["standard", "subsampled"])
def test_a_file_gives_one_line_per_scan_with_the_numbers_of_track(scans, tmp_path, capsys,
                                                                 method):
    path = write(tmp_path / "in.csv", lines_of(scans, TIMES))
    rows = follow(capsys, ["--follow", str(path), "--method", method])
    ref = reference(scans, np.array(TIMES), method)
    assert [r["scan"] for r in rows] == list(range(len(scans)))
    assert [r["time"] for r in rows] == TIMES
    assert [r["n_points"] for r in rows] == [s.shape[0] for s in scans]
    assert np.array_equal(np.array([r["estimate"] for r in rows]), ref.estimates)
    assert np.array_equal(np.array([r["covariance"] for r in rows]), ref.covariances)
    assert sum(r["evaluations"] for r in rows) == ref.likelihood_evaluations
    assert all(r["seconds"] > 0 for r in rows)
    assert ("D" in rows[0]) == (method == "subsampled")
    assert rows[2]["D" if method == "subsampled" else "n_points"] in (None, 0)


def test_stdin_without_times_header_or_empty_scan_marker(scans, capsys, monkeypatch):
    """Skipped scan indices are empty scans, as in a --scans table."""
    text = "".join(line for line in lines_of(scans, header=False) if ",," not in line)
    rows = follow(capsys, ["--follow", "-"], stdin=text, monkeypatch=monkeypatch)
    ref = reference(scans, None)
    assert [r["time"] for r in rows] == [None] * len(scans)
    assert np.array_equal(np.array([r["estimate"] for r in rows]), ref.estimates)
    assert rows[2]["n_points"] == 0


def test_several_targets_from_a_prior_table(tmp_path, capsys):
    sc = smcmc.simulate(smcmc.data.presets.preset("parallel", n_steps=3, lambda_target=30.0,
                                             lambda_clutter=100.0), seed=2)
    prior = tmp_path / "prior.csv"
    rows = ["x,y,vx,vy,var_x,var_y,var_vx,var_vy"] + [
        ",".join(repr(float(x)) for x in (*m, *np.diag(c)))
        for m, c in zip(sc.prior_mean, sc.prior_cov, strict=True)
    ]
    prior.write_text("\n".join(rows) + "\n")
    path = write(tmp_path / "in.csv", lines_of(sc.scans))
    got = follow(capsys, ["--follow", str(path), "--prior", str(prior)])
    assert np.shape(got[0]["estimate"]) == (2, 4)
    assert np.shape(got[0]["covariance"]) == (2, 4, 4)
    assert set(got[0]["acceptance"]) == {"joint", "block_draw", "refine"}


def _proc(argv: list[str], **kw) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "smcmc", "track", *MODEL, *ITERS, *argv],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV, **kw,
    )


def _readline(stream, timeout: float) -> str:
    """One line of ``stream`` within ``timeout`` seconds (``""`` if none came)."""
    box: list[str] = []
    t = threading.Thread(target=lambda: box.append(stream.readline()), daemon=True)
    t.start()
    t.join(timeout)
    return box[0] if box else ""


def test_a_scan_is_printed_as_soon_as_the_next_one_starts(scans):
    """Piped through: scan 0's line comes out while stdin is still open."""
    text = lines_of(scans, TIMES)
    p = _proc(["--follow", "-"], stdin=subprocess.PIPE)
    try:
        first = next(i for i, line in enumerate(text) if line.startswith("1,"))
        p.stdin.write("".join(text[: first + 1]))
        p.stdin.flush()
        line = _readline(p.stdout, 120.0)
        assert json.loads(line)["scan"] == 0
        p.stdin.write("".join(text[first + 1:]))
        p.stdin.close()
        rest = p.stdout.read()
        assert p.wait(60) == 0, p.stderr.read()
    finally:
        p.kill()
        p.wait()
    assert [r["scan"] for r in parse(rest)] == list(range(1, len(scans)))


def test_a_growing_file_is_followed_until_the_timeout(scans, tmp_path):
    text = lines_of(scans, TIMES)
    path = write(tmp_path / "grow.csv", text[:40])
    p = _proc(["--follow", str(path), "--follow-timeout", "3"])
    try:
        time.sleep(1.0)
        with open(path, "a") as f:
            for line in text[40:]:
                f.write(line)
            f.flush()
        out, err = p.communicate(timeout=120)
    finally:
        p.kill()
    assert p.returncode == 0, err
    rows = parse(out)
    ref = reference(scans, np.array(TIMES))
    assert np.array_equal(np.array([r["estimate"] for r in rows]), ref.estimates)


def test_a_regular_file_is_not_waited_for_by_default(scans, tmp_path, capsys):
    path = write(tmp_path / "in.csv", lines_of(scans[:2], TIMES[:2]))
    start = time.monotonic()
    assert len(follow(capsys, ["--follow", str(path)])) == 2
    assert time.monotonic() - start < 30


# --- checkpoints -----------------------------------------------------------------------------


@pytest.mark.parametrize("every", [1, 2])
def test_a_restart_from_the_checkpoint_prints_what_an_uninterrupted_run_would(
    scans, tmp_path, capsys, every
):
    full = lines_of(scans, TIMES)
    path = write(tmp_path / "in.csv", full)
    whole = follow(capsys, ["--follow", str(path), "--method", "subsampled"])
    ckpt = tmp_path / "run.ckpt"
    # Stopped after scan 3: the input so far held scans 0..3.
    cut = [line for line in full if not line.split(",")[0].isdigit() or int(
        line.split(",")[0]) <= 3]
    part = write(tmp_path / "part.csv", cut)
    argv = ["--method", "subsampled", "--checkpoint", str(ckpt), "--checkpoint-every",
            str(every)]
    first = follow(capsys, ["--follow", str(part), *argv])
    assert [r["scan"] for r in first] == [0, 1, 2, 3]
    assert smcmc.Tracker.load(ckpt).scans_done == 4  # saved at the end whatever N
    second = follow(capsys, ["--follow", str(path), *argv])
    assert [r["scan"] for r in second] == [4, 5]
    assert without_seconds(first + second) == without_seconds(whole)
    # Done: a third run has nothing left to print.
    assert follow(capsys, ["--follow", str(path), *argv]) == []


def test_a_killed_run_resumes_from_its_last_checkpoint(scans, tmp_path, capsys):
    full = lines_of(scans, TIMES)
    path = write(tmp_path / "in.csv", full)
    whole = without_seconds(follow(capsys, ["--follow", str(path)]))
    ckpt = tmp_path / "kill.ckpt"
    p = _proc(["--follow", "-", "--checkpoint", str(ckpt)], stdin=subprocess.PIPE)
    try:
        # Scans 0..3 and the first line of scan 4: four lines come out, then SIGKILL.
        n = max(i for i, line in enumerate(full) if line.startswith("3,")) + 2
        p.stdin.write("".join(full[:n]))
        p.stdin.flush()
        got = [_readline(p.stdout, 120.0) for _ in range(4)]
        p.send_signal(signal.SIGKILL)
        p.wait(30)
    finally:
        p.kill()
        p.wait()
    before = without_seconds(parse("".join(got)))
    assert [r["scan"] for r in before] == [0, 1, 2, 3]
    done = smcmc.Tracker.load(ckpt).scans_done  # 3 or 4: the kill may beat the last save
    assert done in (3, 4)
    after = without_seconds(follow(capsys, ["--follow", str(path), "--checkpoint", str(ckpt)]))
    assert [r["scan"] for r in after] == list(range(done, len(scans)))
    assert before[:done] + after == whole


def test_a_checkpoint_of_other_settings_or_input_is_refused(scans, tmp_path, capsys):
    path = write(tmp_path / "in.csv", lines_of(scans[:3], TIMES[:3]))
    ckpt = tmp_path / "c.ckpt"
    follow(capsys, ["--follow", str(path), "--checkpoint", str(ckpt)])
    for argv, frag in (
        (["--seed", "4"], "another seed"),
        (["--method", "subsampled"], "another method"),
        (["--lambda-clutter", "90"], "another model"),
        (["--proposal-var", "0.02"], "another options"),
    ):
        code = run(["track", *MODEL, *ITERS, "--follow", str(path), "--checkpoint", str(ckpt),
                    *argv])
        err = capsys.readouterr().err
        assert code == 2 and frag in err and err.startswith("smcmc: error: --checkpoint"), err
    other = write(tmp_path / "other.csv", lines_of(scans[1:4], TIMES[:3]))
    code = run(["track", *MODEL, *ITERS, "--follow", str(other), "--checkpoint", str(ckpt)])
    assert code == 2 and "differ from those the checkpoint" in capsys.readouterr().err
    short = write(tmp_path / "short.csv", lines_of(scans[:2], TIMES[:2]))
    code = run(["track", *MODEL, *ITERS, "--follow", str(short), "--checkpoint", str(ckpt)])
    assert code == 2 and "ends after 2 scans" in capsys.readouterr().err


# --- errors ----------------------------------------------------------------------------------


def error_of(capsys, argv: list[str], stdin: str | None = None, monkeypatch=None) -> str:
    capsys.readouterr()
    if stdin is not None:
        monkeypatch.setattr(sys, "stdin", io.StringIO(stdin))
    code = run(["track", *MODEL, *ITERS, *argv])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("smcmc: error: "), err
    return err[0]


HEAD = "scan,x,y,time\n0,1.0,2.0,1.0\n0,1.5,2.5,1.0\n"


@pytest.mark.parametrize(("text", "fragments"), [
    (HEAD + "1,abc,2.0,2.0\n", ["line 4", "x 'abc' is not a number"]),
    (HEAD + "1,nan,2.0,2.0\n", ["line 4", "x 'nan' is not finite"]),
    (HEAD + "1,1.0,inf,2.0\n", ["line 4", "y 'inf' is not finite"]),
    (HEAD + "1,1.0,2.0,0.5\n", ["line 4", "time 0.5 of scan 1 is not after", "increase"]),
    (HEAD + "1,1.0,2.0,1.0\n", ["line 4", "is not after"]),
    (HEAD + "0,1.0,2.0,1.5\n", ["line 4", "differs from the time"]),
    (HEAD + "2,1.0,2.0,2.0\n", ["line 4", "scan 1 has no line, so its time"]),
    (HEAD + "1,1.0,2.0,2.0\n0,1.0,2.0,3.0\n", ["line 5", "scan 0 after scan 1",
                                              "must not decrease"]),
    (HEAD + "1,1.0,2.0\n", ["line 4", "expected 4 fields"]),
    (HEAD + "1,1.0,,2.0\n", ["line 4", "x and y must both be numbers"]),
    (HEAD + "-1,1.0,2.0,2.0\n", ["line 4", "not a non-negative integer"]),
    (HEAD + "1.5,1.0,2.0,2.0\n", ["line 4", "not a non-negative integer"]),
    ("scan,x,y\n0,1,2\n40,1,2\n", ["line 3", "skips 39 scans"]),
    ("id,x,y\n0,1,2\n", ["line 1", "a header must be 'scan,x,y' or 'scan,x,y,time'"]),
    ("0,1,2,3,4\n", ["line 1", "expected 3 fields (scan,x,y) or 4"]),
])
def test_bad_input_is_one_line_naming_the_line(capsys, monkeypatch, text, fragments):
    msg = error_of(capsys, ["--follow", "-"], stdin=text, monkeypatch=monkeypatch)
    for frag in fragments:
        assert frag in msg, (frag, msg)
    assert "standard input" in msg


def test_the_scans_before_a_bad_line_are_printed(capsys, monkeypatch):
    monkeypatch.setattr(sys, "stdin", io.StringIO(HEAD + "1,1,1,2\n2,x,1,3\n"))
    assert run(["track", *MODEL, *ITERS, "--follow", "-"]) == 2
    captured = capsys.readouterr()
    assert [r["scan"] for r in parse(captured.out)] == [0, 1]
    assert "line 5" in captured.err


def test_bad_checkpoints_and_options_are_one_line(scans, tmp_path, capsys):
    path = write(tmp_path / "in.csv", lines_of(scans[:2], TIMES[:2]))
    bad = tmp_path / "bad.ckpt"
    bad.write_bytes(b"PK\x03\x04 not really a zip")
    msg = error_of(capsys, ["--follow", str(path), "--checkpoint", str(bad)])
    assert "bad.ckpt" in msg and "truncated or corrupt" in msg
    np.savez(tmp_path / "foreign.npz", x=np.arange(2))
    msg = error_of(capsys, ["--follow", str(path), "--checkpoint", str(tmp_path / "foreign.npz")])
    assert "foreign.npz" in msg and "not a tracker checkpoint" in msg
    for argv, frag in (
        (["--checkpoint", str(tmp_path / "x.ckpt")], "--checkpoint: applies only with --follow"),
        (["--follow-timeout", "2"], "--follow-timeout: applies only with --follow"),
        (["--follow", str(path), "--scans", str(path)], "--scans: does not apply with --follow"),
        (["--follow", str(path), "--compare", "delayed"], "--compare: does not apply"),
        (["--follow", str(path), "--follow-timeout", "-1"], "--follow-timeout must be"),
        (["--follow", "-", "--follow-timeout", "1"], "'-' reads until stdin closes"),
        (["--follow", str(path), "--checkpoint-every", "2"], "applies only with --checkpoint"),
        (["--follow", str(tmp_path / "nope.csv")], "nope.csv' does not exist"),
        (["--follow", str(path), "--n-particles", "10"], "--n-particles does not apply"),
        (["--follow", str(path), "--method", "subsampled", "--delta", "2"], "delta"),
    ):
        assert frag in error_of(capsys, argv), (frag, argv)


def test_a_point_outside_the_clutter_map_names_the_scan(tmp_path, capsys):
    cmap = tmp_path / "map.csv"
    cmap.write_text("# extent: -10 10 -10 10\n0.5,0.5\n0.5,0.5\n")
    path = write(tmp_path / "in.csv", ["scan,x,y\n", "0,1,1\n", "1,50,1\n"])
    capsys.readouterr()
    code = run(["track", "--lambda-target", "30", *ITERS, "--clutter-map", str(cmap),
                "--follow", str(path)])
    captured = capsys.readouterr()
    assert code == 2 and "scan 1 (line 3)" in captured.err, captured.err
    assert [r["scan"] for r in parse(captured.out)] == [0]
