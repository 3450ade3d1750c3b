"""Clutter maps: the map object, the mapped likelihood's derivatives and bounds, the kernels'
interface functions, bit identity with the uniform model, the fast sampler's audit, simulation,
files and bad input."""

from __future__ import annotations

import dataclasses
import io
import math
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import numpy as np
import pytest

import smcmc
from derivative_checks import cubic, directions, point_bounds_within_the_ball
from smcmc import cli, filters
from smcmc.kernels.likelihoods import clutter_map as kcm
from smcmc.kernels.likelihoods import measurement as km
from smcmc.kernels.likelihoods import uniform as lk
from smcmc.models.base import (
    PoissonClutterLikelihood,
    TrackingModel,
    hessian_profile,
    sup_over_radius,
    third_profile,
)
from smcmc.models.clutter_map import ClutterMap, MappedClutterLikelihood
from smcmc.tracking import warm

EXTENT = (-12.0, 12.0, -12.0, 12.0)


def _wide_map() -> ClutterMap:
    """c from 1e-4 to 1 across x (4 orders of magnitude), a bump in y on top."""
    return ClutterMap.from_function(
        lambda x, y: 10.0 ** (-4.0 + 4.0 * (x + 12.0) / 24.0) * (1.0 + np.exp(-y * y / 8.0)) / 2.0,
        EXTENT,
        (24, 48),
    )


@pytest.fixture(scope="module")
def wide():
    meas = MappedClutterLikelihood(50.0, _wide_map(), np.array([[1.0, 0.3], [0.3, 0.6]]))
    return meas, TrackingModel(measurement=meas)


def _grid_points(n: int, lo: float = -11.9, hi: float = 11.9) -> np.ndarray:
    g = np.linspace(lo, hi, n)
    return np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2)


# --- the map ---------------------------------------------------------------------------------


def test_map_evaluates_piecewise_constant_cells_and_integrates_exactly():
    cmap = ClutterMap(np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]), (0.0, 3.0, 0.0, 2.0))
    # Row 0 is the bottom row (y in [0, 1)); the upper edges belong to the last cells.
    x = np.array([0.0, 0.99, 1.0, 2.5, 3.0, 0.5, 3.0])
    y = np.array([0.0, 0.5, 0.5, 0.99, 0.0, 1.0, 2.0])
    np.testing.assert_array_equal(cmap.evaluate(x, y), [1.0, 1.0, 2.0, 3.0, 3.0, 4.0, 6.0])
    assert cmap.expected_count == 21.0  # cells of area 1
    assert (cmap.c_min, cmap.c_max) == (1.0, 6.0)
    with pytest.raises(ValueError, match="outside the map's extent"):
        cmap.evaluate(np.array([3.01]), np.array([1.0]))


def test_map_draws_poisson_counts_and_cells_in_proportion_to_their_intensity():
    cmap = ClutterMap(np.array([[1.0, 9.0], [0.5, 0.5]]), (0.0, 2.0, 0.0, 2.0))
    rng = np.random.default_rng(11)
    counts = np.array([cmap.draw(rng).shape[0] for _ in range(2000)])
    # Poisson mean 11: the mean of 2000 counts has sd sqrt(11 / 2000) = 0.074; 5 sd.
    assert abs(counts.mean() - 11.0) < 5 * math.sqrt(11.0 / 2000)
    pts = cmap.draw_points(np.random.default_rng(12), 100_000)
    assert np.all(cmap.contains(pts[:, 0], pts[:, 1]))
    cell = (pts[:, 1] >= 1.0) * 2 + (pts[:, 0] >= 1.0)
    frac = np.bincount(cell, minlength=4) / pts.shape[0]
    expect = np.array([1.0, 9.0, 0.5, 0.5]) / 11.0
    # Binomial sd of a fraction from 1e5 draws is at most 0.0016; 5 sd.
    np.testing.assert_allclose(frac, expect, atol=5 * 0.0016)


def test_map_from_a_function_samples_cell_centres():
    cmap = ClutterMap.from_function(lambda x, y: 1.0 + x + 0 * y, (0.0, 4.0, 0.0, 1.0), (1, 4))
    np.testing.assert_array_equal(cmap.intensity, [[1.5, 2.5, 3.5, 4.5]])


