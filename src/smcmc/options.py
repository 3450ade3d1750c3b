"""Method options, each declared once.

An :class:`Option` is one immutable record: name, kind, allowed range or choices, default and
help text (plus how it is spelled on the command line). A method declares the tuple of options
it takes when it registers (:func:`smcmc.filters.register`), and everything else is derived
from that tuple: the validation in :func:`smcmc.track`, the command line's flags and ``--help``
(:mod:`smcmc.cli`), the kinds and ranges of a study file (:mod:`smcmc.experiments.study`), the
check of ``smcmc bench``'s configurations and the options table of the README
(:func:`smcmc.filters.options_table`).

Adding an option is one :class:`Option` in its method's declaration, and its use in the runner.
An option that acts only on some problems says so in its ``scope`` (:data:`SCOPES`): given a
problem it does not reach, any value but its default is refused by name, so that no option is
ever accepted and silently ignored. An option that no method takes any more is refused with
the reason it went (:data:`RETIRED`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from smcmc import _validation as v
from smcmc.models.base import STATE_DIM

#: Kinds of option: ``bool``, ``int``, ``float``, ``choice`` (one of ``choices``, strings) and
#: ``cov`` (a positive variance ``V``, meaning ``V I``, or a 4x4 symmetric positive definite
#: matrix).
KINDS = ("bool", "int", "float", "choice", "cov")

#: Where an option can act, by the problem it is given (:attr:`Option.scope`), and how the
#: README's table says it.
SCOPES: Mapping[str, str] = {"several": "several targets (K > 1)"}
SCOPE_WORDS: Mapping[str, str] = {"several": "K > 1"}

#: Options of earlier versions that no method takes any more, with why: the one-target screened
#: kernel they tuned gave way to the superposition kernels, whose screen is always the
#: second-order surrogate at the mode searched to convergence, with no re-expansion (0.2.0).
RETIRED: Mapping[str, str] = {
    "order": "the screen is always the second-order surrogate",
    "newton": "the screen's mode search runs to convergence (newton stays an option of "
    "method='laplace')",
    "kappa": "the screen's expansion point is the mode, never moved",
    "rho": "the screen's expansion point is the mode, never moved",
    "settle": "the screen's expansion point is the mode, never moved",
    "delayed": "variant='fast' always screens (delayed acceptance); method='standard' decides "
    "on the full data",
}

#: Ranges of numeric options: the check of :mod:`smcmc._validation` and how the README writes it.
RANGES: Mapping[str, tuple[Any, str]] = {
    "positive": (None, "> 0"),
    "nonnegative": (None, ">= 0"),
    "open_unit": (v.open_unit_float, "in (0, 1)"),
    "unit": (v.unit_float, "in [0, 1]"),
    "greater_than_one": (v.greater_than_one, "> 1"),
}


@dataclass(frozen=True)
class Option:
    """One option of a method.

    Attributes
    ----------
    name : str
        The keyword of :func:`smcmc.track` (and the key of a study file's ``options`` table).
    kind : str
        One of :data:`KINDS`.
    default : Any
        The value used when the option is not given.
    help : str
        What the option means: the README's table and the command line's ``--help`` show it.
    range : str, optional
        For ``int`` and ``float``: a key of :data:`RANGES`.
    choices : tuple, optional
        For ``choice`` (and for an ``int`` restricted to a few values, e.g. ``order``).
    why : str, optional
        Appended to the error message of a value outside ``choices`` (``"(the Taylor proxies'
        order)"``).
    variants : tuple of str, optional
        For a method with variants (``method="subsampled"``): the variants the option applies
        to; ``None`` for all. Given to another variant, it is an error.
    flag : str, optional
        The command-line flag; by default ``--name`` with ``_`` as ``-``, or ``--no-name`` for
        a boolean whose default is ``True``.
    metavar : str, optional
        The command line's placeholder for the value.
    cli_help : str, optional
        The command line's help when it differs from ``help`` (e.g. ``--proposal-var`` takes
        only the scalar form).
    scope : str, optional
        A key of :data:`SCOPES`: the problems the option acts on; ``None`` for every problem
        its method takes. :meth:`check_scope` refuses any other value than the default
        elsewhere.
    """

    name: str
    kind: str
    default: Any
    help: str
    range: str | None = None
    choices: tuple = ()
    why: str = ""
    variants: tuple[str, ...] | None = None
    flag: str | None = None
    metavar: str | None = None
    cli_help: str | None = None
    scope: str | None = None

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"kind must be one of {', '.join(KINDS)}; got {self.kind!r}")
        if self.range is not None and self.range not in RANGES:
            raise ValueError(f"range must be one of {', '.join(RANGES)}; got {self.range!r}")
        if self.scope is not None and self.scope not in SCOPES:
            raise ValueError(f"scope must be one of {', '.join(SCOPES)}; got {self.scope!r}")
        if self.kind == "choice" and not self.choices:
            raise ValueError(f"option {self.name!r}: a choice needs its choices")

    # ------------------------------------------------------------------------------------------
    # Validation

    def check(self, value: Any) -> Any:
        """The value as the method uses it, or ``ValueError`` naming the option and its range."""
        name = self.name
        if self.kind == "bool":
            if not isinstance(value, (bool, np.bool_)):
                raise ValueError(f"{name} must be True or False, got {value!r}")
            return bool(value)
        if self.kind == "cov":
            if np.ndim(value) == 0:
                return np.eye(STATE_DIM) * v.positive_float(name, value)
            return v.spd_matrix(name, value, STATE_DIM)
        if self.choices:
            if value not in self.choices or isinstance(value, bool) != isinstance(
                self.choices[0], bool
            ):
                if self.kind == "choice":
                    allowed = ", ".join(str(c) for c in self.choices)
                    raise ValueError(f"{name} must be one of {allowed}; got {value!r}")
                allowed = " or ".join(str(c) for c in self.choices)
                why = f" {self.why}" if self.why else ""
                raise ValueError(f"{name} must be {allowed}{why}, got {value!r}")
            return int(value) if self.kind == "int" else value
        if self.kind == "int":
            if self.range == "positive":
                return v.positive_int(name, value)
            return v.nonnegative_int(name, value)
        if self.range == "positive":
            return v.positive_float(name, value)
        if self.range == "nonnegative":
            return v.nonnegative_float(name, value)
        return RANGES[self.range][0](name, value)

    def applies_to(self, variant: str | None) -> bool:
        return self.variants is None or variant is None or variant in self.variants

    def in_scope(self, n_targets: int) -> bool:
        """Whether the option acts on a problem with ``n_targets`` targets."""
        if self.scope == "several":
            return n_targets > 1
        return True

    def check_scope(self, value: Any, n_targets: int) -> None:
        """``ValueError`` naming the option when ``value`` is not its default and the problem
        lies outside its :attr:`scope`: an option is honoured or refused, never ignored."""
        if self.in_scope(n_targets) or _same(value, self.check(self.default)):
            return
        raise ValueError(
            f"{self.name}={_show(value)} acts only on {SCOPES[self.scope]}, and this problem "
            f"has K = {n_targets}: leave {self.name} at its default "
            f"({self.default_text.strip('`')})"
        )

    # ------------------------------------------------------------------------------------------
    # How others show it

    @property
    def cli_flag(self) -> str:
        if self.flag is not None:
            return self.flag
        stem = self.name.replace("_", "-")
        return f"--no-{stem}" if self.kind == "bool" and self.default is True else f"--{stem}"

    @property
    def study_kind(self) -> str:
        """The kind a study file checks before the value (:mod:`smcmc.experiments.study`)."""
        return {
            "bool": "bool", "int": "int", "float": "number", "choice": "str", "cov": "number|array"
        }[self.kind]

    @property
    def allowed(self) -> str:
        """The allowed values in words (the README's table)."""
        if self.kind == "bool":
            return "true / false"
        if self.kind == "cov":
            return "variance > 0, or 4x4 SPD matrix"
        if self.choices:
            return " / ".join(f"`{c}`" if self.kind == "choice" else str(c) for c in self.choices)
        word = "integer" if self.kind == "int" else "number"
        return f"{word} {RANGES[self.range or 'positive'][1]}"

    @property
    def default_text(self) -> str:
        if self.kind == "choice":
            return f"`{self.default}`"
        if self.kind == "bool":
            return "true" if self.default else "false"
        return f"{self.default:g}" if isinstance(self.default, float) else str(self.default)


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return bool(np.array_equal(a, b))
    return a == b


def _show(value: Any) -> str:
    return "a matrix" if isinstance(value, np.ndarray) else repr(value)


def resolve(
    declared: Sequence[Option], given: Mapping[str, Any], variant_option: str | None = None,
    variants: Sequence[str] = (),
) -> dict[str, Any]:
    """Validate ``given`` against ``declared`` and fill in the defaults.

    With ``variant_option`` (the name of the option that selects a variant, checked first), an
    option that does not apply to the chosen variant is an error, and is left out of the
    result when not given. Unknown options are an error.
    """
    opts = dict(given)
    variant = None
    if variant_option is not None:
        spec = next(o for o in declared if o.name == variant_option)
        variant = opts.get(variant_option, spec.default)
        if variant not in variants:
            raise ValueError(f"variant must be one of {', '.join(variants)}; got {variant!r}")
        wrong = [o.name for o in declared if not o.applies_to(variant) and o.name in opts]
        if wrong:
            raise ValueError(f"option(s) {', '.join(wrong)} do not apply to variant={variant!r}")
    out: dict[str, Any] = {}
    for o in declared:
        if o.applies_to(variant):
            out[o.name] = o.check(opts.pop(o.name, o.default))
    if opts:
        retired = [name for name in sorted(opts) if name in RETIRED]
        if retired:
            name = retired[0]
            raise ValueError(f"option {name} was retired in 0.2.0: {RETIRED[name]}")
        raise ValueError(f"unknown option(s) for this method: {', '.join(sorted(opts))}")
    return out
