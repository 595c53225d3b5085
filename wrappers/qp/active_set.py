r"""The dual active-set method for the module's QP, and its warm start.

Solves the QP of :mod:`wrappers.qp.problem` with a diagonal weight (the CBF-QP of
chapter eq. 9.33 with ``p = 1``, the CLF-CBF QP of eq. 9.34), written as
``C x >= d``: the general rows ``-G x >= -h`` followed by the finite box bounds
``x_i >= lo_i`` and ``-x_i >= -hi_i``::

    minimize_x   1/2 x^T diag(p) x + q^T x
    subject to   C x >= d

by the dual active-set method of Goldfarb and Idnani (1983), which needs no
feasible start and detects infeasibility: with numpy
(:func:`_solve_goldfarb_idnani`) or, step for step the same, on plain floats
(:func:`_solve_goldfarb_idnani_small`, for the filters' problems of a few
variables and rows).

:func:`solve_on_active_set` is the warm start for a sequence of similar problems:
the minimiser of a guessed active set ``A`` (rows tight, coordinates at bounds)
from its small normal equations ``(N^T D N) lambda = N^T x_0 - h_A``,
``D = diag(1/p)``, returned only when the KKT conditions certify it as the
optimum.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from itertools import repeat
from operator import add, mul, neg, sub, truediv

import numpy as np

from wrappers.qp.problem import Array, QPProblem, QPResult

__all__ = ["solve_on_active_set"]

#: the smallest constraint norm the method divides by
_TOL = 1e-12


def _solve_goldfarb_idnani(
    p: Array, q: Array, G: Array, h: Array, lo: Array, hi: Array, max_iter: int = 200
) -> QPResult:
    """Dual active-set method (Goldfarb and Idnani 1983) for a diagonal Hessian.

    Constraints are written ``C x >= d``: the general rows ``-G x >= -h`` followed
    by the finite box bounds. Starting from the unconstrained minimiser, each
    outer step adds the most violated constraint and moves primal and dual
    variables along the exact step until it is satisfied, dropping active
    constraints whose multipliers reach zero; the dual objective increases
    strictly, so the method ends in finitely many steps at the optimum, or
    proves infeasibility when the violated constraint cannot be restored.

    One pass: the outer step (add a violated constraint) and the inner one (drop
    an active constraint) share the iterate, the active set and its multipliers.
    """
    n = p.shape[0]
    eye = np.eye(n)
    fin_lo, fin_hi = np.isfinite(lo), np.isfinite(hi)
    C = np.vstack([-G, eye[fin_lo], -eye[fin_hi]])
    d = np.concatenate([-h, lo[fin_lo], -hi[fin_hi]])
    norms = np.maximum(np.linalg.norm(C, axis=1), _TOL)
    dinv = 1.0 / p
    x = -dinv * q
    active: list[int] = []
    mult: list[float] = []
    scale = 1.0 + float(np.max(np.abs(d), initial=0.0)) + float(np.max(np.abs(x), initial=0.0))
    tol = 1e-11 * scale
    for _ in range(max_iter):
        slack = C @ x - d
        viol = slack / norms
        viol[active] = np.inf
        j = int(np.argmin(viol)) if viol.size else -1
        if j < 0 or slack[j] >= -tol * norms[j]:
            if np.any(slack < -1e-7 * scale * norms):  # never hand out an infeasible x
                return QPResult(None, "failed", "exact:active-set", message="lost feasibility")
            return QPResult(x, "optimal", "exact:active-set")
        n_p = C[j]
        u_plus = np.array(mult + [0.0])
        while True:
            if active:
                N = C[active].T  # (n, |A|)
                dn = dinv[:, None] * N
                r = np.linalg.solve(N.T @ dn, dn.T @ n_p)
                z = dinv * n_p - dn @ r
            else:
                r = np.zeros(0)
                z = dinv * n_p
            t1, drop = math.inf, -1
            for idx, ri in enumerate(r):
                if ri > 1e-14:
                    ratio = u_plus[idx] / ri
                    if ratio < t1:
                        t1, drop = ratio, idx
            zn = float(z @ n_p)
            s_p = float(n_p @ x - d[j])
            # z = 0 (n_p in the span of the active normals) means no primal step exists
            degenerate = len(active) >= n or np.linalg.norm(z) <= 1e-10 * np.linalg.norm(dinv * n_p)
            t2 = math.inf if degenerate or zn <= 0.0 else -s_p / zn
            if math.isinf(t1) and math.isinf(t2):
                return QPResult(None, "infeasible", "exact:active-set")
            if math.isinf(t2):
                u_plus[:-1] -= t1 * r
                u_plus[-1] += t1
                del active[drop]
                u_plus = np.delete(u_plus, drop)
                continue
            t = min(t1, t2)
            x = x + t * z
            u_plus[:-1] -= t * r
            u_plus[-1] += t
            if t2 <= t1:
                active.append(j)
                mult = list(u_plus)
                break
            del active[drop]
            u_plus = np.delete(u_plus, drop)
    return QPResult(None, "failed", "exact:active-set", message="iteration limit")


def _solve_goldfarb_idnani_small(  # noqa: C901, PLR0912, PLR0915 - one pass (docstring)
    p: list, q: list, G: list, h: list, lo: list, hi: list, max_iter: int = 200
) -> QPResult:
    """:func:`_solve_goldfarb_idnani` in plain floats, for small problems.

    The same dual active-set method, step for step (the same constraint order,
    tolerances, step lengths and degeneracy tests), with the box bounds kept as
    bounds (their slacks and normals are read off, not multiplied out) and the
    active set's small normal equations solved by Gaussian elimination with
    partial pivoting: numpy's per-call overhead dominates problems of a few
    variables and rows (``SMALL_ACTIVE_SET``), the filters' usual ones. One pass, as
    the numpy method.
    """
    n = len(p)
    isfinite, sqrt = math.isfinite, math.sqrt
    # C x >= d: the general rows -G x >= -h, then lo_i <= x_i, then x_i <= hi_i; a box
    # constraint is (i, sign) so that sign * x_i >= sign * bound
    rows = [[-g for g in row] for row in G]
    offsets = [-v for v in h]
    norms = [max(sqrt(sum(map(mul, row, row))), _TOL) for row in rows]
    k = len(rows)
    box = [(i, 1.0, v) for i, v in enumerate(lo) if isfinite(v)]
    box += [(i, -1.0, -v) for i, v in enumerate(hi) if isfinite(v)]
    for i, sign, bound in box:
        row = [0.0] * n
        row[i] = sign
        rows.append(row)
        offsets.append(bound)
        norms.append(1.0)
    dinv = [1.0 / v for v in p]
    x = list(map(mul, map(neg, dinv), q))
    scale = 1.0 + max(map(abs, offsets), default=0.0) + max(map(abs, x), default=0.0)
    tol = 1e-11 * scale
    active: list[int] = []
    mult: list[float] = []
    inf = math.inf
    for _ in range(max_iter):
        slack = [sum(map(mul, row, x)) - o for row, o in zip(rows[:k], offsets)]
        slack += [sign * x[i] - bound for i, sign, bound in box]
        j, worst = -1, inf
        for idx, (s, nrm) in enumerate(zip(slack, norms)):
            if idx not in active and s / nrm < worst:
                j, worst = idx, s / nrm
        if j < 0 or slack[j] >= -tol * norms[j]:
            if any(s < -1e-7 * scale * nrm for s, nrm in zip(slack, norms)):
                return QPResult(None, "failed", "exact:active-set", message="lost feasibility")
            return QPResult(np.array(x), "optimal", "exact:active-set")
        n_p = rows[j]
        d_np = list(map(mul, dinv, n_p))
        u_plus = mult + [0.0]
        while True:
            if active:
                normals = [rows[a] for a in active]
                dn = [list(map(mul, dinv, row)) for row in normals]
                gram = [[sum(map(mul, u, v)) for v in normals] for u in dn]
                r = _solve_small(gram, [sum(map(mul, u, n_p)) for u in dn])
                z = d_np
                for ra, u in zip(r, dn):
                    z = list(map(sub, z, map(mul, u, repeat(ra))))
            else:
                r = []
                z = d_np
            t1, drop = inf, -1
            for idx, ri in enumerate(r):
                if ri > 1e-14:
                    ratio = u_plus[idx] / ri
                    if ratio < t1:
                        t1, drop = ratio, idx
            zn = sum(map(mul, z, n_p))
            s_p = sum(map(mul, n_p, x)) - offsets[j]
            # z = 0 (n_p in the span of the active normals) means no primal step exists
            degenerate = len(active) >= n or sqrt(sum(map(mul, z, z))) <= 1e-10 * sqrt(
                sum(map(mul, d_np, d_np))
            )
            t2 = inf if degenerate or zn <= 0.0 else -s_p / zn
            if t1 == inf and t2 == inf:
                return QPResult(None, "infeasible", "exact:active-set")
            if t2 == inf:
                u_plus = [u - t1 * ri for u, ri in zip(u_plus, r)] + [u_plus[-1] + t1]
                del active[drop]
                del u_plus[drop]
                continue
            t = min(t1, t2)
            x = list(map(add, x, map(mul, z, repeat(t))))
            u_plus = [u - t * ri for u, ri in zip(u_plus, r)] + [u_plus[-1] + t]
            if t2 <= t1:
                active.append(j)
                mult = u_plus
                break
            del active[drop]
            del u_plus[drop]
    return QPResult(None, "failed", "exact:active-set", message="iteration limit")


def solve_on_active_set(
    problem: QPProblem, rows: Sequence[int], fixed: Sequence[tuple[int, float]]
) -> Array | None:
    """The minimiser with ``rows`` tight and the coordinates ``fixed`` at bounds, if optimal.

    A warm start for a sequence of similar problems (the safety filter's, along a
    trajectory): the equality-constrained minimiser of the guessed active set, from its
    small normal equations (:func:`_active_set_minimiser`), returned only when it passes
    the KKT conditions (:func:`_kkt_certified`), which for this strictly convex problem
    certify the unique optimum. ``None`` when the guess is not the optimum (or its rows
    are dependent): solve the problem then.

    Args:
        problem: the QP.
        rows: indices of the guessed tight rows of ``problem.G``, at most ``n`` of them.
        fixed: ``(coordinate, bound)`` pairs: coordinates guessed at ``lo`` or ``hi``.
    """
    if len(rows) + len(fixed) > len(problem.p):
        return None
    found = _active_set_minimiser(problem, rows, fixed)
    if found is None or not _kkt_certified(problem, rows, fixed, *found):
        return None
    return np.array(found[0])


def _active_set_minimiser(
    problem: QPProblem, rows: Sequence[int], fixed: Sequence[tuple[int, float]]
) -> tuple[list, list, list] | None:
    """``(x, lambda, normals)``: the minimiser with ``rows`` tight and ``fixed`` at bounds.

    ``x = x_0 - D N lambda`` with ``x_0 = -q / p`` (the fixed coordinates at their
    bounds, ``D = diag(1 / p)`` zero there) and ``(N^T D N) lambda = N^T x_0 - h_A``;
    ``None`` when those normal equations are singular.
    """
    p, q, G, h, lo, hi = problem
    n = len(p)
    normals = list(map(G.__getitem__, rows))
    if not fixed and p.count(1.0) == n:  # the filters' unit weight: D = I
        x = list(map(neg, q))
        dn = normals
    else:
        x = list(map(truediv, map(neg, q), p))
        dinv = [1.0 / v for v in p]
        for i, bound in fixed:
            x[i] = bound
            dinv[i] = 0.0  # the fixed coordinates do not move
        dn = [list(map(mul, dinv, row)) for row in normals]
    lam: list = []
    if normals:  # (explicit loops: a comprehension's call costs more than these few items)
        excess = []
        gram = []
        for row, u, j in zip(normals, dn, rows):
            excess.append(sum(map(mul, row, x)) - h[j])
            line = []
            for v in normals:
                line.append(sum(map(mul, u, v)))
            gram.append(line)
        try:
            lam = _solve_small(gram, excess)
        except ZeroDivisionError:
            return None
        for la, u in zip(lam, dn):
            x = list(map(sub, x, map(mul, u, repeat(la))))
    return x, lam, normals


def _kkt_certified(
    problem: QPProblem,
    rows: Sequence[int],
    fixed: Sequence[tuple[int, float]],
    x: list,
    lam: list,
    normals: list,
) -> bool:
    """Whether the active set's minimiser ``x`` passes the KKT conditions.

    Every row and bound met (to ``1e-11`` of the scale of the right-hand sides and the
    answer), a nonnegative multiplier for every tight row and bound (the row's force
    ``lambda_j ||G_j||`` and the bound's multiplier to ``1e-11`` of the reference's
    scale).
    """
    p, q, G, h, lo, hi = problem
    # a row's force lambda_j ||G_j|| and a bound's multiplier have the action's units:
    # compare them with the reference's scale (a bare lambda_j shrinks as the row grows,
    # and a wrong tight row of a large-scale spec would pass); the slacks with the answer
    top = max(map(abs, h), default=0.0)
    tol = 1e-11 * (1.0 + max(map(abs, map(truediv, q, p))))
    for la, row in zip(lam, normals):
        if la < 0.0 and la * math.sqrt(sum(map(mul, row, row))) < -tol:
            return False
    for i, bound in fixed:  # the bound's multiplier: -+(p x + q + G_A^T lambda)_i >= 0
        grad = p[i] * x[i] + q[i] + sum([la * row[i] for la, row in zip(lam, normals)])
        if (grad > tol) if bound == hi[i] else (grad < -tol):
            return False
    tol = 1e-11 * (1.0 + top + max(map(abs, x)))
    for v, a, b in zip(x, lo, hi):
        if v < a - tol or v > b + tol:
            return False
    for j, (row, bj) in enumerate(zip(G, h)):
        if j in rows:
            continue  # tight by construction
        over = sum(map(mul, row, x)) - bj
        if over > 0.0 and over > tol * math.sqrt(sum(map(mul, row, row)) or 1.0):
            return False
    return True


def _solve_small(a: list, b: list) -> list:
    """``a^{-1} b`` for a small square system by Gaussian elimination with partial pivoting.

    Raises ``ZeroDivisionError`` on an exactly singular ``a`` (as ``np.linalg.solve``
    raises ``LinAlgError``; :func:`wrappers.qp.solve` reports either as a failed backend).
    """
    m = len(b)
    if m == 1:
        return [b[0] / a[0][0]]
    if m == 2:  # Cramer's rule
        (a00, a01), (a10, a11) = a
        det = a00 * a11 - a01 * a10
        return [(b[0] * a11 - a01 * b[1]) / det, (a00 * b[1] - a10 * b[0]) / det]
    if m == 3:  # the adjugate over the determinant
        (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = a
        c00, c01, c02 = a11 * a22 - a12 * a21, a02 * a21 - a01 * a22, a01 * a12 - a02 * a11
        c10, c11, c12 = a12 * a20 - a10 * a22, a00 * a22 - a02 * a20, a02 * a10 - a00 * a12
        c20, c21, c22 = a10 * a21 - a11 * a20, a01 * a20 - a00 * a21, a00 * a11 - a01 * a10
        det = a00 * c00 + a01 * c10 + a02 * c20
        b0, b1, b2 = b
        return [
            (c00 * b0 + c01 * b1 + c02 * b2) / det,
            (c10 * b0 + c11 * b1 + c12 * b2) / det,
            (c20 * b0 + c21 * b1 + c22 * b2) / det,
        ]
    rows = [row + [v] for row, v in zip(a, b)]
    for c in range(m):
        piv = max(range(c, m), key=lambda r: abs(rows[r][c]))
        rows[c], rows[piv] = rows[piv], rows[c]
        top = rows[c]
        inv = 1.0 / top[c]
        for r in range(c + 1, m):
            f = rows[r][c] * inv
            if f != 0.0:
                rows[r] = [v - f * t for v, t in zip(rows[r], top)]
    out = [0.0] * m
    for c in range(m - 1, -1, -1):
        row = rows[c]
        out[c] = (row[m] - sum([row[i] * out[i] for i in range(c + 1, m)])) / row[c]
    return out
