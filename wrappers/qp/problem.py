"""The QP every safety filter of this package builds, and the check of its answers.

The problem (:class:`QPProblem`), with a diagonal positive weight ``p``::

    minimize_x   1/2 x^T diag(p) x + q^T x
    subject to   G x <= h                       (k general rows; G is k x n)
                 lo <= x <= hi                  (box; +-inf allowed)

For the CBF-QP (chapter eq. 9.33) ``x = u``, ``p = 1`` and ``q = -u_ref``: the
Euclidean projection of ``u_ref`` onto the polyhedron; for the CLF-CBF QP
(eq. 9.34) ``x = (u, delta)``, for the slack-relaxed CBF-QP ``x = (u, s)``.

An answer ``x`` is accepted (:meth:`QPProblem.accept`) when it is finite, lies
inside the box (an answer outside it by at most ``BOX_TOL (1 + |bound|)`` is
clipped onto it, anything further is rejected) and meets every row,
``G_j x - h_j <= ROW_TOL (|h_j| + sum_i |G_ji| s_i)`` with ``s_i = max(|lo_i|,
|hi_i|)`` (``|x_i|`` for an unbounded variable): relative to the row's own
scale, the largest effect the box allows it, so a problem scaled by any factor
is judged alike (an absolute floor would pass answers of tiny-scale problems
that break their rows by many times the action's whole effect).

A backend (:class:`QPBackend`) is any callable ``backend(p, q, G, h, lo, hi) ->
QPResult`` with a ``name``; :mod:`wrappers.qp.boundary` tries them in turn.
"""

from __future__ import annotations

import math
from typing import Any, Literal, NamedTuple, Protocol

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]
Status = Literal["optimal", "infeasible", "failed"]

__all__ = ["BOX_TOL", "ROW_TOL", "QPBackend", "QPProblem", "QPResult", "Status"]

#: row j is met when G_j x - h_j <= ROW_TOL (|h_j| + sum_i |G_ji| max(|lo_i|, |hi_i|))
ROW_TOL = 1e-9
#: an answer outside the box by at most ``BOX_TOL (1 + |bound|)`` is clipped onto it
BOX_TOL = 1e-9
#: references further than ``REFERENCE_LIMIT (1 + box width)`` outside the box are pulled back


class QPResult(NamedTuple):
    """The outcome of one QP solve.

    Attributes:
        x: the minimiser, or ``None`` unless ``status == "optimal"``.
        status: ``"optimal"``, ``"infeasible"`` or ``"failed"`` (backend error).
        backend: which solver produced it (``"exact:interval"``, ``"clarabel"``, ...).
        message: the backend's own status text on failure.
    """

    x: Array | None
    status: Status
    backend: str
    message: str = ""


class QPProblem(NamedTuple):
    """One instance of the module's QP, as plain lists (the filters' hot path avoids numpy).

    Attributes:
        p: the diagonal weight, ``n`` positive numbers.
        q: the linear term, ``n`` numbers.
        G: the general rows, ``k`` lists of ``n`` numbers.
        h: their right-hand sides, ``k`` numbers.
        lo: lower bounds, ``n`` numbers (``-inf`` allowed).
        hi: upper bounds, ``n`` numbers (``+inf`` allowed).
    """

    p: list
    q: list
    G: list
    h: list
    lo: list
    hi: list

    def accept(self, x: Any) -> tuple[Array | None, str]:
        """``(x, "")`` when ``x`` passes the module's check, clipped onto the box if needed.

        The array returned is ``x`` itself when it needed no clipping (and was a
        float64 array), else a new one. Returns ``(None, why)`` when ``x`` is not
        finite, lies outside the box by more than ``BOX_TOL (1 + |bound|)`` or
        breaks a row by more than ``ROW_TOL (|h_j| + sum_i |G_ji| s_i)`` (module
        docstring).
        """
        if not (isinstance(x, np.ndarray) and x.dtype == np.float64):
            x = np.asarray(x, dtype=np.float64).reshape(-1)
        xs = x.tolist()
        if len(xs) != len(self.q):
            return None, f"the answer has {len(xs)} entries, the problem {len(self.q)} variables"
        if len(xs) == 1:  # the one-input hot path, unrolled
            return _accept_one(self, x, xs[0])
        out = []
        clipped = False
        isfinite = math.isfinite
        for v, lo, hi in zip(xs, self.lo, self.hi):
            if v < lo:
                if lo - v > BOX_TOL * (1.0 + abs(lo)):
                    return None, _why_box(xs, self.lo, self.hi)
                v, clipped = lo, True
            elif v > hi:
                if v - hi > BOX_TOL * (1.0 + abs(hi)):
                    return None, _why_box(xs, self.lo, self.hi)
                v, clipped = hi, True
            elif not isfinite(v):  # nan fails both comparisons
                return None, _why_box(xs, self.lo, self.hi)
            out.append(v)
        reach = [
            b if (b := max(abs(lo), abs(hi))) < math.inf else abs(v)
            for v, lo, hi in zip(out, self.lo, self.hi)
        ]
        for row, bj in zip(self.G, self.h):
            s = mag = 0.0
            for g, v, r in zip(row, out, reach):
                s += g * v
                mag += (g if g >= 0.0 else -g) * r
            if s - bj > ROW_TOL * ((bj if bj >= 0.0 else -bj) + mag):
                return None, f"a row is violated by {s - bj:.3g} (row . x = {s!r}, {bj!r})"
        return (np.array(out) if clipped else x), ""


def _accept_one(problem: QPProblem, x: Array, v: float) -> tuple[Array | None, str]:
    """:meth:`QPProblem.accept` for one variable ``v`` (``x`` as a float64 array)."""
    v0 = v
    lo, hi = problem.lo[0], problem.hi[0]
    if not lo <= v <= hi:
        if v < lo and lo - v <= BOX_TOL * (1.0 + abs(lo)):
            v = lo
        elif v > hi and v - hi <= BOX_TOL * (1.0 + abs(hi)):
            v = hi
        else:  # outside by more than the tolerance, or nan
            return None, _why_box([v0], problem.lo, problem.hi)
    elif v - v != 0.0:  # +-inf inside an infinite box
        return None, _why_box([v0], problem.lo, problem.hi)
    reach = max(abs(lo), abs(hi))
    if reach == math.inf:
        reach = abs(v)
    for row, bj in zip(problem.G, problem.h):
        t = row[0] * v
        if t - bj > ROW_TOL * (abs(bj) + abs(row[0]) * reach):
            return None, f"a row is violated by {t - bj:.3g} (row . x {t!r} > {bj!r})"
    return (x if v == v0 else np.array([v])), ""


def _why_box(xs: list, lo: list, hi: list) -> str:
    """The first entry of ``xs`` that is not finite or lies outside its bounds, in words."""
    for i, (v, a, b) in enumerate(zip(xs, lo, hi)):
        if not math.isfinite(v):
            return f"x[{i}] = {v} is not finite"
        if v < a:
            return f"x[{i}] = {v!r} lies below its bound {a!r}"
        if v > b:
            return f"x[{i}] = {v!r} lies above its bound {b!r}"
    return "outside the box"


class QPBackend(Protocol):
    """A QP solver: ``backend(p, q, G, h, lo, hi) -> QPResult`` (any array-likes)."""

    name: str

    def __call__(self, p: Any, q: Any, G: Any, h: Any, lo: Any, hi: Any) -> QPResult:
        """Solve one instance."""
        ...
