"""The package's exceptions and the helpers that word them.

Every error is one line that names the parameter, the value it received, what is
allowed and, for a misspelled name, the closest allowed one ("Did you mean ...?").
All of them subclass :class:`ValueError`, so ``except ValueError`` keeps working;
:class:`ConfigurationTypeError` (an argument of the wrong kind) is also a
:class:`TypeError`.
"""

from __future__ import annotations

import difflib
import functools
import inspect
import math
from collections.abc import Callable, Iterable, Mapping
from typing import Any, TypeVar

__all__ = [
    "METHOD",
    "PHYSICS",
    "ConfigurationError",
    "ConfigurationTypeError",
    "SafeEnvsError",
    "SpecificationError",
    "UncertifiedConfigurationError",
    "UnknownOptionError",
    "check_bool",
    "check_choice",
    "check_count",
    "check_finite",
    "check_keywords",
    "check_range",
    "check_reset_options",
    "did_you_mean",
    "keyword_names",
    "method_reason",
    "physics_reason",
    "refusal_kind",
    "refuse_uncertified",
    "strict_keywords",
]

#: How a reason in ``SafetySpec.uncertified`` begins: who says no.
#: ``physics``: no admissible action keeps the constraint from some state of the
#: set (the reason names that state, its witness); ``method``: the certificate's
#: argument does not cover the configuration (the physics may well allow it: these
#: are the list of what is left to certify).
PHYSICS = "physics: "
METHOD = "method: "

F = TypeVar("F", bound=Callable[..., Any])


class SafeEnvsError(ValueError):
    """Base class of every error raised by safe-envs on bad input."""


class ConfigurationError(SafeEnvsError):
    """An environment or filter was constructed with an invalid argument."""


class SpecificationError(SafeEnvsError):
    """A :class:`~safe_envs.spec.SafetySpec` is malformed (shapes, bounds, ...)."""


class UncertifiedConfigurationError(ConfigurationError):
    """A shield given a spec outside its env's certified region, without ``allow_uncertified``."""


class UnknownOptionError(ConfigurationError):
    """A keyword argument or option name that the callee does not take (a misspelling, mostly).

    Python's own error for an unexpected keyword argument is a :class:`TypeError`
    without a suggestion; the package's constructors raise this instead, before any
    work, naming the allowed names and the closest one.
    """


class ConfigurationTypeError(ConfigurationError, TypeError):
    """An argument of the wrong kind (an env id where an env belongs, an array for a callable)."""


def physics_reason(text: str) -> str:
    """A refusal the physics makes: no admissible action keeps the constraint (name the witness)."""
    return text if text.startswith(PHYSICS) else PHYSICS + text


def method_reason(text: str) -> str:
    """A refusal the method makes: the certificate's argument does not cover the configuration."""
    return text if text.startswith(METHOD) else METHOD + text


def refusal_kind(reason: str) -> str | None:
    """``"physics"``, ``"method"`` or ``None`` (a reason that does not say) for one reason."""
    for kind, prefix in (("physics", PHYSICS), ("method", METHOD)):
        if reason.startswith(prefix):
            return kind
    return None


def refuse_uncertified(owner: str, reasons: Iterable[str], allow_uncertified: bool) -> None:
    """Refuse a spec its env's certificate does not cover, unless explicitly allowed.

    The envs build every configuration in their documented ranges and record why one
    lies outside the certified region in the spec's ``uncertified``; the shields that
    rely on the certificate call this at their construction.

    Args:
        owner: who refuses (the shield's class), for the message.
        reasons: the spec's ``uncertified`` (empty: certified, nothing happens).
        allow_uncertified: the user's explicit opt-in (then it warns instead).

    Raises:
        UncertifiedConfigurationError: some reason applies and ``allow_uncertified`` is false.
    """
    found = tuple(reasons)
    if not found:
        return
    if not allow_uncertified:
        raise UncertifiedConfigurationError(
            f"{owner}: this configuration is outside its env's certified region: "
            + "; ".join(found)
            + ". Change the env's parameters, or pass allow_uncertified=True to the shield "
            "to run it anyway (it then reports the reasons in info['shield']['uncertified'])"
        )
    import warnings

    warnings.warn(f"{owner} shields an uncertified spec: " + "; ".join(found), stacklevel=3)


def check_finite(name: str, value: Any) -> None:
    """Raise :class:`ConfigurationError` unless every number in ``value`` is finite."""
    try:
        values = [float(v) for v in _flatten(value)]
    except (TypeError, ValueError) as exc:
        raise ConfigurationError(f"{name} must be a number or numbers, got {value!r}") from exc
    if not all(math.isfinite(v) for v in values):
        raise ConfigurationError(f"{name} must be finite, got {value!r}")


def check_bool(name: str, value: Any) -> bool:
    """Return ``value`` as a bool if it is one (Python or numpy), else raise naming it.

    ``bool("False")`` is true: a flag that accepts anything silently flips.
    """
    if isinstance(value, bool) or type(value).__name__ == "bool_":
        return bool(value)
    raise ConfigurationError(f"{name}={value!r} must be True or False")


