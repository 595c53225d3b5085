"""Small convex QPs with box bounds, the kind every safety filter of this package builds.

The problem (:class:`QPProblem`), with a diagonal positive weight ``p``::

    minimize_x   1/2 x^T diag(p) x + q^T x
    subject to   G x <= h                       (k general rows; G is k x n)
                 lo <= x <= hi                  (box; +-inf allowed)

For the CBF-QP (chapter eq. 9.33) ``x = u``, ``p = 1`` and ``q = -u_ref``: the
Euclidean projection of ``u_ref`` onto the polyhedron; for the CLF-CBF QP
(eq. 9.34) ``x = (u, delta)``. Every shield of the package solves through one
boundary, :func:`solve`:

* a **backend** (:class:`QPBackend`: ``backend(p, q, G, h, lo, hi) -> QPResult``)
  chosen by :func:`select_backends` from a name and the problem's shape;
* **every answer is checked** before it leaves (:meth:`QPProblem.accept`):
  finite, inside the box (an answer outside it by at most ``BOX_TOL (1 + |bound|)``
  is clipped onto it, anything further is rejected) and every row met,
  ``G_j x - h_j <= ROW_TOL (|h_j| + sum_i |G_ji| s_i)`` with ``s_i = max(|lo_i|,
  |hi_i|)`` (``|x_i|`` for an unbounded variable): relative to the row's own
  scale, the largest effect the box allows it, so a problem scaled by any factor
  is judged alike (an absolute floor would pass answers of tiny-scale problems
  that break their rows by many times the action's whole effect); an answer that
  fails is never returned as optimal: the next backend is tried, and the
  caller's fallback acts when none passes;
* a backend that raises is reported as ``"failed"``, never propagated.

Proposals of any finite magnitude: the projection of a huge ``u_ref`` cannot be
computed in floating point from ``u_ref`` itself (the multiplier is as large
as ``u_ref`` and the answer is a difference of huge numbers), so
:func:`bounded_reference` first pulls a reference that lies more than
``REFERENCE_LIMIT (1 + box width)`` outside the box back along the ray from
its clipped point. For a polytope the projection of points along a ray is
eventually constant (the ray enters the normal cone of one face and stays),
so the answer is the exact projection for all but degenerate geometry; the
filters flag it (``fallback="rescaled_reference"``) all the same.

Backends:

* ``"exact"``: solvers of our own that return the exact optimum (up to
  floating point) in a finite number of steps, without iterations to
  tolerance:

  - one variable: the feasible set is an interval, the answer a clip;
  - one general row: the multiplier ``lambda`` of ``a^T x <= b`` solves the
    monotone piecewise-linear equation ``a^T clip(-(q + lambda a) / p, lo, hi) = b``,
    located exactly between its sorted breakpoints;
  - otherwise: the dual active-set method of Goldfarb and Idnani (1983),
    which needs no feasible start and detects infeasibility (on plain floats
    while ``n (n + k) <= SMALL_ACTIVE_SET``, with numpy above).

  :func:`solve_on_active_set` is the warm start for a sequence of similar
  problems: the minimiser of a guessed active set, returned only when the KKT
  conditions certify it as the optimum.

* ``"clarabel"`` (default for anything else) with a persistent workspace: the
  sparse CSC matrices keep a fixed pattern, so each call only updates
  ``q``, ``A`` and ``b`` and re-solves (about 20 us instead of the ~800 us of a
  fresh ``qpsolvers.solve_qp`` call); any other ``qpsolvers`` backend by name.

``"auto"`` takes the exact solvers for small problems with Clarabel behind
them (consulted only when the exact answer is rejected or reports
infeasibility), Clarabel alone for large ones.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from itertools import repeat
from operator import add, mul, neg, sub, truediv
from typing import Any, Literal, NamedTuple, Protocol

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]
Status = Literal["optimal", "infeasible", "failed"]

__all__ = [
    "BOX_TOL",
    "EXACT_MAX_SIZE",
    "REFERENCE_LIMIT",
    "ROW_TOL",
    "ExactQP",
    "IntervalQP",
    "QPBackend",
    "QPProblem",
    "QPResult",
    "QPSolver",
    "bounded_reference",
    "make_qp_solver",
    "project_box_halfspace_batch",
    "rows_met_batch",
    "select_backends",
    "solve",
    "solve_exact",
    "solve_interval",
    "solve_on_active_set",
]

_TOL = 1e-12
#: row j is met when G_j x - h_j <= ROW_TOL (|h_j| + sum_i |G_ji| max(|lo_i|, |hi_i|))
ROW_TOL = 1e-9
#: an answer outside the box by at most ``BOX_TOL (1 + |bound|)`` is clipped onto it
BOX_TOL = 1e-9
#: references further than ``REFERENCE_LIMIT (1 + box width)`` outside the box are pulled back
REFERENCE_LIMIT = 1e6
#: "auto" solves problems with ``n + k`` up to this size exactly
EXACT_MAX_SIZE = 64
#: the active-set method runs on plain floats while ``n (n + k)`` is at most this
SMALL_ACTIVE_SET = 64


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
            v0 = v = xs[0]
            lo, hi = self.lo[0], self.hi[0]
            if not lo <= v <= hi:
                if v < lo and lo - v <= BOX_TOL * (1.0 + abs(lo)):
                    v = lo
                elif v > hi and v - hi <= BOX_TOL * (1.0 + abs(hi)):
                    v = hi
                else:  # outside by more than the tolerance, or nan
                    return None, _why_box(xs, self.lo, self.hi)
            elif v - v != 0.0:  # +-inf inside an infinite box
                return None, _why_box(xs, self.lo, self.hi)
            reach = max(abs(lo), abs(hi))
            if reach == math.inf:
                reach = abs(v)
            for row, bj in zip(self.G, self.h):
                t = row[0] * v
                if t - bj > ROW_TOL * (abs(bj) + abs(row[0]) * reach):
                    return None, f"a row is violated by {t - bj:.3g} (row . x {t!r} > {bj!r})"
            return (x if v == v0 else np.array([v])), ""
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
        # layers of the general loop below cost as much as the solve itself here)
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
    notes = []
    infeasible = False
    for backend in backends:
        try:
            res = backend(*problem)
        except Exception as exc:  # a backend must never crash the caller (a training run)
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


def _solve_goldfarb_idnani_small(
    p: list, q: list, G: list, h: list, lo: list, hi: list, max_iter: int = 200
) -> QPResult:
    """:func:`_solve_goldfarb_idnani` in plain floats, for small problems.

    The same dual active-set method, step for step (the same constraint order,
    tolerances, step lengths and degeneracy tests), with the box bounds kept as
    bounds (their slacks and normals are read off, not multiplied out) and the
    active set's small normal equations solved by Gaussian elimination with
    partial pivoting: numpy's per-call overhead dominates problems of a few
    variables and rows (``SMALL_ACTIVE_SET``), the filters' usual ones.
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
    small normal equations, returned only when it passes the KKT conditions, which for
    this strictly convex problem certify the unique optimum: every row and bound met (to
    ``1e-11`` of the scale of the right-hand sides and the answer), a nonnegative
    multiplier for every tight row and bound (the row's force ``lambda_j ||G_j||`` and
    the bound's multiplier to ``1e-11`` of the reference's scale).
    ``None`` when the guess is not the optimum
    (or its rows are dependent): solve the problem then.

    Args:
        problem: the QP.
        rows: indices of the guessed tight rows of ``problem.G``, at most ``n`` of them.
        fixed: ``(coordinate, bound)`` pairs: coordinates guessed at ``lo`` or ``hi``.
    """
    p, q, G, h, lo, hi = problem
    n = len(p)
    if len(rows) + len(fixed) > n:
        return None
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
    # a row's force lambda_j ||G_j|| and a bound's multiplier have the action's units:
    # compare them with the reference's scale (a bare lambda_j shrinks as the row grows,
    # and a wrong tight row of a large-scale spec would pass); the slacks with the answer
    top = max(map(abs, h), default=0.0)
    tol = 1e-11 * (1.0 + max(map(abs, map(truediv, q, p))))
    for la, row in zip(lam, normals):
        if la < 0.0 and la * math.sqrt(sum(map(mul, row, row))) < -tol:
            return None
    for i, bound in fixed:  # the bound's multiplier: -+(p x + q + G_A^T lambda)_i >= 0
        grad = p[i] * x[i] + q[i] + sum([la * row[i] for la, row in zip(lam, normals)])
        if (grad > tol) if bound == hi[i] else (grad < -tol):
            return None
    tol = 1e-11 * (1.0 + top + max(map(abs, x)))
    for v, a, b in zip(x, lo, hi):
        if v < a - tol or v > b + tol:
            return None
    for j, (row, bj) in enumerate(zip(G, h)):
        if j in rows:
            continue  # tight by construction
        over = sum(map(mul, row, x)) - bj
        if over > 0.0 and over > tol * math.sqrt(sum(map(mul, row, row)) or 1.0):
            return None
    return np.array(x)


def _solve_small(a: list, b: list) -> list:
    """``a^{-1} b`` for a small square system by Gaussian elimination with partial pivoting.

    Raises ``ZeroDivisionError`` on an exactly singular ``a`` (as ``np.linalg.solve``
    raises ``LinAlgError``; :func:`solve` reports either as a failed backend).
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

    def __getstate__(self) -> dict[str, Any]:
        return {"rebuild": True}  # neither the module nor a workspace pickles: rebuild on load

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__()  # type: ignore[misc]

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
        # no equilibration: an updated workspace keeps the scaling computed from the problem
        # it was built with, so its answers would depend on which instance came first
        # (tests/test_qp.py fails with it on); unscaled, every answer is a function of
        # its own instance alone, to the bit
        settings.equilibrate_enable = False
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


def make_qp_solver(name: str) -> QPBackend:
    """The backend for ``name``: ``"exact"``, ``"clarabel"`` or another qpsolvers name.

    ``"auto"`` depends on the problem's shape: see :func:`select_backends`.
    """
    from safe_envs.errors import check_choice

    choices = [b for b in available_backends() if b != "auto"]
    check_choice("solver", name, choices)
    if name == "exact":
        return ExactQP()
    if name == "clarabel":
        return ClarabelQP()
    return QpsolversQP(name)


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


class _LazyClarabel:
    """Clarabel built on first use (the second opinion behind the exact solvers is rarely asked)."""

    name = "clarabel"

    def __init__(self) -> None:
        self._solver: ClarabelQP | None = None

    def __call__(self, p: Any, q: Any, G: Any, h: Any, lo: Any, hi: Any) -> QPResult:
        """Solve with a (then persistent) Clarabel workspace."""
        if self._solver is None:
            self._solver = ClarabelQP()
        return self._solver(p, q, G, h, lo, hi)

    def __getstate__(self) -> dict[str, Any]:
        return {"_solver": None}  # a Clarabel workspace does not pickle; rebuild on demand