@pytest.mark.parametrize("suffix", [".npz", ".csv"])
def test_map_files_round_trip_bit_for_bit(tmp_path, suffix):
    cmap = _wide_map()
    path = tmp_path / f"map{suffix}"
    cmap.save(path)
    assert ClutterMap.from_file(path) == cmap
    assert ClutterMap.from_dict(cmap.to_dict()) == cmap


def test_csv_format_is_extent_line_then_rows_bottom_first(tmp_path):
    path = tmp_path / "m.csv"
    path.write_text("# extent: 0 2 0 1\n1, 2\n3, 4\n")
    cmap = ClutterMap.from_file(path)
    assert cmap.extent == (0.0, 2.0, 0.0, 1.0)
    assert cmap.evaluate(np.array([1.5]), np.array([0.1]))[0] == 2.0  # bottom row, right cell


BAD_MAPS = [
    (np.array([[1.0, -1.0]]), EXTENT, "negative"),
    (np.array([[1.0, np.nan]]), EXTENT, "NaN"),
    (np.zeros((2, 2)), EXTENT, "zero in every cell"),
    (np.array([[1.0, 0.0]]), EXTENT, "zero in 1 cell"),
    (np.ones(3), EXTENT, "2-D grid"),
    (np.ones((2, 2, 2)), EXTENT, "2-D grid"),
    (np.ones((0, 2)), EXTENT, "2-D grid"),
    (np.array([["a"]]), EXTENT, "real numbers"),
    (np.ones((2, 2)), (1.0, 0.0, 0.0, 1.0), "xmin < xmax"),
    (np.ones((2, 2)), (0.0, 1.0, 0.0, 0.0), "ymin < ymax"),
    (np.ones((2, 2)), (0.0, np.nan, 0.0, 1.0), "extent"),
    (np.ones((2, 2)), (0.0, 1.0, 0.0), "extent"),
]


@pytest.mark.parametrize(("intensity", "extent", "fragment"), BAD_MAPS)
def test_bad_maps_are_refused_naming_the_parameter(intensity, extent, fragment):
    with pytest.raises(ValueError, match="clutter_map") as info:
        ClutterMap(intensity, extent)
    assert fragment in str(info.value)


# --- the likelihood: derivatives against finite differences ----------------------------------


def test_log_terms_use_each_points_own_intensity(wide):
    meas, model = wide
    rng = np.random.default_rng(0)
    pts = rng.uniform(-11.0, 11.0, (300, 2))
    x = np.array([0.4, -0.3])
    c = meas.clutter_map.evaluate(pts[:, 0], pts[:, 1])
    d = pts - x
    q = np.einsum("ia,ab,ib->i", d, meas.precision, d)
    direct = np.log(np.exp(meas.log_peak - 0.5 * q) + c)
    # One exp and one log each, to rounding: a few ulps of terms of size ~10.
    np.testing.assert_allclose(model.log_terms(pts, x), direct, rtol=1e-13, atol=1e-13)
    # loglik_sum adds them sequentially, np.sum pairwise: 300 terms differ by ~300 ulps at most.
    assert model.log_likelihood(pts, x) == pytest.approx(direct.sum(), rel=1e-12)


def test_gradients_hessians_and_third_derivatives_match_finite_differences(wide):
    _, model = wide
    rng = np.random.default_rng(1)
    x = np.array([0.3, -0.2])
    pts = np.clip(x + rng.normal(0.0, 2.5, (300, 2)), -11.9, 11.9)
    h = 1e-5
    g, hess = model.gradients(pts, x), model.hessians(pts, x)
    third = model.third_derivatives(pts, x)
    for c in range(2):
        step = np.zeros(2)
        step[c] = h
        # The derivatives are in Hx, so the finite differences move the position. Central
        # differences err by O(h^2 |l'''|) ~ 1e-10 relative plus rounding eps|l| / h ~ 1e-11.
        fd_g = (model.log_terms(pts, x + step) - model.log_terms(pts, x - step)) / (2 * h)
        np.testing.assert_allclose(g[:, c], fd_g, rtol=1e-6, atol=1e-8)
        fd_h = (model.gradients(pts, x + step) - model.gradients(pts, x - step)) / (2 * h)
        np.testing.assert_allclose(hess[:, :, c], fd_h, rtol=1e-6, atol=1e-8)
        fd_t = (model.hessians(pts, x + step) - model.hessians(pts, x - step)) / (2 * h)
        np.testing.assert_allclose(third[:, :, :, c], fd_t, rtol=1e-5, atol=1e-6)


