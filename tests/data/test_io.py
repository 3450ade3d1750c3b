"""Reading and writing scans and scenarios (src/smcmc/data/io.py)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from smcmc import (
    ScanData,
    Scenario,
    ScenarioConfig,
    load_scenario,
    read_scans,
    save_scenario,
    simulate,
    write_scans,
)

FORMATS = ["csv", "parquet", "npz"]


@pytest.fixture
def scans(rng):
    """Scans with values over 10 decades (exact round trip needs all 17 digits) and an empty
    scan in the middle."""
    out = []
    for m in (50, 0, 1, 30):
        mag = 10.0 ** rng.uniform(-5, 5, size=(m, 1))
        out.append(rng.normal(size=(m, 2)) * mag)
    out.append(np.array([[0.1, -1.0 / 3.0], [np.pi, -0.0]]))
    return out


def _assert_same_scans(got, want):
    assert len(got) == len(want)
    for k, (g, w) in enumerate(zip(got, want, strict=True)):
        assert g.shape == (len(w), 2), f"scan {k}"
        assert g.dtype == np.float64
        np.testing.assert_array_equal(g, w, err_msg=f"scan {k}")


@pytest.mark.parametrize("fmt", FORMATS)
def test_round_trip_is_exact(tmp_path, scans, fmt):
    path = tmp_path / f"scans.{fmt}"
    write_scans(path, scans)
    data = read_scans(path)
    assert isinstance(data, ScanData)
    assert data.times is None
    _assert_same_scans(data.scans, scans)
    # Bit-exact, including the sign of zero.
    assert np.signbit(data.scans[-1][1, 1])


@pytest.mark.parametrize("fmt", FORMATS)
def test_trailing_empty_scans_round_trip(tmp_path, scans, fmt):
    path = tmp_path / f"scans.{fmt}"
    padded = [*scans, np.empty((0, 2)), np.empty((0, 2))]
    write_scans(path, padded)
    if fmt == "npz":
        # NPZ archives record the number of scans, so trailing empty scans survive as they are.
        _assert_same_scans(read_scans(path).scans, padded)
    else:
        # A table cannot know about trailing empty scans ...
        _assert_same_scans(read_scans(path).scans, scans)
    # ... n_scans restores them in every format.
    _assert_same_scans(read_scans(path, n_scans=len(padded)).scans, padded)
    with pytest.raises(ValueError, match="n_scans"):
        read_scans(path, n_scans=len(scans) - 1)
    with pytest.raises(ValueError, match="n_scans"):
        read_scans(path, n_scans=0)


@pytest.mark.parametrize("fmt", FORMATS)
def test_all_scans_empty(tmp_path, fmt):
    path = tmp_path / f"scans.{fmt}"
    empty = [np.empty((0, 2))] * 3
    write_scans(path, empty)
    if fmt == "npz":
        _assert_same_scans(read_scans(path).scans, empty)
    else:
        with pytest.raises(ValueError, match="no points"):
            read_scans(path)
    _assert_same_scans(read_scans(path, n_scans=3).scans, empty)


@pytest.mark.parametrize("fmt", FORMATS)
def test_time_column_round_trip(tmp_path, scans, fmt):
    path = tmp_path / f"scans.{fmt}"
    full = [s for s in scans if len(s)]  # a time column needs a point in every scan
    times = 1.0 / 3.0 + np.cumsum(np.array([0.1, 2.0, 1e-3, 7.0]))
    write_scans(path, full, times=times)
    data = read_scans(path)
    _assert_same_scans(data.scans, full)
    np.testing.assert_array_equal(data.times, times)


@pytest.mark.parametrize("fmt", FORMATS)
def test_times_with_empty_scan_refused_on_write_or_round_trip(tmp_path, scans, fmt):
    """Writing must not produce a file the reader cannot read: either refuse, or round trip."""
    path = tmp_path / f"scans.{fmt}"
    times = np.arange(len(scans), dtype=float)
    try:
        write_scans(path, scans, times=times)
    except ValueError as exc:
        assert "time" in str(exc)
        return
    data = read_scans(path)
    np.testing.assert_array_equal(data.times, times)


def test_write_rejects_bad_scans(tmp_path):
    with pytest.raises(ValueError, match=r"scans\[1\]"):
        write_scans(tmp_path / "s.csv", [np.zeros((2, 2)), np.zeros((2, 3))])
    with pytest.raises(ValueError, match=r"scans\[0\]"):
        write_scans(tmp_path / "s.csv", [np.array([[0.0, np.nan]])])
    with pytest.raises(ValueError, match="times"):
        write_scans(tmp_path / "s.csv", [np.zeros((2, 2))], times=[0.0, 1.0])
    with pytest.raises(ValueError, match=r"\.txt"):
        write_scans(tmp_path / "s.txt", [np.zeros((2, 2))])
    assert not (tmp_path / "s.csv").exists()  # nothing half-written


def test_column_names_are_case_and_space_insensitive(tmp_path):
    path = tmp_path / "s.csv"
    path.write_text(" Scan ,X, y\n1,0.5,2\n0,1,3\n1,4,5\n")
    data = read_scans(path)
    _assert_same_scans(data.scans, [np.array([[1.0, 3.0]]), np.array([[0.5, 2.0], [4.0, 5.0]])])


def test_rows_in_any_order_keep_their_order_within_a_scan(tmp_path):
    path = tmp_path / "s.parquet"
    frame = pd.DataFrame({"scan": [2, 0, 2, 0], "x": [1.0, 2.0, 3.0, 4.0], "y": [5.0, 6, 7, 8]})
    frame.to_parquet(path, index=False)
    data = read_scans(path)
    _assert_same_scans(
        data.scans,
        [np.array([[2.0, 6.0], [4.0, 8.0]]), np.empty((0, 2)), np.array([[1.0, 5.0], [3.0, 7.0]])],
    )


# ---------------------------------------------------------------------------------------------
# malformed files


def _csv(tmp_path, text, name="bad.csv"):
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("scan,x\n0,1\n", "missing column.*y"),
        ("x,y\n0,1\n", "missing column.*scan"),
        ("scan,x,y\n0,abc,2\n", "'x' must be numeric"),
        ("scan,x,y\n0,1,\n", "'y' holds NaN"),
        ("scan,x,y\n0,1,nan\n", "'y' holds NaN"),
        ("scan,x,y\n0,inf,1\n", "'x' holds NaN"),
        ("scan,x,y\n0,1,-inf\n", "'y' holds NaN"),
        ("scan,x,y\n-1,1,2\n", "'scan' must hold non-negative integers"),
        ("scan,x,y\n0,1,2\n1.5,1,2\n", "'scan' must hold non-negative integers"),
        ("scan,x,y,time\n0,1,2,0.0\n0,3,4,0.5\n", "'time' must be constant within scan 0"),
        ("scan,x,y,time\n0,1,2,1.0\n1,3,4,0.5\n", "'time' must increase"),
        ("scan,x,y,time\n0,1,2,1.0\n1,3,4,1.0\n", "'time' must increase"),
        ("scan,x,y,time\n0,1,2,1.0\n2,3,4,3.0\n", "scan 1 has no points"),
        ("scan,x,y\n", "no points"),
    ],
)
def test_malformed_csv(tmp_path, text, match):
    path = _csv(tmp_path, text)
    with pytest.raises(ValueError, match=match) as info:
        read_scans(path)
    assert str(path) in str(info.value)  # the message names the file


@pytest.mark.parametrize("fmt", ["parquet", "npz"])
@pytest.mark.parametrize(
    ("columns", "match"),
    [
        ({"scan": [0, 0], "x": [1.0, 2.0]}, "missing column"),
        ({"scan": [0, 0], "x": [1.0, np.nan], "y": [1.0, 2.0]}, "'x' holds NaN"),
        ({"scan": [0, 0], "x": [1.0, 2.0], "y": [1.0, np.inf]}, "'y' holds NaN"),
        ({"scan": [0, -1], "x": [1.0, 2.0], "y": [1.0, 2.0]}, "non-negative integers"),
        ({"scan": [0.0, 0.5], "x": [1.0, 2.0], "y": [1.0, 2.0]}, "non-negative integers"),
        ({"scan": [0, 0], "x": ["a", "b"], "y": [1.0, 2.0]}, "'x' must be numeric"),
        (
            {"scan": [0, 0], "x": [1.0, 2.0], "y": [1.0, 2.0], "time": [0.0, 1.0]},
            "constant within scan 0",
        ),
        (
            {"scan": [0, 1], "x": [1.0, 2.0], "y": [1.0, 2.0], "time": [1.0, 0.0]},
            "must increase",
        ),
    ],
)
def test_malformed_binary_files(tmp_path, fmt, columns, match):
    path = tmp_path / f"bad.{fmt}"
    if fmt == "npz":
        np.savez(path, **{k: np.asarray(v) for k, v in columns.items()})
    else:
        pd.DataFrame(columns).to_parquet(path, index=False)
    with pytest.raises(ValueError, match=match):
        read_scans(path)


def test_npz_columns_of_unequal_length(tmp_path):
    path = tmp_path / "bad.npz"
    np.savez(path, scan=np.array([0, 0]), x=np.array([1.0]), y=np.array([1.0, 2.0]))
    with pytest.raises(ValueError, match="same length"):
        read_scans(path)


def test_missing_file_and_unknown_suffix(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        read_scans(tmp_path / "nope.csv")
    path = _csv(tmp_path, "scan,x,y\n0,1,2\n", name="scans.txt")
    with pytest.raises(ValueError, match=r"\.csv, \.parquet, \.npz"):
        read_scans(path)


@pytest.mark.parametrize(
    ("name", "content"),
    [
        ("empty.csv", b""),
        ("empty.parquet", b""),
        ("empty.npz", b""),
        ("garbage.csv", b"\x00\xff\xfe binary \x00 junk"),
        ("garbage.parquet", b"not a parquet file at all"),
        ("garbage.npz", b"not an npz archive"),
    ],
)
def test_unreadable_file_is_a_value_error_naming_the_file(tmp_path, name, content):
    """Empty or corrupt files: a ValueError (the CLI's exit code 2) that names the file."""
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(ValueError) as info:
        read_scans(path)
    assert path.name in str(info.value)


@pytest.mark.parametrize("value", [np.array([1, 2]), np.array(np.nan), np.array(2.5)])
def test_malformed_recorded_n_scans_is_rejected(tmp_path, value):
    path = tmp_path / "bad.npz"
    np.savez(
        path, scan=np.array([0, 1]), x=np.array([1.0, 2.0]), y=np.array([1.0, 2.0]), n_scans=value
    )
    with pytest.raises(ValueError, match="n_scans") as info:
        read_scans(path)
    assert path.name in str(info.value)


@pytest.mark.filterwarnings("ignore:invalid value encountered in cast:RuntimeWarning")
def test_scan_index_too_large_is_rejected(tmp_path):
    path = _csv(tmp_path, "scan,x,y\n1e30,1,2\n")
    with pytest.raises(ValueError, match="scan"):
        read_scans(path)


# ---------------------------------------------------------------------------------------------
# scenarios


def _assert_same_full_scenario(got: Scenario, want: Scenario):
    _assert_same_scans(got.scans, want.scans)
    assert got.model == want.model
    np.testing.assert_array_equal(got.prior_mean, want.prior_mean)
    np.testing.assert_array_equal(got.prior_cov, want.prior_cov)
    for name in ("truth", "times", "n_target"):
        a, b = getattr(got, name), getattr(want, name)
        assert (a is None) == (b is None), name
        if a is not None:
            np.testing.assert_array_equal(a, b, err_msg=name)
    assert got.config == want.config


def test_scenario_round_trip(tmp_path):
    cfg = ScenarioConfig(
        n_steps=4, lambda_target=30.0, lambda_clutter=80.0, meas_cov=[[2.0, 0.6], [0.6, 0.5]]
    )
    s = simulate(cfg, seed=4)
    path = tmp_path / "sub" / "scenario.npz"
    save_scenario(path, s)
    _assert_same_full_scenario(load_scenario(path), s)
    # The archive is also a plain scans file.
    _assert_same_scans(read_scans(path).scans, s.scans)


def test_user_scenario_round_trip_with_times_and_no_truth(tmp_path):
    s = simulate(ScenarioConfig(n_steps=3, lambda_target=10.0, lambda_clutter=10.0), seed=1)
    user = Scenario(
        model=s.model,
        scans=s.scans,
        prior_mean=s.prior_mean,
        prior_cov=s.prior_cov,
        times=np.array([0.5, 1.25, 4.0]),
    )
    path = tmp_path / "user.npz"
    save_scenario(path, user)
    _assert_same_full_scenario(load_scenario(path), user)


def test_load_scenario_errors(tmp_path):
    with pytest.raises(ValueError, match="npz"):
        load_scenario(tmp_path / "missing.npz")
    with pytest.raises(ValueError, match="npz"):
        save_scenario(tmp_path / "s.csv", simulate(ScenarioConfig(n_steps=2), seed=0))
    plain = tmp_path / "plain.npz"
    write_scans(plain, [np.zeros((2, 2))])
    with pytest.raises(ValueError, match="not a scenario archive"):
        load_scenario(plain)


def test_scenario_with_a_cluster_round_trips_and_old_archives_load(tmp_path):
    import json

    cfg = ScenarioConfig(n_steps=3, lambda_target=10.0, lambda_clutter=20.0, cluster_rate=15.0,
                         cluster_offset=4.0, cluster_angle=2.0)
    s = simulate(cfg, seed=8)
    path = tmp_path / "cluster.npz"
    save_scenario(path, s)
    got = load_scenario(path)
    _assert_same_full_scenario(got, s)
    assert got.config.cluster_rate == 15.0 and got.config.cluster_angle == 2.0
    # An archive without a cluster stores the config as archives did before the cluster
    # fields existed, and such an archive loads with the cluster off.
    plain = tmp_path / "plain.npz"
    save_scenario(plain, simulate(ScenarioConfig(n_steps=2), seed=1))
    with np.load(plain) as f:
        stored = json.loads(str(f["config"]))
    assert not any(k.startswith("cluster") for k in stored)
    assert load_scenario(plain).config.cluster_rate == 0.0
