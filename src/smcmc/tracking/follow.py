"""``smcmc track --follow FILE|-``: track points as they arrive, one JSON line per scan.

Input: text lines ``scan,x,y`` or ``scan,x,y,time``, one point a line, as a ``--scans`` CSV
table holds them:

- an optional header line (``scan,x,y`` or ``scan,x,y,time``); without one the first data
  line's field count says whether there is a time column; every line has the same fields;
- ``scan`` is the 0-based scan index, as in a ``--scans`` table: the lines of a scan are
  contiguous and the indices never decrease; an index that is skipped is a scan without
  points (more than :data:`MAX_GAP` skipped at once is refused as a likely typo);
- a scan without points can also be given explicitly as ``scan,,`` (``scan,,,time`` with a
  time column, which is then the only way to give an empty scan's time);
- ``time``, if present, is the same on every line of a scan and increases from scan to scan;
- blank lines and lines starting with ``#`` are ignored.

A scan is finished, filtered (:meth:`smcmc.Tracker.update`) and printed when the next scan's
first line arrives or the input ends: one JSON object per line (``scan``, ``time``,
``n_points``, ``estimate``, ``covariance``, ``seconds``, ``evaluations``, ``acceptance``
where the method has it and ``D`` where the method subsamples), stdout flushed after each.

``-`` reads standard input until it closes. A FILE is read to its end; with
``--follow-timeout S`` it is followed as it grows (polled every :data:`POLL_SECONDS` or
faster), until ``S`` seconds pass without a new byte. The default, 0, does not wait: a file
that does not grow is read once.

``--checkpoint PATH`` writes the tracker's checkpoint (:meth:`smcmc.Tracker.save`) after every
scan (every ``N`` with ``--checkpoint-every N``) and when the input ends. If PATH exists when
the command starts, the run continues from it: the scans it has done are read (and checked to
be the ones it saw, by a digest) but not filtered again nor printed, and the later scans give
the lines an uninterrupted run would have printed. The checkpoint must come from a run with
the same model, prior, method, options, iterations and seed.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import sys
import time as _time
from collections.abc import Iterator
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from smcmc.atomic import check_output_path
from smcmc.data.io import read_prior
from smcmc.tracking import inputs
from smcmc.tracking.checkpoint import _model_records, _seed_record
from smcmc.tracking.result import to_jsonable
from smcmc.tracking.streaming import Tracker
from smcmc.tracking.warm import warm_up

#: The most scans a jump in the scan index may skip (scans without points), as the empty
#: scans a ``--scans`` table may imply beyond its scans with points (:mod:`smcmc.data.io`).
MAX_GAP = 10
#: The longest sleep between two looks at a followed file that has not grown.
POLL_SECONDS = 0.05
#: The largest scan index accepted (that of ``--scans`` tables).
MAX_SCAN_INDEX = 10_000_000


# ----------------------------------------------------------------------------------------------
# Reading lines


def _lines_of_stream(stream: TextIO) -> Iterator[str]:
    while True:
        line = stream.readline()
        if not line:
            return
        yield line


def _lines_of_file(path: Path, timeout: float) -> Iterator[str]:
    """The lines of ``path``; at its end, wait up to ``timeout`` seconds for it to grow."""
    with open(path, encoding="utf-8", errors="replace", newline="") as f:
        partial = ""
        last_growth = _time.monotonic()
        while True:
            chunk = f.readline()
            if chunk:
                last_growth = _time.monotonic()
                partial += chunk
                if partial.endswith("\n"):
                    yield partial
                    partial = ""
                continue
            waited = _time.monotonic() - last_growth
            if timeout <= 0.0 or waited >= timeout:
                break
            _time.sleep(min(POLL_SECONDS, timeout - waited))
        if partial:
            yield partial


def input_lines(source: str, timeout: float) -> Iterator[str]:
    """The lines of ``source`` (``-``: standard input)."""
    if source == "-":
        return _lines_of_stream(sys.stdin)
    path = Path(source)
    if not path.exists():
        raise ValueError(f"--follow: {source!r} does not exist")
    if path.is_dir():
        raise ValueError(f"--follow: {source!r} is a folder, not a file")
    return _lines_of_file(path, timeout)


# ----------------------------------------------------------------------------------------------
# Parsing lines into scans


class Scan:
    """One finished scan of the input."""

    __slots__ = ("index", "line", "points", "time")

    def __init__(self, index: int, points: np.ndarray, time: float | None, line: int) -> None:
        self.index, self.points, self.time, self.line = index, points, time, line


def _number(text: str, what: str, where: str) -> float:
    try:
        val = float(text)
    except ValueError:
        raise ValueError(f"{where}: {what} {text!r} is not a number") from None
    if not math.isfinite(val):
        raise ValueError(f"{where}: {what} {text!r} is not finite")
    return val


def _scan_index(text: str, where: str) -> int:
    val = _number(text, "scan", where)
    if val < 0 or val != round(val):
        raise ValueError(f"{where}: scan {text!r} is not a non-negative integer")
    if val > MAX_SCAN_INDEX:
        raise ValueError(f"{where}: scan {text!r} is above {MAX_SCAN_INDEX}")
    return int(val)


HEADERS = {("scan", "x", "y"): False, ("scan", "x", "y", "time"): True}


def scans_of(lines: Iterator[str], source: str) -> Iterator[Scan]:
    """The scans of the input lines, each as soon as the next scan's first line arrives (the
    last one when the input ends); ``ValueError`` naming the line for bad input."""
    name = "standard input" if source == "-" else repr(source)
    timed: bool | None = None
    current: int | None = None
    xs: list[float] = []
    ys: list[float] = []
    scan_time: float | None = None
    first_line = 0
    last: Scan | None = None
    seen_data = False

    def finish() -> Scan:
        pts = np.column_stack([np.array(xs, dtype=np.float64), np.array(ys, dtype=np.float64)])
        return Scan(current, pts.reshape(-1, 2), scan_time, first_line)

    for lineno, raw in enumerate(lines, start=1):
        where = f"{name} line {lineno}"
        text = raw.strip()
        if not text or text.startswith("#"):
            continue
        fields = [f.strip() for f in text.split(",")]
        if not seen_data and timed is None:
            key = tuple(f.lower() for f in fields)
            if key in HEADERS:
                timed = HEADERS[key]
                continue
            try:
                float(fields[0])
            except ValueError:
                raise ValueError(
                    f"{where}: a header must be 'scan,x,y' or 'scan,x,y,time', got {text[:80]!r}"
                ) from None
        if timed is None:
            if len(fields) not in (3, 4):
                raise ValueError(
                    f"{where}: expected 3 fields (scan,x,y) or 4 (scan,x,y,time), got "
                    f"{len(fields)}: {text[:80]!r}"
                )
            timed = len(fields) == 4
        want = 4 if timed else 3
        if len(fields) != want:
            layout = "scan,x,y,time" if timed else "scan,x,y"
            raise ValueError(
                f"{where}: expected {want} fields ({layout}), got {len(fields)}: {text[:80]!r}"
            )
        seen_data = True
        idx = _scan_index(fields[0], where)
        t = _number(fields[3], "time", where) if timed else None
        if current is not None and idx < current:
            raise ValueError(
                f"{where}: scan {idx} after scan {current}: scan indices must not decrease "
                "(the lines of a scan are contiguous)"
            )
        if current is None or idx > current:
            if current is not None:
                last = finish()
                yield last
            start = 0 if last is None else last.index + 1
            if idx - start > MAX_GAP:
                raise ValueError(
                    f"{where}: scan {idx} after scan {start - 1} skips {idx - start} scans "
                    f"without points (at most {MAX_GAP} are taken as empty scans: a mistyped "
                    "scan index? Give empty scans as lines 'scan,,')"
                )
            for gap in range(start, idx):
                if timed:
                    raise ValueError(
                        f"{where}: scan {gap} has no line, so its time is unknown (give it as "
                        f"a line '{gap},,,time')"
                    )
                last = Scan(gap, np.empty((0, 2)), None, lineno)
                yield last
            if timed and last is not None and last.time is not None and not t > last.time:
                raise ValueError(
                    f"{where}: time {fields[3]} of scan {idx} is not after scan "
                    f"{last.index}'s time {last.time!r}: time stamps must increase from scan "
                    "to scan"
                )
            current, xs, ys, scan_time, first_line = idx, [], [], t, lineno
        elif timed and t != scan_time:
            raise ValueError(
                f"{where}: time {fields[3]} differs from the time {scan_time!r} of scan "
                f"{idx}'s earlier lines (one time stamp a scan)"
            )
        fx, fy = fields[1], fields[2]
        if fx == "" and fy == "":
            continue  # an empty scan's marker (or nothing more for this scan)
        if fx == "" or fy == "":
            raise ValueError(f"{where}: x and y must both be numbers (or both empty for a scan "
                             f"without points), got {text[:80]!r}")
        xs.append(_number(fx, "x", where))
        ys.append(_number(fy, "y", where))
    if current is not None:
        yield finish()


# ----------------------------------------------------------------------------------------------
# The command


def _digest_update(h: Any, scan: Scan) -> None:
    h.update(f"{scan.index}|{scan.time!r}|{scan.points.shape[0]}|".encode())
    h.update(np.ascontiguousarray(scan.points, dtype=np.float64).tobytes())


def scan_line(up: Any, index: int) -> str:
    """The JSON line of one finished scan."""
    out: dict[str, Any] = {
        "scan": index,
        "time": up.time,
        "n_points": up.n_points,
        "estimate": up.mean,
        "covariance": up.cov,
        "seconds": up.seconds,
        "evaluations": up.diagnostics.get("evaluations"),
    }
    if "acceptance" in up.diagnostics:
        out["acceptance"] = up.diagnostics["acceptance"]
    if "subsample_fraction" in up.diagnostics:
        out["D"] = up.diagnostics["subsample_fraction"]
    return json.dumps(to_jsonable(out, strict=True))


#: The options of ``track`` that ``--follow`` does not take, with why.
_NOT_WITH_FOLLOW = (
    ("scans", "--scans", "the points come from --follow"),
    ("truth", "--truth", "a followed stream has no truth"),
    ("scenario_seed", "--scenario-seed", "nothing is simulated"),
    ("compare", "--compare", "one method follows the input"),
    ("plot", "--plot", "the output is one JSON line per scan"),
    ("n_steps", "--n-steps", "the input's end ends the run"),
)


def check_follow_arguments(args: argparse.Namespace) -> None:
    """``--follow-timeout``, ``--checkpoint`` and ``--checkpoint-every`` need ``--follow``,
    which takes neither of :data:`_NOT_WITH_FOLLOW`."""
    if args.follow is None:
        for attr, flag in (("follow_timeout", "--follow-timeout"),
                           ("checkpoint", "--checkpoint"),
                           ("checkpoint_every", "--checkpoint-every")):
            if getattr(args, attr, None) is not None:
                raise ValueError(f"{flag}: applies only with --follow")
        return
    for attr, flag, why in _NOT_WITH_FOLLOW:
        if getattr(args, attr, None) is not None:
            raise ValueError(f"{flag}: does not apply with --follow ({why})")
    if args.follow_timeout is not None:
        if not math.isfinite(args.follow_timeout) or args.follow_timeout < 0:
            raise ValueError(
                f"--follow-timeout must be a non-negative number of seconds, got "
                f"{args.follow_timeout:g}"
            )
        if args.follow == "-":
            raise ValueError("--follow-timeout: applies to a FILE; '-' reads until stdin closes")
    if args.checkpoint_every is not None and args.checkpoint_every < 1:
        raise ValueError(f"--checkpoint-every must be at least 1, got {args.checkpoint_every}")
    if args.checkpoint_every is not None and args.checkpoint is None:
        raise ValueError("--checkpoint-every: applies only with --checkpoint")


def _setup(args: argparse.Namespace) -> tuple[Any, Any, Any, int]:
    """Model, prior mean and covariance, ``K``: as ``track`` builds them for a ``--scans``
    table (``--prior`` rows set ``K``)."""
    given = inputs.scenario_given(args)
    if args.prior is not None:
        inputs.reject_given(
            args, ["prior_mean", "prior_cov", "initial_state"],
            "cannot be combined with --prior, whose table gives every target's prior mean and "
            "covariance",
        )
    prior = None if args.prior is None else read_prior(args.prior, flag="--prior")
    k = 1 if prior is None else prior[0].shape[0]
    why = (
        f"the --prior table gives K = {k} target(s)" if prior is not None
        else "without --prior one target is tracked (a --prior table gives one row per target)"
    )
    given = inputs.per_target_values(given, k, why)
    config = inputs.track_config(given, prior)
    mean = config.prior_mean if args.prior_mean is None else args.prior_mean
    return config.model, mean, config.prior_cov, k


def _same_run(tracker: Any, fresh: Any) -> str | None:
    """The first setting in which a loaded tracker differs from the command's, or ``None``."""
    pairs = (
        ("method", tracker.method, fresh.method),
        ("options", to_jsonable(tracker.options), to_jsonable(fresh.options)),
        ("n_iter", tracker.n_iter, fresh.n_iter),
        ("n_burn", tracker.n_burn, fresh.n_burn),
        ("seed", _seed_record(tracker.seed), _seed_record(fresh.seed)),
        ("model", _model_records(tracker.model), _model_records(fresh.model)),
        ("prior mean", tracker.prior_mean.tolist(), fresh.prior_mean.tolist()),
        ("prior covariance", tracker.prior_cov.tolist(), fresh.prior_cov.tolist()),
    )
    for what, a, b in pairs:
        if a != b:
            return what
    return None