# --- the bounds ------------------------------------------------------------------------------


def test_the_suprema_are_non_increasing_in_log_kappa():
    # The map's Y and T rest on this (the c_min end decides); the grid of KAPPA_GRID covers
    # the range anyway.
    lk_ = np.linspace(-60.0, 20.0, 81)
    for profile in (hessian_profile, third_profile):
        sups = np.array([sup_over_radius(x, profile) for x in lk_])
        assert np.all(np.diff(sups) <= 0.0)


def test_hessian_and_third_derivative_bounds_hold_over_the_maps_range(wide):
    meas, model = wide
    assert meas.clutter_map.c_max / meas.clutter_map.c_min > 100.0  # >= 2 orders of magnitude
    z = _grid_points(241)  # step 0.1: far finer than the profiles' widths (~1 sd)
    u = directions(60)
    worst_h = worst_t = 0.0
    for x in ([-11.0, 0.0], [-8.0, 0.3], [-2.0, -1.0], [3.0, 2.0], [10.5, -0.5]):
        x = np.asarray(x)
        near = np.sum((z - x) ** 2, axis=1) < 81.0  # beyond 9 sd every weight is ~0
        pts = z[near]
        hs = np.linalg.norm(model.hessians(pts, x), ord=2, axis=(1, 2))
        ts = cubic(model.third_derivatives(pts, x), u).max(axis=1)
        worst_h, worst_t = max(worst_h, hs.max()), max(worst_t, ts.max())
    assert worst_h <= meas.hessian_bound
    assert worst_t <= meas.third_derivative_bound
    # Useful, not just valid: the grid reaches a good share of them near c_min (the bounds
    # are the uniform model's at c_min; the positions sample other c as well).
    assert worst_h >= 0.5 * meas.hessian_bound
    assert worst_t >= 0.3 * meas.third_derivative_bound


def test_bounds_cover_the_uniform_models_at_both_ends_of_the_range(wide):
    meas, _ = wide
    for c in (meas.clutter_map.c_min, meas.clutter_map.c_max):
        uni = PoissonClutterLikelihood(meas.lambda_target, c, 1.0, meas.meas_cov)
        assert uni.hessian_bound <= meas.hessian_bound
        assert uni.third_derivative_bound <= meas.third_derivative_bound
    lo, hi = meas.term_bounds
    assert lo == math.log(meas.clutter_map.c_min)
    assert hi == float(np.logaddexp(meas.log_peak, math.log(meas.clutter_map.c_max)))


def test_point_bounds_cover_the_third_derivatives_within_the_ball(wide):
    meas, model = wide
    z = _grid_points(121, -11.0, 11.0)
    rec = meas.scan_record(z[:, 0].copy(), z[:, 1].copy())
    pts = km.pack_points(rec, z[:, 0].copy(), z[:, 1].copy())
    e, radius = np.array([-4.1, 0.05]), 0.4
    lam_max = float(np.linalg.eigvalsh(meas.precision)[-1])
    tb = point_bounds_within_the_ball(model, rec, pts, z, e, radius, lam_max)
    assert np.median(tb) < meas.third_derivative_bound / 100


# --- the kernel interface --------------------------------------------------------------------


