"""``track``: the one entry point to every filter, and the result it returns.

The Python layer validates and prepares arrays; the compiled kernels in :mod:`smcmc.kernels`
trust what they get. Each scan draws its randomness from its own child seed stream
(:mod:`smcmc.seeds`), so a result depends only on the seed, never on what ran before it.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from smcmc import _validation as v
from smcmc import limits, seeds
from smcmc.kalman import kalman_scan
from smcmc.kernels.pf import bootstrap_scan
from smcmc.kernels.screened import (
    GUARD_BIMODAL,
    GUARD_FEW_POINTS,
    GUARD_STAGE2,
    ScreenConfig,
    screened_scan,
)
from smcmc.kernels.smcmc import PaperConfig, standard_scan, subsampled_scan
from smcmc.kernels.subsample import BOUND_MODES
from smcmc.metrics import position_rmse, subsample_fraction
from smcmc.models import STATE_DIM, TrackingModel
from smcmc.scenario import Scenario

#: Default refinement random-walk covariance, ``Sigma_q = 0.01 I`` (paper, Section "Parameters").
DEFAULT_PROPOSAL_VAR = 0.01
#: Default particle count of the bootstrap filter.
DEFAULT_N_PARTICLES = 500


@dataclass(frozen=True)
class Problem:
    """Validated inputs of a tracking run: what every method needs, as kernel-ready arrays."""

    model: TrackingModel
    zx: tuple[np.ndarray, ...]
    zy: tuple[np.ndarray, ...]
    prior_mean: np.ndarray
    prior_cov: np.ndarray
    dts: np.ndarray
    truth: np.ndarray | None

    @property
    def n_steps(self) -> int:
        return len(self.zx)

    @property
    def n_points(self) -> np.ndarray:
        return np.array([z.shape[0] for z in self.zx], dtype=np.int64)

    def motion_matrices(self, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``A``, ``chol(Q)`` and ``Q^{-1}`` of the interval before scan ``k`` (0-based)."""
        return _motion_matrices(self.model, float(self.dts[k]))

    def points(self, k: int) -> np.ndarray:
        return np.column_stack([self.zx[k], self.zy[k]])


def _motion_matrices(model: TrackingModel, dt: float):
    a = model.motion.transition_matrix(dt)
    q = model.motion.noise_covariance(dt)
    return a, np.linalg.cholesky(q), np.linalg.inv(q)


@dataclass(frozen=True)
class TrackResult:
    """What a filter run returns.

    Attributes
    ----------
    method : str
    estimates : ndarray (T, 4)
        Posterior mean of ``x_k`` per scan (for the MCMC methods, the mean of the kept samples).
    covariances : ndarray (T, 4, 4)
        Posterior covariance per scan (sample covariance of the kept samples for MCMC).
    particles : ndarray (T, N_p, 4) or None
        Every scan's samples: the ``N - N_burn`` kept chain states for the MCMC methods, the
        resampled particles for the bootstrap filter, ``None`` for the Kalman filter.
    truth : ndarray (T, 4) or None
    rmse : ndarray (T,) or None
        Position RMSE per scan: square root of the mean over x and y of the squared error.
    n_points : ndarray (T,)
        ``M_k`` per scan.
    likelihood_evaluations : int
        Terms ``l_i`` really evaluated (cached values reused are not counted again).
    subsample_fraction : float
        The paper's ``D``; 1.0 for full-data methods.
    acceptance : dict
        Acceptance rate per move type (``"joint"``, ``"refine"``), empty for non-MCMC methods.
    seconds : float
        Wall time of the filtering loop (includes compilation on the first call in a process).
    diagnostics : dict
        Method-specific extras (e.g. effective sample sizes, subsample statistics).
    options : dict
        The method's options as used, defaults filled in.
    """

    method: str
    estimates: np.ndarray
    covariances: np.ndarray
    particles: np.ndarray | None
    truth: np.ndarray | None
    rmse: np.ndarray | None
    n_points: np.ndarray
    likelihood_evaluations: int
    subsample_fraction: float
    acceptance: dict[str, float]
    seconds: float
    diagnostics: dict[str, Any] = field(default_factory=dict)
    options: dict[str, Any] = field(default_factory=dict)

    @property
    def mean_rmse(self) -> float | None:
        """RMSE averaged over scans, or ``None`` without truth."""
        return None if self.rmse is None else float(np.mean(self.rmse))

    def summary(self) -> dict[str, Any]:
        """JSON-ready summary: the keys the command line's ``--json`` prints."""
        return {
            "method": self.method,
            "rmse": self.mean_rmse,
            "subsample_fraction": self.subsample_fraction,
            "likelihood_evaluations": self.likelihood_evaluations,
            "seconds": self.seconds,
            "acceptance": self.acceptance,
            "n_steps": int(self.n_points.size),
            "mean_points_per_scan": float(self.n_points.mean()) if self.n_points.size else 0.0,
            "options": to_jsonable(self.options),
            **{k: to_jsonable(val) for k, val in self.diagnostics.items() if _is_summary(val)},
        }


