"""The ``track`` and ``simulate`` commands' inputs, assembled from their parsed arguments.

What the commands and ``track --follow`` (:mod:`smcmc.tracking.follow`) share between parsing
and running: the scenario options as flags (:data:`SCENARIO_OPTIONS`, every
:class:`~smcmc.data.scenario.ScenarioConfig` field a flag), the scenario, model and prior built
from them, the scans, priors, truth and clutter maps read from their files, the method options
and iterations given, and the checks that are made before any work. The library's errors are
rewritten here to name the flag the user gave (``--prior: ...``, ``--lambda-target: ...``), so
that every error of a command says which option is wrong.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import inspect
import re
import zipfile
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from smcmc import limits
from smcmc.data import presets
from smcmc.data.io import load_scenario, read_prior, read_scans, read_truth
from smcmc.data.scenario import ScenarioConfig, simulate
from smcmc.filters import all_options, declared_options, methods
from smcmc.filters.bootstrap import DEFAULT_N_PARTICLES
from smcmc.models.base import STATE_DIM
from smcmc.models.clutter_map import ClutterMap
from smcmc.tracking.batch import MULTI_TARGET_METHODS, track
from smcmc.tracking.problem import n_targets_of

# ----------------------------------------------------------------------------------------------
# Argument types: they raise ArgumentTypeError, which argparse reports as
# "argument --opt: <message>", so the user sees which option is wrong.


def _numbers(text: str) -> list[float]:
    parts = [p for p in re.split(r"[,\s]+", text.strip()) if p]
    if not parts:
        raise argparse.ArgumentTypeError("expected comma-separated numbers, got nothing")
    out = []
    for p in parts:
        try:
            out.append(float(p))
        except ValueError:
            raise argparse.ArgumentTypeError(f"{p!r} is not a number") from None
    return out


def vector_type(n: int) -> Callable[[str], np.ndarray]:
    """The argument type of a vector of ``n`` comma-separated numbers."""

    def parse(text: str) -> np.ndarray:
        vals = _numbers(text)
        if len(vals) != n:
            raise argparse.ArgumentTypeError(f"expected {n} comma-separated numbers, got {text!r}")
        return np.array(vals)

    return parse


def meas_cov_type(text: str) -> np.ndarray:
    """The argument type of a 2 x 2 covariance: ``sigma_z^2``, ``xx,xy,yy`` or the full 4."""
    vals = _numbers(text)
    if len(vals) == 1:
        return np.diag([vals[0], vals[0]])  # not vals[0] * eye: inf * 0 would warn and be NaN
    if len(vals) == 3:
        xx, xy, yy = vals
        return np.array([[xx, xy], [xy, yy]])
    if len(vals) == 4:
        return np.array(vals).reshape(2, 2)
    raise argparse.ArgumentTypeError(
        f"expected 1 (sigma_z^2), 3 (xx,xy,yy) or 4 (full 2x2) numbers, got {len(vals)}"
    )


def state_cov_type(text: str) -> np.ndarray:
    """The argument type of a 4 x 4 covariance: its diagonal, or the full 16 numbers."""
    vals = _numbers(text)
    if len(vals) == STATE_DIM:
        return np.diag(vals)
    if len(vals) == STATE_DIM**2:
        return np.array(vals).reshape(STATE_DIM, STATE_DIM)
    raise argparse.ArgumentTypeError(
        f"expected {STATE_DIM} (diagonal) or {STATE_DIM**2} (full 4x4) numbers, got {len(vals)}"
    )


# ----------------------------------------------------------------------------------------------
# Scenario options, shared by `simulate` and `track`


@dataclass(frozen=True)
class _Option:
    """A :class:`~smcmc.data.scenario.ScenarioConfig` field as a command-line option."""

    field: str
    flag: str
    type: Callable[[str], Any]
    metavar: str
    help: str


#: Every ScenarioConfig field as a command-line option (field, flag, type, metavar, help).
#: Their defaults are None, so that a run knows which ones the user really gave.
SCENARIO_OPTIONS: tuple[_Option, ...] = (
    _Option("n_steps", "--n-steps", int, "T", "number of scans T"),
    _Option("dt", "--dt", float, "TS", "sampling interval T_s"),
    _Option("sigma_x", "--sigma-x", float, "S", "process noise intensity sigma_x"),
    _Option("lambda_target", "--lambda-target", float, "L", "mean target points per scan"),
    _Option("lambda_clutter", "--lambda-clutter", float, "L", "mean clutter points per scan"),
    _Option("clutter_area", "--clutter-area", float, "A", "area A_C of the clutter square"),
    _Option("clutter_center", "--clutter-center", vector_type(2), "X,Y", "centre of the clutter"),
    _Option(
        "meas_cov",
        "--meas-cov",
        meas_cov_type,
        "V[,..]",
        "measurement covariance Sigma: 1 number (sigma_z^2 I), 3 (xx,xy,yy) or 4 (full)",
    ),
    _Option(
        "initial_state",
        "--initial-state",
        vector_type(STATE_DIM),
        "X,Y,VX,VY",
        "true x_0, one interval before the first scan; also the default prior mean",
    ),
    _Option(
        "prior_cov",
        "--prior-cov",
        state_cov_type,
        "V[,..]",
        "prior covariance of x_0: 4 numbers (diagonal) or 16 (full 4x4)",
    ),
)


#: The scenario options that ``track`` takes once per target (``nargs="+"``): one value for
#: every target, or ``K`` values, one per target (``K`` the rows of ``--prior``).
PER_TARGET_FIELDS = ("lambda_target", "meas_cov")


def scenario_given(args: argparse.Namespace) -> dict[str, Any]:
    """The scenario options the user gave, as ScenarioConfig keyword arguments (the clutter
    map read from its file)."""
    given = {
        o.field: getattr(args, o.field)
        for o in SCENARIO_OPTIONS
        if getattr(args, o.field) is not None
    }
    if getattr(args, "clutter_map", None) is not None:
        given["clutter_map"] = _read_clutter_map(args.clutter_map)
    return given


def _read_clutter_map(path: str) -> ClutterMap:
    try:
        return ClutterMap.from_file(path)
    except ValueError as exc:
        raise ValueError(f"--clutter-map: {exc}") from None


def flag_of(field: str) -> str:
    """The flag that sets the config field ``field``."""
    return {o.field: o.flag for o in SCENARIO_OPTIONS}.get(field, "--" + field.replace("_", "-"))


def scenario_config(given: dict[str, Any]) -> ScenarioConfig:
    """``ScenarioConfig(**given)``, an error about a field the map fixes naming its flag."""
    try:
        return ScenarioConfig(**given)
    except ValueError as exc:
        msg = str(exc)
        field = msg.split(":", 1)[0]
        if "clutter_map" in given and "does not apply with a clutter_map" in msg:
            raise ValueError(
                f"{flag_of(field)}: does not apply with --clutter-map, which fixes it"
            ) from None
        raise


def reject_given(args: argparse.Namespace, fields: Sequence[str], reason: str) -> None:
    """``ValueError`` naming the flags of ``fields`` that were given, and ``reason``."""
    flags = {o.field: o.flag for o in SCENARIO_OPTIONS} | {
        "prior_mean": "--prior-mean",
        "scenario_seed": "--scenario-seed",
        "clutter_map": "--clutter-map",
        "truth": "--truth",
        "prior": "--prior",
    }
    given = [flags.get(f, f) for f in fields if getattr(args, f, None) is not None]
    if given:
        raise ValueError(f"{', '.join(given)}: {reason}")


# ----------------------------------------------------------------------------------------------
# smcmc simulate


#: Preset keywords whose errors name them, as the flags that give them.
_PRESET_FLAGS = {"n_targets": "--targets", "separation": "--separation", "angle": "--angle"}


def simulate_config(args: argparse.Namespace) -> ScenarioConfig:
    """The scenario of ``simulate``: a preset with the options given, or the options alone."""
    given = scenario_given(args)
    only = {"separation": "parallel", "angle": "crossing"}
    for name, preset in only.items():
        if getattr(args, name) is not None and args.preset != preset:
            raise ValueError(f"--{name}: applies only with --preset {preset}")
    if args.preset is None:
        if args.n_targets is not None and args.n_targets != 1:
            if args.n_targets < 1:
                raise ValueError(f"--targets must be a positive integer, got {args.n_targets}")
            raise ValueError(
                f"--targets {args.n_targets}: several targets need --preset parallel or swarm "
                "(or crossing, for 2), which place them; without a preset the scenario has one "
                "target"
            )
        return scenario_config(given)
    if "initial_state" in given:
        raise ValueError("--initial-state: does not apply with --preset, which places the targets")
    params: dict[str, Any] = dict(given)
    for name in _PRESET_FLAGS:
        if getattr(args, name) is not None:
            params[name] = getattr(args, name)
    if args.preset == "swarm":
        params["layout_seed"] = args.seed
    try:
        return presets.preset(args.preset, **params)
    except ValueError as exc:
        msg = str(exc)
        field = re.split(r"[\s:\[]", msg, maxsplit=1)[0]
        if field in _PRESET_FLAGS:
            raise ValueError(f"{_PRESET_FLAGS[field]}: {msg}") from None
        if "clutter_map" in given and "does not apply with a clutter_map" in msg:
            raise ValueError(
                f"{flag_of(field)}: does not apply with --clutter-map, which fixes it"
            ) from None
        raise


# ----------------------------------------------------------------------------------------------
# smcmc track


#: Which command-line options each method accepts, as (track keyword, namespace attribute),
#: derived from the methods' declared options (:mod:`smcmc.options`). Only these are passed to
#: ``track`` for that method, and only when given, so the library's defaults apply otherwise.
METHOD_OPTIONS: dict[str, tuple[tuple[str, str], ...]] = {
    m: tuple((o.name, o.name) for o in declared_options(m)) for m in methods()
}


def track_default(name: str) -> Any:
    """The default of :func:`smcmc.track`'s argument ``name``."""
    return inspect.signature(track).parameters[name].default