def test_records_carry_c_and_log_c_aligned_with_the_points_and_packed_rows_carry_them(wide):
    meas, _ = wide
    rng = np.random.default_rng(3)
    z = rng.uniform(-11.0, 11.0, (500, 2))
    zx, zy = z[:, 0].copy(), z[:, 1].copy()
    rec = meas.scan_record(zx, zy)
    np.testing.assert_array_equal(rec.c, meas.clutter_map.evaluate(zx, zy))
    # log c_i exactly as log_of computes it, so the far-point shortcut gives the same bits.
    np.testing.assert_array_equal(rec.log_c, [lk.log_of(c) for c in rec.c])
    pts = km.pack_points(rec, zx, zy)
    assert pts.shape == (500, kcm.MAPPED_WIDTH) and kcm.MAPPED_WIDTH >= lk.PACKED_WIDTH
    np.testing.assert_array_equal(pts[:, kcm.C], rec.c)
    np.testing.assert_array_equal(pts[:, kcm.LOG_C], rec.log_c)
    # Rows reordered (as the strata step does) still give each point's own term.
    perm = rng.permutation(500)
    px, py = 0.3, -1.2
    for i in perm[:50]:
        row = pts[perm][np.flatnonzero(perm == i)[0]]
        assert km.row_log_term(rec, row, row[0] - px, row[1] - py) == km.log_term(
            rec, i, zx[i] - px, zy[i] - py
        )
    # The expansion's stored numbers are the gradients and Hessians.
    model = TrackingModel(measurement=meas)
    grads, hess = model.gradients(z, [px, py]), model.hessians(z, [px, py])
    for i in range(0, 500, 7):
        near, _, _w, g0, g1, h00, h01, h11 = km.expansion_row(
            rec, pts[i], pts[i, 0] - px, pts[i, 1] - py
        )
        if near:
            # Same formulas, differently arranged (log1p form): agree to rounding.
            np.testing.assert_allclose([g0, g1], grads[i], rtol=1e-12, atol=1e-300)
            np.testing.assert_allclose([h00, h01, h11], hess[i].ravel()[[0, 1, 3]], rtol=1e-10,
                                       atol=1e-300)
        else:
            assert np.all(np.abs(hess[i]) < 1e-15)
    assert km.precision(rec) == tuple(meas.precision.ravel()[[0, 1, 3]])


def test_the_numpy_peer_reads_the_per_point_intensities(wide):
    from smcmc.bench.peers import scan_log_likelihood

    meas, model = wide
    z = np.random.default_rng(4).uniform(-11.0, 11.0, (400, 2))
    rec = meas.scan_record(z[:, 0].copy(), z[:, 1].copy())
    positions = np.array([[0.0, 0.0], [-5.0, 2.0], [7.0, -3.0]])
    want = [model.log_likelihood(z, p) for p in positions]
    # numpy's vectorised exp/log and pairwise sum against the kernels' sequential loop.
    np.testing.assert_allclose(scan_log_likelihood(positions, z, rec), want, rtol=1e-12)


def test_the_interface_has_both_models_registered():
    assert {lk.UniformClutter, kcm.MappedClutter} <= set(km.registered())


# --- a constant map is the uniform model, bit for bit ----------------------------------------

BIT_CASES = [
    {"method": "standard"},
    {"method": "subsampled", "audit": True},
    {"method": "delayed"},
    {"method": "subsampled", "variant": "paper", "audit": True},
    {"method": "bootstrap"},
    {"method": "laplace"},
]


@pytest.fixture(scope="module")
def uniform_pair():
    cfg = smcmc.ScenarioConfig(n_steps=3, lambda_target=100.0, lambda_clutter=400.0)
    sc = smcmc.simulate(cfg, seed=7)
    uni = sc.model.measurement
    x0, x1, y0, y1 = cfg.clutter_bounds
    # Several cells of the same c = lambda_C / A_C, over an extent a little larger than the
    # square (target points may fall outside it).
    cmap = ClutterMap(np.full((3, 5), uni.lambda_clutter / uni.clutter_area),
                      (x0 - 10, x1 + 10, y0 - 10, y1 + 10))
    mapped = MappedClutterLikelihood(uni.lambda_target, cmap, uni.meas_cov)
    return sc, dataclasses.replace(sc, model=TrackingModel(sc.model.motion, mapped))


def test_a_constant_maps_bounds_are_the_uniform_models(uniform_pair):
    sc, sc_map = uniform_pair
    uni, mapped = sc.model.measurement, sc_map.model.measurement
    assert mapped.hessian_bound == uni.hessian_bound
    assert mapped.third_derivative_bound == uni.third_derivative_bound
    assert mapped.term_bounds == uni.term_bounds


