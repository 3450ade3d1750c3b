"""The registry of methods: each one's runner and its declared options (:mod:`smcmc.options`).

A method is one :func:`register` call on its runner, with the tuple of :class:`~smcmc.options.
Option` it takes. :func:`smcmc.track` validates with :func:`resolve_options`; the command line,
the study schema, ``smcmc bench`` and the README's options table read :func:`declared_options`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from smcmc.filters.common import run_steps
from smcmc.options import SCOPE_WORDS, Option, resolve
from smcmc.tracking.problem import Problem, n_targets_of

Runner = Callable[[Problem, np.random.SeedSequence, int, int, dict, Callable], dict]
#: ``make(setup, n_iter, n_burn, options) -> Stepper`` (:class:`smcmc.filters.common.Stepper`).
StepperFactory = Callable[[Any, int, int, dict], Any]


@dataclass(frozen=True)
class Method:
    """A registered method.

    Attributes
    ----------
    name : str
    runner : callable
        ``runner(problem, base_seed, n_iter, n_burn, options, tick) -> dict``: the whole
        problem (what :func:`smcmc.track` calls), :func:`~smcmc.filters.common.run_steps` over
        the method's stepper.
    options : tuple of Option
        Every option it takes, in the order ``--help`` and the README list them.
    summary : str
        One line: what the method is (the README's table and ``--help``).
    variants : tuple of str
        For a method with variants: their names; the option named ``variant`` selects one.
    check : callable, optional
        ``check(options, problem)``: checks that need the problem (after the options').
    stepper : callable, optional
        ``stepper(setup, n_iter, n_burn, options) -> Stepper``: the method scan by scan
        (:class:`~smcmc.filters.common.Stepper`), what :class:`smcmc.Tracker` runs;
        ``setup`` has the ``model``, ``prior_mean``, ``prior_cov`` and ``n_targets`` of a
        :class:`~smcmc.tracking.problem.Problem`.
    """

    name: str
    runner: Runner
    options: tuple[Option, ...]
    summary: str = ""
    variants: tuple[str, ...] = ()
    check: Callable[[dict, Problem], None] | None = None
    stepper: StepperFactory | None = None

    def resolve(self, given: dict[str, Any]) -> dict[str, Any]:
        """The options as used, defaults filled in; ``ValueError`` on a wrong one."""
        return resolve(
            self.options, given, "variant" if self.variants else None, self.variants
        )


_METHODS: dict[str, Method] = {}


def register(
    name: str,
    options: Sequence[Option] = (),
    summary: str = "",
    variants: Sequence[str] = (),
    check: Callable[[dict, Problem], None] | None = None,
):
    """Register a method under ``name`` with the options it takes: the decorated function is
    its stepper factory, ``make(setup, n_iter, n_burn, options) -> Stepper``
    (:class:`~smcmc.filters.common.Stepper`); the method's runner is the outer loop over it."""

    def deco(fn: StepperFactory) -> StepperFactory:
        names = [o.name for o in options]
        if len(set(names)) != len(names):
            raise ValueError(f"method {name!r} declares an option twice")
        _METHODS[name] = Method(
            name, _runner_of(fn), tuple(options), summary, tuple(variants), check, fn
        )
        return fn

    return deco


def _runner_of(make: StepperFactory) -> Runner:
    def runner(problem: Problem, base, n_iter: int, n_burn: int, opts: dict, tick) -> dict:
        return run_steps(make(problem, n_iter, n_burn, opts), problem, base, tick)

    return runner


def method(name: str) -> Method:
    """The registered method ``name``."""
    if name not in _METHODS:
        raise ValueError(f"method must be one of {', '.join(_METHODS)}; got {name!r}")
    return _METHODS[name]


def methods() -> tuple[str, ...]:
    """Names accepted by ``track(method=...)``."""
    return tuple(_METHODS)


def method_options(name: str) -> frozenset[str]:
    """The option names ``track(method=name, ...)`` accepts."""
    return frozenset(o.name for o in method(name).options)


def declared_options(name: str) -> tuple[Option, ...]:
    """The options of method ``name`` as declared."""
    return method(name).options


def defaults(name: str, variant: str | None = None) -> dict[str, Any]:
    """Default value of every option of ``name`` (of ``variant`` for a method with variants)."""
    return {o.name: o.default for o in method(name).options if o.applies_to(variant)}


def resolve_options(name: str, given: dict[str, Any], problem: Problem | None = None) -> dict:
    """Validate ``given`` for method ``name``: its declared options, then (with a problem, or a
    stepper's setup) each option's scope (:meth:`~smcmc.options.Option.check_scope`) and the
    method's own checks."""
    m = method(name)
    out = m.resolve(given)
    if problem is not None:
        k = n_targets_of(problem.model)
        for o in m.options:
            if o.name in out:
                o.check_scope(out[o.name], k)
        if m.check is not None:
            m.check(out, problem)
    return out


def option(name: str) -> Option:
    """The declaration of option ``name`` (the first method's, in registration order).

    Options of the same name share their kind and range across methods (checked at import by
    :func:`_check_consistent`); only defaults and help may differ.
    """
    for m in _METHODS.values():
        for o in m.options:
            if o.name == name:
                return o
    raise ValueError(f"no method takes an option {name!r}")


def all_options() -> dict[str, Option]:
    """Every declared option name, with its first declaration."""
    out: dict[str, Option] = {}
    for m in _METHODS.values():
        for o in m.options:
            out.setdefault(o.name, o)
    return out


def _check_consistent() -> None:
    seen: dict[str, Option] = {}
    for m in _METHODS.values():
        for o in m.options:
            first = seen.setdefault(o.name, o)
            same = (o.kind, o.range, o.choices, o.cli_flag) == (
                first.kind, first.range, first.choices, first.cli_flag
            )
            if not same:
                raise ValueError(
                    f"option {o.name!r} of method {m.name!r} differs in kind, range, choices or "
                    "flag from its first declaration"
                )


# ----------------------------------------------------------------------------------------------
# The README's options table.

README_BEGIN = "<!-- options table: generated by smcmc.filters.options_table(); do not edit -->"
README_END = "<!-- end of options table -->"




def options_table() -> str:
    """The Markdown table of every method's options, as the README shows it."""
    rows = ["| method | option | values | default | meaning |", "|---|---|---|---|---|"]
    for m in _METHODS.values():
        if not m.options:
            rows.append(f"| `{m.name}` | (none) | | | {m.summary} |")
            continue
        for i, o in enumerate(m.options):
            who = f"`{m.name}`" if i == 0 else ""
            tags = []
            if o.variants is not None and m.variants:
                tags.append(f"{', '.join(o.variants)} only")
            if o.scope is not None:
                tags.append(SCOPE_WORDS[o.scope])
            name = f"`{o.name}`" + (f" ({'; '.join(tags)})" if tags else "")
            help_ = o.help.replace("|", "\\|")
            rows.append(
                f"| {who} | {name} | {o.allowed} | {o.default_text} | {help_} |"
            )
    return "\n".join(rows)


def update_readme(path: str = "README.md") -> bool:
    """Rewrite the options table between the README's markers; ``True`` if it changed."""
    from pathlib import Path

    p = Path(path)
    text = p.read_text(encoding="utf-8")
    start = text.index(README_BEGIN) + len(README_BEGIN)
    end = text.index(README_END)
    new = text[:start] + "\n" + options_table() + "\n" + text[end:]
    if new != text:
        p.write_text(new, encoding="utf-8")
    return new != text