def _is_summary(val: Any) -> bool:
    # Arrays (per-move sample sizes, ESS per scan) stay in ``diagnostics``; the summary keeps
    # scalars and small dicts so that its keys do not depend on the problem's size.
    return not isinstance(val, np.ndarray)


def to_jsonable(val: Any) -> Any:
    """Plain Python values (lists, floats, ints) for dicts of numpy arrays and scalars."""
    if isinstance(val, dict):
        return {k: to_jsonable(x) for k, x in val.items()}
    if isinstance(val, np.ndarray):
        return val.tolist()
    if isinstance(val, np.generic):
        return val.item()
    return val


Runner = Callable[[Problem, np.random.SeedSequence, int, int, dict, Callable], dict]
_METHODS: dict[str, tuple[Runner, Callable[[dict, Problem], dict]]] = {}
_OPTION_NAMES: dict[str, frozenset[str]] = {}


def register(name: str, options: Callable[[dict, Problem], dict], takes: Sequence[str] = ()):
    """Register a method runner under ``name`` with its option validator and option names."""

    def deco(fn: Runner) -> Runner:
        _METHODS[name] = (fn, options)
        _OPTION_NAMES[name] = frozenset(takes)
        return fn

    return deco


def method_options(name: str) -> frozenset[str]:
    """The option names ``track(method=name, ...)`` accepts."""
    if name not in _OPTION_NAMES:
        raise ValueError(f"method must be one of {', '.join(_METHODS)}; got {name!r}")
    return _OPTION_NAMES[name]


def methods() -> tuple[str, ...]:
    """Names accepted by ``track(method=...)``."""
    return tuple(_METHODS)