@pytest.mark.parametrize("kwargs", BIT_CASES, ids=lambda k: "-".join(map(str, k.values())))
def test_a_constant_map_tracks_bit_for_bit_like_the_uniform_model(uniform_pair, kwargs):
    sc, sc_map = uniform_pair
    a = smcmc.track(sc, seed=5, n_iter=150, n_burn=30, **kwargs)
    b = smcmc.track(sc_map, seed=5, n_iter=150, n_burn=30, **kwargs)
    assert a.estimates.tobytes() == b.estimates.tobytes()
    assert a.covariances.tobytes() == b.covariances.tobytes()
    if a.particles is None:  # the Laplace filter keeps no particles
        assert b.particles is None
    else:
        assert a.particles.tobytes() == b.particles.tobytes()
    sa, sb = a.summary(), b.summary()
    sa.pop("seconds")
    sb.pop("seconds")
    assert sa == sb


# --- the fast sampler's decision audit with a non-uniform map --------------------------------


def _hotspot_config(n_steps: int = 6) -> smcmc.ScenarioConfig:
    # Background 0.02 per unit area and a bump 40x denser on the target's path.
    cmap = ClutterMap.from_function(
        lambda x, y: 0.02 * (1.0 + 40.0 * np.exp(-((x + 4.0) ** 2 + (y + 4.0) ** 2) / 18.0)),
        (-60.0, 60.0, -60.0, 60.0),
        (60, 60),
    )
    return smcmc.ScenarioConfig(n_steps=n_steps, lambda_target=60.0, clutter_map=cmap)


def test_the_fast_samplers_audit_stays_within_delta_on_a_hotspot_map():
    sc = smcmc.simulate(_hotspot_config(), seed=3)
    assert isinstance(sc.model.measurement, MappedClutterLikelihood)
    res = smcmc.track(sc, method="subsampled", seed=4, n_iter=400, n_burn=100, audit=True)
    audit = res.diagnostics["audit"]
    n, frac, delta = audit["decisions"], audit["disagreement_fraction"], res.options["delta"]
    # The bound is per decision: the count of disagreements is at most Binomial(n, delta), so
    # its fraction exceeds delta + 3 sd = delta + 3 sqrt(delta (1 - delta) / n) with
    # probability below 0.2%.
    assert frac <= delta + 3.0 * math.sqrt(delta * (1.0 - delta) / n)
    assert res.mean_rmse < 1.0  # it tracks


# --- scenarios -------------------------------------------------------------------------------


def test_a_map_scenario_draws_its_clutter_from_the_map_and_round_trips_its_config():
    cfg = _hotspot_config(n_steps=4)
    cmap = cfg.clutter_map
    assert cfg.lambda_clutter == cmap.expected_count
    assert cfg.clutter_bounds == cmap.extent
    assert smcmc.ScenarioConfig.from_dict(cfg.to_dict()) == cfg
    sc = smcmc.simulate(cfg, seed=1)
    pts = np.concatenate(sc.scans)
    assert np.all(cmap.contains(pts[:, 0], pts[:, 1]))
    # The hot spot's 5 x 5 square holds ~ 0.02 * 41 * 25 * 4 scans = 80 clutter points, the
    # same square of background ~ 2; plus target points near the truth, which crosses it.
    hot = np.sum((np.abs(pts[:, 0] + 4.0) < 2.5) & (np.abs(pts[:, 1] + 4.0) < 2.5))
    cold = np.sum((np.abs(pts[:, 0] - 40.0) < 2.5) & (np.abs(pts[:, 1] - 40.0) < 2.5))
    assert hot > 40 * max(cold, 1) or (cold == 0 and hot > 40)


def test_configs_without_a_map_keep_their_dictionaries_and_numbers():
    cfg = smcmc.ScenarioConfig(n_steps=2)
    assert "clutter_map" not in cfg.to_dict()
    a = smcmc.simulate(cfg, seed=9)
    b = smcmc.simulate(smcmc.ScenarioConfig.from_dict(cfg.to_dict()), seed=9)
    assert all(np.array_equal(x, y) for x, y in zip(a.scans, b.scans, strict=True))


def test_a_map_fixes_the_uniform_clutter_fields():
    with pytest.raises(ValueError, match="lambda_clutter: does not apply with a clutter_map"):
        smcmc.ScenarioConfig(lambda_clutter=10.0, clutter_map=_wide_map())
    with pytest.raises(ValueError, match="clutter_map must be a ClutterMap"):
        smcmc.ScenarioConfig(clutter_map=np.ones((2, 2)))


