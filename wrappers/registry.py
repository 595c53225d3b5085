"""Shields by name, so wrappers and scripts can choose one with a string.

Every shield is built from a :class:`~safe_envs.spec.SafetySpec` and options and
has ``filter(x, u_ref) -> FilterResult``: ``cbf`` (:class:`SafetyFilter`),
``clf_cbf`` (eq. 9.34), ``hj`` (the least-restrictive HJ switch, eq. 9.52)
and ``hj_cbf`` (the HJ value function as the barrier). Register new ones with
:func:`register_shield`.

A shield is built per episode (the spec may change at each reset), but its name
and options can be checked before any spec exists: :func:`check_shield` refuses an
unknown name, an option the shield does not take (both with a did-you-mean) and an
option value that is wrong whatever the spec (a negative gain, a misspelled
``relax``, a table file that does not exist). The wrappers and
:class:`~wrappers.SafePolicy` call it in their constructors, so a mistake is
reported where it is made, not at the first ``reset()``.
"""

from __future__ import annotations

import contextlib
import inspect
from collections.abc import Callable, Iterable, Iterator, Mapping
from typing import Any, Protocol

from safe_envs.errors import (
    ConfigurationError,
    ConfigurationTypeError,
    check_choice,
    check_keywords,
    keyword_names,
    refuse_uncertified,
)
from safe_envs.spec import Array, SafetySpec
from wrappers.filter import FilterResult, SafetyFilter

__all__ = [
    "Shield",
    "check_shield",
    "make_shield",
    "refuse_uncertified_env",
    "register_shield",
    "shield_names",
    "shield_options",
]


class Shield(Protocol):
    """Anything with the safety filter's surface."""

    def filter(self, x: Array, u_ref: Array) -> FilterResult:
        """The safe action for ``u_ref`` at ``x``."""
        ...


_SHIELDS: dict[str, Callable[..., Shield]] = {}
_OPTIONS: dict[str, Callable[[], set[str]]] = {}
_CHECKS: dict[str, Callable[[Mapping[str, Any]], None]] = {}
_KNOWN_OPTIONS: dict[str, frozenset[str]] = {}  # shield_options' answers, once per name
#: shields registered without an option list whose factory takes ``**kwargs``: any name goes
_OPEN: set[str] = set()


def _parameters(*callables: Callable[..., Any]) -> set[str]:
    """Named parameters of ``callables`` (no ``self``, ``spec``, ``*args`` or ``**kwargs``)."""
    names: set[str] = set()
    for fn in callables:
        for p in inspect.signature(fn).parameters.values():
            if p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD) and p.name not in ("self", "spec"):
                names.add(p.name)
    return names


def _no_check(options: Mapping[str, Any]) -> None:
    """A shield registered without a value check: its constructor checks the values."""


def register_shield(
    name: str,
    factory: Callable[..., Shield],
    options: Callable[[], set[str]] | None = None,
    check: Callable[[Mapping[str, Any]], None] | None = None,
) -> None:
    """Make ``factory(spec, **options)`` available as ``name``.

    Args:
        name: the shield's name (``--shield NAME``, ``CBFSafetyWrapper(env, shield=NAME)``).
        factory: ``factory(spec, **options) -> shield``.
        options: lists the option names the shield accepts (checked before the shield is
            built, on the command line and in the wrappers); by default, the factory's
            named parameters (a factory that takes ``**kwargs`` and no list: the wrappers
            pass any name on, the command lines take its named parameters only).
        check: ``check(options)`` raises :class:`~safe_envs.errors.ConfigurationError`
            for a value that is wrong whatever the spec (called by :func:`check_shield`).

    Raises:
        ConfigurationTypeError: a name that is not a non-empty string, or arguments that
            are not callable.
    """
    if not isinstance(name, str) or not name:
        raise ConfigurationTypeError(f"register_shield: name={name!r} must be a non-empty string")
    for arg, value in (("factory", factory), ("options", options), ("check", check)):
        if not callable(value) and not (value is None and arg != "factory"):
            raise ConfigurationTypeError(
                f"register_shield: {arg}={value!r} must be callable ({type(value).__name__})"
            )
    _SHIELDS[name] = factory
    _OPTIONS[name] = options if options is not None else (lambda: _parameters(factory))
    _CHECKS[name] = check if check is not None else _no_check
    _KNOWN_OPTIONS.pop(name, None)
    _OPEN.discard(name)
    if options is None and keyword_names(factory) is None:
        _OPEN.add(name)


def shield_options(name: str) -> set[str]:
    """The option names shield ``name`` accepts."""
    check_choice("shield", name, shield_names())
    if name not in _KNOWN_OPTIONS:
        _KNOWN_OPTIONS[name] = frozenset(_OPTIONS[name]())
    return set(_KNOWN_OPTIONS[name])


