"""Studies as data: the TOML schema, its strict validation, and the resolved parameter grid.

A study compares tracking methods over a list of *settings* (one value of the swept parameter
each), on ``runs`` independent simulated scenarios per setting. The paper's three studies, the
regime sweep (``regimes``) and the studies of several targets (``targets``: cost against K;
``separation``: two targets from overlapping to apart, with the cluster-then-track baseline;
``lowrate``: five targets with few points each) ship as ``studies/*.toml`` inside this package;
a user writes their own with the same schema.

Schema
------
Top level (unknown keys are an error)::

    name = "measurements"        # required; letters, digits, '.', '_', '-'
    description = "..."          # optional text
    runs = 50                    # required, >= 1: independent runs N_I per setting
    seed = 0                     # optional, >= 0 (default 0): the study's root SeedSequence
    methods = ["standard", "subsampled"]   # required, non-empty; see below
    reference = "standard"       # optional: the method label ratios are taken against

    [base]                       # optional: parameters shared by every setting
    n_steps = 20                 # any ScenarioConfig field (n_steps, dt, sigma_x,
    lambda_target = 500.0        #   lambda_target, lambda_clutter, clutter_area,
    ...                          #   clutter_center, meas_cov, initial_state, prior_cov,
                                 #   cluster_rate, cluster_offset, cluster_sd, cluster_angle)
    n_iter = 500                 # sampler: n_iter (N), n_burn (N_burn)
    n_burn = 125
    proposal_cov = 0.01          # method options: proposal_cov (standard, subsampled),
    delta = 0.1                  #   delta, gamma, p, bound, cache, audit (subsampled),
    ...                          #   n_particles (bootstrap)

    [[settings]]                 # required, non-empty; one table per setting
    label = "250"                # required, unique
    lambda_target = 50.0         # any key allowed in [base]; overrides it
    lambda_clutter = 200.0

    [quick]                      # optional: what --quick runs (default: 3 runs, every setting)
    runs = 2                     # runs per setting of the quick preset
    settings = ["250"]           # only these settings (their seeds are those of the full study)
    n_particles = 2000           # any key allowed in [base], applied last (after QUICK_OVERRIDES)

Several targets
---------------
A setting describes ``K > 1`` targets in one of two ways (both in any table that takes
scenario parameters: ``[base]``, a setting, ``[quick]``)::

    preset = "parallel"          # a preset of smcmc.data.presets: crossing, parallel, swarm
    separation = 3.0             #   with its own keywords (separation, angle, heading, speed,
    n_targets = 2                #   layout_seed) and any ScenarioConfig field it takes

    n_targets = 2                # or the fields themselves: K, one initial state per target,
    initial_states = [[-10.0, -10.0, 1.0, 1.0], [10.0, -10.0, -1.0, 1.0]]
    lambda_target = [500.0, 50.0]   # a number (every target) or one per target; meas_cov and
    truth_noise = false             #   prior_cov likewise as (2, 2) / (K, 2, 2), (4, 4) / (K, 4, 4)

A preset places the targets itself (it refuses ``initial_states``); a preset keyword without
``preset`` is an error, and so is a per-target array of the wrong length (the message names
the field). The resolved scenario (and the hash) is the preset's :class:`ScenarioConfig`, so a
study of one target resolves exactly as before. When any setting of a study has ``K > 1``,
every task record of the study carries the multi-target metrics (GOSPA and its parts, label
swaps, per-target RMSE after assignment; see :mod:`smcmc.experiments.tasks`), at ``K = 1``
too, so that its cells compare.

An entry of ``methods`` is a method name accepted by :func:`smcmc.track` or a baseline of
:mod:`smcmc.experiments.baselines` (``"cluster-track"``), or a table with
keys ``method``, ``label`` (default: ``method``) and ``options`` to run one method with options
of its own, written inline on one line
(``{ method = "subsampled", label = "sub-df", options = { bound = "data-free" } }``) or, for
the whole list, as ``[[methods]]`` tables. Labels are unique and name the result files.
Two more keys of a method table: ``settings``, a list of setting labels, runs the method on
those settings only (an expensive reference where it is affordable; the ``reference`` method
runs everywhere); ``optional = true`` leaves the method out, and says so, when this
installation of smcmc has no such method (instead of rejecting the study).
A method option given in ``[base]`` or a setting reaches only the methods that take it; a key
that no listed method takes is an error, and so is a key set both in a method's ``options`` and
in a setting (it would be ambiguous which one wins).
Precedence: ``[base]`` < method ``options`` < setting.

``reference`` defaults to the first method whose ``method`` is ``"standard"``, else the first
method. ``runs`` is not part of a study's identity (see :attr:`Study.hash`): the results of run
``r`` do not depend on how many runs are asked for, so a results folder can be extended.
"""

