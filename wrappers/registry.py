"""Shields by name, so wrappers and scripts can choose one with a string.

Every shield is built from a :class:`~safe_envs.spec.SafetySpec` and options and
has ``filter(x, u_ref) -> FilterResult``. Register new ones with
:func:`register_shield`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

from safe_envs.errors import check_choice
from safe_envs.spec import Array, SafetySpec
from wrappers.filter import FilterResult, SafetyFilter

__all__ = ["Shield", "make_shield", "register_shield", "shield_names"]


class Shield(Protocol):
    """Anything with the safety filter's surface."""

    def filter(self, x: Array, u_ref: Array) -> FilterResult:
        """The safe action for ``u_ref`` at ``x``."""
        ...


_SHIELDS: dict[str, Callable[..., Shield]] = {}


def register_shield(name: str, factory: Callable[..., Shield]) -> None:
    """Make ``factory(spec, **options)`` available as ``name``."""
    _SHIELDS[name] = factory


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


register_shield("cbf", SafetyFilter)
register_shield("clf_cbf", _clf_cbf)
register_shield("hj", _hj)
register_shield("hj_cbf", _hj_cbf)
