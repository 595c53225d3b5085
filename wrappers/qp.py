"""Small convex QPs with box bounds, the kind every safety filter of this package builds.

The problem, with a diagonal positive weight ``p``::

    minimize_x   1/2 x^T diag(p) x + q^T x
    subject to   G x <= h                       (k general rows)
                 lo <= x <= hi                  (box; +-inf allowed)

For the CBF-QP (chapter eq. 9.33) ``x = u``, ``p = 1`` and ``q = -u_ref``: the
Euclidean projection of ``u_ref`` onto the polyhedron. Two families of backends
solve it:

* ``"exact"``: solvers of our own that return the exact optimum (up to
  floating point) in a finite number of steps, without iterations to
  tolerance:

  - one variable: the feasible set is an interval, the answer a clip;
  - one general row: the multiplier ``lambda`` of ``a^T x <= b`` solves the
    monotone piecewise-linear equation ``a^T clip(-(q + lambda a) / p, lo, hi) = b``,
    located exactly between its sorted breakpoints;
  - otherwise: the dual active-set method of Goldfarb and Idnani (1983),
    which needs no feasible start and detects infeasibility.

* ``"clarabel"`` (default for anything else) with a persistent workspace: the
  sparse CSC matrices keep a fixed pattern, so each call only updates
  ``q``, ``A`` and ``b`` and re-solves (about 20 us instead of the ~800 us of a
  fresh ``qpsolvers.solve_qp`` call); any other ``qpsolvers`` backend by name.

Every backend reports a status and never hands out an ``x`` from a failed solve.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, Literal, NamedTuple

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]
Status = Literal["optimal", "infeasible", "failed"]

__all__ = [
    "QPResult",
    "QPSolver",
    "make_qp_solver",
    "project_box_halfspace_batch",
    "solve_exact",
    "solve_interval",
]

_TOL = 1e-12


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


# ---------------------------------------------------------------------- exact solvers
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


def solve_exact(p: Any, q: Any, G: Any, h: Any, lo: Any, hi: Any) -> QPResult:
    """Solve the module's QP exactly, choosing the cheapest exact method for its shape.

    Accepts numpy arrays or plain lists (``G`` as ``k`` rows of ``n``); the
    one-variable and one-row methods run on Python floats, which is what makes
    the filters' hot path fast.
    """
    p, q, lo, hi = _as_list(p), _as_list(q), _as_list(lo), _as_list(hi)
    G, h = _as_list(G), _as_list(h)
    return exact_solver_for(len(q), len(h))(p, q, G, h, lo, hi)


def exact_solver_for(n: int, k: int) -> Callable[..., QPResult]:
    """The exact method for ``n`` variables and ``k`` general rows, taking plain lists."""
    if n == 1:
        return lambda p, q, G, h, lo, hi: solve_interval(
            p[0], q[0], [row[0] for row in G], h, lo[0], hi[0]
        )
    if k == 0:
        return lambda p, q, G, h, lo, hi: QPResult(
            np.array(_clip_path(p, q, [0.0] * len(q), 0.0, lo, hi)), "optimal", "exact:box"
        )
    if k == 1:
        return lambda p, q, G, h, lo, hi: _solve_halfspace(p, q, G[0], h[0], lo, hi)
    return lambda p, q, G, h, lo, hi: _solve_goldfarb_idnani(
        np.asarray(p, dtype=np.float64),
        np.asarray(q, dtype=np.float64),
        np.asarray(G, dtype=np.float64).reshape(k, n),
        np.asarray(h, dtype=np.float64),
        np.asarray(lo, dtype=np.float64),
        np.asarray(hi, dtype=np.float64),
    )


def _as_list(v: Any) -> list:
    return v.tolist() if isinstance(v, np.ndarray) else list(v)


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
    upper = np.full(u_ref.shape, float(hi))
    lower = np.full(u_ref.shape, float(lo))
    bad = np.zeros(u_ref.shape, dtype=bool)
    with np.errstate(divide="ignore", invalid="ignore"):
        for j in range(a.shape[1]):  # whole-column operations: k is small
            aj, bj = a[:, j], b[:, j]
            ratio = bj / aj
            upper = np.where(aj > 0.0, np.minimum(upper, ratio), upper)
            lower = np.where(aj < 0.0, np.maximum(lower, ratio), lower)
            bad |= (aj == 0.0) & (bj < 0.0)
    feasible = (lower <= upper) & ~bad
    u = np.where(feasible, np.minimum(upper, np.maximum(lower, u_ref)), np.nan)
    return u, feasible


# ---------------------------------------------------------------------- library backends
class QPSolver:
    """A library QP backend; call it with the numbers of each instance.

    ``solver(p, q, G, h, lo, hi) -> QPResult``. Build with :func:`make_qp_solver`.
    """

    name: str = "base"

    def __call__(self, p: Any, q: Any, G: Any, h: Any, lo: Any, hi: Any) -> QPResult:
        """Solve one instance."""
        raise NotImplementedError


class ClarabelQP(QPSolver):
    """Clarabel with a persistent workspace (fixed sparsity pattern, data updates only).

    The constraint matrix ``A = [G; I_hi; -I_lo]`` (finite bounds only) is stored
    with its full dense pattern, explicit zeros kept, so every instance of the
    same shape is a pure data update (presolve and zero-dropping are off, as
    Clarabel requires for updates).
    """

    name = "clarabel"

    def __init__(self) -> None:
        import clarabel

        self._clarabel = clarabel
        self._key: tuple | None = None
        self._solver: Any = None

    def _build(self, p: Array, q: Array, A: Array, b: Array) -> None:
        import scipy.sparse as sp

        clarabel = self._clarabel
        rows, cols = A.shape
        indptr = np.arange(0, rows * cols + 1, rows)
        indices = np.tile(np.arange(rows), cols)
        A_csc = sp.csc_matrix((A.T.ravel().copy(), indices, indptr), shape=A.shape)
        P_csc = sp.csc_matrix(np.diag(p))
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        settings.presolve_enable = False
        settings.input_sparse_dropzeros = False
        # tight enough that degenerate vertices (zero multipliers on active bounds, where an
        # interior-point method converges slowest) come out within 1e-6 (tests/test_qp.py)
        settings.tol_gap_abs = settings.tol_gap_rel = 1e-12
        settings.tol_feas = 1e-12
        settings.tol_ktratio = 1e-7
        cones = [clarabel.NonnegativeConeT(rows)] if rows else []
        self._solver = clarabel.DefaultSolver(P_csc, q, A_csc, b, cones, settings)

    def __call__(self, p: Array, q: Array, G: Array, h: Array, lo: Array, hi: Array) -> QPResult:
        """Update the workspace with this instance and solve."""
        p, q, G, h, lo, hi = _as_arrays(p, q, G, h, lo, hi)
        n = q.shape[0]
        eye = np.eye(n)
        fin_lo, fin_hi = np.isfinite(lo), np.isfinite(hi)
        A = np.vstack([G, eye[fin_hi], -eye[fin_lo]])
        b = np.concatenate([h, hi[fin_hi], -lo[fin_lo]])
        key = (n, G.shape[0], tuple(fin_lo), tuple(fin_hi), tuple(p))
        try:
            if key != self._key or self._solver is None:
                self._build(p, q, A, b)
                self._key = key
            else:
                self._solver.update(q=q, A=A.T.ravel().copy(), b=b)
            sol = self._solver.solve()
        except Exception as exc:  # the backend must never crash a training run
            self._key = None
            return QPResult(None, "failed", self.name, message=f"{type(exc).__name__}: {exc}")
        status = self._clarabel.SolverStatus
        if sol.status in (status.Solved, status.AlmostSolved):
            x = np.asarray(sol.x, dtype=np.float64)
            if np.all(np.isfinite(x)):
                return QPResult(x, "optimal", self.name, message=str(sol.status))
        if sol.status in (status.PrimalInfeasible, status.AlmostPrimalInfeasible):
            return QPResult(None, "infeasible", self.name, message=str(sol.status))
        return QPResult(None, "failed", self.name, message=str(sol.status))


class QpsolversQP(QPSolver):
    """Any backend of ``qpsolvers`` by name, through ``solve_problem`` (status checked)."""

    def __init__(self, backend: str) -> None:
        self.name = backend

    def __call__(self, p: Array, q: Array, G: Array, h: Array, lo: Array, hi: Array) -> QPResult:
        """Solve one instance with the named qpsolvers backend."""
        import qpsolvers
        import scipy.sparse as sp

        p, q, G, h, lo, hi = _as_arrays(p, q, G, h, lo, hi)
        problem = qpsolvers.Problem(
            sp.csc_matrix(np.diag(p)),
            q,
            sp.csc_matrix(G) if G.shape[0] else None,
            h if G.shape[0] else None,
            lb=lo,
            ub=hi,
        )
        try:
            sol = qpsolvers.solve_problem(problem, solver=self.name)
        except Exception as exc:
            return QPResult(None, "failed", self.name, message=f"{type(exc).__name__}: {exc}")
        if sol.found and sol.x is not None and np.all(np.isfinite(sol.x)):
            return QPResult(np.asarray(sol.x, dtype=np.float64), "optimal", self.name)
        # qpsolvers reports "not found" for infeasible and failed solves alike; decide by LP
        if not _feasible(G, h, lo, hi):
            return QPResult(None, "infeasible", self.name)
        return QPResult(None, "failed", self.name, message="no solution found")


def _as_arrays(p: Any, q: Any, G: Any, h: Any, lo: Any, hi: Any) -> tuple[Array, ...]:
    q = np.asarray(q, dtype=np.float64)
    h = np.asarray(h, dtype=np.float64).reshape(-1)
    G = np.asarray(G, dtype=np.float64).reshape(h.shape[0], q.shape[0])
    return (
        np.asarray(p, dtype=np.float64),
        q,
        G,
        h,
        np.asarray(lo, dtype=np.float64),
        np.asarray(hi, dtype=np.float64),
    )


def _feasible(G: Array, h: Array, lo: Array, hi: Array) -> bool:
    from scipy.optimize import linprog

    n = lo.shape[0]
    res = linprog(
        np.zeros(n),
        A_ub=G if G.shape[0] else None,
        b_ub=h if G.shape[0] else None,
        bounds=[
            (None if not np.isfinite(a) else a, None if not np.isfinite(b) else b)
            for a, b in zip(lo, hi, strict=True)
        ],
    )
    return bool(res.status == 0)


def available_backends() -> list[str]:
    """Names accepted by :func:`make_qp_solver`."""
    import qpsolvers

    return ["auto", "exact", *sorted(set(qpsolvers.available_solvers) | {"clarabel"})]


def make_qp_solver(name: str) -> Callable[..., QPResult]:
    """The backend for ``name``: ``"exact"``, ``"clarabel"`` or another qpsolvers name.

    ``"auto"`` is resolved by the caller (the filter knows its problem shape).
    """
    from safe_envs.errors import check_choice

    choices = [b for b in available_backends() if b != "auto"]
    check_choice("solver", name, choices)
    if name == "exact":
        return solve_exact
    if name == "clarabel":
        return ClarabelQP()
    return QpsolversQP(name)
