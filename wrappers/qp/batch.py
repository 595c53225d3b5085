"""The one-variable QP and the answer check, batched over many states.

For ``N`` states at once, with one action variable ``u`` (the CBF-QP of chapter
eq. 9.33 with ``m = 1``), each state's problem::

    u_i* = argmin_u  (u - u_ref_i)^2
           s.t.      a_ij u <= b_ij    (j = 1..k),    lo <= u <= hi

is the clip of ``u_ref_i`` onto an interval (:func:`project_box_halfspace_batch`),
and :func:`rows_met_batch` is the row test of :meth:`wrappers.qp.QPProblem.accept`
for a batch of answers (any number of inputs).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from wrappers.qp.problem import ROW_TOL, Array

__all__ = ["project_box_halfspace_batch", "rows_met_batch"]


def rows_met_batch(G: Array, b: Array, U: Array, reach: Array) -> NDArray[np.bool_]:
    """Per state, whether ``U_i`` meets every row ``G_i u <= b_i`` within ``ROW_TOL``.

    ``G`` of shape ``(N, k, m)``, ``b`` ``(N, k)``, ``U`` ``(N, m)``, ``reach`` the
    ``m`` numbers ``max(|lo_c|, |hi_c|)`` of a finite box: the batched form of the row
    test of :meth:`QPProblem.accept` (box not included; a ``nan`` entry fails).
    Whole-column operations: ``k`` and ``m`` are small.
    """
    with np.errstate(invalid="ignore", over="ignore"):
        if U.shape[1] == 1:  # one input: all rows at once, in place (runs on every batch)
            g = G[:, :, 0]
            lhs = g * U
            lhs -= b
            tol = np.abs(g)
            tol *= reach[0]
            tol += np.abs(b)
            tol *= ROW_TOL
            met = lhs <= tol
            ok = met[:, 0].copy()
            for j in range(1, met.shape[1]):
                ok &= met[:, j]
            return ok
    ok = np.ones(U.shape[0], dtype=bool)
    with np.errstate(invalid="ignore", over="ignore"):
        for j in range(G.shape[1]):  # in place: these run on every batch
            gj = G[:, j, 0]
            lhs = gj * U[:, 0]
            tol = np.abs(gj)
            tol *= reach[0]
            for c in range(1, U.shape[1]):
                gc = G[:, j, c]
                lhs += gc * U[:, c]
                tol += np.abs(gc) * reach[c]
            bj = b[:, j]
            lhs -= bj
            tol += np.abs(bj)
            tol *= ROW_TOL
            ok &= lhs <= tol
    return ok


def project_box_halfspace_batch(
    u_ref: Array, a: Array, b: Array, lo: Array, hi: Array
) -> tuple[Array, NDArray[np.bool_]]:
    """Batched exact projection for one variable: ``argmin (u - u_ref)^2``, ``A u <= b``, box.

    Args:
        u_ref: ``(N,)`` references.
        a: ``(N, k)`` row coefficients (one variable, ``k`` rows each).
        b: ``(N, k)`` right-hand sides.
        lo: lower bound (scalar).
        hi: upper bound (scalar).

    Returns:
        ``(u, feasible)``: the projections ``(N,)`` (``nan`` where infeasible) and the mask.
    """
    n = u_ref.shape[0]
    upper = np.full(n, float(hi))
    lower = np.full(n, float(lo))
    bad = np.zeros(n, dtype=bool)
    ratio = np.empty(n)
    with np.errstate(divide="ignore", invalid="ignore"):
        for j in range(a.shape[1]):  # whole-column operations, in place: k is small
            aj, bj = a[:, j], b[:, j]
            np.divide(bj, aj, out=ratio)
            pos, neg = aj > 0.0, aj < 0.0
            np.minimum(upper, ratio, out=upper, where=pos)
            np.maximum(lower, ratio, out=lower, where=neg)
            bad |= ~(pos | neg) & (bj < 0.0)
        feasible = lower <= upper
    feasible &= ~bad
    u = np.maximum(lower, u_ref)
    np.minimum(upper, u, out=u)
    np.copyto(u, np.nan, where=~feasible)
    return u, feasible