def check_range(
    name: str,
    value: float,
    low: float = -math.inf,
    high: float = math.inf,
    *,
    low_inclusive: bool = True,
    high_inclusive: bool = True,
) -> float:
    """Return ``float(value)`` if it lies in the interval, else raise naming the range."""
    if (
        isinstance(value, str | bytes | bool)
        or not hasattr(value, "__float__")
        or getattr(value, "ndim", 0) != 0
    ):
        raise ConfigurationError(f"{name}={value!r} must be a single number")
    check_finite(name, value)
    v = float(value)
    ok_low = v >= low if low_inclusive else v > low
    ok_high = v <= high if high_inclusive else v < high
    if not (ok_low and ok_high):
        lb = "[" if low_inclusive else "("
        rb = "]" if high_inclusive else ")"
        raise ConfigurationError(
            f"{name}={value!r} is out of range; allowed: {lb}{low}, {high}{rb}"
        )
    return v


def check_count(name: str, value: Any, low: int = 0) -> int:
    """Return ``int(value)`` if it is a whole number ``>= low`` (not a bool), else raise."""
    if (
        isinstance(value, bool)
        or not hasattr(value, "__index__")
        or getattr(value, "ndim", 0) != 0
        or value < low
    ):
        raise ConfigurationError(f"{name}={value!r} must be an integer >= {low}")
    return int(value)


def did_you_mean(value: Any, options: Iterable[str]) -> str:
    """``" Did you mean 'x'?"`` for the option closest to ``value`` (``""`` if none is close)."""
    if not isinstance(value, str):
        return ""
    close = difflib.get_close_matches(value, [str(o) for o in options], n=1)
    return f" Did you mean {close[0]!r}?" if close else ""


def check_choice(name: str, value: Any, choices: Iterable[str]) -> str:
    """Return ``value`` if it is one of ``choices``, else raise with a did-you-mean hint."""
    options = list(choices)
    if isinstance(value, str) and value in options:
        return value
    hint = did_you_mean(value, options)
    raise ConfigurationError(f"{name}={value!r} is not one of {options}.{hint}")


def check_keywords(
    owner: str,
    given: Iterable[str],
    allowed: Iterable[str],
    *,
    what: str = "keyword argument",
    also: Iterable[str] = (),
) -> None:
    """Raise :class:`UnknownOptionError` for the first name of ``given`` not in ``allowed``.

    Args:
        owner: who takes them, the message's first word (``""``: none).
        given: the names received.
        allowed: the names accepted, listed in the message.
        what: what a name is (``"keyword argument"``, ``"option of the cbf shield"``).
        also: further names a misspelling may be of (suggested, not allowed here: the
            wrapper's own arguments beside its shield's options).
    """
    names = sorted(set(allowed))
    for key in given:
        if key not in names:
            hint = did_you_mean(key, [*names, *also])
            prefix = f"{owner}: " if owner else ""
            listed = ", ".join(names) if names else "none"
            raise UnknownOptionError(f"{prefix}unknown {what} {key!r}.{hint} Allowed: {listed}")


def keyword_names(fn: Callable[..., Any]) -> set[str] | None:
    """The names ``fn`` takes by keyword (``self`` aside); ``None`` if it takes ``**kwargs``."""
    try:
        params = inspect.signature(fn).parameters.values()
    except (TypeError, ValueError):  # a builtin without a signature: nothing to check
        return None
    if any(p.kind is p.VAR_KEYWORD for p in params):
        return None
    return {
        p.name
        for p in params
        if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY) and p.name != "self"
    }


def strict_keywords(fn: F) -> F:
    """Make an unknown keyword argument of ``fn`` an :class:`UnknownOptionError` with a hint.

    For a constructor (``__init__``) the message names the instance's class. The
    signature (``inspect.signature``) stays ``fn``'s.
    """
    names = keyword_names(fn)
    if names is None:
        return fn
    owner = fn.__qualname__

    @functools.wraps(fn)
    def checked(*args: Any, **kwargs: Any) -> Any:
        if not kwargs.keys() <= names:
            who = type(args[0]).__name__ if fn.__name__ == "__init__" and args else owner
            check_keywords(who, kwargs, names)
        return fn(*args, **kwargs)

    return checked  # type: ignore[return-value]


def _flatten(value: Any) -> Iterable[Any]:
    if isinstance(value, (list, tuple)):
        for v in value:
            yield from _flatten(v)
    elif hasattr(value, "tolist") and not isinstance(value, (int, float)):
        yield from _flatten(value.tolist())
    else:
        yield value


def check_reset_options(options: Any, allowed: Iterable[str]) -> dict[str, Any]:
    """``reset(options=...)`` as a dict, refusing a non-mapping or an unknown key.

    Returns:
        a copy of ``options`` (an empty dict for ``None``).

    Raises:
        ConfigurationError: ``options`` is neither a mapping nor ``None``, or names a key
            outside ``allowed``.
    """
    if options is not None and not isinstance(options, Mapping):
        raise ConfigurationError(
            f"reset options must be a dict or None, got {type(options).__name__} {options!r}"
        )
    out = dict(options or {})
    names = list(allowed)
    unknown = set(out) - set(names)
    if unknown:
        raise ConfigurationError(
            f"unknown reset option(s) {sorted(unknown)}; allowed: {', '.join(names)}"
        )
    return out
