"""Method options declared once (src/smcmc/options.py, src/smcmc/filters/registry.py): every
declared option reaches track's validation, the command line, the study schema, the bench
configurations' check and the README's table, and a new option needs nothing more."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

import smcmc
from smcmc import cli, filters
from smcmc.bench.suite import BenchConfig, check_options
from smcmc.cli import track as track_command
from smcmc.experiments import study
from smcmc.filters import registry
from smcmc.options import Option, resolve
from smcmc.tracking import inputs

README = Path(__file__).resolve().parents[1] / "README.md"


def _every_option():
    for m in filters.methods():
        for o in filters.declared_options(m):
            yield m, o


def _bad_value(o: Option):
    return {"bool": 1, "int": -1, "float": -1.0, "choice": "no-such", "cov": -1.0}[o.kind]


def test_readme_holds_exactly_the_generated_options_table():
    text = README.read_text(encoding="utf-8")
    start = text.index(filters.README_BEGIN) + len(filters.README_BEGIN)
    end = text.index(filters.README_END)
    assert text[start:end].strip("\n") == filters.options_table(), (
        "README's options table is stale: run "
        "python -c 'import smcmc.filters as f; f.update_readme()'"
    )


@pytest.mark.parametrize(("method", "opt"), list(_every_option()), ids=lambda x: str(x))
def test_every_declared_option_reaches_every_consumer(method, opt):
    # track's validation: the default is accepted, a bad value rejected by name.
    given = {opt.name: opt.default}
    variant = None
    if opt.variants is not None:
        variant = opt.variants[0]
        given["variant"] = variant
    assert opt.name in filters.resolve_options(method, given)
    with pytest.raises(ValueError, match=opt.name):
        filters.resolve_options(method, {**given, opt.name: _bad_value(opt)})
    # The command line: a flag, routed to this method.
    parser = cli.build_parser()
    track_parser = parser._subparsers._group_actions[0].choices["track"]
    flags = {s for a in track_parser._actions for s in a.option_strings}
    assert opt.cli_flag in flags
    assert (opt.name, opt.name) in inputs.METHOD_OPTIONS[method]
    # The study schema: its kind, and the option among the method's.
    assert study._OPTION_KINDS[opt.name] == opt.study_kind
    assert opt.name in study.METHOD_OPTIONS[method]
    # smcmc bench's configurations are checked against it.
    check_options(method, given, "test")
    with pytest.raises(ValueError, match=f"test: .*{opt.name}"):
        check_options(method, {**given, opt.name: _bad_value(opt)}, "test")
    # The README's table.
    assert f"`{opt.name}`" in filters.options_table()


def test_a_new_option_is_one_declaration(monkeypatch):
    """Declaring a dummy option on a copy of the bootstrap method makes track validate it, the
    command line offer it, the study schema type it and the README table list it."""
    spec = registry.method("bootstrap")
    dummy = Option("dummy_level", "float", 0.25, "a test option", range="unit", metavar="L")
    seen = {}

    def runner(problem, base, n_iter, n_burn, opts, tick):
        seen.update(opts)
        return spec.runner(problem, base, n_iter, n_burn, {"n_particles": 20}, tick)

    monkeypatch.setitem(
        registry._METHODS, "bootstrap",
        dataclasses.replace(spec, runner=runner, options=(*spec.options, dummy)),
    )
    sc = smcmc.simulate(smcmc.ScenarioConfig(n_steps=2, lambda_target=20.0,
                                             lambda_clutter=20.0), seed=0)
    smcmc.track(sc, method="bootstrap", dummy_level=0.5)
    assert seen["dummy_level"] == 0.5
    with pytest.raises(ValueError, match=r"dummy_level must lie in \[0, 1\]"):
        smcmc.track(sc, method="bootstrap", dummy_level=2.0)
    assert "dummy_level" in filters.method_options("bootstrap")
    track_parser = cli.build_parser()._subparsers._group_actions[0].choices["track"]
    assert "--dummy-level" in track_parser.format_help()
    assert "| `dummy_level` | number in [0, 1] | 0.25 | a test option |" in filters.options_table()
    # The study schema: typed and range-checked from the declaration.
    assert study._OPTION_KINDS["dummy_level"] == "number"
    assert "dummy_level" in study.METHOD_OPTIONS["bootstrap"]
    with pytest.raises(ValueError, match=r"dummy_level must lie in \[0, 1\]"):
        study._option("dummy_level", 3.0)


def test_variant_options_are_refused_for_the_other_variant():
    with pytest.raises(ValueError, match=r"option\(s\) bound do not apply to variant='fast'"):
        filters.resolve_options("subsampled", {"bound": "taylor"})
    with pytest.raises(
        ValueError, match=r"option\(s\) first_batch, strata do not apply to variant='paper'"
    ):
        filters.resolve_options(
            "subsampled", {"variant": "paper", "first_batch": 2, "strata": False}
        )
    paper = filters.resolve_options("subsampled", {"variant": "paper"})
    assert "strata" not in paper and paper["bound"] == "taylor"
    fast = filters.resolve_options("subsampled", {})
    assert "bound" not in fast and fast["strata"] is True


def test_compatibility_defaults_come_from_the_declarations():
    assert filters.FAST_DEFAULTS["strata"] == filters.defaults("subsampled", "fast")["strata"]
    assert filters.SUBSAMPLE_DEFAULTS == {"delta": 0.1, "gamma": 1.2, "p": 2.0, "bound": "taylor"}
    assert filters.DELAYED_DEFAULTS["guard"] == 0.5


def test_resolve_checks_kinds_and_unknown_names():
    decl = (
        Option("flag", "bool", False, "h"),
        Option("cov", "cov", 0.01, "h"),
        Option("k", "int", 2, "h", choices=(1, 2), why="(why)"),
    )
    out = resolve(decl, {"flag": np.True_, "cov": 0.5})
    assert out["flag"] is True and np.array_equal(out["cov"], 0.5 * np.eye(4)) and out["k"] == 2
    with pytest.raises(ValueError, match=r"k must be 1 or 2 \(why\), got True"):
        resolve(decl, {"k": True})
    with pytest.raises(ValueError, match="unknown option"):
        resolve(decl, {"other": 1})


def test_bench_configurations_are_checked_when_defined():
    with pytest.raises(ValueError, match=r"configuration 'x': .*delta"):
        BenchConfig("x", "subsampled", {"delta": 2.0})
    with pytest.raises(ValueError, match="unknown option"):
        BenchConfig("x", "standard", {"n_particles": 3})


def test_one_warm_up_is_shared():
    from smcmc.experiments import tasks

    assert tasks.warm_up is filters.warm_up
    assert track_command.warm_up is filters.warm_up
    filters.warm_up("kalman")  # nothing compiled: returns at once
    filters.warm_up("particles")  # a peer, not a method: skipped
