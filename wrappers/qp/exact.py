r"""The exact solvers: the optimum of a small QP, in a finite number of steps.

They solve the QP of :mod:`wrappers.qp.problem`::

    minimize_x   1/2 x^T diag(p) x + q^T x
    subject to   G x <= h,   lo <= x <= hi

(for the CBF-QP of chapter eq. 9.33, ``p = 1`` and ``q = -u_ref``: the projection of
``u_ref``), each returning the exact optimum (up to floating point) without
iterations to tolerance, chosen by the problem's shape (:func:`solve_exact`):

- one variable: the feasible set is the interval ``[L, U]`` of ``[lo, hi]`` where
  every ``g_i x <= h_i``, the answer the clip ``x* = clip(-q / p, L, U)``
  (:func:`solve_interval`);
- no general row: the clip of ``-q / p`` onto the box;
- one general row: the multiplier ``lambda`` of ``a^T x <= b`` solves the
  monotone piecewise-linear equation ``a^T clip(-(q + lambda a) / p, lo, hi) = b``,
  located exactly between its sorted breakpoints (:func:`_solve_halfspace`);
- otherwise: the dual active-set method of Goldfarb and Idnani
  (:mod:`wrappers.qp.active_set`; on plain floats while ``n (n + k) <=
  SMALL_ACTIVE_SET``, with numpy above).

:class:`IntervalQP` and :class:`ExactQP` are these solvers as backends.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from wrappers.qp.active_set import _solve_goldfarb_idnani, _solve_goldfarb_idnani_small
from wrappers.qp.problem import QPResult

__all__ = ["SMALL_ACTIVE_SET", "ExactQP", "IntervalQP", "solve_exact", "solve_interval"]

#: the active-set method runs on plain floats while ``n (n + k)`` is at most this
SMALL_ACTIVE_SET = 64


def solve_interval(p: float, q: float, g: list, h: list, lo: float, hi: float) -> QPResult:
    """One variable: ``x* = clip(-q/p, L, U)`` with ``[L, U]`` the feasible interval.

    Each row ``g_i x <= h_i`` bounds ``x`` above (``g_i > 0``) or below
    (``g_i < 0``), or is a constant condition ``0 <= h_i`` (``g_i = 0``).
    """
    low, high = lo, hi
    for gi, bi in zip(g, h):
        if gi > 0.0:
            r = bi / gi
            if r < high:
                high = r
        elif gi < 0.0:
            r = bi / gi
            if r > low:
                low = r
        elif bi < 0.0:
            return _INFEASIBLE_INTERVAL
    if low > high:
        return _INFEASIBLE_INTERVAL
    x = -q / p
    if x < low:
        x = low
    elif x > high:
        x = high
    return QPResult(np.array([x]), "optimal", "exact:interval", "")


_INFEASIBLE_INTERVAL = QPResult(None, "infeasible", "exact:interval")
_NAN_INTERVAL = QPResult(None, "failed", "exact:interval", "the interval bounds are not numbers")


def _clip_path(p: list, q: list, a: list, lam: float, lo: list, hi: list) -> list:
    return [min(h_, max(l_, -(qi + lam * ai) / pi)) for pi, qi, ai, l_, h_ in zip(p, q, a, lo, hi)]


def _solve_halfspace(p: list, q: list, a: list, b: float, lo: list, hi: list) -> QPResult:
    """One general row ``a^T x <= b`` plus the box, by an exact breakpoint sweep.

    ``x(lambda) = clip(c - lambda a / p, lo, hi)`` with ``c = -q / p``, and
    ``phi(lambda) = a^T x(lambda)`` is continuous, non-increasing and piecewise
    linear in the multiplier. The optimum is ``x(0)`` if ``phi(0) <= b``, else
    ``x(lambda*)`` with ``phi(lambda*) = b``: sweep the sorted breakpoints
    (a coordinate starts or stops moving), keeping the slope
    ``-sum_{moving} a_i^2 / p_i``, and solve the linear piece that crosses ``b``.
    """
    x0 = []
    phi = 0.0
    events = []  # (lambda, change of the slope, change of the number of moving coordinates)
    slope = 0.0
    moving = 0
    for pi, qi, ai, l_, h_ in zip(p, q, a, lo, hi):
        ci = -qi / pi
        xi = l_ if ci < l_ else (h_ if ci > h_ else ci)
        x0.append(xi)
        if ai == 0.0:
            continue
        phi += ai * xi
        w = ai * ai / pi  # |dphi/dlambda| while coordinate i moves
        rate = ai / pi  # x_i moves at -rate per unit lambda
        near, far = (h_, l_) if ai > 0.0 else (l_, h_)  # the bound it leaves from, heads to
        start = (ci - near) / rate if (ci - near) * rate > 0.0 else 0.0
        stop = (ci - far) / rate if far not in (math.inf, -math.inf) else math.inf
        if stop <= start:
            continue  # pinned at the far bound from the start
        if start == 0.0:
            slope -= w
            moving += 1
        else:
            events.append((start, -w, 1))
        if stop != math.inf:
            events.append((stop, w, -1))
    if phi <= b:
        return QPResult(np.array(x0), "optimal", "exact:halfspace")
    events.sort()
    lam = 0.0
    for when, change, count in events:
        if moving:
            reach = lam + (b - phi) / slope  # where this piece crosses b
            if reach <= when:
                return QPResult(np.array(_clip_path(p, q, a, reach, lo, hi)), "optimal",
                                "exact:halfspace")  # fmt: skip
            phi += slope * (when - lam)
        lam = when
        moving += count
        slope = slope + change if moving else 0.0  # no rounding residue once all stop
    if moving:
        reach = lam + (b - phi) / slope
        return QPResult(np.array(_clip_path(p, q, a, reach, lo, hi)), "optimal", "exact:halfspace")
    return QPResult(None, "infeasible", "exact:halfspace")


class IntervalQP:
    """The one-variable exact solver as a backend (plain lists in: 1-input specs' hot path)."""

    name = "exact"

    __slots__ = ()

    def __call__(self, p: Any, q: Any, G: Any, h: Any, lo: Any, hi: Any) -> QPResult:
        """Solve one one-variable instance exactly (:func:`solve_interval`).

        (:func:`solve` inlines this, with its check, on the one-input hot path; a
        test checks the two agree.)
        """
        return solve_interval(p[0], q[0], [row[0] for row in G], h, lo[0], hi[0])


class ExactQP:
    """The exact solvers as a backend: the cheapest exact method for each instance's shape."""

    name = "exact"

    def __call__(self, p: Any, q: Any, G: Any, h: Any, lo: Any, hi: Any) -> QPResult:
        """Solve one instance exactly (:func:`solve_exact`)."""
        return solve_exact(p, q, G, h, lo, hi)


def solve_exact(p: Any, q: Any, G: Any, h: Any, lo: Any, hi: Any) -> QPResult:
    """Solve the module's QP exactly, choosing the cheapest exact method for its shape.

    Accepts numpy arrays or plain lists (``G`` as ``k`` rows of ``n``); the
    one-variable and one-row methods run on Python floats, which is what makes
    the filters' hot path fast.
    """
    p, q, lo, hi = _as_list(p), _as_list(q), _as_list(lo), _as_list(hi)
    G, h = [_as_list(row) for row in _as_list(G)], _as_list(h)
    n, k = len(q), len(h)
    if n == 1:
        return solve_interval(p[0], q[0], [row[0] for row in G], h, lo[0], hi[0])
    if k == 0:
        return QPResult(np.array(_clip_path(p, q, [0.0] * n, 0.0, lo, hi)), "optimal", "exact:box")
    if k == 1:
        return _solve_halfspace(p, q, G[0], h[0], lo, hi)
    if n * (n + k) <= SMALL_ACTIVE_SET:
        return _solve_goldfarb_idnani_small(p, q, G, h, lo, hi)
    return _solve_goldfarb_idnani(
        np.asarray(p, dtype=np.float64),
        np.asarray(q, dtype=np.float64),
        np.asarray(G, dtype=np.float64).reshape(k, n),
        np.asarray(h, dtype=np.float64),
        np.asarray(lo, dtype=np.float64),
        np.asarray(hi, dtype=np.float64),
    )


def _as_list(v: Any) -> list:
    if isinstance(v, np.ndarray):
        return v.tolist()
    return v if isinstance(v, list) else list(v)