def test_scenario_archives_refuse_a_map_scenario(tmp_path):
    sc = smcmc.simulate(_hotspot_config(n_steps=2), seed=0)
    with pytest.raises(ValueError, match=r"MappedClutterLikelihood.*uniform clutter model only"):
        smcmc.save_scenario(tmp_path / "s.npz", sc)


def test_track_refuses_points_outside_the_map_naming_the_scan():
    sc = smcmc.simulate(smcmc.ScenarioConfig(n_steps=2, lambda_target=20.0,
                                             lambda_clutter=80.0), seed=0)
    small = MappedClutterLikelihood(20.0, ClutterMap.uniform(0.01, (-10, 10, -10, 10)))
    with pytest.raises(ValueError, match=r"outside the map's extent.*\(scans\[0\]\)"):
        smcmc.track(scans=sc.scans, model=TrackingModel(measurement=small),
                    prior_mean=sc.prior_mean, prior_cov=sc.prior_cov, n_iter=10, n_burn=2)


def test_warm_up_covers_the_map_model():
    meas = MappedClutterLikelihood(20.0, _wide_map())
    filters.warm_up("standard", {}, measurement=meas)
    assert any(k.endswith("MappedClutterLikelihood") for k in warm._WARM)


def test_models_compare_by_value():
    a = MappedClutterLikelihood(20.0, _wide_map())
    assert a == MappedClutterLikelihood(20.0, _wide_map())
    assert a != MappedClutterLikelihood(21.0, _wide_map())
    with pytest.raises(ValueError, match="lambda_target"):
        MappedClutterLikelihood(-1.0, _wide_map())
    with pytest.raises(ValueError, match="clutter_map must be a ClutterMap"):
        MappedClutterLikelihood(1.0, None)  # type: ignore[arg-type]


# --- the command line ------------------------------------------------------------------------


