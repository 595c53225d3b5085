r"""The boundary every shield solves through: :func:`solve`, and which backends it tries.

Every shield's QP (the CBF-QP of chapter eq. 9.33, its slack relaxation, the
CLF-CBF QP of eq. 9.34, the HJ filters' projections)::

    minimize_x   1/2 x^T diag(p) x + q^T x
    subject to   G x <= h,   lo <= x <= hi

goes through :func:`solve` with the backends :func:`select_backends` chose for
its shape; every answer is checked there (:meth:`wrappers.qp.QPProblem.accept`)
before it leaves, and one that fails hands over to the next backend.

Proposals of any finite magnitude: the projection of a huge ``u_ref`` cannot be
computed in floating point from ``u_ref`` itself (the multiplier is as large
as ``u_ref`` and the answer is a difference of huge numbers), so
:func:`bounded_reference` first pulls a reference that lies more than
``REFERENCE_LIMIT (1 + box width)`` outside the box back along the ray from
its clipped point ``y = clip(u)`` to ``y + t (u - y)``. For a polytope the
projection of points along a ray is eventually constant (the ray enters the
normal cone of one face and stays), so the answer is the exact projection for
all but degenerate geometry; the filters flag it
(``fallback="rescaled_reference"``) all the same.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from wrappers.qp.backends import ClarabelQP, _LazyClarabel, make_qp_solver
from wrappers.qp.exact import _INFEASIBLE_INTERVAL, _NAN_INTERVAL, ExactQP, IntervalQP
from wrappers.qp.problem import ROW_TOL, QPBackend, QPProblem, QPResult

__all__ = ["EXACT_MAX_SIZE", "REFERENCE_LIMIT", "bounded_reference", "select_backends", "solve"]

#: references further than ``REFERENCE_LIMIT (1 + box width)`` outside the box are pulled back
REFERENCE_LIMIT = 1e6
#: "auto" solves problems with ``n + k`` up to this size exactly
EXACT_MAX_SIZE = 64


def solve(problem: QPProblem, backends: Sequence[QPBackend]) -> QPResult:
    """Solve ``problem`` with the first backend whose answer passes :meth:`QPProblem.accept`.

    The boundary every shield solves through: a backend that raises, fails or
    returns an answer that fails the check hands over to the next one. The
    result is ``"optimal"`` only with a checked ``x`` (a float64 array inside
    the box), ``"infeasible"`` when a backend proved infeasibility and none
    found an acceptable answer, ``"failed"`` otherwise; ``message`` says what
    each backend that did not deliver reported.
    """
    if type(backends[0]) is IntervalQP and len(backends) == 1:
        # the one-input hot path: the interval solution and the same check, inlined (the
        # layers of the general loop, _first_accepted, cost as much as the solve itself here)
        p, q, G, h, lo, hi = problem
        low, high = lo[0], hi[0]
        for row, bi in zip(G, h):
            gi = row[0]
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
        if not low <= high:
            return _INFEASIBLE_INTERVAL if low > high else _NAN_INTERVAL
        v = -q[0] / p[0]
        v = low if v < low else (high if v > high else v)
        if v - v != 0.0:  # not finite
            return _NAN_INTERVAL
        reach = max(abs(lo[0]), abs(hi[0]))
        if reach == math.inf:
            reach = abs(v)
        for row, bj in zip(G, h):
            t = row[0] * v
            if t - bj > ROW_TOL * (abs(bj) + abs(row[0]) * reach):
                why = f"exact:interval answer rejected: a row is violated by {t - bj:.3g}"
                return QPResult(None, "failed", "exact:interval", why)
        return QPResult(np.array([v]), "optimal", "exact:interval", "")
    return _first_accepted(problem, backends)


def _first_accepted(problem: QPProblem, backends: Sequence[QPBackend]) -> QPResult:
    """:func:`solve` for any backends: each in turn, until one's answer passes the check."""
    notes = []
    infeasible = False
    for backend in backends:
        try:
            res = backend(*problem)
        except Exception as exc:  # noqa: BLE001 - a backend must never crash the caller (a training run)
            notes.append(f"{backend.name} raised {type(exc).__name__}: {exc}")
            continue
        if res.status == "optimal":
            x, why = problem.accept(res.x)
            if x is not None:
                if x is res.x and not notes:
                    return res  # the common case: the backend's own array, checked
                return QPResult(x, "optimal", res.backend, "; ".join(notes))
            notes.append(f"{res.backend} answer rejected: {why}")
        elif res.status == "infeasible":
            infeasible = True
            notes.append(f"{res.backend}: infeasible")
        else:
            notes.append(f"{res.backend} failed: {res.message or 'no message'}")
    name = "+".join(b.name for b in backends) or "none"
    return QPResult(None, "infeasible" if infeasible else "failed", name, "; ".join(notes))


def bounded_reference(u: list, lo: list, hi: list) -> tuple[list, bool]:
    """``(u, False)``, or ``u`` pulled back along the ray from ``clip(u)`` and ``True``.

    A reference further than ``REFERENCE_LIMIT (1 + w)`` outside the box (``w``
    its largest finite width) cannot be projected accurately in floating
    point; the pulled-back reference ``y + t (u - y)``, ``y = clip(u)``, lies
    exactly that far out (see the module docstring). Needs finite ``u``.
    """
    width = 0.0
    far = 0.0
    for v, a, b in zip(u, lo, hi):
        if b - a > width and math.isfinite(b - a):
            width = b - a
        y = a if v < a else (b if v > b else v)
        if abs(v - y) > far:
            far = abs(v - y)
    limit = REFERENCE_LIMIT * (1.0 + width)
    if far <= limit:
        return u, False
    t = limit / far
    out = []
    for v, a, b in zip(u, lo, hi):
        y = a if v < a else (b if v > b else v)
        out.append(y + t * (v - y))
    return out, True


def select_backends(name: str, n: int, k: int) -> tuple[QPBackend, ...]:
    """The backends :func:`solve` tries, in order, for ``name`` and a problem of that shape.

    ``"auto"``: the exact solvers with Clarabel behind them when ``n + k <=
    EXACT_MAX_SIZE`` (the interval solver alone for one variable), else Clarabel alone;
    a named backend alone (its answers are still checked, and the caller's fallback acts
    on a rejection).
    """
    if n == 1 and name in ("auto", "exact"):
        return (IntervalQP(),)  # the interval solution is exact, its infeasibility too
    if name == "auto":
        if n + k <= EXACT_MAX_SIZE:
            return (ExactQP(), _LazyClarabel())
        return (ClarabelQP(),)
    return (make_qp_solver(name),)
