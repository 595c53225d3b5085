"""The filter's options: their choices and limits, and the checks made at construction.

:class:`~wrappers.filter.SafetyFilter` validates what it is given here, before it
builds anything: the class-K function ``alpha`` of the barrier condition (chapter
eq. 9.31/9.33: an extended class-K function, Definition 9.4), the barriers it
enforces, and their relative degree (a barrier whose ``L_g h`` vanishes leaves the
QP nothing to act on). :func:`check_filter_options` checks what needs no spec, for
the wrappers to call before the first episode's spec exists.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from safe_envs.errors import ConfigurationError, check_bool, check_choice, check_range
from safe_envs.spec import Barrier, SafetySpec
from wrappers.qp import EXACT_MAX_SIZE, available_backends

Array = NDArray[np.float64]
Form = Literal["zeroing", "reciprocal"]
Relax = Literal["backup", "slack"]

__all__ = [
    "EXACT_MAX_VARIABLES",
    "FORMS",
    "Form",
    "RECIPROCALS",
    "RELATIVE_DEGREE_PROBES",
    "RELAXATIONS",
    "Relax",
    "SCREEN_MARGIN",
    "SCREEN_MIN_ROWS",
    "backend_names",
    "check_barriers_option",
    "check_filter_options",
    "check_relative_degree",
    "resolve_alpha",
    "resolve_barriers",
    "validate_alpha",
]

FORMS = ("zeroing", "reciprocal")
RECIPROCALS = ("inverse", "log")
RELAXATIONS = ("backup", "slack")
EXACT_MAX_VARIABLES = EXACT_MAX_SIZE
#: perturbed copies of the probe state on which a barrier's L_g h must not vanish everywhere
RELATIVE_DEGREE_PROBES = 16
#: filters enforcing at least this many rows build them as arrays and screen them
#: (:meth:`~wrappers.filter.SafetyFilter._screened_rows`)
SCREEN_MIN_ROWS = 16
#: a row whose largest value over the action box stays below its right-hand side by more
#: than this share of their magnitudes is met by every action in the box
SCREEN_MARGIN = 1e-12


def resolve_alpha(
    spec: SafetySpec, alpha: float | Callable[[Array], Array] | None
) -> tuple[float | None, Callable[[Array], Array] | None]:
    """``(gain, function)``: the linear gain, or the validated class-K function.

    ``None`` takes the spec's certified linear gain; a positive number below it is
    accepted with a warning (feasibility is then not guaranteed).
    """
    if alpha is None:
        return float(spec.alpha), None
    if callable(alpha):
        validate_alpha(alpha)
        return None, alpha
    gain = check_range("alpha", alpha, 0.0, math.inf, low_inclusive=False)
    if gain < spec.alpha:
        warnings.warn(
            f"alpha={gain} is below the gain the spec certifies ({spec.alpha}); "
            "feasibility of the barrier conditions is not guaranteed",
            stacklevel=4,  # (the filter's caller: resolve_alpha, __init__, strict_keywords)
        )
    return gain, None


def validate_alpha(alpha: Callable[[Array], Array]) -> None:
    """Check an extended class-K function: finite, ``alpha(0) = 0``, strictly increasing."""
    grid = np.concatenate([-np.logspace(3, -6, 28), [0.0], np.logspace(-6, 3, 28)])
    try:
        values = np.asarray(alpha(grid), dtype=np.float64)
    except Exception as exc:
        raise ConfigurationError(
            f"alpha must accept a numpy array of barrier values; calling it raised {exc!r}"
        ) from exc
    if values.shape != grid.shape or not np.all(np.isfinite(values)):
        raise ConfigurationError("alpha(h) must return finite values of the same shape as h")
    if abs(values[28]) > 1e-12:
        raise ConfigurationError(f"alpha must satisfy alpha(0) = 0, got alpha(0) = {values[28]}")
    if not np.all(np.diff(values) > 0):
        raise ConfigurationError(
            "alpha must be strictly increasing (an extended class-K function, Definition 9.4)"
        )


def check_barriers_option(barriers: Any, allow_empty: bool = False) -> None:
    """``barriers`` is ``None`` or a list of names or :class:`~safe_envs.spec.Barrier` objects.

    A single name (``barriers="wall"``) is refused: iterated, it would be letters.
    """
    if barriers is None:
        return
    if isinstance(barriers, str | Barrier) or not isinstance(barriers, Sequence | set | frozenset):
        raise ConfigurationError(
            f"barriers={barriers!r} must be a list of barrier names or Barrier objects "
            f"(e.g. barriers=[{barriers!r}])"
        )
    for b in barriers:
        if not isinstance(b, str | Barrier):
            raise ConfigurationError(
                f"barriers: {b!r} is neither a barrier name nor a Barrier ({type(b).__name__})"
            )
    if not barriers and not allow_empty:
        raise ConfigurationError("barriers must name at least one barrier")


def check_alpha_option(alpha: Any) -> None:
    """``alpha`` is ``None``, a positive finite gain or an extended class-K function."""
    if alpha is None:
        return
    if callable(alpha):
        validate_alpha(alpha)
    else:
        check_range("alpha", alpha, 0.0, math.inf, low_inclusive=False)


#: each option of :class:`~wrappers.filter.SafetyFilter` that can be checked without a spec,
#: checked as the filter checks it (its names, values and messages)
_OPTION_CHECKS: dict[str, Callable[[Any], Any]] = {
    "form": lambda v: check_choice("form", v, FORMS),
    "reciprocal_barrier": lambda v: check_choice("reciprocal_barrier", v, RECIPROCALS),
    "robust": lambda v: check_bool("robust", v),
    "sampled_data": lambda v: check_bool("sampled_data", v),
    "allow_uncertified": lambda v: check_bool("allow_uncertified", v),
    "relax": lambda v: check_choice("relax", v, RELAXATIONS),
    "slack_penalty": lambda v: check_range("slack_penalty", v, 0.0, math.inf, low_inclusive=False),
    "solver": lambda v: check_choice("solver", v, ["auto", *backend_names()]),
    "alpha": check_alpha_option,
    "barriers": check_barriers_option,
}


def check_filter_options(options: Mapping[str, Any]) -> None:
    """Check the values of the filter's options that need no spec (names are the caller's).

    What :class:`~wrappers.filter.SafetyFilter` would refuse at its construction whatever the
    spec: a choice not among its choices (with a did-you-mean), a non-bool flag, a
    non-positive penalty or gain, an invalid class-K function, barriers that are not a list.
    Barrier names and the rate bounds ``sampled_data`` needs are the spec's, checked when the
    filter is built.

    Raises:
        ConfigurationError: the first invalid value, naming the option.
    """
    for name, value in options.items():
        check = _OPTION_CHECKS.get(name)
        if check is not None:
            check(value)


def resolve_barriers(
    spec: SafetySpec, barriers: Sequence[str | Barrier] | None
) -> tuple[Barrier, ...]:
    """The barriers to enforce: all of ``spec.barriers``, or those named or given."""
    if barriers is None:
        return spec.barriers
    check_barriers_option(barriers, allow_empty=True)
    known = {b.name: b for b in spec.constraints + spec.barriers}
    out = []
    for b in barriers:
        if isinstance(b, Barrier):
            out.append(b)
        else:
            out.append(known[check_choice("barriers", b, list(known))])
    if not out:
        raise ConfigurationError("barriers must name at least one barrier")
    return tuple(out)


def check_relative_degree(spec: SafetySpec, barriers: Sequence[Barrier]) -> None:
    """Refuse barriers whose ``L_g h`` vanishes at the probe state and all around it."""
    if spec.probe_state is None:
        return
    x0 = np.asarray(spec.probe_state, dtype=np.float64)
    probes = [x0]  # the random probes are drawn on first need (the probe state decides most)
    rng = np.random.default_rng(0)
    scale = np.maximum(1.0, np.abs(x0))

    def probe(i: int) -> Array:
        while len(probes) <= i:
            probes.append(x0 + 0.1 * scale * rng.standard_normal(x0.shape))
        return probes[i]

    for b in barriers:
        moved = False
        for i in range(RELATIVE_DEGREE_PROBES + 1):
            x = probe(i)
            try:
                grad = np.asarray(b.grad(x), dtype=np.float64)
                lg = grad @ np.asarray(spec.g(x))
            except Exception:  # noqa: BLE001 - a probe outside the model's domain says nothing
                continue
            gmax = float(np.max(np.abs(grad), initial=0.0))
            if np.any(np.abs(lg) > 1e-12 * max(1.0, gmax)):
                moved = True
                break
        if not moved:
            raise ConfigurationError(
                f"barrier {b.name!r} has L_g h = 0 at the probe state and at "
                f"{RELATIVE_DEGREE_PROBES} states around it: the action does not enter hdot "
                "(relative degree two or higher), so the CBF-QP cannot keep h >= 0. Use a "
                "barrier with a stopping-distance term (the braking-aware construction) or a "
                "high-order CBF h_1 = hdot + k h; `python -m wrappers.certify` checks a spec"
            )


def backend_names() -> list[str]:
    """The solver names a filter accepts besides ``"auto"``."""
    return [b for b in available_backends() if b != "auto"]
