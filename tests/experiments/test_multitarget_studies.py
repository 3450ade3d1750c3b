"""Studies of several targets: the schema (presets, per-target arrays, baselines), the built-in
studies ``targets``, ``separation`` and ``lowrate``, their records and tables, and the one-target
studies left exactly as they were.

The runs are tiny (a few points per target, T = 3, N = 40, one run per cell) so that the file
runs in well under a minute on two cores; nothing here is statistical or about wall time (the
slope of the cost against K is checked to be reported, not for its value).
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from test_experiments import TINY

from smcmc import filters
from smcmc.bench.suite import format_study_table, run_study_suite
from smcmc.data.presets import preset
from smcmc.experiments import (
    load_results,
    load_study,
    parse_study,
    run_study,
    study_from_dict,
    write_report,
)
from smcmc.experiments.runner import tasks_of
from smcmc.experiments.summary import cost_slopes, summary_table
from smcmc.experiments.tasks import run_task

#: Hashes of the one-target studies (full and quick preset): no change of the code may alter a
#: parameter set unnoticed, since a result folder resumes only under its own hash. Last changed
#: in 0.2.0, when the fast variant stopped taking ``cache`` (the study's shared ``cache = true``
#: reaches the paper's variant only) and its kernel changed, so that 0.1's folders are refused.
ONE_TARGET_HASHES = {
    "covariance": (
        "90209e40ffce20d2def4af8dc647eef2b53b8400accca1f49dd8e0ac0dac8115",
        "b7cd8dee2a79157906c21b257b098790e6f666244b417ddd5a95c0f0b8749542",
    ),
    "measurements": (
        "f49f02f2237b26a8bb02675e8abf72798b5bbee01145ac1a4f56b3be6cf687ef",
        "a0ff6e0f565648e6eb8cbaf8f173b1154205955aaa625e632452e7fe625c7f64",
    ),
    "ratio": (
        "ec0862985622fa1e2fcf08df257c2220124c1997e400f5ee5557ef9ed0b9c2c6",
        "fccbf2a12e4e68d0786551f432fe0be187e7b38308e24bd85dbe0a7cc2861c52",
    ),
    "regimes": (
        "40fb3408576264ce64f32e0e271298eb17550f468c0ed299430fc931187d7924",
        "7e82fdb4d1e09b5621447b969a43fc2184446ceb359e04f8b631bf341c722fa0",
    ),
}

#: The hash (full, quick) of the ``tiny`` study of tests/experiments/test_experiments.py and the
#: columns of its first task's record, all taken before the change.
TINY_HASHES = (
    "f4c0b8d0f2dfba9f930be878aa52db94095babc590eb2bc53f088a6bc96a5b38",
    "28ffded6a64315a9412231f7d09964384241f69befc42514d0e66a7b65399970",
)
ONE_TARGET_COLUMNS = [
    "acceptance_joint", "acceptance_refine", "coverage50", "coverage90", "ess_position",
    "ess_velocity", "est_x", "est_y", "gradient_evaluations", "kept", "likelihood_evaluations",
    "lost", "mean_points", "mean_rmse", "method", "method_name", "n_points", "n_steps", "nees",
    "nees_mean", "options", "rmse", "run", "seconds", "setting", "setting_index", "study_hash",
    "subsample_fraction", "truth_x", "truth_y",
]
#: ... and its numbers (the first task: setting "low", run 0, standard).
TINY_FIRST = {"mean_rmse": 0.43253035201825735, "likelihood_evaluations": 7388}

GOSPA_FIELDS = (
    "n_targets", "gospa", "gospa_localisation", "gospa_missed", "gospa_false", "gospa_c",
    "label_swaps", "mean_rmse", "seconds",
)

#: A two-target study written out with per-target arrays (no preset).
ARRAYS = """
name = "arrays"
runs = 1
methods = ["standard"]

[base]
n_steps = 3
n_iter = 40
n_burn = 10
lambda_clutter = 50.0