@dataclass(frozen=True)
class TrackInput:
    """The problem to track: ``track`` keyword arguments, plus what the output needs."""

    data: dict[str, Any]
    scans: tuple[np.ndarray, ...]
    source: str
    #: The number of targets ``K`` the model tracks.
    n_targets: int = 1


def _is_scenario_archive(path: Path) -> bool:
    if path.suffix.lower() != ".npz" or not path.is_file():
        return False
    try:
        with np.load(path, allow_pickle=False) as f:
            return "model" in f.files
    except (OSError, ValueError, zipfile.BadZipFile):
        return False  # read_scans will say what is wrong with the file


def track_input(args: argparse.Namespace) -> TrackInput:
    """The problem ``track`` runs on: a simulated scenario (one target), a scenario archive
    (its ``K`` targets), or a scans table with the model options and a prior (``K`` the rows
    of ``--prior``, one target without it). Every disagreement about ``K`` names its flags."""
    given = scenario_given(args)
    if args.prior is not None:
        # --initial-state is the prior mean only with --scans (the truth's x_0 otherwise).
        reject_given(
            args,
            ["prior_mean", "prior_cov", *(["initial_state"] if args.scans is not None else [])],
            "cannot be combined with --prior, whose table gives every target's prior mean and "
            "covariance",
        )
    prior = None if args.prior is None else read_prior(args.prior, flag="--prior")
    truth = None if args.truth is None else read_truth(args.truth, "--truth")
    if args.scans is None:
        reject_given(
            args, ["truth"], "applies only with --scans; a simulated scenario has its own"
        )
        why = "the simulated scenario has one target (give --scans for several)"
        _check_prior_targets(prior, 1, why)
        given = per_target_values(given, 1, why)
        seed = 0 if args.scenario_seed is None else args.scenario_seed
        scenario = simulate(track_config(given, None), seed)
        if args.prior_mean is not None:
            scenario = dataclasses.replace(scenario, prior_mean=args.prior_mean)
        if prior is not None:
            scenario = dataclasses.replace(scenario, prior_mean=prior[0][0], prior_cov=prior[1][0])
        return TrackInput({"scenario": scenario}, scenario.scans, f"simulated, seed {seed}")

    reject_given(args, ["scenario_seed"], "applies only without --scans")
    path = Path(args.scans)
    if _is_scenario_archive(path):
        # The archive fixes model and prior; silently ignoring options would mislead.
        reject_given(
            args,
            [*given, "prior_mean"],
            f"cannot be combined with the scenario archive {str(path)!r}, which holds its own "
            "model and prior",
        )
        with _naming_file(path):
            scenario = load_scenario(path)
        k = n_targets_of(scenario.model)
        why = f"the scenario archive {str(path)!r} holds K = {k} target(s)"
        _check_prior_targets(prior, k, why)
        _check_truth_targets(truth, k, why)
        if prior is not None:
            # A one-target archive's prior is (4,) and (4, 4).
            means, covs = prior if k > 1 else (prior[0][0], prior[1][0])
            scenario = dataclasses.replace(scenario, prior_mean=means, prior_cov=covs)
        data: dict[str, Any] = {"scenario": scenario}
        if truth is not None:
            data["truth"] = truth
        return TrackInput(data, scenario.scans, _source(str(path), k), k)

    k = 1 if prior is None else prior[0].shape[0]
    why = (
        f"the --prior table gives K = {k} target(s)" if prior is not None
        else "without --prior one target is tracked (a --prior table gives one row per target)"
    )
    _check_truth_targets(truth, k, why)
    given = per_target_values(given, k, why)
    # Building the config validates every option and names the one that is wrong.
    config = track_config(given, prior)
    try:
        with _naming_file(path):
            scan_data = read_scans(path, n_scans=given.get("n_steps"))
    except ValueError as exc:
        # read_scans calls it n_scans; here the user set it with --n-steps.
        if str(exc).startswith("n_scans "):
            raise ValueError(f"--n-steps: {exc}") from None
        raise
    data = {
        "scans": scan_data.scans,
        "model": config.model,
        "prior_mean": config.prior_mean if args.prior_mean is None else args.prior_mean,
        "prior_cov": config.prior_cov,
        "times": scan_data.times,
        "truth": truth,
    }
    if config.clutter_map is not None:
        _check_map_covers(config.clutter_map, scan_data.scans, args.clutter_map)
    return TrackInput(data, scan_data.scans, _source(str(path), k), k)