from __future__ import annotations

import dataclasses
import hashlib
import inspect
import json
import math
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from smcmc import _validation as v
from smcmc import filters
from smcmc.data import presets
from smcmc.data.scenario import ScenarioConfig
from smcmc.experiments import baselines

#: Bumped whenever the meaning of a resolved parameter or of a task record changes, so that old
#: result folders are refused rather than silently mixed with new ones.
FORMAT_VERSION = 1

#: The quick preset: a smoke test of a study's whole pipeline, not the paper's parameters.
QUICK_RUNS = 3
QUICK_OVERRIDES: Mapping[str, int] = MappingProxyType({"n_iter": 100, "n_burn": 25, "n_steps": 5})
QUICK_LABEL = "QUICK PRESET — not the paper's parameters"

_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")
_TOP_KEYS = (
    "name", "description", "runs", "seed", "methods", "reference", "base", "settings", "quick",
)
_METHOD_KEYS = ("method", "label", "options", "settings", "optional")

# Kinds checked before values: "int" (not bool), "number" (int or float, not bool), "array"
# (nested list of numbers), "number|array", "str", "bool".
#: Fields whose default is None: what they are when given (TOML has no null).
_NONE_KINDS = {"cluster_angle": "number", "initial_states": "array"}
#: Per-target fields of K > 1 targets that take a number (the same for every target) or an
#: array of one value per target; meas_cov and prior_cov are arrays either way.
_PER_TARGET_KINDS = {"lambda_target": "number|array"}
_SCENARIO_KINDS: dict[str, str] = {}
for _f in dataclasses.fields(ScenarioConfig):
    if _f.name == "clutter_map":
        # A clutter map is a grid, not a TOML value; studies keep to uniform clutter, and a
        # study that names it is told the parameters it may set.
        continue
    _d = _f.default if _f.default is not dataclasses.MISSING else _f.default_factory()  # type: ignore[misc]
    if _f.name in _PER_TARGET_KINDS:
        _SCENARIO_KINDS[_f.name] = _PER_TARGET_KINDS[_f.name]
    elif _d is None:
        _SCENARIO_KINDS[_f.name] = _NONE_KINDS[_f.name]
    elif isinstance(_d, bool):
        _SCENARIO_KINDS[_f.name] = "bool"
    else:
        _SCENARIO_KINDS[_f.name] = (
            "int" if isinstance(_d, int) else "number" if isinstance(_d, float) else "array"
        )


def _preset_kinds() -> dict[str, str]:
    """The keywords of the scenario presets (:mod:`smcmc.data.presets`) that are not
    :class:`ScenarioConfig` fields (``separation``, ``layout_seed``, ...), with their kinds,
    read from the presets' signatures; and ``preset`` itself, the preset's name."""
    out = {"preset": "str"}
    for name in presets.PRESETS:
        for p in inspect.signature(getattr(presets, name)).parameters.values():
            if p.kind is not p.KEYWORD_ONLY or p.name in _SCENARIO_KINDS:
                continue
            d = p.default
            out.setdefault(
                p.name,
                "bool" if isinstance(d, bool) else "int" if isinstance(d, int) else "number",
            )
    return out


#: ``preset`` and the presets' own keywords.
_PRESET_KINDS = _preset_kinds()
_SAMPLER_KINDS = {"n_iter": "int", "n_burn": "int"}