def run_follow(args: argparse.Namespace) -> int:
    """Run ``smcmc track --follow`` (module docstring)."""
    check_follow_arguments(args)
    inputs.reject_unused_options(args, [args.method])
    model, mean, cov, k = _setup(args)
    inputs.check_methods_track_targets(args, k)
    opts = inputs.given_method_options(args.method, args)
    iters = inputs.iteration_options(args)
    tracker = Tracker(model, mean, cov, method=args.method, seed=args.seed, **iters, **opts)
    ckpt = None if args.checkpoint is None else Path(args.checkpoint)
    every = args.checkpoint_every or 1
    done_digest = None
    if ckpt is not None:
        check_output_path(ckpt, "--checkpoint")
        if ckpt.exists():
            loaded = Tracker.load(ckpt)
            differs = _same_run(loaded, tracker)
            if differs is not None:
                raise ValueError(
                    f"--checkpoint {str(ckpt)!r}: written by a run with another {differs}; "
                    "continue it with the same options, or give another --checkpoint"
                )
            done_digest = loaded.meta.get("input_sha256")
            tracker = loaded
    resume_at = tracker.scans_done
    warm_up(args.method, opts, measurement=model.measurement)
    timeout = 0.0 if args.follow_timeout is None else float(args.follow_timeout)
    digest = hashlib.sha256()
    seen = 0
    saved_at = resume_at
    out = sys.stdout

    def save() -> None:
        tracker.save(ckpt, meta={"input_sha256": digest.hexdigest(), "scans": tracker.scans_done})

    for scan in scans_of(input_lines(args.follow, timeout), args.follow):
        seen = scan.index + 1
        if scan.index < resume_at:
            _digest_update(digest, scan)
            continue
        if scan.index == resume_at and resume_at > 0 and digest.hexdigest() != done_digest:
            raise ValueError(
                f"--checkpoint {str(ckpt)!r}: the input's first {resume_at} scans differ from "
                "those the checkpoint has filtered; give the same input, or another --checkpoint"
            )
        try:
            up = tracker.update(scan.points, scan.time)
        except ValueError as exc:
            raise ValueError(f"scan {scan.index} (line {scan.line}): {exc}") from None
        _digest_update(digest, scan)
        out.write(scan_line(up, scan.index) + "\n")
        out.flush()
        if ckpt is not None and tracker.scans_done - saved_at >= every:
            save()
            saved_at = tracker.scans_done
    if seen < resume_at:
        raise ValueError(
            f"--checkpoint {str(ckpt)!r}: the input ends after {seen} scans, before the "
            f"{resume_at} the checkpoint has filtered; give the same input, or another "
            "--checkpoint"
        )
    if seen == resume_at and resume_at > 0 and digest.hexdigest() != done_digest:
        raise ValueError(
            f"--checkpoint {str(ckpt)!r}: the input's {resume_at} scans differ from those the "
            "checkpoint has filtered; give the same input, or another --checkpoint"
        )
    if ckpt is not None and (tracker.scans_done != saved_at or not ckpt.exists()):
        save()
    return 0
