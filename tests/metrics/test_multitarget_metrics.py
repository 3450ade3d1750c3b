"""Multi-target metrics (src/smcmc/metrics/target_sets.py): GOSPA and OSPA against hand values
and Stone Soup's reference implementations, assigned RMSE, label swaps, bad input."""

from __future__ import annotations

import datetime
import math

import numpy as np
import pytest
from stonesoup.metricgenerator.ospametric import GOSPAMetric, OSPAMetric
from stonesoup.types.state import State

from smcmc.metrics.target_sets import assigned_rmse, gospa, gospa_series, label_swaps, ospa


def test_gospa_of_a_hand_case():
    # One truth found at distance 1, one missed (farther than c from every estimate).
    g = gospa([[0.0, 0.0], [10.0, 0.0]], [[1.0, 0.0]], c=5.0, p=2.0)
    assert g.localisation == 1.0
    assert g.missed == 12.5 and g.false == 0.0
    assert g.distance == pytest.approx(math.sqrt(13.5), rel=1e-15)
    assert g.truth_to_estimate.tolist() == [0, -1]
    # Empty sets: everything is missed, or false, at c^p / 2 each.
    assert gospa(np.empty((0, 2)), [[1.0, 2.0], [3.0, 4.0]], c=2.0).false == 4.0
    assert gospa([[1.0, 2.0]], np.empty((0, 4)), c=2.0).missed == 2.0
    assert gospa(np.empty((0, 2)), np.empty((0, 2)), c=2.0).distance == 0.0


def test_a_pair_at_the_cut_off_is_not_a_pair():
    g = gospa([[0.0, 0.0]], [[3.0, 4.0]], c=5.0)
    assert g.localisation == 0.0 and g.missed == g.false == 12.5
    assert g.truth_to_estimate.tolist() == [-1]


def test_gospa_reads_the_positions_of_states():
    states = np.array([[0.0, 0.0, 9.0, -9.0]])
    assert gospa(states, [[0.0, 1.0, 0.0, 0.0]], c=3.0).localisation == 1.0


def _stone_soup_states(points: np.ndarray, when: datetime.datetime) -> list:
    return [State(np.array([[p[0]], [p[1]]]), timestamp=when) for p in points]


@pytest.mark.parametrize("p", [1.0, 2.0, 3.0])
def test_gospa_and_ospa_agree_with_stone_soup(p):
    """Random scenes of 0..6 truths and 0..6 estimates, some near, some far (seeded); Stone
    Soup's GOSPAMetric and OSPAMetric are the reference. Both solve the same assignment, so they
    agree to rounding (1e-9 relative: the sums' order differs)."""
    rng = np.random.default_rng(11)
    when = datetime.datetime(2026, 1, 1)
    ref_g = GOSPAMetric(c=4.0, p=p)
    ref_o = OSPAMetric(c=4.0, p=p)
    for _ in range(60):
        n, m = rng.integers(0, 7, size=2)
        truth = rng.uniform(-10, 10, (n, 2))
        near = truth[rng.permutation(n)[: min(n, m)]] + rng.normal(0, 1.5, (min(n, m), 2))
        est = np.vstack([near, rng.uniform(-10, 10, (m - min(n, m), 2))])
        got = gospa(truth, est, c=4.0, p=p)
        if n == m == 0:  # Stone Soup needs a time stamp, hence a state
            assert got.distance == 0.0
            continue
        want, _ = ref_g.compute_gospa_metric(
            _stone_soup_states(est, when), _stone_soup_states(truth, when)
        )
        for part in ("distance", "localisation", "missed", "false"):
            assert getattr(got, part) == pytest.approx(want.value[part], rel=1e-9, abs=1e-12)
        want_o = ref_o.compute_OSPA_distance(
            _stone_soup_states(est, when), _stone_soup_states(truth, when)
        )
        assert ospa(truth, est, c=4.0, p=p) == pytest.approx(want_o.value, rel=1e-9)