class _Declared(Mapping):
    """A read-only view of the methods' declarations (:mod:`smcmc.options`), read when used, so
    that the schema is always the registry's."""

    def __init__(self, table) -> None:
        self._table = table

    def __getitem__(self, key: str) -> Any:
        return self._table()[key]

    def __iter__(self):
        return iter(self._table())

    def __len__(self) -> int:
        return len(self._table())


def _all_options() -> dict[str, Any]:
    """Every declared option: the methods' of :func:`smcmc.track`, then the baselines'."""
    return {**filters.all_options(), **baselines.all_options()}


def study_methods() -> tuple[str, ...]:
    """The method names a study may list: :func:`smcmc.track`'s, then the baselines of
    :mod:`smcmc.experiments.baselines` (``cluster-track``)."""
    return (*filters.methods(), *baselines.names())


#: Kind of every method option (``"number"``, ``"bool"`` ...), from its declaration.
_OPTION_KINDS: Mapping[str, str] = _Declared(
    lambda: {name: o.study_kind for name, o in _all_options().items()}
)
#: Which options each method takes, as :mod:`smcmc.filters` registered them (and the
#: baselines declare theirs).
METHOD_OPTIONS: Mapping[str, frozenset[str]] = _Declared(
    lambda: {
        **{name: filters.method_options(name) for name in filters.methods()},
        **{name: baselines.method_options(name) for name in baselines.names()},
    }
)
# track's defaults are the paper's N and N_burn: read them rather than repeat them.
_TRACK_DEFAULTS = {
    k: inspect.signature(filters.track).parameters[k].default for k in ("n_iter", "n_burn")
}


@dataclass(frozen=True)
class MethodSpec:
    """One compared method: a ``label`` naming it in results, the ``method`` given to
    :func:`smcmc.track`, options of its own (read-only), and the labels of the settings it
    runs on (``None``: all)."""

    label: str
    method: str
    options: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({}))
    settings: tuple[str, ...] | None = None

    def runs_on(self, setting: str) -> bool:
        """Whether the method runs on the setting labelled ``setting``."""
        return self.settings is None or setting in self.settings

    def to_dict(self) -> dict[str, Any]:
        out = {"label": self.label, "method": self.method, "options": _thaw(self.options)}
        # Only when restricted, so that the parameters (and hashes) of other studies stay put.
        if self.settings is not None:
            out["settings"] = list(self.settings)
        return out


@dataclass(frozen=True)
class Setting:
    """One point of the study's sweep: a ``label`` and the parameters it overrides."""

    label: str
    overrides: Mapping[str, Any]

    def to_dict(self) -> dict[str, Any]:
        return {"label": self.label, **_thaw(self.overrides)}