def _factory_options(factory: Callable[..., Any]) -> set[str] | None:
    """The keyword names a factory takes after its spec (``None``: ``**kwargs``, any)."""
    names = keyword_names(factory)
    if names is None:
        return None
    params = [
        p
        for p in inspect.signature(factory).parameters.values()
        if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD) and p.name != "self"
    ]
    return names - {params[0].name} if params else names


@contextlib.contextmanager
def _given_to(owner: str) -> Iterator[None]:
    """Re-raise a :class:`ConfigurationError` prefixed with ``owner`` (who was given the value)."""
    try:
        yield
    except ConfigurationError as exc:
        raise type(exc)(f"{owner}: {exc}" if owner else str(exc)) from None


def check_shield(
    shield: Any,
    options: Mapping[str, Any],
    *,
    owner: str = "make_shield",
    also: Iterable[str] = (),
) -> None:
    """Check a shield and its options before any spec exists (module docstring).

    Args:
        shield: a registered name or a factory ``spec -> shield``.
        options: the shield's options (for a factory: checked against its signature
            unless it takes ``**kwargs``).
        owner: who was given them, for the message.
        also: the caller's own argument names (suggested for a misspelled option).

    Raises:
        ConfigurationError: an unknown shield name or option (with a did-you-mean), or an
            option value the shield refuses whatever the spec.
        ConfigurationTypeError: ``shield`` is neither a string nor callable.
    """
    if isinstance(shield, str):
        with _given_to(owner):
            check_choice("shield", shield, shield_names())
        if shield not in _OPEN:
            check_keywords(
                owner, options, shield_options(shield), what=f"{shield} shield option", also=also
            )
        with _given_to(owner):
            _CHECKS[shield](options)
        return
    if not callable(shield):
        raise ConfigurationTypeError(
            f"{owner}: shield={shield!r} must be a registered name ({', '.join(shield_names())}) "
            "or a factory spec -> shield"
        )
    names = _factory_options(shield)
    if names is not None:
        label = getattr(shield, "__name__", type(shield).__name__)
        check_keywords(owner, options, names, what=f"option of shield factory {label}", also=also)


def refuse_uncertified_env(owner: str, plant: Any, shield: Any, options: Mapping[str, Any]) -> None:
    """Refuse, at a wrapper's construction, an env its shield's certificate does not cover.

    For a registered shield that takes ``allow_uncertified`` (those that rely on the
    env's certificate: ``cbf``, ``clf_cbf``), an env whose ``uncertified`` lists reasons
    is refused unless the options say ``allow_uncertified=True`` (the shield warns when
    it is built). An episode's own layout is checked when its shield is built.
    """
    if not isinstance(shield, str) or "allow_uncertified" not in shield_options(shield):
        return
    if options.get("allow_uncertified") is True:
        return
    refuse_uncertified(owner, getattr(plant, "uncertified", ()), False)


def shield_names() -> list[str]:
    """The registered shield names."""
    return sorted(_SHIELDS)


def make_shield(shield: str | Callable[..., Shield], spec: SafetySpec, **options: Any) -> Shield:
    """Build ``shield`` for ``spec``: a registered name (did-you-mean if unknown) or a factory.

    The name and the option names are checked first (:func:`check_shield`'s
    did-you-mean); the values are the shield's constructor's to check.
    """
    if not isinstance(shield, str):
        if not callable(shield) or options:
            check_shield(shield, options)
        built = shield(spec, **options)
        if not callable(getattr(built, "filter", None)):
            name = getattr(shield, "__name__", repr(shield))
            raise ConfigurationTypeError(
                f"shield factory {name} returned {type(built).__name__}, not a shield: a shield "
                "has filter(x, u_ref) -> FilterResult (see wrappers.registry.Shield)"
            )
        return built
    check_choice("shield", shield, shield_names())
    if options and shield not in _OPEN:
        check_keywords(
            "make_shield", options, shield_options(shield), what=f"{shield} shield option"
        )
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


def _check_cbf(options: Mapping[str, Any]) -> None:
    from wrappers.filter.options import check_filter_options

    check_filter_options(options)


def _check_clf_cbf(options: Mapping[str, Any]) -> None:
    from wrappers.clf import check_clf_cbf_options

    check_clf_cbf_options(options)


def _check_hj(options: Mapping[str, Any]) -> None:
    from wrappers.hj.filters import check_hj_options

    check_hj_options(options)


def _check_hj_cbf(options: Mapping[str, Any]) -> None:
    from wrappers.hj.filters import check_hj_cbf_options

    check_hj_cbf_options(options)


register_shield("cbf", SafetyFilter, lambda: _parameters(SafetyFilter.__init__), _check_cbf)
register_shield("clf_cbf", _clf_cbf, _clf_cbf_options, _check_clf_cbf)
register_shield("hj", _hj, _hj_options, _check_hj)
register_shield("hj_cbf", _hj_cbf, _hj_cbf_options, _check_hj_cbf)