def _run(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        try:
            code = cli.main(argv)
        except SystemExit as exc:
            code = 0 if exc.code is None else int(exc.code)
    return code, out.getvalue(), err.getvalue()


def _assert_error(argv: list[str], *fragments: str) -> None:
    code, _, err = _run(argv)
    assert "Traceback" not in err, err
    assert code == 2, (code, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("smcmc: error: "), err
    for frag in fragments:
        assert frag in lines[0], (frag, lines[0])


SMALL = ["--n-steps", "2", "--lambda-target", "20", "--n-iter", "40", "--n-burn", "10",
         "--no-progress"]


@pytest.fixture(scope="module")
def map_files(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("maps")
    ClutterMap.from_function(
        lambda x, y: 0.005 * (1.0 + 30.0 * np.exp(-(x * x + y * y) / 50.0)),
        (-100.0, 100.0, -100.0, 100.0), (40, 40),
    ).save(d / "good.csv")
    ClutterMap.uniform(0.01, (0.0, 50.0, 0.0, 50.0)).save(d / "small.npz")
    (d / "negative.csv").write_text("# extent: 0 1 0 1\n1,-1\n2,2\n")
    (d / "nan.csv").write_text("# extent: 0 1 0 1\n1,nan\n2,2\n")
    (d / "zeros.csv").write_text("# extent: 0 1 0 1\n0,0\n0,0\n")
    (d / "ragged.csv").write_text("# extent: 0 1 0 1\n1,2\n3\n")
    (d / "noextent.csv").write_text("1,2\n3,4\n")
    (d / "badextent.csv").write_text("# extent: 1 0 0 1\n1,2\n3,4\n")
    (d / "words.csv").write_text("# extent: 0 1 0 1\n1,x\n")
    np.savez(d / "noarrays.npz", grid=np.ones((2, 2)))
    np.savez(d / "shape.npz", intensity=np.ones(4), extent=np.array([0.0, 1, 0, 1]))
    (d / "broken.npz").write_bytes(b"not a zip")
    (d / "map.txt").write_text("")
    return d


def test_cli_tracks_and_simulates_with_a_map(map_files, tmp_path):
    good = str(map_files / "good.csv")
    code, out, err = _run(["track", "--clutter-map", good, *SMALL, "--compare", "subsampled"])
    assert code == 0, err
    assert "standard" in out and "subsampled" in out
    scans = tmp_path / "s.csv"
    code, out, err = _run(["simulate", "--clutter-map", good, "--n-steps", "2",
                           "--lambda-target", "20", "--out", str(scans)])
    assert code == 0, err
    code, out, err = _run(["track", "--scans", str(scans), "--clutter-map", good, *SMALL])
    assert code == 0, err


@pytest.mark.parametrize(
    ("name", "fragments"),
    [
        ("negative.csv", ["--clutter-map", "negative.csv", "negative"]),
        ("nan.csv", ["--clutter-map", "NaN"]),
        ("zeros.csv", ["--clutter-map", "zero in every cell"]),
        ("ragged.csv", ["--clutter-map", "same number of values"]),
        ("noextent.csv", ["--clutter-map", "# extent: xmin xmax ymin ymax"]),
        ("badextent.csv", ["--clutter-map", "xmin < xmax"]),
        ("words.csv", ["--clutter-map", "line 2"]),
        ("noarrays.npz", ["--clutter-map", "missing array(s) intensity, extent"]),
        ("shape.npz", ["--clutter-map", "2-D grid"]),
        ("broken.npz", ["--clutter-map", "broken.npz"]),
        ("map.txt", ["--clutter-map", ".npz or .csv"]),
        ("missing.csv", ["--clutter-map", "does not exist"]),
    ],
)
def test_cli_refuses_bad_maps_in_one_line(map_files, name, fragments):
    _assert_error(["track", "--clutter-map", str(map_files / name), *SMALL], *fragments)


def test_cli_refuses_a_map_that_does_not_cover_the_scans(map_files, tmp_path):
    scans = tmp_path / "s.csv"
    code = _run(["simulate", "--n-steps", "2", "--lambda-target", "20", "--out", str(scans)])[0]
    assert code == 0
    _assert_error(["track", "--scans", str(scans), "--clutter-map", str(map_files / "small.npz"),
                   *SMALL], "--clutter-map", "does not cover the scans", "scan 0")


def test_cli_refuses_fields_a_map_fixes_and_map_archives(map_files, tmp_path):
    good = str(map_files / "good.csv")
    _assert_error(["track", "--clutter-map", good, "--lambda-clutter", "5", *SMALL],
                  "--lambda-clutter", "does not apply with --clutter-map")
    _assert_error(["simulate", "--clutter-map", good, "--out", str(tmp_path / "x.npz")],
                  "--out", ".csv or .parquet")
    archive = tmp_path / "a.npz"
    assert _run(["simulate", "--n-steps", "2", "--out", str(archive)])[0] == 0
    _assert_error(["track", "--scans", str(archive), "--clutter-map", good, "--no-progress"],
                  "--clutter-map", "cannot be combined with the scenario archive")


# --- a clutter intensity of one's own --------------------------------------------------------


class _Through:
    """A map seen only through the three members of the protocol."""

    def __init__(self, cmap: ClutterMap) -> None:
        self._map = cmap
        self.c_min, self.c_max = cmap.c_min, cmap.c_max

    def evaluate(self, x, y):
        return self._map.evaluate(x, y)


class _Radial:
    """``c(z) = c0 (1 + |z|^2 / s^2)`` capped at ``c_max``: no grid, evaluated exactly."""

    c_min, c_max = 0.01, 0.05

    def evaluate(self, x, y):
        return np.minimum(0.01 * (1.0 + (x * x + y * y) / 900.0), self.c_max)


class _Broken:
    def __init__(self, value, c_min=0.01, c_max=0.05, shape=None):
        self.value, self.c_min, self.c_max, self.shape = value, c_min, c_max, shape

    def evaluate(self, x, y):
        return np.full(self.shape or np.shape(x), self.value)


@pytest.mark.parametrize("kwargs", BIT_CASES, ids=lambda k: "-".join(map(str, k.values())))
def test_an_intensity_of_ones_own_tracks_bit_for_bit_like_the_map_it_reads(uniform_pair,
                                                                           kwargs):
    """The likelihoods ask a clutter intensity for its values and its range only: a map behind
    the protocol gives the map's own numbers, in every method."""
    _, sc_map = uniform_pair
    meas = sc_map.model.measurement
    own = MappedClutterLikelihood(meas.lambda_target, _Through(meas.clutter_map), meas.meas_cov)
    sc_own = dataclasses.replace(sc_map, model=TrackingModel(sc_map.model.motion, own))
    a = smcmc.track(sc_map, seed=5, n_iter=150, n_burn=30, **kwargs)
    b = smcmc.track(sc_own, seed=5, n_iter=150, n_burn=30, **kwargs)
    assert a.estimates.tobytes() == b.estimates.tobytes()
    assert a.covariances.tobytes() == b.covariances.tobytes()
    assert own.hessian_bound == meas.hessian_bound
    assert math.isnan(own.lambda_clutter) and math.isnan(own.clutter_area)


def test_an_intensity_of_ones_own_reaches_k_targets_and_the_index():
    from smcmc.data.presets import preset
    from smcmc.models import MultiTargetLikelihood

    sc = smcmc.simulate(preset("parallel", n_targets=2, n_steps=3, lambda_target=60.0,
                               lambda_clutter=300.0), seed=2)
    meas = sc.model.measurement
    own = MultiTargetLikelihood(meas.lambda_targets, meas.meas_covs, clutter_map=_Radial())
    sc_own = dataclasses.replace(sc, model=TrackingModel(sc.model.motion, own))
    pts = np.concatenate(sc.scans)
    c = own.clutter_at(pts[:, 0], pts[:, 1])
    np.testing.assert_array_equal(c, _Radial().evaluate(pts[:, 0], pts[:, 1]))
    for method in ("standard", "delayed", "subsampled"):
        res = smcmc.track(sc_own, method=method, seed=1, n_iter=120, n_burn=30)
        assert res.estimates.shape == (3, 2, 4) and np.all(np.isfinite(res.estimates))
        # 60 points a scan around each target against ~0.02 clutter per unit area: each target
        # is held, its error a fraction of Sigma's 1 sd, far below a lost track's several sd.
        assert res.mean_rmse < 1.0


@pytest.mark.parametrize(
    ("intensity", "fragment"),
    [
        (object(), "clutter_map must be a ClutterMap or a clutter intensity"),
        (_Broken(0.02, c_min=0.0), r"clutter_map: its range must be finite with 0 < c_min"),
        (_Broken(0.02, c_min=0.05, c_max=0.01), r"0 < c_min <= c_max"),
        (_Broken(0.02, c_max=math.inf), r"its range must be finite"),
        (_Broken(0.02, c_min="low"), r"c_min and c_max must be numbers"),
    ],
)
def test_a_bad_intensity_is_refused_naming_the_parameter(intensity, fragment):
    with pytest.raises(ValueError, match=fragment):
        MappedClutterLikelihood(20.0, intensity)


@pytest.mark.parametrize(
    ("intensity", "fragment"),
    [
        (_Broken(0.2), r"clutter_map: evaluate returned 0.2 at .* outside its range"),
        (_Broken(math.nan), r"clutter_map: evaluate returned nan"),
        (_Broken(0.02, shape=(3,)), r"clutter_map: evaluate returned shape \(3,\)"),
    ],
)
def test_an_intensity_outside_its_range_is_refused_when_the_scan_is_loaded(intensity, fragment):
    sc = smcmc.simulate(smcmc.ScenarioConfig(n_steps=2, lambda_target=20.0,
                                             lambda_clutter=80.0), seed=0)
    model = TrackingModel(measurement=MappedClutterLikelihood(20.0, intensity))
    with pytest.raises(ValueError, match=fragment):
        smcmc.track(scans=sc.scans, model=model, prior_mean=sc.prior_mean,
                    prior_cov=sc.prior_cov, n_iter=10, n_burn=2)


def test_a_checkpoint_refuses_an_intensity_it_cannot_store(tmp_path):
    sc = smcmc.simulate(smcmc.ScenarioConfig(n_steps=2, lambda_target=20.0,
                                             lambda_clutter=80.0), seed=0)
    model = TrackingModel(measurement=MappedClutterLikelihood(20.0, _Radial()))
    tracker = smcmc.Tracker(model, sc.prior_mean, sc.prior_cov, seed=1, n_iter=20, n_burn=5)
    tracker.update(sc.scans[0])
    with pytest.raises(ValueError, match=r"a checkpoint stores clutter maps.*_Radial"):
        tracker.save(tmp_path / "t.ckpt")
