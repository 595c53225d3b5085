r"""The rows of the CBF-QP: ``G u <= b`` at one state, from the spec's barrier terms.

The filter solves, at the current state ``x`` and for the policy's proposal
``u_ref`` (chapter eq. 9.33, with the input bounds of ``U``)::

    u*(x) = argmin_u  1/2 ||u - u_ref||^2
            s.t.      L_f h_j(x) + L_g h_j(x) u + min_w grad h_j(x) . E w
                           >= -alpha_dt(h_j(x)) + m_j(x)        for every barrier j
                      u_min <= u <= u_max

written as ``G u <= b`` with ``G_j = -L_g h_j`` and
``b_j = L_f h_j + min_w grad h_j . E w + alpha_dt(h_j) - m_j`` (plus the box);
this module builds those rows (:func:`barrier_rows`; :func:`screened_rows` for
many) and tests a point against them (:func:`satisfies`).
Three ingredients go beyond the textbook QP:


**Robustness** (``robust=True``). The disturbance term ``min_w grad h . E w``
(closed form for the spec's box bound, :meth:`Disturbance.worst_case`) makes
the condition hold for every admissible disturbance, which the classical CBF
(``robust=False``) ignores (the weakness the chapter names in 9.4.3).

**Sampled data** (``sampled_data=True``). The plant holds ``u`` for ``dt``,
so the condition at the sampling instant ``t_k`` alone proves nothing about
``t_k + s``. Let ``phi(x) = grad h(x) . (f(x) + g(x) u) + min_w grad h(x) . E w``
for the held ``u``. Along the real trajectory ``hdot(s) >= phi(x(s))``, and the
barrier's ``rate_bound`` gives ``d/ds phi(x(s)) >= -M`` on the period, so::

    h(t_k + s) >= h_k + s phi(x_k) - M s^2 / 2.

Enforcing ``phi(x_k) >= -alpha_dt(h_k) + M dt / 2`` with
``alpha_dt(h) = min(alpha(h), h / dt)`` for ``h >= 0`` gives, for
``0 <= s <= dt``::

    h(t_k + s) >= h_k - s alpha_dt(h_k) + (M s / 2)(dt - s) >= h_k (1 - s / dt) >= 0,

so the certified set stays invariant for the real, zero-order-hold plant at
every instant, not only at the samples. (The cap ``h / dt`` is what a
discrete-time CBF with ``gamma = 1`` allows; the linear gains this package
certifies satisfy ``alpha dt <= 1`` anyway.)

**Reciprocal form** (``form="reciprocal"``, eq. 9.27-9.29). With ``B = 1/h``
(eq. 9.10) or ``B = -log(h / (1 + h))`` (eq. 9.7), the condition
``L_f B + L_g B u <= alpha(h)`` is, since ``dB/dh < 0``, the same half-space as
the zeroing condition with the gain ``alpha(h) / |dB/dh|``: ``alpha(h) h^2``
for ``1/h`` and ``alpha(h) h (1 + h)`` for the log form. Defined on the
interior only: the sampled-data cap is ``h / (2 dt)``, so ``h`` at most
halves over a period and never reaches zero; a state with some ``h <= 0`` is
infeasible for this form (the fallback acts).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from safe_envs.spec import Barrier, SafetySpec
from wrappers.screening import assemble_and_screen, assemble_and_screen_flat

if TYPE_CHECKING:
    from wrappers.filter.scalar import SafetyFilter

Array = NDArray[np.float64]

__all__ = [
    "all_finite",
    "barrier_gains",
    "barrier_rows",
    "generic_terms",
    "satisfies",
    "satisfies_scalar",
    "screened_rows",
]

_isfinite = math.isfinite


def barrier_rows(shield: SafetyFilter, x: Array) -> tuple[list, list, list]:
    """Barrier values, the rows ``G`` and right-hand sides ``b`` (module docstring).

    Plain Python floats: the problems are tiny and numpy's per-call overhead
    would dominate.
    """
    values, drift, inputs, worst, rates = shield._terms(x)
    if type(values) is not list:  # arrays (e.g. views of a spec's flat terms): floats
        values, drift, inputs, worst, rates = (
            a.tolist() if isinstance(a, np.ndarray) else list(a)
            for a in (values, drift, inputs, worst, rates)
        )
    robust, half_dt = shield._use_worst, shield._half_dt
    linear = shield._linear_cap is not None  # the common case, inlined: linear zeroing gain
    if linear:
        cap, gain = shield._linear_cap, float(shield._alpha_gain)  # type: ignore[arg-type]
    one = shield.m == 1
    rows, rhs = [], []
    # one pass: G_j = -L_g h_j, b_j = L_f h_j + alpha_dt(h_j) [+ worst case] [- m_j dt / 2]
    for v, d, row, w, r in zip(values if linear else barrier_gains(shield, values), drift,
                               inputs, worst, rates):  # fmt: skip
        bj = d + ((cap * v if v >= 0.0 else gain * v) if linear else v)
        if robust:
            bj += w
        if half_dt:
            bj -= half_dt * r
        rhs.append(bj)
        rows.append([-row[0]] if one else [-g for g in row])
    return values, rows, rhs


def screened_rows(shield: SafetyFilter, x: Array) -> tuple[list, list, list, list | None]:
    """:func:`barrier_rows` in one compiled pass, and the rows that may bind.

    The same numbers as :func:`barrier_rows` (the same operations in the same order, in
    :func:`wrappers.screening.assemble_and_screen`; specs with many barriers return
    their terms as arrays, read there without conversion), plus
    the indices of the rows that some action in the box could violate: row ``j`` is
    met by every ``u`` in the box when its right-hand side ``b_j`` exceeds ``r_j =
    sum_i |G_ji| max(|lo_i|, |hi_i|)`` by more than ``SCREEN_MARGIN (|b_j| + r_j)``,
    far above the rounding of either side, so a proposal or a QP answer inside the
    box need only be checked against the others (and the QP's answer is the same:
    those rows do not cut the box). ``None`` instead of the indices when some number
    is not finite (the caller's checks act). With ``SafetySpec.fused_terms_flat``
    the terms arrive as one array and are assembled in place
    (:func:`wrappers.screening.assemble_and_screen_flat`: the same pass).
    """
    linear = shield._linear_cap is not None
    cap, gain = shield._linear_cap or 0.0, float(shield._alpha_gain or 0.0)
    G, b, binding = shield._screen_G, shield._screen_b, shield._screen_binding
    if shield._flat_screen is not None:
        t = shield._flat_screen(x)
        values = t[: shield.k].tolist()
        gains = shield._no_gains if linear else np.array(barrier_gains(shield, values))
        options = (gains, linear, cap, gain, shield._use_worst, shield._half_dt, shield._reach,
                   shield._screen_factor)  # fmt: skip
        count = assemble_and_screen_flat(t, options, G, b, binding)
    else:
        values, drift, inputs, worst, rates = shield._terms(x)
        h = np.asarray(values, dtype=np.float64)
        gains = shield._no_gains if linear else np.array(barrier_gains(shield, h.tolist()))
        count = assemble_and_screen(
            h, np.asarray(drift, dtype=np.float64),
            np.asarray(inputs, dtype=np.float64).reshape(shield.k, shield.m),
            np.asarray(worst, dtype=np.float64), np.asarray(rates, dtype=np.float64),
            gains, linear, cap, gain, shield._use_worst, shield._half_dt, shield._reach,
            shield._screen_factor, G, b, binding,
        )  # fmt: skip
        if type(values) is not list:
            values = h.tolist()
    return values, G.tolist(), b.tolist(), binding[:count].tolist() if count >= 0 else None


def barrier_gains(shield: SafetyFilter, values: list) -> list:
    """``alpha_dt(h_j)`` for the zeroing form, its reciprocal-form equivalent otherwise.

    (The linear zeroing gain, the common case, is computed in :func:`barrier_rows`.)
    """
    if shield._alpha_fn is not None:
        alpha = np.asarray(shield._alpha_fn(np.asarray(values)), dtype=np.float64).tolist()
    else:
        gain = float(shield._alpha_gain)  # type: ignore[arg-type]
        alpha = [gain * h for h in values]
    inv_dt = shield._inv_dt
    if shield._reciprocal:
        inverse = shield.reciprocal_barrier == "inverse"
        out = []
        for a, h in zip(alpha, values):
            a = a * (h * h if inverse else h * (1.0 + h))
            out.append(min(a, 0.5 * h * inv_dt) if shield.sampled_data else a)
        return out
    if shield.sampled_data:
        return [min(a, h * inv_dt) if h >= 0.0 else a for a, h in zip(alpha, values)]
    return alpha


def all_finite(values: list) -> bool:
    """Whether every number is finite (a finite sum proves it; otherwise look closer)."""
    return _isfinite(sum(values)) or all(map(_isfinite, values))


def satisfies_scalar(v: float, rows: list, rhs: list, low: float, high: float) -> bool:
    """:func:`satisfies` for one input (the 1-input hot path)."""
    if not low <= v <= high:
        return False
    for row, bj in zip(rows, rhs):
        if row[0] * v > bj:
            return False
    return True


def satisfies(u: list, rows: list, rhs: list, low: list, high: list) -> bool:
    """Whether ``u`` lies in the box and meets every row ``row . u <= rhs`` (exactly)."""
    for v, lo, hi in zip(u, low, high):
        if v < lo or v > hi:
            return False
    for row, bj in zip(rows, rhs):
        s = 0.0
        for g, v in zip(row, u):
            s += g * v
        if s > bj:
            return False
    return True


def generic_terms(spec: SafetySpec, barriers: Sequence[Barrier], x: Array) -> tuple:
    """Barrier-condition terms of an arbitrary list of barriers (no fast path)."""
    values = [float(b.h(x)) for b in barriers]
    grads = np.stack([np.asarray(b.grad(x), dtype=np.float64) for b in barriers])
    drift = (grads @ spec.f(x)).tolist()
    inputs = (grads @ spec.g(x)).tolist()
    if spec.disturbance is not None:
        worst = spec.disturbance.worst_case(grads).tolist()
    else:
        worst = [0.0] * len(barriers)
    rates = [
        float(b.rate_bound(x, spec.dt)) if b.rate_bound is not None else math.nan for b in barriers
    ]
    return values, drift, inputs, worst, rates