def _source(path: str, k: int) -> str:
    return path if k == 1 else f"{path}, {k} targets"


def _check_prior_targets(prior: tuple[np.ndarray, np.ndarray] | None, k: int, why: str) -> None:
    if prior is not None and prior[0].shape[0] != k:
        raise ValueError(
            f"--prior: the table holds {prior[0].shape[0]} row(s), one per target, but {why}"
        )


def _check_truth_targets(truth: np.ndarray | None, k: int, why: str) -> None:
    if truth is None:
        return
    got = truth.shape[1] if truth.ndim == 3 else 1
    if got != k:
        raise ValueError(
            f"--truth: the table holds the states of {got} target(s), but {why}"
        )


def per_target_values(given: dict[str, Any], k: int, why: str) -> dict[str, Any]:
    """``given`` with the lists of :data:`PER_TARGET_FIELDS` as one value (one given) or as an
    array of ``k`` (``k`` given); another count is an error naming the flag and ``why``."""
    out = dict(given)
    for field in PER_TARGET_FIELDS:
        vals = out.get(field)
        if not isinstance(vals, list):
            continue
        if len(vals) == 1:
            out[field] = vals[0]
        elif len(vals) == k:
            out[field] = np.array(vals)
        else:
            raise ValueError(
                f"{flag_of(field)}: got {len(vals)} values, neither one (for every target) nor "
                f"one per target: {why}"
            )
    return out