def test_gospa_is_a_metric_on_random_sets():
    """The triangle inequality (GOSPA with alpha = 2 is a metric for p >= 1), on seeded random
    sets; rounding slack 1e-12."""
    rng = np.random.default_rng(5)
    for _ in range(200):
        a, b, c_ = (rng.uniform(-6, 6, (rng.integers(0, 5), 2)) for _ in range(3))
        ab = gospa(a, b, c=3.0).distance
        bc = gospa(b, c_, c=3.0).distance
        ac = gospa(a, c_, c=3.0).distance
        assert ac <= ab + bc + 1e-12
        assert gospa(a, a, c=3.0).distance == 0.0


def _two_crossing(swap_at: int | None):
    t = np.arange(10.0)
    truth = np.zeros((10, 2, 4))
    truth[:, 0, 0], truth[:, 1, 0] = t, -t
    truth[:, :, 1] = 1.0
    est = truth + 0.1
    if swap_at is not None:
        est[swap_at:] = est[swap_at:, ::-1]
    return truth, est


def test_label_swaps_count_the_scans_where_the_labels_change():
    truth, est = _two_crossing(None)
    assert label_swaps(truth, est) == 0
    truth, est = _two_crossing(6)
    assert label_swaps(truth, est) == 1
    # The assignment follows the labels: the swapped estimates are still 0.1 off in x and y.
    np.testing.assert_allclose(assigned_rmse(truth, est), [0.1, 0.1], rtol=1e-12)
    assert label_swaps(truth[:, 0], est[:, 0]) == 0  # one target, (T, 4)


def test_targets_at_one_point_are_a_tie_not_a_swap():
    # Two true targets meet (1e-8 apart) at scan 2, where the other labelling is cheaper by
    # 2e-16, a rounding-level tie; the estimates keep their labels before and after, so no swap
    # is counted there, nor one back at scan 3.
    t = np.arange(5.0) - 2.0
    truth = np.zeros((5, 2, 4))
    truth[:, 0, 0], truth[:, 1, 1] = t, t
    truth[2, 1, 0] = 1e-8
    est = truth + 0.05
    est[2, 0, :2], est[2, 1, :2] = truth[2, 1, :2] + 0.05, truth[2, 0, :2] + 0.05
    assert label_swaps(truth, est) == 0
    est[3:] = est[3:, ::-1]  # a real swap after the meeting
    assert label_swaps(truth, est) == 1


def test_gospa_series_per_scan():
    truth, est = _two_crossing(None)
    s = gospa_series(truth, est[:, :1], c=1.0)
    np.testing.assert_allclose(s["localisation"], 0.02, rtol=1e-12)  # 0.1^2 + 0.1^2
    np.testing.assert_allclose(s["missed"], 0.5)
    np.testing.assert_allclose(s["distance"] ** 2, s["localisation"] + s["missed"] + s["false"])


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"c": 0.0}, "c must be a finite number > 0"),
        ({"c": float("inf")}, "c must be a finite number > 0"),
        ({"c": 1.0, "p": 0.5}, "p must be a finite number >= 1"),
        ({"c": "x"}, "c and p must be numbers"),
    ],
)
def test_bad_cut_off_or_order_is_refused_by_name(kwargs, match):
    with pytest.raises(ValueError, match=match):
        gospa([[0.0, 0.0]], [[1.0, 1.0]], **kwargs)


def test_bad_sets_are_refused_by_name():
    with pytest.raises(ValueError, match="truth must be finite"):
        gospa([[np.nan, 0.0]], [[1.0, 1.0]], c=1.0)
    with pytest.raises(ValueError, match=r"estimates must be an \(n, 4\) array"):
        ospa([[0.0, 0.0]], [[1.0, 1.0, 1.0]], c=1.0)
    truth, est = _two_crossing(None)
    with pytest.raises(ValueError, match="estimates must have the shape of truth"):
        assigned_rmse(truth, est[:, :1])
    with pytest.raises(ValueError, match="one row per scan"):
        gospa_series(truth, est[:5], c=1.0)