def track(
    scenario: Scenario | None = None,
    method: str = "standard",
    seed: seeds.SeedLike = 0,
    n_iter: int = 500,
    n_burn: int = 125,
    *,
    scans: Sequence[np.ndarray] | None = None,
    model: TrackingModel | None = None,
    prior_mean: np.ndarray | None = None,
    prior_cov: np.ndarray | None = None,
    truth: np.ndarray | None = None,
    times: np.ndarray | None = None,
    progress: Callable[[int], None] | None = None,
    **options: Any,
) -> TrackResult:
    """Filter a sequence of scans.

    Parameters
    ----------
    scenario : Scenario, optional
        A simulated or loaded problem. Alternatively pass ``scans``, ``model``, ``prior_mean``
        and ``prior_cov`` (and optionally ``truth`` and ``times``) for your own data.
    method : {"standard", "subsampled", "delayed", "bootstrap", "kalman"}
        ``"standard"``: sequential MCMC on the full data (Algorithm 1). ``"subsampled"``:
        adaptive subsampling; ``variant="fast"`` (default) screens each proposal with a
        second-order Taylor surrogate (delayed acceptance) and decides the correction by
        subsampling with an exactly summed stratum, ``variant="paper"`` is the paper's
        Algorithms 2 and 3 exactly. ``"delayed"``: exact delayed acceptance with the same
        surrogate, the correction on the full data. ``"bootstrap"``: bootstrap particle filter
        (option ``n_particles``, default 500). ``"kalman"``: exact Kalman filter on the scan
        mean, valid only when ``lambda_clutter == 0``.
    seed : int, SeedSequence or Generator
        Same seed, same numbers.
    n_iter, n_burn : int
        MH iterations per scan ``N`` and burn-in ``N_burn`` (``0 <= n_burn < n_iter``);
        ``N - N_burn`` samples are kept and become the next scan's particles.
    progress : callable, optional
        Called with the number of scans done after each scan.
    **options
        Method options; ``proposal_cov`` (scalar variance or 4x4, default 0.01) for the MCMC
        methods. Subsampling: ``delta``, ``gamma``, ``p`` (paper, Section "Parameters"),
        ``cache``, ``audit``; ``bound`` for ``variant="paper"``; for ``variant="fast"``
        ``order`` (1 or 2), ``delayed``, ``first_batch``, ``newton``, ``kappa``, ``rho``,
        ``settle``, ``strata`` (:data:`FAST_DEFAULTS`, :class:`~smcmc.kernels.screened.
        ScreenConfig`); ``"delayed"`` takes ``order``, ``newton``, ``kappa``, ``rho``,
        ``settle``. Unknown options, and options of the other variant, are an error.

    Returns
    -------
    TrackResult
    """
    problem = make_problem(scenario, scans, model, prior_mean, prior_cov, truth, times)
    if method not in _METHODS:
        raise ValueError(f"method must be one of {', '.join(_METHODS)}; got {method!r}")
    n_iter = v.positive_int("n_iter", n_iter)
    n_burn = v.nonnegative_int("n_burn", n_burn)
    if n_burn >= n_iter:
        raise ValueError(f"n_burn must be < n_iter ({n_iter}), got {n_burn}")
    runner, validate = _METHODS[method]
    opts = validate(dict(options), problem)
    # Sizes against the memory they imply (smcmc.limits), before anything is allocated.
    limits.check_track(problem.n_points, method, n_iter, int(n_burn), opts)
    base = seeds.root(seed)
    tick = progress if progress is not None else (lambda k: None)
    start = time.perf_counter()
    out = runner(problem, base, n_iter, int(n_burn), opts, tick)
    seconds = time.perf_counter() - start
    est = out["estimates"]
    rmse = None if problem.truth is None else position_rmse(est, problem.truth)
    return TrackResult(
        method=method,
        estimates=est,
        covariances=out["covariances"],
        particles=out.get("particles"),
        truth=problem.truth,
        rmse=rmse,
        n_points=problem.n_points,
        likelihood_evaluations=int(out["evaluations"]),
        subsample_fraction=float(out.get("subsample_fraction", 1.0)),
        acceptance=out.get("acceptance", {}),
        seconds=seconds,
        diagnostics=out.get("diagnostics", {}),
        options=opts,
    )


def make_problem(scenario, scans, model, prior_mean, prior_cov, truth, times) -> Problem:
    """Validate a scenario or user data into a :class:`Problem`."""
    if scenario is not None:
        if not isinstance(scenario, Scenario):
            raise ValueError(f"scenario must be a Scenario, got {type(scenario).__name__}")
        given = [
            n
            for n, x in (
                ("scans", scans),
                ("model", model),
                ("prior_mean", prior_mean),
                ("prior_cov", prior_cov),
            )
            if x is not None
        ]
        if given:
            raise ValueError(f"{given[0]}: pass either a scenario or your own data, not both")
        scans, model = scenario.scans, scenario.model
        prior_mean, prior_cov = scenario.prior_mean, scenario.prior_cov
        truth = scenario.truth if truth is None else truth
        times = scenario.times if times is None else times
    for name, x in (
        ("scans", scans),
        ("model", model),
        ("prior_mean", prior_mean),
        ("prior_cov", prior_cov),
    ):
        if x is None:
            raise ValueError(f"{name} is required when no scenario is given")
    if not isinstance(model, TrackingModel):
        raise ValueError(f"model must be a TrackingModel, got {type(model).__name__}")
    if isinstance(scans, np.ndarray) and scans.ndim == 2:
        raise ValueError("scans must be a sequence of (M_k, 2) arrays, one per scan, not one array")
    try:
        scans = list(scans)
    except TypeError:
        raise ValueError("scans must be a sequence of (M_k, 2) arrays") from None
    if not scans:
        raise ValueError("scans must hold at least one scan")
    zx, zy = [], []
    for k, s in enumerate(scans):
        pts = v.points_array(f"scans[{k}]", s)
        zx.append(np.ascontiguousarray(pts[:, 0]))
        zy.append(np.ascontiguousarray(pts[:, 1]))
    n = len(scans)
    mean = v.bounded_array("prior_mean", v.finite_array("prior_mean", prior_mean, (STATE_DIM,)))
    cov = v.bounded_array("prior_cov", v.spd_matrix("prior_cov", prior_cov, STATE_DIM))
    if truth is not None:
        truth = v.finite_array("truth", truth, (n, STATE_DIM))
    dts = np.full(n, model.motion.dt)
    if times is not None:
        t = v.finite_array("times", times, (n,))
        steps = np.diff(t)
        if np.any(steps <= 0):
            raise ValueError("times must be strictly increasing")
        model.motion.check_intervals(steps, "times")
        dts[1:] = steps
    dts.setflags(write=False)
    # The model's constants and bounds are cached on first use and cost a scipy search: derive
    # them here, so that a run's seconds are the filtering's alone.
    meas = model.measurement
    _ = meas.kernel_params, meas.hessian_bound, meas.third_derivative_bound
    return Problem(model, tuple(zx), tuple(zy), mean, cov, dts, truth)