#: A message about a config field (``lambda_target[1] must ...``, ``meas_cov: ...``).
_FIELD_MESSAGE = re.compile(r"^(\w+)(\[\d+\])?[\s:]")


def track_config(
    given: dict[str, Any], prior: tuple[np.ndarray, np.ndarray] | None
) -> ScenarioConfig:
    """The config of ``track``'s model: the options given, with ``K`` targets the rows of
    ``--prior`` (their means the initial states, their covariances the priors). An error
    about a field names its flag."""
    if prior is not None:
        means, covs = prior
        if means.shape[0] == 1:
            given = {**given, "initial_state": means[0], "prior_cov": covs[0]}
        else:
            given = {
                **given, "n_targets": means.shape[0], "initial_states": means, "prior_cov": covs,
            }
    try:
        return scenario_config(given)
    except ValueError as exc:
        msg = str(exc)
        m = _FIELD_MESSAGE.match(msg)
        field = None if m is None else m.group(1)
        if msg.startswith("--") or field is None:
            raise
        if field in ("initial_states", "prior_cov") and prior is not None:
            raise ValueError(f"--prior: {msg}") from None
        if field in {o.field for o in SCENARIO_OPTIONS}:
            raise ValueError(f"{flag_of(field)}: {msg}") from None
        raise


