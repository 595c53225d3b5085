"""The package's exceptions and the helpers that word them.

Every error says what was expected, what was received and how to fix it. All
of them subclass :class:`ValueError`, so ``except ValueError`` keeps working.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Iterable, Mapping
from typing import Any

__all__ = [
    "ConfigurationError",
    "SafeEnvsError",
    "SpecificationError",
    "UncertifiedConfigurationError",
    "check_bool",
    "check_certified",
    "check_choice",
    "check_finite",
    "check_range",
    "check_reset_options",
]


class SafeEnvsError(ValueError):
    """Base class of every error raised by safe-envs on bad input."""


class ConfigurationError(SafeEnvsError):
    """An environment or filter was constructed with an invalid argument."""


class SpecificationError(SafeEnvsError):
    """A :class:`~safe_envs.spec.SafetySpec` is malformed (shapes, bounds, ...)."""


class UncertifiedConfigurationError(ConfigurationError):
    """A configuration outside the env's certified region, refused without ``allow_uncertified``."""


def check_certified(
    env_name: str, reasons: Iterable[str], allow_uncertified: bool
) -> tuple[str, ...]:
    """Refuse a configuration the env's certificate does not cover, unless explicitly allowed.

    Args:
        env_name: the env's class name, for the message.
        reasons: one line per violated condition of the certified region, each naming the
            parameters, their values and the certified limit (empty: certified).
        allow_uncertified: the user's explicit opt-in.

    Returns:
        ``tuple(reasons)``: what the spec's ``uncertified`` field records (empty if certified).

    Raises:
        UncertifiedConfigurationError: some reason applies and ``allow_uncertified`` is false.
    """
    found = tuple(reasons)
    if found and not allow_uncertified:
        raise UncertifiedConfigurationError(
            f"{env_name}: this configuration is outside the certified region: "
            + "; ".join(found)
            + ". Change the parameters, or pass allow_uncertified=True to run it anyway "
            "(every shield then reports the configuration as uncertified)"
        )
    if found:
        import warnings

        warnings.warn(
            f"{env_name} runs an uncertified configuration: " + "; ".join(found), stacklevel=3
        )
    return found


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


def check_choice(name: str, value: Any, choices: Iterable[str]) -> str:
    """Return ``value`` if it is one of ``choices``, else raise with a did-you-mean hint."""
    options = list(choices)
    if isinstance(value, str) and value in options:
        return value
    hint = ""
    if isinstance(value, str):
        close = difflib.get_close_matches(value, options, n=1)
        if close:
            hint = f" Did you mean {close[0]!r}?"
    raise ConfigurationError(f"{name}={value!r} is not one of {options}.{hint}")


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