def _mcmc_options(opts: dict, problem: Problem) -> dict:
    q = opts.pop("proposal_cov", DEFAULT_PROPOSAL_VAR)
    if np.ndim(q) == 0:
        cov = np.eye(STATE_DIM) * v.positive_float("proposal_cov", q)
    else:
        cov = v.spd_matrix("proposal_cov", q, STATE_DIM)
    _reject_unknown(opts)
    return {"proposal_cov": cov}


def _reject_unknown(opts: dict) -> None:
    if opts:
        raise ValueError(f"unknown option(s) for this method: {', '.join(sorted(opts))}")


def initial_particles(problem: Problem, base: np.random.SeedSequence, n: int) -> np.ndarray:
    """``n`` draws from the prior of ``x_0``, on their own seed stream."""
    rng = seeds.generator(base, seeds.INIT)
    return rng.multivariate_normal(problem.prior_mean, problem.prior_cov, size=n, method="cholesky")


def _sample_moments(kept: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    if kept.shape[0] < 2:  # one kept sample: no spread to estimate
        return kept.mean(axis=0), np.zeros((STATE_DIM, STATE_DIM))
    return kept.mean(axis=0), np.cov(kept, rowvar=False)


def _chain(problem: Problem, base, n_keep: int, scan: Callable, tick) -> tuple:
    """The outer loop of Algorithm 1, shared by the MCMC runners.

    ``scan(k, prev, a, chol_q, q_prec, rng)`` runs scan ``k`` from the particles ``prev`` and
    returns a kernel's result record (a NamedTuple with a ``kept`` field); the kept samples
    become the next scan's particles. Returns the particles, the estimates, the covariances and
    a dict of every other field stacked over the scans (``(T, ...)`` arrays), by field name.
    """
    t = problem.n_steps
    particles = np.empty((t, n_keep, STATE_DIM))
    est = np.empty((t, STATE_DIM))
    covs = np.empty((t, STATE_DIM, STATE_DIM))
    outs = []
    prev = initial_particles(problem, base, n_keep)
    for k in range(t):
        a, chol_q, q_prec = problem.motion_matrices(k)
        res = scan(k, prev, a, chol_q, q_prec, seeds.generator(base, seeds.SCAN, k))
        particles[k] = prev = res.kept
        est[k], covs[k] = _sample_moments(res.kept)
        outs.append(res)
        tick(k + 1)
    names = [f for f in outs[0]._fields if f != "kept"]
    counters = {f: np.stack([np.asarray(getattr(o, f)) for o in outs]) for f in names}
    return particles, est, covs, counters


def _acceptance(accepted: np.ndarray, n_iter: int) -> dict[str, float]:
    """Acceptance rate per move type from the ``(T, 2)`` accepted counts."""
    rate = accepted.sum(axis=0) / float(n_iter * accepted.shape[0])
    return {"joint": float(rate[0]), "refine": float(rate[1])}


@register("standard", _mcmc_options, takes=("proposal_cov",))
def _run_standard(problem: Problem, base, n_iter: int, n_burn: int, opts: dict, tick) -> dict:
    theta = problem.model.measurement.kernel_params
    chol_prop = np.linalg.cholesky(opts["proposal_cov"])

    def scan(k, prev, a, chol_q, q_prec, rng):
        return standard_scan(
            prev, problem.zx[k], problem.zy[k], a, chol_q, q_prec, chol_prop, n_iter, n_burn,
            theta, rng,
        )

    particles, est, covs, c = _chain(problem, base, n_iter - n_burn, scan, tick)
    accepted, evaluations = c["accepted"], c["evaluations"]
    return {
        "estimates": est,
        "covariances": covs,
        "particles": particles,
        "evaluations": int(evaluations.sum()),
        "acceptance": _acceptance(accepted, n_iter),
    }


def _bootstrap_options(opts: dict, problem: Problem) -> dict:
    n = v.positive_int("n_particles", opts.pop("n_particles", DEFAULT_N_PARTICLES))
    _reject_unknown(opts)
    return {"n_particles": n}


@register("bootstrap", _bootstrap_options, takes=("n_particles",))
def _run_bootstrap(problem: Problem, base, n_iter: int, n_burn: int, opts: dict, tick) -> dict:
    t = problem.n_steps
    n = opts["n_particles"]
    theta = problem.model.measurement.kernel_params
    particles = np.empty((t, n, STATE_DIM))
    est = np.empty((t, STATE_DIM))
    covs = np.empty((t, STATE_DIM, STATE_DIM))
    ess = np.empty(t)
    evaluations = 0
    prev = initial_particles(problem, base, n)
    for k in range(t):
        a, chol_q, _ = problem.motion_matrices(k)
        res = bootstrap_scan(
            prev,
            problem.zx[k],
            problem.zy[k],
            a,
            chol_q,
            theta,
            seeds.generator(base, seeds.SCAN, k),
        )
        prev, est[k], covs[k], ess[k] = res.resampled, res.mean, res.cov, res.ess
        particles[k] = prev
        evaluations += res.evaluations
        tick(k + 1)
    return {
        "estimates": est,
        "covariances": covs,
        "particles": particles,
        "evaluations": evaluations,
        "diagnostics": {"ess": ess, "min_ess": float(ess.min())},
    }


def _kalman_options(opts: dict, problem: Problem) -> dict:
    _reject_unknown(opts)
    if problem.model.measurement.lambda_clutter != 0.0:
        raise ValueError(
            "lambda_clutter must be 0 for method='kalman' (the scan-mean Kalman filter is exact "
            "only without clutter)"
        )
    return {}


@register("kalman", _kalman_options)
def _run_kalman(problem: Problem, base, n_iter: int, n_burn: int, opts: dict, tick) -> dict:
    t = problem.n_steps
    est = np.empty((t, STATE_DIM))
    covs = np.empty((t, STATE_DIM, STATE_DIM))
    mean, cov = problem.prior_mean.copy(), problem.prior_cov.copy()
    meas_cov = problem.model.measurement.meas_cov
    for k in range(t):
        a = problem.model.motion.transition_matrix(float(problem.dts[k]))
        q = problem.model.motion.noise_covariance(float(problem.dts[k]))
        mean, cov = kalman_scan(mean, cov, a, q, problem.points(k), meas_cov)
        est[k], covs[k] = mean, cov
        tick(k + 1)
    return {"estimates": est, "covariances": covs, "particles": None, "evaluations": 0}


#: Defaults of the paper's subsampling parameters (paper, Section "Parameters").
SUBSAMPLE_DEFAULTS = {"delta": 0.1, "gamma": 1.2, "p": 2.0, "bound": "taylor"}
#: Defaults of ``variant="fast"``: second-order proxies, Newton expansion, delayed acceptance and
#: strata; ``kappa`` re-expands only as a safety net (choices measured in benchmarks/RESULTS.md).
FAST_DEFAULTS = {
    "delta": 0.1, "gamma": 1.2, "p": 2.0, "order": 2, "delayed": True, "first_batch": 1,
    "newton": 20, "kappa": 16.0, "rho": 2.0, "settle": False, "strata": True, "guard": 0.5,
}
#: Defaults of ``method="delayed"`` (exact delayed acceptance on the full data).
DELAYED_DEFAULTS = {
    "order": 2, "newton": 20, "kappa": 16.0, "rho": 2.0, "settle": False, "guard": 0.5,
}
VARIANTS = ("fast", "paper")
_PAPER_ONLY = ("bound",)
_FAST_ONLY = (
    "order", "delayed", "first_batch", "newton", "kappa", "rho", "settle", "strata", "guard",
)


def _flag(opts: dict, name: str, default: bool) -> bool:
    val = opts.pop(name, default)
    if not isinstance(val, (bool, np.bool_)):
        raise ValueError(f"{name} must be True or False, got {val!r}")
    return bool(val)


def _order(opts: dict, default: int) -> int:
    order = opts.pop("order", default)
    if order not in (1, 2) or isinstance(order, bool):
        raise ValueError(f"order must be 1 or 2 (the Taylor proxies' order), got {order!r}")
    return int(order)


def _expansion_options(opts: dict, defaults: dict) -> dict:
    newton = v.nonnegative_int("newton", opts.pop("newton", defaults["newton"]))
    kappa = v.nonnegative_float("kappa", opts.pop("kappa", defaults["kappa"]))
    rho = v.nonnegative_float("rho", opts.pop("rho", defaults["rho"]))
    settle = _flag(opts, "settle", defaults["settle"])
    guard = v.unit_float("guard", opts.pop("guard", defaults["guard"]))
    return {"newton": newton, "kappa": kappa, "rho": rho, "settle": settle, "guard": guard}


def _subsampled_options(opts: dict, problem: Problem) -> dict:
    variant = opts.pop("variant", "fast")
    if variant not in VARIANTS:
        raise ValueError(f"variant must be one of {', '.join(VARIANTS)}; got {variant!r}")
    wrong = [k for k in (_FAST_ONLY if variant == "paper" else _PAPER_ONLY) if k in opts]
    if wrong:
        raise ValueError(f"option(s) {', '.join(wrong)} do not apply to variant={variant!r}")
    defaults = SUBSAMPLE_DEFAULTS if variant == "paper" else FAST_DEFAULTS
    out: dict[str, Any] = {"variant": variant}
    out["delta"] = v.open_unit_float("delta", opts.pop("delta", defaults["delta"]))
    out["gamma"] = v.greater_than_one("gamma", opts.pop("gamma", defaults["gamma"]))
    out["p"] = v.greater_than_one("p", opts.pop("p", defaults["p"]))
    if variant == "paper":
        bound = opts.pop("bound", SUBSAMPLE_DEFAULTS["bound"])
        if bound not in BOUND_MODES:
            raise ValueError(f"bound must be one of {', '.join(BOUND_MODES)}; got {bound!r}")
        out["bound"] = bound
    else:
        out["order"] = _order(opts, FAST_DEFAULTS["order"])
        out["delayed"] = _flag(opts, "delayed", FAST_DEFAULTS["delayed"])
        out["first_batch"] = v.positive_int(
            "first_batch", opts.pop("first_batch", FAST_DEFAULTS["first_batch"])
        )
        out.update(_expansion_options(opts, FAST_DEFAULTS))
        out["strata"] = _flag(opts, "strata", FAST_DEFAULTS["strata"])
    out["cache"] = _flag(opts, "cache", True)
    out["audit"] = _flag(opts, "audit", False)
    return {**_mcmc_options(opts, problem), **out}


def _delayed_options(opts: dict, problem: Problem) -> dict:
    out: dict[str, Any] = {"order": _order(opts, DELAYED_DEFAULTS["order"])}
    out.update(_expansion_options(opts, DELAYED_DEFAULTS))
    return {**_mcmc_options(opts, problem), **out}


@register(
    "subsampled", _subsampled_options,
    takes=("proposal_cov", "variant", "delta", "gamma", "p", "cache", "audit", *_PAPER_ONLY,
           *_FAST_ONLY),
)
def _run_subsampled(problem: Problem, base, n_iter: int, n_burn: int, opts: dict, tick) -> dict:
    if opts["variant"] == "paper":
        return _run_paper(problem, base, n_iter, n_burn, opts, tick)
    cfg = ScreenConfig(
        order=opts["order"], delayed=opts["delayed"], subsample=True, delta=opts["delta"],
        gamma=opts["gamma"], p=opts["p"], first_batch=opts["first_batch"],
        newton=opts["newton"], kappa=opts["kappa"], rho=opts["rho"], settle=opts["settle"],
        strata=opts["strata"], cache=opts["cache"], audit=opts["audit"], guard=opts["guard"],
    )
    return _run_screened(problem, base, n_iter, n_burn, opts, cfg, tick)


@register(
    "delayed", _delayed_options,
    takes=("proposal_cov", "order", "newton", "kappa", "rho", "settle", "guard"),
)
def _run_delayed(problem: Problem, base, n_iter: int, n_burn: int, opts: dict, tick) -> dict:
    cfg = ScreenConfig(
        order=opts["order"], delayed=True, subsample=False, delta=0.5, gamma=2.0, p=2.0,
        first_batch=1, newton=opts["newton"], kappa=opts["kappa"], rho=opts["rho"],
        settle=opts["settle"], strata=False, cache=False, audit=False, guard=opts["guard"],
    )
    return _run_screened(problem, base, n_iter, n_burn, opts, cfg, tick)


def _run_screened(
    problem: Problem, base, n_iter: int, n_burn: int, opts: dict, cfg: ScreenConfig, tick
) -> dict:
    meas = problem.model.measurement
    theta = meas.kernel_params
    bound = meas.third_derivative_bound if cfg.order == 2 else meas.hessian_bound
    chol_prop = np.linalg.cholesky(opts["proposal_cov"])

    def scan(k, prev, a, chol_q, q_prec, rng):
        return screened_scan(
            prev, problem.zx[k], problem.zy[k], a, chol_q, q_prec, chol_prop, n_iter, n_burn,
            theta, bound, cfg, rng,
        )

    particles, est, covs, c = _chain(problem, base, n_iter - n_burn, scan, tick)
    accepted, sizes, looks, passes = c["accepted"], c["sizes"], c["looks"], c["passes"]
    evaluations, expansion_evaluations = c["evaluations"], c["expansion_evaluations"]
    expansions, disagree, guard_state = c["expansions"], c["disagreements"], c["guard_state"]
    window_passes, window_accepts = c["window_passes"], c["window_accepts"]
    passes = passes.sum(axis=0)
    decisions = float(n_iter * problem.n_steps)
    diagnostics: dict[str, Any] = {
        "expansion_evaluations": int(expansion_evaluations.sum()),
        "expansions": int(expansions.sum()),
        "screen_pass": {
            "joint": float(passes[0] / decisions), "refine": float(passes[1] / decisions)
        },
        "guard": _guard_summary(guard_state, window_passes, window_accepts),
        "guard_state": guard_state,
    }
    if cfg.subsample:
        diagnostics.update(subsample_diagnostics(sizes, looks, problem.n_points, n_burn))
        diagnostics["sample_sizes"] = sizes
        diagnostics["looks"] = looks
    if cfg.audit:
        diagnostics["audit"] = _audit_summary(disagree.sum(axis=0), int(passes.sum()))
    return {
        "estimates": est, "covariances": covs, "particles": particles,
        "evaluations": int(evaluations.sum() + expansion_evaluations.sum()),
        "subsample_fraction": subsample_fraction(sizes, problem.n_points),
        "acceptance": _acceptance(accepted, n_iter),
        "diagnostics": diagnostics,
    }


def _guard_summary(state: np.ndarray, passes: np.ndarray, accepts: np.ndarray) -> dict:
    """How often the guard switched the screen off, and the second stage's acceptance rate
    over the checked windows (:mod:`smcmc.kernels.screened`)."""
    n = max(int(state.size), 1)
    return {
        "screen_off_fraction": float(np.count_nonzero(state) / n),
        "bimodal_scans": int(np.count_nonzero(state == GUARD_BIMODAL)),
        "few_points_scans": int(np.count_nonzero(state == GUARD_FEW_POINTS)),
        "stage2_scans": int(np.count_nonzero(state == GUARD_STAGE2)),
        "stage2_acceptance": float(accepts.sum() / passes.sum()) if passes.sum() else None,
    }


def _audit_summary(disagree: np.ndarray, decisions: int) -> dict[str, Any]:
    return {
        "decisions": decisions,
        "disagreements": {"joint": int(disagree[0]), "refine": int(disagree[1])},
        "disagreement_fraction": float(disagree.sum() / max(decisions, 1)),
    }


def _run_paper(problem: Problem, base, n_iter: int, n_burn: int, opts: dict, tick) -> dict:
    meas = problem.model.measurement
    theta = meas.kernel_params
    lo, hi = meas.term_bounds
    span = hi - lo  # infinite without clutter: the data-free bound then never stops early
    chol_prop = np.linalg.cholesky(opts["proposal_cov"])

    cfg = PaperConfig(
        hess_bound=meas.hessian_bound, span=span, delta=opts["delta"], gamma=opts["gamma"],
        p=opts["p"], bound_mode=BOUND_MODES[opts["bound"]], cache=opts["cache"],
        audit=opts["audit"],
    )

    def scan(k, prev, a, chol_q, q_prec, rng):
        return subsampled_scan(
            prev, problem.zx[k], problem.zy[k], a, chol_q, q_prec, chol_prop, n_iter, n_burn,
            theta, cfg, rng,
        )

    particles, est, covs, c = _chain(problem, base, n_iter - n_burn, scan, tick)
    accepted, sizes, looks, evaluations = c["accepted"], c["sizes"], c["looks"], c["evaluations"]
    gradient_evaluations, disagree = c["gradient_evaluations"], c["disagreements"]
    diagnostics = subsample_diagnostics(sizes, looks, problem.n_points, n_burn)
    diagnostics["gradient_evaluations"] = int(gradient_evaluations.sum())
    diagnostics["sample_sizes"] = sizes
    diagnostics["looks"] = looks
    if opts["audit"]:
        decisions = n_iter * int(np.count_nonzero(problem.n_points))
        diagnostics["audit"] = _audit_summary(disagree.sum(axis=0), 2 * decisions)
    return {
        "estimates": est, "covariances": covs, "particles": particles,
        "evaluations": int(evaluations.sum()),
        "subsample_fraction": subsample_fraction(sizes, problem.n_points),
        "acceptance": _acceptance(accepted, n_iter),
        "diagnostics": diagnostics,
    }


def subsample_diagnostics(
    sizes: np.ndarray, looks: np.ndarray, n_points: np.ndarray, n_burn: int
) -> dict[str, Any]:
    """Summaries of ``S`` and of the looks per decision, by move type and phase.

    ``S / M_k`` is summarised rather than ``S`` so that scans of different sizes are comparable;
    scans with no points are left out.
    """
    keep = n_points > 0
    frac = sizes[keep] / n_points[keep, None, None]
    out: dict[str, Any] = {}
    for move, name in enumerate(("joint", "refine")):
        for phase, sl in (("burn_in", slice(0, n_burn)), ("after", slice(n_burn, None))):
            f = frac[:, sl, move]
            key = f"{name}_{phase}"
            if f.size == 0:
                continue
            out[f"mean_fraction_{key}"] = float(f.mean())
            q = np.quantile(f, [0.1, 0.5, 0.9])
            out[f"quantiles_fraction_{key}"] = {"q10": q[0], "q50": q[1], "q90": q[2]}
        lk_ = looks[keep][:, :, move]
        if lk_.size:
            out[f"mean_looks_{name}"] = float(lk_.mean())
            out[f"exact_fraction_{name}"] = float(np.mean(frac[:, :, move] >= 1.0))
    return out


from smcmc import laplace as _laplace  # noqa: E402, F401  (registers method="laplace")