def _check_map_covers(cmap: ClutterMap, scans: Sequence[np.ndarray], path: str) -> None:
    """The map must cover every point: it says nothing about the clutter elsewhere. Checked
    here, before any tracking, to name the flag and the scan."""
    for k, s in enumerate(scans):
        try:
            cmap.evaluate(s[:, 0], s[:, 1])
        except ValueError as exc:
            reason = str(exc).removeprefix("clutter_map: ")
            raise ValueError(
                f"--clutter-map {path!r}: does not cover the scans: {reason} (scan {k})"
            ) from None


@contextlib.contextmanager
def _naming_file(path: Path) -> Iterator[None]:
    """Make sure an error while reading ``path`` says which file it was about.

    Some parser errors (pandas' ``EmptyDataError``, ``ParserError``) are ValueErrors that
    ``read_scans`` passes on unchanged, without the file name.
    """
    try:
        yield
    except ValueError as exc:
        msg = str(exc)
        if str(path) not in msg and not msg.startswith("n_scans "):
            raise ValueError(f"--scans {str(path)!r}: {msg}") from None
        raise


def given_method_options(method: str, args: argparse.Namespace) -> dict[str, Any]:
    """The options of ``method`` the command line gave, as :func:`smcmc.track` keywords."""
    return {
        kw: getattr(args, attr)
        for kw, attr in METHOD_OPTIONS.get(method, ())
        if getattr(args, attr) is not None
    }


#: The flag of every method option's namespace attribute (``--no-cache`` for ``cache``).
_FLAGS = {o.name: o.cli_flag for o in all_options().values()}


def reject_unused_options(args: argparse.Namespace, method_names: Sequence[str]) -> None:
    """A method option that none of the methods run takes is a mistake, not a no-op."""
    used = {attr for m in method_names for _, attr in METHOD_OPTIONS.get(m, ())}
    every = {attr for rows in METHOD_OPTIONS.values() for _, attr in rows}
    for attr in sorted(every - used):
        if getattr(args, attr, None) is not None:
            flag = _FLAGS.get(attr, "--" + attr.replace("_", "-"))
            raise ValueError(f"{flag} does not apply to method(s) {', '.join(method_names)}")


def iteration_options(args: argparse.Namespace) -> dict[str, Any]:
    """``n_iter`` and ``n_burn`` as given (``--n-iter`` alone keeps the default proportion)."""
    out: dict[str, Any] = {}
    if args.n_iter is not None:
        out["n_iter"] = args.n_iter
    if args.n_burn is not None:
        out["n_burn"] = args.n_burn
    elif args.n_iter is not None and args.n_iter > 0:
        # Keep track's default burn-in proportion, so that --n-iter alone is never rejected.
        out["n_burn"] = args.n_iter * track_default("n_burn") // track_default("n_iter")
    return out


def check_methods_track_targets(args: argparse.Namespace, k: int) -> None:
    """With ``K > 1`` targets every method run must be one of ``MULTI_TARGET_METHODS``."""
    if k == 1:
        return
    allowed = ", ".join(sorted(MULTI_TARGET_METHODS))
    for flag, names in (("--method", [args.method]), ("--compare", args.compare or [])):
        for m in names:
            if m not in MULTI_TARGET_METHODS:
                raise ValueError(
                    f"{flag} {m}: tracks one target, and the input has K = {k} targets; use one "
                    f"of: {allowed}"
                )


def check_track_memory(
    inp: TrackInput, method_names: Sequence[str], args: argparse.Namespace,
    iters: dict[str, Any], plot: bool,
) -> None:
    """Every method's run and the figure against the memory limit, before the first run.

    The copies of the scans are freed after each run, so the largest counts; the results
    (particles, per-move records) are kept side by side, so they add up.
    """
    n_points = [s.shape[0] for s in inp.scans]
    n_iter = iters.get("n_iter", track_default("n_iter"))
    n_burn = iters.get("n_burn", track_default("n_burn"))
    data: list[limits.Need] = []
    kept: list[limits.Need] = []
    for m in method_names:
        opts = {"n_particles": DEFAULT_N_PARTICLES, **given_method_options(m, args)}
        needs = limits.track_needs(n_points, m, n_iter, n_burn, opts, n_targets=inp.n_targets)
        scans = [n for n in needs if n.name == "scans"]
        if sum(n.nbytes for n in scans) > sum(n.nbytes for n in data):
            data = scans
        kept += [n for n in needs if n.name != "scans"]
    limits.check_memory("tracking", [*data, *kept, *(limits.plot_needs(n_points) if plot else [])])
