"""Shields by name, so wrappers and scripts can choose one with a string.

Every shield is built from a :class:`~safe_envs.spec.SafetySpec` and options and
has ``filter(x, u_ref) -> FilterResult``: ``cbf`` (:class:`SafetyFilter`),
``clf_cbf`` (eq. 9.34), ``hj`` (the least-restrictive HJ switch, eq. 9.52)
and ``hj_cbf`` (the HJ value function as the barrier). Register new ones with
:func:`register_shield`.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from typing import Any, Protocol

from safe_envs.errors import check_choice
from safe_envs.spec import Array, SafetySpec
from wrappers.filter import FilterResult, SafetyFilter

__all__ = ["Shield", "make_shield", "register_shield", "shield_names", "shield_options"]


class Shield(Protocol):
    """Anything with the safety filter's surface."""

    def filter(self, x: Array, u_ref: Array) -> FilterResult:
        """The safe action for ``u_ref`` at ``x``."""
        ...


_SHIELDS: dict[str, Callable[..., Shield]] = {}
_OPTIONS: dict[str, Callable[[], set[str]]] = {}


def _parameters(*callables: Callable[..., Any]) -> set[str]:
    """Named parameters of ``callables`` (no ``self``, ``spec``, ``*args`` or ``**kwargs``)."""
    names: set[str] = set()
    for fn in callables:
        for p in inspect.signature(fn).parameters.values():
            if p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD) and p.name not in ("self", "spec"):
                names.add(p.name)
    return names


def register_shield(
    name: str, factory: Callable[..., Shield], options: Callable[[], set[str]] | None = None
) -> None:
    """Make ``factory(spec, **options)`` available as ``name``.

    ``options()`` lists the option names the shield accepts (for strict
    command-line checking); by default, the factory's named parameters.
    """
    _SHIELDS[name] = factory
    _OPTIONS[name] = options if options is not None else (lambda: _parameters(factory))


def shield_options(name: str) -> set[str]:
    """The option names shield ``name`` accepts."""
    check_choice("shield", name, shield_names())
    return _OPTIONS[name]()


def shield_names() -> list[str]:
    """The registered shield names."""
    return sorted(_SHIELDS)


def make_shield(shield: str | Callable[..., Shield], spec: SafetySpec, **options: Any) -> Shield:
    """Build ``shield`` for ``spec``: a registered name (did-you-mean if unknown) or a factory."""
    if not isinstance(shield, str):
        return shield(spec, **options)
    check_choice("shield", shield, shield_names())
    return _SHIELDS[shield](spec, **options)


def _clf_cbf(spec: SafetySpec, **options: Any) -> Shield:
    from wrappers.clf import CLFCBFController

    return CLFCBFController(spec, **options)


def _hj(spec: SafetySpec, **options: Any) -> Shield:
    from wrappers.hj.filters import hj_filter

    return hj_filter(spec, **options)


def _hj_cbf(spec: SafetySpec, **options: Any) -> Shield:
    from wrappers.hj.filters import hj_cbf_filter

    return hj_cbf_filter(spec, **options)


def _clf_cbf_options() -> set[str]:
    from wrappers.clf import CLFCBFController

    return _parameters(SafetyFilter.__init__, CLFCBFController.__init__)


def _hj_options() -> set[str]:
    from wrappers.hj.filters import HJSwitchFilter

    return _parameters(HJSwitchFilter.__init__) | {"table", "problem"}


def _hj_cbf_options() -> set[str]:
    from wrappers.hj.filters import HJBarrierFilter

    return _parameters(HJBarrierFilter.__init__) | {"table", "problem"}


register_shield("cbf", SafetyFilter, lambda: _parameters(SafetyFilter.__init__))
register_shield("clf_cbf", _clf_cbf, _clf_cbf_options)
register_shield("hj", _hj, _hj_options)
register_shield("hj_cbf", _hj_cbf, _hj_cbf_options)