@dataclass(frozen=True)
class ResolvedSetting:
    """Every parameter of one setting, defaults filled in, as plain JSON-ready values.

    Attributes
    ----------
    index, label : int, str
        Position in the study's ``settings`` (part of every seed) and its label.
    scenario : dict
        :meth:`ScenarioConfig.to_dict` of the setting's scenario.
    n_iter, n_burn : int
        ``N`` and ``N_burn``.
    options : dict
        Method label -> options passed to :func:`smcmc.track`, for the methods that run on
        this setting (see ``MethodSpec.settings``) and only those.
    """

    index: int
    label: str
    scenario: dict[str, Any]
    n_iter: int
    n_burn: int
    options: dict[str, dict[str, Any]]

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class Study:
    """A validated, immutable study. Build it with :func:`load_study` or :func:`parse_study`.

    Attributes
    ----------
    name, description : str
    runs : int
        Independent runs per setting (``N_I``).
    seed : int
        Root of every random stream of the study (see :mod:`smcmc.experiments.tasks`).
    methods : tuple of MethodSpec
    reference : str
        Label of the method that ratios (evaluations, time) are taken against.
    base : mapping
        Parameters shared by all settings.
    settings : tuple of Setting
    source : str
        Where the study came from (file path, built-in name or ``"<string>"``), for messages.
    quick : bool
        True for the quick preset (:meth:`quick_preset`).
    quick_table : mapping
        The study's ``[quick]`` table (``runs``, ``settings``, parameters), empty if none.
    omitted : tuple of str
        Labels of ``optional`` methods left out because this installation lacks them.
    """

    name: str
    description: str
    runs: int
    seed: int
    methods: tuple[MethodSpec, ...]
    reference: str
    base: Mapping[str, Any]
    settings: tuple[Setting, ...]
    source: str = "<string>"
    quick: bool = False
    quick_table: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({}))
    omitted: tuple[str, ...] = ()

    def replace(self, *, runs: int | None = None, seed: int | None = None) -> Study:
        """A copy with another number of runs and/or root seed (validated)."""
        changes: dict[str, Any] = {}
        if runs is not None:
            changes["runs"] = _positive_int("runs", runs)
        if seed is not None:
            changes["seed"] = _seed("seed", seed)
        return dataclasses.replace(self, **changes)

    def quick_preset(self) -> Study:
        """The same study shrunk to :data:`QUICK_RUNS` runs and :data:`QUICK_OVERRIDES`
        (applied on top of every setting), or to what its ``[quick]`` table says (runs, a
        subset of the settings, parameters applied last), flagged ``quick`` so it can never
        pass for a full run: its hash differs and its figures and report say so."""
        if self.quick:
            return self
        runs = self.quick_table.get("runs", QUICK_RUNS)
        return dataclasses.replace(self, runs=runs, quick=True)

    def resolve(self) -> tuple[ResolvedSetting, ...]:
        """The full parameters of every setting (validated when the study was built); under
        the quick preset, of the settings its ``[quick]`` table keeps. ``index`` stays the
        setting's position in the study, so a setting's scenarios never depend on which
        others run."""
        keep = self.quick_table.get("settings") if self.quick else None
        return tuple(
            _resolve_setting(self, i, s)
            for i, s in enumerate(self.settings)
            if keep is None or s.label in keep
        )

    def parameters(self) -> dict[str, Any]:
        """Everything that determines a task's numbers, as JSON-ready values (hashed)."""
        return {
            "format": FORMAT_VERSION,
            "name": self.name,
            "seed": self.seed,
            "quick": self.quick,
            "reference": self.reference,
            "methods": [m.to_dict() for m in self.methods],
            "settings": [s.to_dict() for s in self.resolve()],
        }

    @property
    def several_targets(self) -> bool:
        """Whether any setting of the study (under the quick preset too: all of them, not only
        those it keeps) tracks ``K > 1`` targets; its task records then carry the
        multi-target metrics at every ``K``."""
        full = dataclasses.replace(self, quick=False)
        return any(
            _resolve_setting(full, i, s).scenario.get("n_targets", 1) > 1
            for i, s in enumerate(self.settings)
        )

    @property
    def hash(self) -> str:
        """SHA-256 of :meth:`parameters` in canonical JSON; ``runs`` and ``description`` are
        left out because no task's result depends on them."""
        text = json.dumps(self.parameters(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()

    def to_dict(self) -> dict[str, Any]:
        """The study in its file schema (``quick``, ``source`` and ``omitted`` are not part of
        it; the methods are those this installation runs)."""
        out = {
            "name": self.name,
            "description": self.description,
            "runs": self.runs,
            "seed": self.seed,
            "methods": [m.to_dict() for m in self.methods],
            "reference": self.reference,
            "base": _thaw(self.base),
            "settings": [s.to_dict() for s in self.settings],
        }
        if self.quick_table:
            out["quick"] = _thaw(self.quick_table)
        return out


def builtin_studies() -> tuple[str, ...]:
    """Names of the studies shipped with the package."""
    folder = resources.files("smcmc.experiments").joinpath("studies")
    return tuple(
        sorted(p.name[: -len(".toml")] for p in folder.iterdir() if p.name.endswith(".toml"))
    )


def load_study(study: str | Path) -> Study:
    """Load a built-in study by name, or a study file by path.

    Parameters
    ----------
    study : str or Path
        A built-in study (:func:`builtin_studies`: ``"measurements"``, ``"ratio"``,
        ``"covariance"``, ``"regimes"``, ``"targets"``, ``"separation"``, ``"lowrate"``), or
        the path of a TOML file with the schema of this module.

    Raises
    ------
    ValueError
        Unknown name, missing or unreadable file, or a file that breaks the schema; the message
        is one line naming the file and the key.
    """
    text = str(study)
    looks_like_path = isinstance(study, Path) or text.endswith(".toml") or "/" in text
    if not looks_like_path:
        names = builtin_studies()
        if text not in names:
            raise ValueError(
                f"unknown study {text!r}: give a built-in study ({', '.join(names)}) "
                "or the path of a .toml study file"
            )
        res = resources.files("smcmc.experiments").joinpath("studies", f"{text}.toml")
        return parse_study(res.read_text(encoding="utf-8"), source=f"built-in study {text!r}")
    path = Path(study)
    if not path.is_file():
        raise ValueError(f"study file {str(path)!r} does not exist")
    try:
        content = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"study file {str(path)!r} could not be read: {exc}") from None
    return parse_study(content, source=str(path))


def parse_study(text: str, source: str = "<string>") -> Study:
    """Parse and validate a study from TOML text (``source`` names it in messages)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{source}: not valid TOML: {_one_line(exc)}") from None
    return study_from_dict(data, source)


def study_from_dict(data: Mapping[str, Any], source: str = "<dict>") -> Study:
    """Validate a study given as a mapping with the file schema."""

    def fail(where: str, msg: str) -> ValueError:
        return ValueError(f"{source}: {where}: {msg}")

    if not isinstance(data, Mapping):
        raise ValueError(f"{source}: a study must be a table, got {type(data).__name__}")
    unknown = sorted(set(data) - set(_TOP_KEYS))
    if unknown:
        raise fail(unknown[0], f"unknown key (allowed at the top level: {', '.join(_TOP_KEYS)})")
    for key in ("name", "runs", "methods", "settings"):
        if key not in data:
            raise fail(key, "required key is missing")
    name = _label("name", data["name"], fail, pattern=True)
    description = data.get("description", "")
    if not isinstance(description, str):
        raise fail("description", f"must be a string, got {_type(description)}")
    runs = _checked(fail, "runs", lambda: _positive_int("runs", data["runs"]))
    seed = _checked(fail, "seed", lambda: _seed("seed", data.get("seed", 0)))
    methods, omitted = _methods(data["methods"], fail)
    labels = [m.label for m in methods]
    reference = data.get("reference")
    if reference is None:
        reference = next((m.label for m in methods if m.method == "standard"), labels[0])
    elif not isinstance(reference, str) or reference not in labels:
        raise fail("reference", f"must be one of the method labels {labels}, got {reference!r}")
    accepted = _accepted_options(methods)
    base_raw = data.get("base", {})
    if not isinstance(base_raw, Mapping):
        raise fail("base", f"must be a table, got {_type(base_raw)}")
    base = _parameters(base_raw, "base", accepted, fail)
    settings_raw = data["settings"]
    if not isinstance(settings_raw, list) or not settings_raw:
        raise fail("settings", "must be a non-empty array of tables ([[settings]])")
    settings: list[Setting] = []
    for i, raw in enumerate(settings_raw):
        where = f"settings[{i}]"
        if not isinstance(raw, Mapping):
            raise fail(where, f"must be a table, got {_type(raw)}")
        if "label" not in raw:
            raise fail(f"{where}.label", "required key is missing")
        label = _label(f"{where}.label", raw["label"], fail)
        if label in (s.label for s in settings):
            raise fail(f"{where}.label", f"duplicate setting label {label!r}")
        params = {k: val for k, val in raw.items() if k != "label"}
        overrides = _parameters(params, f"{where} ({label!r})", accepted, fail)
        _reject_clash(where, overrides, methods, fail)
        settings.append(Setting(label, _freeze(overrides)))
    setting_labels = [s.label for s in settings]
    for i, m in enumerate(methods):
        if m.settings is None:
            continue
        unknown_labels = [x for x in m.settings if x not in setting_labels]
        if unknown_labels:
            raise fail(
                f"methods[{i}].settings",
                f"no setting labelled {unknown_labels[0]!r} (settings: {setting_labels})",
            )
        if m.label == reference:
            raise fail(
                f"methods[{i}].settings",
                f"the reference method {reference!r} must run on every setting",
            )
    quick_table = _quick_table(data.get("quick", {}), setting_labels, accepted, methods, fail)
    study = Study(
        name=name,
        description=description,
        runs=runs,
        seed=seed,
        methods=methods,
        reference=reference,
        base=_freeze(base),
        settings=tuple(settings),
        source=source,
        quick_table=_freeze(quick_table),
        omitted=omitted,
    )
    # Validate the values of every resolved setting now (and of its quick preset, whose
    # overrides can break n_burn < n_iter), so that a bad study fails before any work starts.
    for variant in (study, study.quick_preset()):
        for i, s in enumerate(study.settings):
            where = f"settings[{i}] ({s.label!r})" + (
                " under the quick preset" if variant.quick else ""
            )
            try:
                _resolve_setting(variant, i, s)
            except ValueError as exc:
                raise fail(where, _one_line(exc)) from None
    return study


def _methods(raw: Any, fail) -> tuple[tuple[MethodSpec, ...], tuple[str, ...]]:
    """The method specs, and the labels of the ``optional`` ones this installation lacks."""
    if not isinstance(raw, list) or not raw:
        raise fail("methods", 'must be a non-empty list, e.g. ["standard", "subsampled"]')
    known = study_methods()
    out: list[MethodSpec] = []
    omitted: list[str] = []
    for i, entry in enumerate(raw):
        where = f"methods[{i}]"
        if isinstance(entry, str):
            entry = {"method": entry}
        if not isinstance(entry, Mapping):
            raise fail(where, f"must be a method name or an inline table, got {_type(entry)}")
        unknown = sorted(set(entry) - set(_METHOD_KEYS))
        if unknown:
            raise fail(f"{where}.{unknown[0]}", f"unknown key (allowed: {', '.join(_METHOD_KEYS)})")
        method = entry.get("method")
        optional = entry.get("optional", False)
        if not isinstance(optional, bool):
            raise fail(f"{where}.optional", f"must be true or false, got {optional!r}")
        if optional and isinstance(method, str) and method not in known:
            label = _label(f"{where}.label", entry.get("label", method), fail, pattern=True)
            omitted.append(label)
            continue
        if method not in known:
            raise fail(f"{where}.method", f"must be one of {', '.join(known)}; got {method!r}")
        label = _label(f"{where}.label", entry.get("label", method), fail, pattern=True)
        if label in (m.label for m in out):
            raise fail(f"{where}.label", f"duplicate method label {label!r}")
        only = entry.get("settings")
        if only is not None:
            if (
                not isinstance(only, list)
                or not only
                or not all(isinstance(x, str) for x in only)
                or len(set(only)) != len(only)
            ):
                raise fail(
                    f"{where}.settings",
                    f"must be a non-empty list of distinct setting labels, got {only!r}",
                )
            only = tuple(only)
        opts = entry.get("options", {})
        if not isinstance(opts, Mapping):
            raise fail(f"{where}.options", f"must be a table, got {_type(opts)}")
        takes = METHOD_OPTIONS.get(method)
        for key, val in opts.items():
            if takes is not None and key not in takes:
                allowed = ", ".join(sorted(takes)) or "none"
                raise fail(f"{where}.options.{key}", f"not an option of {method!r} ({allowed})")
            if key in _OPTION_KINDS:
                _kind(f"{where}.options.{key}", val, _OPTION_KINDS[key], fail)
                _checked(fail, f"{where}.options.{key}", lambda k=key, x=val: _option(k, x))
        out.append(MethodSpec(label, method, _freeze(dict(opts)), only))
    if not out:
        raise fail("methods", "no method of this study is available in this installation")
    return tuple(out), tuple(omitted)


def _quick_table(
    raw: Any, setting_labels: list[str], accepted: frozenset[str], methods, fail
) -> dict[str, Any]:
    """Validate the ``[quick]`` table: ``runs``, ``settings`` and parameters."""
    if not isinstance(raw, Mapping):
        raise fail("quick", f"must be a table, got {_type(raw)}")
    out: dict[str, Any] = {}
    params = {k: val for k, val in raw.items() if k not in ("runs", "settings")}
    if "runs" in raw:
        out["runs"] = _checked(fail, "quick.runs", lambda: _positive_int("runs", raw["runs"]))
    if "settings" in raw:
        keep = raw["settings"]
        if not isinstance(keep, list) or not keep or not all(isinstance(x, str) for x in keep):
            raise fail(
                "quick.settings", f"must be a non-empty list of setting labels, got {keep!r}"
            )
        unknown = [x for x in keep if x not in setting_labels]
        if unknown:
            raise fail(
                "quick.settings", f"no setting labelled {unknown[0]!r} (settings: {setting_labels})"
            )
        out["settings"] = list(dict.fromkeys(keep))
    params = _parameters(params, "quick", accepted, fail)
    _reject_clash("quick", params, methods, fail)
    return {**out, **params}


def _accepted_options(methods: tuple[MethodSpec, ...]) -> frozenset[str]:
    keys: set[str] = set()
    for m in methods:
        keys |= METHOD_OPTIONS.get(m.method, frozenset())
    return frozenset(keys)


def _reject_clash(where: str, params: dict, methods, fail) -> None:
    """A parameter set both here and in a method entry's options is ambiguous: refuse it."""
    for m in methods:
        clash = sorted(set(m.options) & set(params))
        if clash:
            raise fail(
                f"{where}.{clash[0]}",
                f"also set in the options of method {m.label!r}; set it in one place",
            )


def _parameters(raw: Mapping[str, Any], where: str, accepted: frozenset[str], fail) -> dict:
    out: dict[str, Any] = {}
    for key, val in raw.items():
        loc = f"{where}.{key}"
        if key in _SCENARIO_KINDS:
            _kind(loc, val, _SCENARIO_KINDS[key], fail)
        elif key in _SAMPLER_KINDS:
            _kind(loc, val, _SAMPLER_KINDS[key], fail)
        elif key in _PRESET_KINDS:
            _kind(loc, val, _PRESET_KINDS[key], fail)
            if key == "preset" and val not in presets.PRESETS:
                raise fail(loc, f"must be one of {', '.join(presets.PRESETS)}, got {val!r}")
        elif key in _OPTION_KINDS:
            if key not in accepted:
                raise fail(loc, "no method of this study takes this option")
            _kind(loc, val, _OPTION_KINDS[key], fail)
            _checked(fail, loc, lambda k=key, x=val: _option(k, x))
        else:
            allowed = (
                sorted(_SCENARIO_KINDS) + sorted(_PRESET_KINDS) + sorted(_SAMPLER_KINDS)
                + sorted(accepted)
            )
            raise fail(loc, f"unknown key (allowed: {', '.join(allowed)})")
        out[key] = val
    return out


def _resolve_setting(study: Study, index: int, setting: Setting) -> ResolvedSetting:
    merged = {**_thaw(study.base), **_thaw(setting.overrides)}
    if study.quick:
        merged.update(QUICK_OVERRIDES)
        merged.update(
            {k: val for k, val in _thaw(study.quick_table).items() if k not in ("runs", "settings")}
        )
    scenario = {k: merged[k] for k in _SCENARIO_KINDS if k in merged}
    config = _scenario_config(scenario, {k: merged[k] for k in _PRESET_KINDS if k in merged})
    n_iter = v.positive_int("n_iter", merged.get("n_iter", _TRACK_DEFAULTS["n_iter"]))
    n_burn = merged.get("n_burn", _TRACK_DEFAULTS["n_burn"])
    if n_burn < 0 or n_burn >= n_iter:
        raise ValueError(f"n_burn must satisfy 0 <= n_burn < n_iter ({n_iter}), got {n_burn}")
    options: dict[str, dict[str, Any]] = {}
    for m in study.methods:
        if not m.runs_on(setting.label):
            continue
        own = _thaw(m.options)
        takes = _variant_options(m.method, own)
        shared = {k: merged[k] for k in sorted(takes) if k in merged and k not in m.options}
        options[m.label] = {**shared, **own}
    return ResolvedSetting(index, setting.label, config.to_dict(), n_iter, int(n_burn), options)


def _variant_options(method: str, own: Mapping[str, Any]) -> frozenset[str]:
    """The options a method of the study takes from the shared parameters: those of its variant
    (``own["variant"]`` or the default), so that a parameter of one variant only (``cache``,
    ``bound``) reaches the other variant's cells as its absence."""
    if method not in filters.methods():
        return METHOD_OPTIONS.get(method, frozenset())
    m = filters.method(method)
    variant = own.get("variant", filters.option("variant").default) if m.variants else None
    return frozenset(o.name for o in m.options if o.applies_to(variant))


def _scenario_config(scenario: dict[str, Any], preset: dict[str, Any]) -> ScenarioConfig:
    """The setting's scenario: :class:`ScenarioConfig` of its fields, or with ``preset`` the
    preset of that name (:func:`smcmc.data.presets.preset`) given its own keywords and the
    fields."""
    params = dict(preset)
    name = params.pop("preset", None)
    if name is None:
        if params:
            first = sorted(params)[0]
            raise ValueError(
                f"{first}: a keyword of the scenario presets; name the preset it belongs to "
                f"(preset = one of {', '.join(presets.PRESETS)})"
            )
        return ScenarioConfig.from_dict(scenario)
    return presets.preset(name, **params, **scenario)


def _option(key: str, val: Any) -> Any:
    """Range checks of the method options, in the words of :func:`smcmc.track` (the checks of
    the options' declarations)."""
    if key in baselines.all_options():
        return baselines.all_options()[key].check(val)
    return filters.option(key).check(val)


def _kind(where: str, val: Any, kind: str, fail) -> None:
    ok = {
        "int": lambda x: isinstance(x, int) and not isinstance(x, bool),
        "number": _is_number,
        "array": _is_array,
        "number|array": lambda x: _is_number(x) or _is_array(x),
        "str": lambda x: isinstance(x, str),
        "bool": lambda x: isinstance(x, bool),
    }[kind](val)
    if not ok:
        want = {
            "int": "an integer",
            "number": "a number",
            "array": "an array of numbers",
            "number|array": "a number or an array of numbers",
            "str": "a string",
            "bool": "true or false",
        }[kind]
        raise fail(where, f"must be {want}, got {_type(val)} {val!r}")


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _is_array(x: Any) -> bool:
    return isinstance(x, list) and bool(x) and all(_is_number(e) or _is_array(e) for e in x)


def _label(where: str, val: Any, fail, pattern: bool = False) -> str:
    if not isinstance(val, str) or not val.strip():
        raise fail(where, f"must be a non-empty string, got {val!r}")
    if pattern and not _NAME.match(val):
        raise fail(
            where, f"must use only letters, digits, '.', '_', '-' (it names files); got {val!r}"
        )
    return val


def _checked(fail, where: str, thunk):
    try:
        return thunk()
    except ValueError as exc:
        raise fail(where, _one_line(exc)) from None


def _positive_int(name: str, val: Any) -> int:
    if isinstance(val, bool) or not isinstance(val, (int, np.integer)) or val < 1:
        raise ValueError(f"{name} must be a positive integer, got {val!r}")
    return int(val)


def _seed(name: str, val: Any) -> int:
    if isinstance(val, bool) or not isinstance(val, (int, np.integer)) or val < 0:
        raise ValueError(f"{name} must be a non-negative integer, got {val!r}")
    return int(val)


def _type(x: Any) -> str:
    return {dict: "table", list: "array", str: "string", bool: "boolean"}.get(
        type(x), type(x).__name__
    )


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


def _freeze(x: Any) -> Any:
    if isinstance(x, Mapping):
        return MappingProxyType({k: _freeze(val) for k, val in x.items()})
    if isinstance(x, (list, tuple)):
        return tuple(_freeze(e) for e in x)
    return x


def _thaw(x: Any) -> Any:
    if isinstance(x, Mapping):
        return {k: _thaw(val) for k, val in x.items()}
    if isinstance(x, (list, tuple)):
        return [_thaw(e) for e in x]
    return x