[[settings]]
label = "two"
n_targets = 2
initial_states = [[-10.0, -10.0, 1.0, 1.0], [10.0, -10.0, -1.0, 1.0]]
lambda_target = [30.0, 10.0]
truth_noise = false
"""


def tiny_quick(name: str):
    """The built-in study's quick preset, shrunk further: a few points per target, T = 3,
    N = 40, one run per cell (the study's own settings, methods and reference)."""
    data = load_study(name).to_dict()
    data["quick"] = {
        **data.get("quick", {}), "runs": 1, "n_steps": 3, "n_iter": 40, "n_burn": 10,
        "lambda_target": 20.0, "lambda_clutter": 100.0,
    }
    return study_from_dict(data, f"tiny {name}").quick_preset()


# --- one target: as before ------------------------------------------------------------------


def test_one_target_studies_keep_their_hashes_and_records():
    for name, (full, quick) in ONE_TARGET_HASHES.items():
        study = load_study(name)
        assert (study.hash, study.quick_preset().hash) == (full, quick), name
        assert not study.several_targets
    tiny = parse_study(TINY)
    assert (tiny.hash, tiny.quick_preset().hash) == TINY_HASHES
    task = tasks_of(tiny)[0]
    assert not task.several_targets
    record = run_task(task)
    assert sorted(record) == ONE_TARGET_COLUMNS
    assert record["mean_rmse"] == TINY_FIRST["mean_rmse"]
    assert record["likelihood_evaluations"] == TINY_FIRST["likelihood_evaluations"]


# --- the schema -----------------------------------------------------------------------------


def test_new_studies_parse_with_their_cells():
    targets = load_study("targets")
    assert [m.label for m in targets.methods] == ["standard", "standard-full", "fast", "delayed"]
    assert [m.method for m in targets.methods] == ["standard", "standard", "subsampled", "delayed"]
    assert dict(targets.methods[1].options) == {"index": False}
    assert targets.reference == "standard" and targets.several_targets
    cells = {s.label: s for s in targets.resolve()}
    assert list(cells) == ["K=1", "K=2", "K=5", "K=10", "K=20"]
    for label, s in cells.items():
        k = int(label[2:])
        sc = s.scenario
        assert sc.get("n_targets", 1) == k
        assert np.all(np.asarray(sc["lambda_target"]) == 500.0)
        assert (sc["lambda_clutter"], sc["clutter_area"]) == (2000.0, 4.0e4)
    assert cells["K=5"].scenario == preset(
        "swarm", n_targets=5, n_steps=20, dt=1.0, sigma_x=0.5, lambda_target=500.0,
        lambda_clutter=2000.0, clutter_area=4.0e4, meas_cov=np.eye(2),
    ).to_dict()
    assert [s.label for s in targets.quick_preset().resolve()] == ["K=1", "K=2", "K=5", "K=10"]

    separation = load_study("separation")
    assert [m.method for m in separation.methods] == [
        "standard", "subsampled", "delayed", "cluster-track"
    ]
    assert [m.label for m in separation.methods] == ["standard", "fast", "delayed", "cluster-track"]
    cells = {s.label: s for s in separation.resolve()}
    assert list(cells) == [
        "s=1", "s=2", "s=3", "s=5", "s=10", "s=3,clutter=8000", "s=10,clutter=8000",
        "s=10,clutter=20000",
    ]
    for label in ("s=1", "s=3", "s=10"):
        sep = float(label[2:])
        states = np.asarray(cells[label].scenario["initial_states"])
        assert np.linalg.norm(states[0, :2] - states[1, :2]) == pytest.approx(sep)
        assert cells[label].scenario["truth_noise"] is False
    assert cells["s=3,clutter=8000"].scenario["lambda_clutter"] == 8000.0
    assert cells["s=3,clutter=8000"].scenario["initial_states"] == (
        cells["s=3"].scenario["initial_states"]
    )

    lowrate = load_study("lowrate")
    assert [m.label for m in lowrate.methods] == ["standard", "fast", "delayed"]
    for s, rate in zip(lowrate.resolve(), (5.0, 20.0), strict=True):
        assert s.scenario["n_targets"] == 5
        assert s.scenario["lambda_target"] == [rate] * 5
        assert s.scenario["lambda_clutter"] == 2000.0


def test_cluster_track_is_a_study_method_not_a_track_method():
    assert "cluster-track" not in filters.methods()
    text = ARRAYS.replace('methods = ["standard"]', 'methods = ["standard", "cluster-track"]')
    study = parse_study(text.replace("[base]", "[base]\nmin_samples = 5"))
    assert study.resolve()[0].options["cluster-track"] == {"min_samples": 5}
    # min_samples reaches only the baseline, proposal_cov only the sampler.
    study = parse_study(text.replace("[base]", "[base]\nproposal_cov = 0.02"))
    assert study.resolve()[0].options == {
        "standard": {"proposal_cov": 0.02}, "cluster-track": {},
    }
    bad = text.replace(
        '"cluster-track"]', '{ method = "cluster-track", options = { eps_sds = -1.0 } }]'
    )
    with pytest.raises(ValueError, match=re.escape("methods[1].options.eps_sds") + ".*eps_sds"):
        parse_study(bad)
    with pytest.raises(ValueError, match=re.escape("base.gate") + ".*no method"):
        parse_study(ARRAYS.replace("[base]", "[base]\ngate = 4.0"))


@pytest.mark.parametrize(
    ("edit", "needle"),
    [
        # Per-target arrays of the wrong length, refused by name.
        (lambda t: t.replace("[30.0, 10.0]", "[30.0, 10.0, 5.0]"),
         r"settings\[0\] \('two'\): lambda_target must be .* shape \(2,\), got shape \(3,\)"),
        (lambda t: t.replace("truth_noise = false", "truth_noise = false\n"
                             "meas_cov = [[[1.0, 0.0], [0.0, 1.0]]]"),
         r"settings\[0\] \('two'\): meas_cov must be"),
        (lambda t: t.replace(", [10.0, -10.0, -1.0, 1.0]]", "]"),
         r"settings\[0\] \('two'\): initial_states must have shape \(2, 4\)"),
        # The type checks built from the ScenarioConfig fields.
        (lambda t: t.replace("truth_noise = false", "truth_noise = 0"),
         r"settings\[0\] \('two'\)\.truth_noise: must be true or false"),
        (lambda t: t.replace("initial_states = [[-10.0, -10.0, 1.0, 1.0], "
                             "[10.0, -10.0, -1.0, 1.0]]", "initial_states = 1.0"),
         r"\.initial_states: must be an array of numbers"),
        (lambda t: t.replace("[30.0, 10.0]", '"many"'),
         r"\.lambda_target: must be a number or an array of numbers"),
        # Presets: a known name, their own keywords only with a preset, the preset's own.
        (lambda t: t.replace('label = "two"', 'label = "two"\npreset = "ring"'),
         r"\.preset: must be one of crossing, parallel, swarm"),
        (lambda t: t.replace('label = "two"', 'label = "two"\nseparation = 2.0'),
         r"separation: a keyword of the scenario presets; name the preset"),
        (lambda t: t.replace('label = "two"', 'label = "two"\npreset = "parallel"'),
         r"initial_states: the parallel preset places its targets itself"),
        (lambda t: t.replace("[base]", '[base]\npreset = "swarm"\nseparation = 2.0'),
         r"unknown parameter\(s\) of preset swarm: separation"),
    ],
)
def test_bad_several_target_settings_are_refused_by_name(edit, needle):
    with pytest.raises(ValueError, match=needle):
        parse_study(edit(ARRAYS), source="arrays")


def test_per_target_arrays_resolve_and_cost():
    study = parse_study(ARRAYS)
    assert study.several_targets
    sc = study.resolve()[0].scenario
    assert sc["n_targets"] == 2 and sc["lambda_target"] == [30.0, 10.0]
    task = tasks_of(study)[0]
    assert task.several_targets
    assert task.cost == pytest.approx(40 * 3 * (40.0 + 50.0 + 1.0))


# --- the built-in studies, end to end ------------------------------------------------------


def check_records(df, study) -> None:
    ks = {s.label: s.scenario.get("n_targets", 1) for s in study.resolve()}
    assert len(df) == sum(len(s.options) for s in study.resolve()) * study.runs
    for _, r in df.iterrows():
        for col in GOSPA_FIELDS:
            assert math.isfinite(float(r[col])), (r["setting"], r["method"], col)
        k = ks[r["setting"]]
        assert r["n_targets"] == k
        assert len(r["gospa_scan"]) == r["n_steps"] and len(r["assigned_rmse"]) == k
        assert np.mean(r["gospa_scan"]) == pytest.approx(r["gospa"])
        assert len(r["est_x"]) == len(r["truth_x"]) == r["n_steps"] * k
        assert r["gospa_c"] == pytest.approx(5.0)
        assert r["label_swaps"] >= 0 and (k > 1 or r["label_swaps"] == 0)


@pytest.mark.parametrize("name", ["targets", "separation", "lowrate"])
def test_quick_presets_run_end_to_end(name, tmp_path):
    study = tiny_quick(name)
    summary = run_study(study, tmp_path / name, backend="serial", progress=False)
    assert summary.computed == summary.total and not summary.failed
    df = load_results(tmp_path / name)
    check_records(df, study)
    if name == "separation":
        cluster = df[df["method"] == "cluster-track"]
        assert (cluster["likelihood_evaluations"] == 0).all()
        assert (cluster["subsample_fraction"] == 0.0).all()
    text = write_report(tmp_path / name).read_text()
    assert "## Several targets" in text and "GOSPA/standard" in text
    assert ("log-log slope of seconds per scan against K" in text) == (name == "targets")
    table = summary_table(df, [m.label for m in study.methods], study.reference)
    ratio = table.set_index(["setting", "method"])["gospa_ratio"]
    assert ratio.xs("standard", level="method").isna().all()
    assert ratio.drop("standard", level="method").notna().all()
    if name == "targets":
        assert set(cost_slopes(table)) == {"standard", "standard-full", "fast", "delayed"}


def test_study_suite_prints_the_several_target_table(tmp_path):
    data = load_study("separation").to_dict()
    study = tiny_quick("separation")
    raw = run_study_suite(tmp_path / "bench", study, cells=["s=3", "s=10"])
    assert set(raw["method"]) == {"standard", "fast", "delayed", "cluster-track"}
    assert {"gospa", "gospa_missed", "n_targets"} <= set(raw.columns)
    assert "gospa_scan" not in raw.columns and "assigned_rmse" not in raw.columns
    table = summary_table(raw, [m["label"] for m in data["methods"]], "standard")
    text = format_study_table(table, "standard")
    assert "several targets:" in text
    head = next(line for line in text.splitlines() if line.startswith("setting") and "K" in line)
    assert re.search(r"GOSPA\s+GOSPA/standard\s+loc\s+missed\s+false\s+swaps", head)
    assert "log-log slope" not in text  # one K only
