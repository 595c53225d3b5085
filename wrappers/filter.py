r"""The control-barrier-function safety filter: the closest safe action to any policy's action.

The filter solves, at the current state ``x`` and for the policy's proposal
``u_ref`` (chapter eq. 9.33, with the input bounds of ``U``)::

    u*(x) = argmin_u  1/2 ||u - u_ref||^2
            s.t.      L_f h_j(x) + L_g h_j(x) u + min_w grad h_j(x) . E w
                           >= -alpha_dt(h_j(x)) + m_j(x)        for every barrier j
                      u_min <= u <= u_max

written as ``G u <= b`` with ``G_j = -L_g h_j`` and
``b_j = L_f h_j + min_w grad h_j . E w + alpha_dt(h_j) - m_j`` (plus the box).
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

**Infeasibility** never raises: ``relax="backup"`` returns the spec's backup
action; ``relax="slack"`` solves the relaxed QP
``min 1/2 ||u - u_ref||^2 + rho/2 ||s||^2``, ``G u - s <= b``, ``s >= 0``. Either
way ``feasible=False`` and the action is finite and within the bounds. A
non-finite ``u_ref`` or a solver failure also ends at the backup action,
flagged in ``fallback``.

**Every answer is checked** (:func:`wrappers.qp.solve`): finite, inside the
box, every row met to ``wrappers.qp.ROW_TOL``; a rejected answer hands over to
the next backend and then to the fallback, never out as feasible. A proposal
whose clipped point already meets the rows gets that point (the exact
projection, however large the proposal); one further than
``REFERENCE_LIMIT (1 + box width)`` outside the box is pulled back along its
ray first (``fallback="rescaled_reference"``, still a checked answer of the
QP; see :mod:`wrappers.qp`).

**Many rows** (``SCREEN_MIN_ROWS`` or more, e.g. a cover of several links by
several obstacles). The rows are built with whole-array operations (the spec's
terms may come as arrays) and screened: a row that no action in the box can
violate (``b_j`` above ``sum_i |G_ji| max(|lo_i|, |hi_i|)`` by a relative
``SCREEN_MARGIN``) cannot change the projection, so the proposal, its clip and
the QP see only the others; the result still reports every row. The exact
solvers then start from the previous answer's active set
(:func:`wrappers.qp.solve_on_active_set`, taken only when the KKT conditions
certify it as the optimum; along a trajectory it rarely changes), else solve from
scratch; a proposal further than one box width outside the box is always solved
from scratch (the two answers differ by rounding of the proposal's size). Both
change the cost, not the answer (tested against the plain path).

**Relative degree.** A barrier with ``L_g h = 0`` everywhere (a position
barrier of a force-controlled plant) leaves the QP nothing to act on; the
filter refuses a spec whose barrier has ``L_g h = 0`` at the probe state and
at every one of ``RELATIVE_DEGREE_PROBES`` states around it (use a
braking-aware barrier, like AdaptiveCruise's, or a high-order CBF).
"""

from __future__ import annotations

import functools
import math
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numba
import numpy as np
from numpy.typing import NDArray

from safe_envs.errors import ConfigurationError, check_bool, check_choice, check_range
from safe_envs.spec import Barrier, SafetySpec
from wrappers.qp import (
    EXACT_MAX_SIZE,
    ROW_TOL,
    ExactQP,
    IntervalQP,
    QPProblem,
    QPResult,
    bounded_reference,
    select_backends,
    solve,
    solve_on_active_set,
)
from wrappers.screening import assemble_and_screen, assemble_and_screen_flat

Array = NDArray[np.float64]
Form = Literal["zeroing", "reciprocal"]
Relax = Literal["backup", "slack"]

__all__ = ["BatchFilterResult", "FilterResult", "SafetyFilter"]

FORMS = ("zeroing", "reciprocal")
RECIPROCALS = ("inverse", "log")
RELAXATIONS = ("backup", "slack")
EXACT_MAX_VARIABLES = EXACT_MAX_SIZE
#: perturbed copies of the probe state on which a barrier's L_g h must not vanish everywhere
RELATIVE_DEGREE_PROBES = 16
#: filter_batch answers batches of at most this many states with one filter() call each (numpy's
#: per-call cost exceeds the arithmetic of a few states; the answers are filter()'s anyway)
BATCH_LOOP_MAX = 8
#: filters enforcing at least this many rows build them as arrays and screen them (see below)
SCREEN_MIN_ROWS = 16
#: a row whose largest value over the action box stays below its right-hand side by more
#: than this share of their magnitudes is met by every action in the box
SCREEN_MARGIN = 1e-12


@dataclass(slots=True)
class FilterResult:
    """What the filter decided at one state, with everything needed to check it.

    Attributes:
        action: the safe action, shape ``(m,)``, finite and within the bounds.
        intervened: whether ``action`` differs from the proposal.
        feasible: whether every barrier condition could be met.
        correction_norm: ``||action - u_ref||`` (``nan`` for a non-finite ``u_ref``).
        values: ``h_j(x)`` of the enforced barriers (see :attr:`barrier_values`).
        slack: the relaxation of each row (zeros unless ``relax="slack"`` was needed).
        backend: the solver that produced ``action`` (``"none"`` when ``u_ref`` was safe,
            ``"clip"`` when its projection onto the box met every row, ``"backup"`` for the
            backup action).
        solve_time: wall time of the whole filter call, in seconds.
        rows: the enforced rows ``G`` (``k`` lists of ``m``; see :attr:`G`).
        rhs: their right-hand sides (see :attr:`b`): ``G action <= b``.
        action_low: the box's lower bounds.
        action_high: the box's upper bounds.
        fallback: ``None``, or why the action is not the plain QP answer:
            ``"infeasible"``, ``"non_finite_reference"``, ``"non_finite_state"``,
            ``"solver_failure"``, ``"outside_interior"``, ``"outside_table"`` (HJ) (the
            backup or slack path acted), or ``"rescaled_reference"`` (a checked QP answer
            for the proposal pulled back toward the box, see :mod:`wrappers.qp`).
        proposed: the proposal ``u_ref`` as received (as float64; when the caller passed a
            float64 array this is that array itself, not a copy: the hot path saves it).
        message: backend status text on failures.
        lyapunov: ``V(x)`` for the CLF controllers (``nan`` for the plain filter).
        relaxation: the CLF relaxation ``delta`` of eq. 9.34 (``0`` for the plain filter).
    """

    action: Array
    intervened: bool
    feasible: bool
    correction_norm: float
    values: list
    slack: list
    backend: str
    solve_time: float
    rows: list
    rhs: list
    action_low: Array
    action_high: Array
    fallback: str | None = None
    proposed: Array | None = None
    message: str = ""
    lyapunov: float = math.nan
    relaxation: float = 0.0

    @property
    def barrier_values(self) -> Array:
        """``h_j(x)`` of the enforced barriers, shape ``(k,)``."""
        return np.asarray(self.values, dtype=np.float64)

    @property
    def G(self) -> Array:  # noqa: N802 - the matrix of G u <= b
        """The enforced rows, shape ``(k, m)``."""
        return np.asarray(self.rows, dtype=np.float64).reshape(len(self.rhs), self.action.shape[0])

    @property
    def b(self) -> Array:
        """The right-hand sides, shape ``(k,)``."""
        return np.asarray(self.rhs, dtype=np.float64)

    @property
    def active(self) -> tuple[int, ...]:
        """Indices of the barrier rows active (tight within 1e-9) at ``action``."""
        return _active_rows(self.action.tolist(), self.rows, self.rhs)

    @property
    def min_barrier(self) -> float:
        """``min_j h_j(x)`` (``inf`` with no barriers)."""
        return float(min(self.values)) if self.values else math.inf

    def satisfied(self, tol: float = 1e-9) -> bool:
        """Whether ``action`` meets every enforced row and the box (within ``tol``)."""
        u = self.action
        b = self.b
        rows_ok = bool(np.all(self.G @ u - b <= tol * (1.0 + np.abs(b)))) if b.size else True
        box_ok = bool(np.all(u >= self.action_low) and np.all(u <= self.action_high))
        return rows_ok and box_ok


@dataclass(slots=True)
class BatchFilterResult:
    """:meth:`SafetyFilter.filter_batch` output: one row per state.

    ``feasible`` is true where the plain QP answer was used: ``feasible and fallback
    is None`` of the single-state :class:`FilterResult` (a non-finite proposal is never
    counted feasible here, whether or not the backup happens to meet the rows).

    Rows the batch answers itself are the proposals that meet every row and the box
    (passed unchanged, as :meth:`SafetyFilter.filter` passes them: backend ``"none"``)
    and, for one input, the closed-form projection onto the rows and the box (the
    interval solution :meth:`SafetyFilter.filter` finds: ``"exact:interval"``). Every
    other row goes through :meth:`SafetyFilter.filter` (QPs of several inputs,
    non-finite numbers, infeasible rows, answers the batch's check rejected); its
    :class:`FilterResult` is kept in ``details``, so a caller can report that row
    exactly as a single call would (its fallback reason, backend and slack).

    Attributes:
        actions: ``(N, m)`` safe actions.
        intervened: ``(N,)``.
        feasible: ``(N,)``.
        correction_norm: ``(N,)``.
        barrier_values: ``(N, k)``.
        fallback: ``(N,)`` booleans: the backup or slack path acted.
        solve_time: wall time of the whole batch, in seconds.
        details: row index -> the :class:`FilterResult` of the rows that took
            :meth:`SafetyFilter.filter` (empty when the batch answered every row).
        batch_backend: the backend the batch's own intervening rows report.
    """

    actions: Array
    intervened: NDArray[np.bool_]
    feasible: NDArray[np.bool_]
    correction_norm: Array
    barrier_values: Array
    fallback: NDArray[np.bool_]
    solve_time: float
    details: dict[int, FilterResult] = field(default_factory=dict)
    batch_backend: str = "exact:interval"

    def backends(self) -> NDArray[np.object_]:
        """``(N,)`` backend names, as :attr:`FilterResult.backend` reports them for each row."""
        names = np.array(["none", self.batch_backend], dtype=object)
        out = names.take(self.intervened.view(np.uint8))
        for i, res in self.details.items():
            out[i] = res.backend
        return out


@numba.njit(cache=True, nogil=True)
def _interval(g: Array, b: Array, lo: float, hi: float) -> tuple[float, float, bool]:
    """The interval ``[low, high]`` of ``[lo, hi]`` where ``g_j u <= b_j`` for every ``j``.

    The operations of :func:`wrappers.qp.solve_interval` (the compiled passes below share
    them); ``feasible`` is false for an empty interval, a row ``0 u <= b_j < 0`` or a
    ``nan`` bound.
    """
    low, high = lo, hi
    for j in range(g.shape[0]):
        gj, bj = g[j], b[j]
        if gj > 0.0:
            r = bj / gj
            if r < high:
                high = r
        elif gj < 0.0:
            r = bj / gj
            if r > low:
                low = r
        elif bj < 0.0:
            return low, high, False
    return low, high, low <= high


@numba.njit(cache=True, nogil=True)
def _one_input_batch(
    u: Array, g: Array, b: Array, lo: float, hi: float, reach: float, row_tol: float
) -> tuple[Array, NDArray[np.bool_]]:
    """One input, many states: the batch's answers and where they stand (one compiled pass).

    Per state ``i`` (rows ``g_ij u <= b_ij``, box ``[lo, hi]``): a proposal ``u_i`` that
    meets every row and the box passes unchanged (as in :meth:`SafetyFilter.filter`);
    otherwise the projection onto the rows' interval and the box
    (:func:`wrappers.qp.project_box_halfspace_batch`'s operations), checked like any
    answer (:func:`wrappers.qp.rows_met_batch`: every row met within ``row_tol``).
    Returns the actions (``nan`` where infeasible) and whether each state was answered;
    the others (and every non-finite one, which the caller screens out) go to ``filter``.
    """
    n, k = g.shape
    act = np.empty(n)
    answered = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        ui = u[i]
        passes = ui >= lo and ui <= hi
        for j in range(k):
            passes = passes and g[i, j] * ui <= b[i, j]
        if passes:
            act[i], answered[i] = ui, True
            continue
        lower, upper, feasible = _interval(g[i], b[i], lo, hi)
        if not feasible:
            act[i] = np.nan
            continue
        v = min(upper, max(lower, ui))
        ok = True
        for j in range(k):
            a, bj = g[i, j], b[i, j]
            ok = ok and a * v - bj <= (abs(a) * reach + abs(bj)) * row_tol
        act[i], answered[i] = v, ok
    return act, answered


@numba.njit(cache=True, nogil=True)
def _one_input_decision(
    t: Array, proposal: Array, p: Array, rhs: Array, g: Array
) -> tuple[int, float]:
    """One input, one state, from the flat terms ``t`` (``SafetySpec.fused_terms_flat``).

    ``proposal`` holds ``u`` (shape ``(1,)``) and ``p`` the filter's constants
    ``(lo, hi, cap, gain, robust, half_dt, row_tol)`` (:func:`_decision_constants`;
    ``robust`` as 0 or 1): packed, because each argument of a compiled call costs
    more to pass than the arithmetic it feeds.

    The operations of :meth:`SafetyFilter._rows` (linear zeroing gain), of
    :func:`_satisfies_scalar` and of :func:`wrappers.qp.solve`'s inlined interval
    solve and check, in the same order: ``rhs`` receives ``b_j = L_f h_j + alpha_dt(h_j)
    [+ worst_j] [- M_j dt / 2]`` and ``g`` the rows ``G_j = -L_g h_j`` (both the
    caller's: nothing is allocated). Returns ``(0, u)``
    when the proposal meets the box and every row, ``(1, v)`` for the checked interval
    answer ``v``, and ``(2, nan)`` for everything else (a non-finite number, an empty
    interval, a rejected answer), which the caller's general path decides.
    """
    u, lo, hi, cap, gain = proposal[0], p[0], p[1], p[2], p[3]
    robust, half_dt, row_tol = p[4] != 0.0, p[5], p[6]
    k = rhs.shape[0]
    finite = u - u == 0.0
    for j in range(k):
        v = t[j]
        bj = t[k + j] + (cap * v if v >= 0.0 else gain * v)
        if robust:
            bj += t[3 * k + j]
        if half_dt != 0.0:
            bj -= half_dt * t[4 * k + j]
        rhs[j] = bj
        g[j] = -t[2 * k + j]
        finite = finite and bj - bj == 0.0 and t[2 * k + j] - t[2 * k + j] == 0.0
    if not finite:
        return 2, np.nan
    passes = lo <= u <= hi
    for j in range(k):
        passes = passes and not g[j] * u > rhs[j]
    if passes:
        return 0, u
    low, high, feasible = _interval(g, rhs, lo, hi)
    if not feasible:
        return 2, np.nan
    v = u  # the general path's -q / p with q = -u, p = 1: u itself, exactly
    v = low if v < low else (high if v > high else v)
    if v - v != 0.0:
        return 2, np.nan
    reach = max(abs(lo), abs(hi))
    if reach == np.inf:
        reach = abs(v)
    for j in range(k):
        gj, bj = g[j], rhs[j]
        if gj * v - bj > row_tol * (abs(bj) + abs(gj) * reach):
            return 2, np.nan
    return 1, v


@numba.njit(cache=True, nogil=True, error_model="numpy")  # (b / 0 is inf, as numpy's)
def _one_input_batch_decisions(
    T: Array, u: Array, lo: float, hi: float, cap: float, gain: float, robust: bool,
    half_dt: float, row_tol: float,
) -> tuple[Array, NDArray[np.bool_]]:  # fmt: skip
    """:func:`_one_input_decision` on every row of the flat terms ``T`` ``(N, 5 k)``.

    Returns the actions (the proposal where it passes, the checked interval answer
    where not; ``nan`` where undecided) and whether each row was decided.

    The same operations per state as :func:`_one_input_decision` (each row's numbers
    equal to the single call's to the bit, tested), reordered so that every loop runs
    over the states with the barrier rows outside: branches become selects and the
    loops vectorise (a column-major ``T``, as the cruise spec gives, is read
    contiguously). The interval's bounds are updated row after row in the same order,
    so even the sign of a zero bound is the single call's.
    """
    n = T.shape[0]
    k = T.shape[1] // 5
    rhs = np.empty((k, n))
    g = np.empty((k, n))
    finite = np.empty(n, dtype=np.bool_)
    passes = np.empty(n, dtype=np.bool_)
    empty = np.zeros(n, dtype=np.bool_)  # a row 0 u <= b < 0
    low = np.full(n, lo)
    high = np.full(n, hi)
    for i in range(n):
        ui = u[i]
        finite[i] = ui - ui == 0.0
        passes[i] = (lo <= ui) & (ui <= hi)
    for j in range(k):  # the rows b_j, G_j, their checks and the interval, state by state
        for i in range(n):
            v = T[i, j]
            bj = T[i, k + j] + (cap * v if v >= 0.0 else gain * v)
            if robust:
                bj += T[i, 3 * k + j]
            if half_dt != 0.0:
                bj -= half_dt * T[i, 4 * k + j]
            lg = T[i, 2 * k + j]
            gj = -lg
            rhs[j, i], g[j, i] = bj, gj
            finite[i] = finite[i] & (bj - bj == 0.0) & (lg - lg == 0.0)
            ui = u[i]
            passes[i] = passes[i] & (not gj * ui > bj)
            r = bj / gj  # (used only where g_j != 0, as _interval divides)
            high[i] = r if (gj > 0.0) & (r < high[i]) else high[i]
            low[i] = r if (gj < 0.0) & (r > low[i]) else low[i]
            empty[i] = empty[i] | ((gj == 0.0) & (bj < 0.0))
    reach = max(abs(lo), abs(hi))
    act = np.empty(n)
    reaches = np.empty(n)
    for i in range(n):  # the interval answer: the proposal clipped to [low, high]
        v = u[i]
        v = low[i] if v < low[i] else (high[i] if v > high[i] else v)
        act[i] = v
        reaches[i] = abs(v) if reach == np.inf else reach
    met = np.ones(n, dtype=np.bool_)
    for j in range(k):  # every row met by the answer, within row_tol
        for i in range(n):
            a, bj = g[j, i], rhs[j, i]
            met[i] = met[i] & (not a * act[i] - bj > row_tol * (abs(bj) + abs(a) * reaches[i]))
    decided = np.empty(n, dtype=np.bool_)
    for i in range(n):
        v = act[i]
        answer = (not empty[i]) & (low[i] <= high[i]) & (v - v == 0.0) & met[i]
        ok = finite[i] & (passes[i] | answer)
        decided[i] = ok
        act[i] = (u[i] if passes[i] else v) if ok else np.nan
    return act, decided


@numba.njit(cache=True, nogil=True)
def _rows_met(t: Array, u: Array, lo: Array, hi: Array, p: Array, G: Array, b: Array) -> bool:
    """Whether ``u`` meets the box ``[lo, hi]`` and the rows of the flat terms ``t``.

    ``p``: the filter's constants (:func:`_decision_constants`, of which ``cap, gain,
    robust, half_dt`` are read). ``False`` also when some number is not finite. The
    rows come from ``t``
    (``SafetySpec.fused_terms_flat``) by the operations of :meth:`SafetyFilter._rows`
    (linear zeroing gain) into ``G`` ``(k, m)`` and ``b`` ``(k,)`` (the caller's:
    nothing is allocated), ``b_j = L_f h_j + alpha_dt(h_j) [+ worst_j] [- M_j dt / 2]``
    and ``G_j = -L_g h_j``; the check is :func:`_satisfies`'s, each ``sum_i G_ji u_i``
    accumulated from ``0.0`` in order.
    """
    cap, gain, robust, half_dt = p[2], p[3], p[4] != 0.0, p[5]
    k, m = b.shape[0], u.shape[0]
    finite = True
    for j in range(k):
        v = t[j]
        bj = t[k + j] + (cap * v if v >= 0.0 else gain * v)
        if robust:
            bj += t[(2 + m) * k + j]
        if half_dt != 0.0:
            bj -= half_dt * t[(3 + m) * k + j]
        b[j] = bj
        finite = finite and bj - bj == 0.0
        for c in range(m):
            g = -t[2 * k + j * m + c]
            G[j, c] = g
            finite = finite and g - g == 0.0
    for c in range(m):
        finite = finite and u[c] - u[c] == 0.0
    if not finite:
        return False
    for c in range(m):
        if u[c] < lo[c] or u[c] > hi[c]:
            return False
    for j in range(k):
        s = 0.0
        for c in range(m):
            s += G[j, c] * u[c]
        if s > b[j]:
            return False
    return True


def _decision_constants(
    lo: float, hi: float, cap: float, gain: float, robust: bool, half_dt: float
) -> Array:
    """The packed constants ``p`` of :func:`_one_input_decision` and :func:`_rows_met`."""
    return np.array([lo, hi, cap, gain, 1.0 if robust else 0.0, half_dt, ROW_TOL])


@numba.njit(cache=True, nogil=True)
def _lie_derivatives(grads: Array, fx: Array, gx: Array) -> tuple[Array, Array]:
    """``L_f h`` ``(N, k)`` and ``G = -L_g h`` ``(N, k, m)`` from ``grad h``, ``f`` and ``g``.

    Shapes ``(N, k, n)``, ``(N, n)``, ``(N, n, m)``; each sum runs over the state
    dimension in order, as the single-state filter's generic composition does.
    """
    cars, k, n = grads.shape
    m = gx.shape[2]
    lf = np.empty((cars, k))
    G = np.empty((cars, k, m))
    for p in range(cars):
        for j in range(k):
            s = grads[p, j, 0] * fx[p, 0]
            for i in range(1, n):
                s += grads[p, j, i] * fx[p, i]
            lf[p, j] = s
            for c in range(m):
                s = grads[p, j, 0] * gx[p, 0, c]
                for i in range(1, n):
                    s += grads[p, j, i] * gx[p, i, c]
                G[p, j, c] = -s
    return lf, G


def _c64(a: Any) -> Array:
    return np.ascontiguousarray(a, dtype=np.float64)


def _validate_alpha(alpha: Callable[[Array], Array]) -> None:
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


class SafetyFilter:
    """CBF-QP safety filter for any :class:`~safe_envs.spec.SafetySpec` (see module docstring).

    Args:
        spec: the plant's safety specification.
        barriers: which barriers to enforce: ``None`` (all of ``spec.barriers``),
            names from ``spec.barriers``/``spec.constraints``, or
            :class:`~safe_envs.spec.Barrier` objects.
        form: ``"zeroing"`` (eq. 9.31) or ``"reciprocal"`` (eq. 9.29).
        reciprocal_barrier: ``"inverse"`` (``B = 1/h``, eq. 9.10) or ``"log"``
            (``B = -log(h/(1+h))``, eq. 9.7).
        alpha: the class-K function: ``None`` for the spec's certified linear gain,
            a positive number for a linear gain, or a callable (validated).
        robust: enforce the condition against the worst-case declared disturbance.
        sampled_data: add the zero-order-hold margin ``M dt / 2`` and cap the gain.
        relax: what to do when no admissible action satisfies every condition.
        slack_penalty: ``rho`` of the slack-relaxed QP.
        solver: ``"auto"`` (exact when small), ``"exact"``, ``"clarabel"`` or any
            qpsolvers backend name.

    Example:
        >>> import gymnasium as gym, numpy as np, safe_envs
        >>> from wrappers import SafetyFilter
        >>> env = gym.make("safe_envs/AdaptiveCruise-v0")
        >>> _ = env.reset(seed=0, options={"state": (20.0, 14.0, 80.0)})
        >>> shield = SafetyFilter(env.unwrapped.safety)
        >>> result = shield.filter(env.unwrapped.state, np.array([1.0]))
        >>> bool(result.intervened), bool(result.action[0] < 1.0)
        (True, True)
    """

    def __init__(
        self,
        spec: SafetySpec,
        *,
        barriers: Sequence[str | Barrier] | None = None,
        form: Form = "zeroing",
        reciprocal_barrier: str = "inverse",
        alpha: float | Callable[[Array], Array] | None = None,
        robust: bool = True,
        sampled_data: bool = True,
        relax: Relax = "backup",
        slack_penalty: float = 1e6,
        solver: str = "auto",
    ) -> None:
        if not isinstance(spec, SafetySpec):
            raise ConfigurationError(f"spec must be a SafetySpec, got {type(spec).__name__}")
        self.spec = spec
        self.form = check_choice("form", form, FORMS)
        self.reciprocal_barrier = check_choice(
            "reciprocal_barrier", reciprocal_barrier, RECIPROCALS
        )
        self.robust = check_bool("robust", robust)
        self.sampled_data = check_bool("sampled_data", sampled_data)
        self.relax = check_choice("relax", relax, RELAXATIONS)
        self.slack_penalty = check_range(
            "slack_penalty", slack_penalty, 0.0, math.inf, low_inclusive=False
        )
        self.barriers = self._resolve_barriers(barriers)
        self._all_spec_barriers = barriers is None
        self._alpha_gain: float | None
        if alpha is None:
            self._alpha_gain, self._alpha_fn = float(spec.alpha), None
        elif callable(alpha):
            _validate_alpha(alpha)
            self._alpha_gain, self._alpha_fn = None, alpha
        else:
            gain = check_range("alpha", alpha, 0.0, math.inf, low_inclusive=False)
            if gain < spec.alpha:
                warnings.warn(
                    f"alpha={gain} is below the gain the spec certifies ({spec.alpha}); "
                    "feasibility of the barrier conditions is not guaranteed",
                    stacklevel=2,
                )
            self._alpha_gain, self._alpha_fn = gain, None
        if self.sampled_data:
            missing = [b.name for b in self.barriers if b.rate_bound is None]
            if missing:
                raise ConfigurationError(
                    f"sampled_data=True needs each barrier's rate_bound; {missing} declare none. "
                    "Add Barrier(rate_bound=...) or pass sampled_data=False"
                )
        self.m = spec.action_dim
        self.k = len(self.barriers)
        self._x_shape = (spec.state_dim,) if spec.probe_state is not None else None
        self._low = spec.action_low
        self._high = spec.action_high
        self._reach = np.maximum(np.abs(self._low), np.abs(self._high))  # the rows' scale
        self._low_list = self._low.tolist()
        self._high_list = self._high.tolist()
        self._ones_list = [1.0] * self.m
        self._u_shape = (self.m,)
        self._inv_dt = 1.0 / spec.dt
        self._half_dt = 0.5 * spec.dt if self.sampled_data else 0.0
        self._use_worst = self.robust and spec.disturbance is not None
        if barriers is None:
            self._terms: Callable[[Array], Any] = spec.fused_terms or spec.barrier_terms
        else:
            self._terms = functools.partial(_generic_terms, spec, self.barriers)
        check_choice("solver", solver, ["auto", *_backend_names()])
        self.solver_name = solver
        self._backends = select_backends(solver, self.m, self.k)
        self._relaxed_backends = select_backends(solver, self.m + self.k, self.k)
        self._scalar_exact = self.m == 1 and self._backends[0].name == "exact"
        self._screen = self.k >= SCREEN_MIN_ROWS
        # a screened problem holds only the rows that may bind: "auto" solves it exactly
        # whenever it is small, however many rows the spec has
        self._screened_backends = (
            select_backends(solver, self.m, 0)
            if self._screen and solver == "auto" and self.m > 1
            else self._backends
        )
        # the exact solvers start from the last answer's active set (see _warm_start)
        self._warm = self.m > 1 and isinstance(
            (self._screened_backends if self._screen else self._backends)[0], ExactQP
        )
        self._guess: tuple[list, list] | None = None
        self._width_list = (self._high - self._low).tolist()
        # b_j - r_j > SCREEN_MARGIN (|b_j| + r_j) with r_j >= 0 is b_j > r_j (1 + M) / (1 - M)
        self._screen_factor = (1.0 + SCREEN_MARGIN) / (1.0 - SCREEN_MARGIN)
        self._no_gains = np.empty(0)
        self._reciprocal = self.form == "reciprocal"
        # linear zeroing gain: alpha_dt(h) = min(alpha, 1/dt) h for h >= 0 when sampled
        self._linear_cap: float | None = None
        if self._alpha_gain is not None and self.form == "zeroing":
            gain = self._alpha_gain
            self._linear_cap = min(gain, self._inv_dt) if self.sampled_data else gain
        # one input, flat compiled terms, the exact interval solver, the linear zeroing gain
        # and no screen: rows, test and solve in one compiled pass (_one_input_decision)
        self._flat_terms = (
            spec.fused_terms_flat
            if barriers is None
            and self._scalar_exact
            and len(self._backends) == 1
            and type(self._backends[0]) is IntervalQP
            and self._linear_cap is not None
            and not self._screen
            else None
        )
        self._flat_rhs = np.empty(self.k)
        self._flat_g = np.empty(self.k)
        self._flat_g_column = self._flat_g.reshape(self.k, 1)  # (a view: the rows as lists)
        # the other specs with flat terms, the linear zeroing gain and no screen: the rows
        # and the proposal's check in one compiled pass (_rows_met); a proposal that meets
        # them is answered from it, any other goes the general way
        self._flat_check = (
            spec.fused_terms_flat
            if barriers is None
            and self._flat_terms is None
            and self._linear_cap is not None
            and not self._screen
            else None
        )
        self._check_G = np.empty((self.k, self.m))
        self._check_b = np.empty(self.k)
        # both compiled passes: the terms from the spec's kernel into this buffer (or from
        # fused_terms_flat), and the constants packed (_decision_constants); the kernel only
        # where the spec checked it (at its probe state: a compiled kernel has no bounds checks)
        checked = spec.fused_terms_flat is not None and spec.probe_state is not None
        kernel = spec.fused_terms_kernel if checked else None
        self._terms_kernel = None if kernel is None else kernel[0]
        self._terms_kernel_args = () if kernel is None else tuple(kernel[1])
        self._terms_out = np.empty(self.k * (4 + self.m))
        self._constants = self._packed_constants()
        # many rows: the terms are assembled and screened into these arrays, in place
        self._flat_screen = spec.fused_terms_flat if barriers is None and self._screen else None
        self._screen_G = np.empty((self.k, self.m))
        self._screen_b = np.empty(self.k)
        self._screen_binding = np.empty(self.k, dtype=np.int64)
        self._flat_backends = self._backends  # (a caller replacing the backends leaves it)
        self._slack_low = self._low_list + [0.0] * self.k
        self._slack_high = self._high_list + [math.inf] * self.k
        self._slack_p = self._ones_list + [self.slack_penalty] * self.k
        self._check_relative_degree()

    def _packed_constants(self) -> Array | None:
        """The compiled passes' constants (:func:`_decision_constants`; linear gain only)."""
        if self._linear_cap is None:
            return None
        return _decision_constants(
            self._low_list[0], self._high_list[0], self._linear_cap, float(self._alpha_gain),
            self._use_worst, self._half_dt,
        )  # fmt: skip

    def __setstate__(self, state: dict[str, Any]) -> None:
        """Unpickled (or deep-copied): the rows' column is a view of ``_flat_g`` again.

        Pickling stores the view as an array of its own, which the compiled decision would
        never write: the copy's one-input answers would report stale rows. A filter
        pickled before the spec's kernel and the packed constants existed gets neither
        kernel (its flat terms come from ``fused_terms_flat``) and its constants.
        """
        self.__dict__.update(state)
        self._flat_g_column = self._flat_g.reshape(self.k, 1)
        if "_constants" not in state:
            self._terms_kernel, self._terms_kernel_args = None, ()
            self._terms_out = np.empty(self.k * (4 + self.m))
            self._constants = self._packed_constants()

    # ------------------------------------------------------------------ configuration
    def _resolve_barriers(self, barriers: Sequence[str | Barrier] | None) -> tuple[Barrier, ...]:
        spec = self.spec
        if barriers is None:
            return spec.barriers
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

    def _check_relative_degree(self) -> None:
        """Refuse barriers whose ``L_g h`` vanishes at the probe state and all around it."""
        spec = self.spec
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

        for b in self.barriers:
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

    def alpha(self, h: Array) -> Array:
        """The class-K function applied to barrier values ``h``."""
        if self._alpha_fn is not None:
            return np.asarray(self._alpha_fn(h), dtype=np.float64)
        return self._alpha_gain * h  # type: ignore[operator]

    # ------------------------------------------------------------------ the QP rows
    def _rows(self, x: Array) -> tuple[list, list, list]:
        """Barrier values, the rows ``G`` and right-hand sides ``b`` (module docstring).

        Plain Python floats: the problems are tiny and numpy's per-call overhead
        would dominate.
        """
        values, drift, inputs, worst, rates = self._terms(x)
        if type(values) is not list:  # arrays (e.g. views of a spec's flat terms): floats
            values, drift, inputs, worst, rates = (
                a.tolist() if isinstance(a, np.ndarray) else list(a)
                for a in (values, drift, inputs, worst, rates)
            )
        robust, half_dt = self._use_worst, self._half_dt
        linear = self._linear_cap is not None  # the common case, inlined: linear zeroing gain
        if linear:
            cap, gain = self._linear_cap, float(self._alpha_gain)  # type: ignore[arg-type]
        one = self.m == 1
        rows, rhs = [], []
        # one pass: G_j = -L_g h_j, b_j = L_f h_j + alpha_dt(h_j) [+ worst case] [- m_j dt / 2]
        for v, d, row, w, r in zip(values if linear else self._gains(values), drift, inputs,
                                   worst, rates):  # fmt: skip
            bj = d + ((cap * v if v >= 0.0 else gain * v) if linear else v)
            if robust:
                bj += w
            if half_dt:
                bj -= half_dt * r
            rhs.append(bj)
            rows.append([-row[0]] if one else [-g for g in row])
        return values, rows, rhs

    def _screened_rows(self, x: Array) -> tuple[list, list, list, list | None]:
        """:meth:`_rows` in one compiled pass, and the rows that may bind.

        The same numbers as :meth:`_rows` (the same operations in the same order, in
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
        linear = self._linear_cap is not None
        cap, gain = self._linear_cap or 0.0, float(self._alpha_gain or 0.0)
        G, b, binding = self._screen_G, self._screen_b, self._screen_binding
        if self._flat_screen is not None:
            t = self._flat_screen(x)
            values = t[: self.k].tolist()
            gains = self._no_gains if linear else np.array(self._gains(values))
            options = (gains, linear, cap, gain, self._use_worst, self._half_dt, self._reach,
                       self._screen_factor)  # fmt: skip
            count = assemble_and_screen_flat(t, options, G, b, binding)
        else:
            values, drift, inputs, worst, rates = self._terms(x)
            h = np.asarray(values, dtype=np.float64)
            gains = self._no_gains if linear else np.array(self._gains(h.tolist()))
            count = assemble_and_screen(
                h, np.asarray(drift, dtype=np.float64),
                np.asarray(inputs, dtype=np.float64).reshape(self.k, self.m),
                np.asarray(worst, dtype=np.float64), np.asarray(rates, dtype=np.float64),
                gains, linear, cap, gain, self._use_worst, self._half_dt, self._reach,
                self._screen_factor, G, b, binding,
            )  # fmt: skip
            if type(values) is not list:
                values = h.tolist()
        return values, G.tolist(), b.tolist(), binding[:count].tolist() if count >= 0 else None

    def _gains(self, values: list) -> list:
        """``alpha_dt(h_j)`` for the zeroing form, its reciprocal-form equivalent otherwise.

        (The linear zeroing gain, the common case, is computed in :meth:`_rows`.)
        """
        if self._alpha_fn is not None:
            alpha = np.asarray(self._alpha_fn(np.asarray(values)), dtype=np.float64).tolist()
        else:
            gain = float(self._alpha_gain)  # type: ignore[arg-type]
            alpha = [gain * h for h in values]
        inv_dt = self._inv_dt
        if self._reciprocal:
            inverse = self.reciprocal_barrier == "inverse"
            out = []
            for a, h in zip(alpha, values):
                a = a * (h * h if inverse else h * (1.0 + h))
                out.append(min(a, 0.5 * h * inv_dt) if self.sampled_data else a)
            return out
        if self.sampled_data:
            return [min(a, h * inv_dt) if h >= 0.0 else a for a, h in zip(alpha, values)]
        return alpha

    # ------------------------------------------------------------------ filtering
    def filter(self, x: Any, u_ref: Any) -> FilterResult:
        """The safe action closest to ``u_ref`` at state ``x`` (never raises on bad numbers).

        Raises:
            ValueError: only for a wrong shape of ``x`` or ``u_ref`` (a programming error).
        """
        t0 = _clock()
        if (
            type(x) is _ndarray
            and type(u_ref) is _ndarray
            and x.dtype == _float64
            and x.shape == self._x_shape
            and u_ref.shape == self._u_shape
        ):  # what the conversions below would leave as it is (the wrapper's every call)
            u_arr = u_ref if u_ref.dtype == _float64 else u_ref.astype(np.float64)
        else:
            u_in = np.asarray(u_ref)
            if u_in.shape != self._u_shape:
                raise ValueError(f"u_ref must have shape ({self.m},), got {u_in.shape}")
            x = np.asarray(x, dtype=np.float64)
            if x.shape != self._x_shape and (self._x_shape is not None or x.ndim != 1):
                want = f"({self._x_shape[0]},)" if self._x_shape is not None else "(n,)"
                raise ValueError(f"x must be a state vector of shape {want}, got shape {x.shape}")
            u_arr = u_in if u_in.dtype == np.float64 else u_in.astype(np.float64)
        if self._flat_terms is not None and self._backends is self._flat_backends:
            done = self._filter_flat(x, u_arr, t0)
            if done is not None:
                return done
        elif self._flat_check is not None:
            done = self._pass_flat(x, u_arr, t0)
            if done is not None:
                return done
        u = u_arr.tolist()
        if not _all_finite(x.tolist()):
            return self._backup(x, u_arr, t0, "non_finite_state", [math.nan] * self.k, [], [])
        if self._screen:
            values, rows, rhs, binding = self._screened_rows(x)
        else:
            (values, rows, rhs), binding = self._rows(x), None
        if not _all_finite(u):
            return self._backup(x, u_arr, t0, "non_finite_reference", values, rows, rhs)
        if self._reciprocal and min(values) <= 0.0:
            return self._backup(x, u_arr, t0, "outside_interior", values, rows, rhs, feasible=False)
        if binding is not None:  # finite (checked with the screen): only these rows can bind
            act_rows, act_rhs = [rows[j] for j in binding], [rhs[j] for j in binding]
        elif not (
            _isfinite(sum(rhs) + sum(map(sum, rows)))
            or _all_finite(rhs + [g for row in rows for g in row])
        ):
            return self._backup(x, u_arr, t0, "non_finite_state", values, rows, rhs, feasible=False)
        else:
            act_rows, act_rhs = rows, rhs
        low, high = self._low_list, self._high_list
        if (
            _satisfies_scalar(u[0], act_rows, act_rhs, low[0], high[0])
            if self.m == 1
            else _satisfies(u, act_rows, act_rhs, low, high)
        ):
            return FilterResult(  # positional, in field order (the hot path)
                u_arr.copy(), False, True, 0.0, values, [0.0] * self.k, "none",
                _clock() - t0, rows, rhs, self._low, self._high, None, u_arr,
            )  # fmt: skip
        if self._scalar_exact:  # one input: the interval solution is a clip, exact at any size
            ref, rescaled = u, False
            problem = QPProblem(self._ones_list, [-u[0]], act_rows, act_rhs, low, high)
        else:
            clipped = [lo if v < lo else (hi if v > hi else v) for v, lo, hi in zip(u, low, high)]
            if clipped != u and _satisfies(clipped, act_rows, act_rhs, low, high):
                # the box's projection already meets the rows: it is the projection onto the
                # polytope inside the box, exact for a proposal of any magnitude
                return self._result(np.array(clipped), u_arr, u, values, rows, rhs, "clip", "", t0)
            ref, rescaled = bounded_reference(u, low, high)
            problem = QPProblem(self._ones_list, [-v for v in ref], act_rows, act_rhs, low, high)
        res = None
        if self._guess is not None and all(
            a - w <= v <= b + w for v, a, b, w in zip(u, low, high, self._width_list)
        ):  # (near the box: the warm and the cold answer then agree to ~1e-15)
            res = self._warm_start(problem, binding)
        if res is None:
            backends = self._backends
            if binding is not None and self.m + len(binding) <= EXACT_MAX_SIZE:
                backends = self._screened_backends
            res = solve(problem, backends)
            if res.status == "failed" and rescaled:
                # a reference far out makes the problem ill-conditioned (its multipliers are
                # as large as it is); the clipped proposal's projection is well-conditioned,
                # and it decides the same feasibility (clipped: the box's projection of u)
                far = res.message
                res = solve(
                    QPProblem(self._ones_list, [-v for v in clipped], act_rows, act_rhs, low, high),
                    backends,
                )
                why = f"the pulled-back reference: {far}; the clipped one: {res.message}"
                res = QPResult(res.x, res.status, res.backend, why)
            if self._warm and res.status == "optimal":  # (a warm start keeps its guess)
                self._remember(res.x, problem, binding)  # type: ignore[arg-type]
        if res.status == "optimal":
            return self._result(
                res.x, u_arr, u, values, rows, rhs, res.backend, res.message, t0,  # type: ignore[arg-type]
                fallback="rescaled_reference" if rescaled else None,
            )  # fmt: skip
        if res.status == "failed":
            return self._backup(
                x, u_arr, t0, "solver_failure", values, rows, rhs, message=res.message
            )
        if self.relax == "slack":
            return self._slack(x, u_arr, ref, values, rows, rhs, t0)
        return self._backup(
            x, u_arr, t0, "infeasible", values, rows, rhs, feasible=False, message=res.message
        )

    def _filter_flat(self, x: Array, u_arr: Array, t0: float) -> FilterResult | None:
        """:meth:`filter`'s answer in one compiled pass, or ``None`` for its general path.

        Only for a one-input spec with ``fused_terms_flat`` (see ``__init__``): the same
        numbers as the general path (:func:`_one_input_decision`; tested equal to the
        bit), which decides everything else (non-finite states, proposals and rows,
        infeasible rows, rejected answers, all rare).
        """
        if not _isfinite(sum(x.tolist())):
            return None
        t = self._flat_terms_at(x, self._flat_terms)  # type: ignore[arg-type]
        rhs = self._flat_rhs
        code, v = _one_input_decision(t, u_arr, self._constants, rhs, self._flat_g)
        if code == 2:
            return None
        k = self.k
        values = t[:k].tolist()
        rows = self._flat_g_column.tolist()  # the decision wrote G_j = -L_g h_j there
        action = u_arr.copy()
        if code == 0:
            return FilterResult(  # positional, in field order (the hot path)
                action, False, True, 0.0, values, [0.0] * k, "none",
                _clock() - t0, rows, rhs.tolist(), self._low, self._high, None, u_arr,
            )  # fmt: skip
        action[0] = v
        corr = abs(v - u_arr[0].item())  # as _result: |u* - u_ref|
        return FilterResult(
            action, corr > 0.0, True, corr, values, [0.0] * k, "exact:interval",
            _clock() - t0, rows, rhs.tolist(), self._low, self._high, None, u_arr,
        )  # fmt: skip

    def _flat_terms_at(self, x: Array, flat: Callable[[Array], Array]) -> Array:
        """``flat(x)``, or the same numbers from the spec's compiled kernel.

        The kernel (checked with the spec) writes into this filter's buffer, which the
        next call overwrites: callers copy what they keep (``tolist``).
        """
        kernel = self._terms_kernel
        if kernel is None:
            return flat(x)
        kernel(x, *self._terms_kernel_args, self._terms_out)
        return self._terms_out

    def _pass_flat(self, x: Array, u_arr: Array, t0: float) -> FilterResult | None:
        """:meth:`filter`'s answer when the proposal meets every row and the box, else ``None``.

        For specs with ``fused_terms_flat`` outside :meth:`_filter_flat`'s (several
        inputs, or one input on another solver; see ``__init__``): :func:`_rows_met`
        builds the rows as :meth:`_rows` does and checks the proposal as
        :func:`_satisfies` does, in one compiled pass; the proposal that passes is
        returned with the numbers the general path reports (tested equal to the bit).
        Everything else (a proposal to correct, a non-finite number) goes the general
        way, which computes its rows again.
        """
        if not _isfinite(sum(x.tolist())):
            return None
        t = self._flat_terms_at(x, self._flat_check)  # type: ignore[arg-type]
        G, b = self._check_G, self._check_b
        if not _rows_met(t, u_arr, self._low, self._high, self._constants, G, b):
            return None
        k = self.k
        return FilterResult(  # positional, in field order (the hot path)
            u_arr.copy(), False, True, 0.0, t[:k].tolist(), [0.0] * k, "none", _clock() - t0,
            G.tolist(), b.tolist(), self._low, self._high, None, u_arr,
        )  # fmt: skip

    def _warm_start(self, problem: QPProblem, binding: list | None) -> QPResult | None:
        """The QP's answer from the last answer's active set, when that set is still optimal.

        Along a trajectory the tight rows and bounds rarely change from one call to the
        next; :func:`wrappers.qp.solve_on_active_set` returns the guess's minimiser only
        when it passes the KKT conditions (then it is the unique optimum, the same point
        the active-set method finds) and the answer passes the same check as any
        backend's. ``None``: solve from scratch.
        """
        rows, fixed = self._guess  # type: ignore[misc]
        if binding is not None:  # the guess names full rows, the problem holds the binding ones
            try:
                rows = [binding.index(j) for j in rows]
            except ValueError:
                return None  # a guessed row cannot bind any more
        x = solve_on_active_set(problem, rows, fixed)
        if x is None:
            return None
        checked, _ = problem.accept(x)
        return None if checked is None else QPResult(checked, "optimal", "exact:warm-start")

    def _remember(self, x: Array, problem: QPProblem, binding: list | None) -> None:
        """Keep the answer's tight rows and bounds as the next call's guess (at most ``m``)."""
        xs = x.tolist()
        tight = _active_rows(xs, problem.G, problem.h)
        fixed = [
            (i, a if abs(v - a) <= abs(v - b) else b)
            for i, (v, a, b) in enumerate(zip(xs, problem.lo, problem.hi))
            if abs(v - a) <= 1e-12 * (1.0 + abs(a)) or abs(v - b) <= 1e-12 * (1.0 + abs(b))
        ]
        if len(tight) + len(fixed) > self.m:
            self._guess = None
        elif binding is not None:
            self._guess = ([binding[t] for t in tight], fixed)
        else:
            self._guess = (list(tight), fixed)

    def _result(
        self,
        action: Array,
        u_arr: Array,
        u: list,
        values: list,
        rows: list,
        rhs: list,
        backend: str,
        message: str,
        t0: float,
        *,
        feasible: bool = True,
        fallback: str | None = None,
        slack: list | None = None,
    ) -> FilterResult:
        if self.m == 1:
            corr = abs(float(action[0]) - u[0])
        else:
            corr = math.hypot(*[a - v for a, v in zip(action.tolist(), u)])  # no overflow
        return FilterResult(
            action=action, intervened=corr > 0.0, feasible=feasible, correction_norm=corr,
            values=values, slack=[0.0] * self.k if slack is None else slack, backend=backend,
            solve_time=_clock() - t0, rows=rows, rhs=rhs, action_low=self._low,
            action_high=self._high, fallback=fallback, proposed=u_arr, message=message,
        )  # fmt: skip

    def _slack(
        self, x: Array, u: Array, ref: list, values: list, rows: list, rhs: list, t0: float
    ) -> FilterResult:
        """The slack-relaxed QP (module docstring), through the same checked boundary."""
        k, m = self.k, self.m
        rows_s = [row + [-1.0 if i == j else 0.0 for i in range(k)] for j, row in enumerate(rows)]
        q = [-v for v in ref] + [0.0] * k
        problem = QPProblem(self._slack_p, q, rows_s, rhs, self._slack_low, self._slack_high)
        res = solve(problem, self._relaxed_backends)
        if res.status != "optimal":
            return self._backup(x, u, t0, "solver_failure", values, rows, rhs, message=res.message)
        z: Array = res.x  # type: ignore[assignment]
        return self._result(
            z[:m].copy(), u, u.tolist(), values, rows, rhs, res.backend, res.message, t0,
            feasible=False, fallback="infeasible", slack=z[m:].tolist(),
        )  # fmt: skip

    def _backup(
        self,
        x: Array,
        u: Array,
        t0: float,
        reason: str,
        values: list,
        rows: list,
        rhs: list,
        *,
        feasible: bool | None = None,
        message: str = "",
    ) -> FilterResult:
        """The spec's backup action (zero if it fails or is not finite), clipped, reported."""
        action = np.zeros(self.m)
        if all(map(math.isfinite, x.tolist())):
            try:
                candidate = np.asarray(self.spec.backup(x), dtype=np.float64).reshape(self.m)
                if np.isfinite(candidate).all():
                    action = candidate
            except Exception as exc:  # a broken backup must not crash the caller
                message = message or f"backup raised {type(exc).__name__}: {exc}"
        action = np.minimum(self._high, np.maximum(self._low, action))
        act = action.tolist()
        if feasible is None:  # the rows are fine, the input was not: check the backup itself
            feasible = bool(rows) and all(
                sum(g * a for g, a in zip(row, act)) <= bj for row, bj in zip(rows, rhs)
            )
        diff = [a - v for a, v in zip(act, u.tolist())]
        corr = math.hypot(*diff) if _all_finite(diff) else math.nan
        return FilterResult(
            action=action, intervened=True, feasible=feasible, correction_norm=corr,
            values=values, slack=[0.0] * self.k, backend="backup",
            solve_time=time.perf_counter() - t0, rows=rows, rhs=rhs, action_low=self._low,
            action_high=self._high, fallback=reason, proposed=u, message=message,
        )  # fmt: skip

    # ------------------------------------------------------------------ batches
    def filter_batch(self, X: Any, U_ref: Any) -> BatchFilterResult:
        """Filter many states at once: ``X`` of shape ``(N, n)``, ``U_ref`` of shape ``(N, m)``.

        Vectorized for specs with ``vectorized=True`` (one-input systems are solved
        exactly in closed form for the whole batch); otherwise, and for batches of at most
        ``BATCH_LOOP_MAX`` states, a loop over :meth:`filter`.
        """
        t0 = time.perf_counter()
        X = np.asarray(X, dtype=np.float64)
        U = np.asarray(U_ref, dtype=np.float64)
        if X.ndim != 2 or U.shape != (X.shape[0], self.m):
            raise ValueError(
                f"expected X of shape (N, n) and U_ref of shape (N, {self.m}), "
                f"got {X.shape} and {U.shape}"
            )
        if X.shape[0] == 0:
            empty = np.zeros(0, dtype=bool)
            return BatchFilterResult(
                actions=np.zeros((0, self.m)), intervened=empty, feasible=empty.copy(),
                correction_norm=np.zeros(0), barrier_values=np.zeros((0, self.k)),
                fallback=empty.copy(), solve_time=time.perf_counter() - t0,
            )  # fmt: skip
        if self._x_shape is not None and X.shape[1:] != self._x_shape:
            raise ValueError(f"expected X of shape (N, {self._x_shape[0]}), got {X.shape}")
        if not self.spec.vectorized or not self._all_spec_barriers or X.shape[0] <= BATCH_LOOP_MAX:
            return self._loop_batch(X, U, t0)
        with np.errstate(over="ignore", invalid="ignore"):  # overflows only fail the checks
            return self._filter_batch(X, U, t0)

    def _filter_batch(self, X: Array, U: Array, t0: float) -> BatchFilterResult:
        if self._flat_terms is not None and self._backends is self._flat_backends:
            return self._filter_batch_flat(X, U, t0)
        values, G, b = self._terms_batch(X)
        low, high = self._low, self._high
        n_states, k, m = G.shape
        # row sums are finite iff every entry is (an overflow only sends a row to the exact path)
        good = np.isfinite(
            U @ np.ones(m) + b @ np.ones(k) + G.reshape(n_states, -1) @ np.ones(k * m)
        )
        if self._reciprocal:
            for j in range(k):
                good &= values[:, j] > 0.0
        if m == 1:  # the closed-form projection (exact for any magnitude), checked like any answer
            act, answered = _one_input_batch(
                np.ascontiguousarray(U[:, 0]), np.ascontiguousarray(G[:, :, 0]),
                np.ascontiguousarray(b), float(low[0]), float(high[0]), float(self._reach[0]),
                ROW_TOL,
            )  # fmt: skip
            actions = act[:, None]
            good &= answered
        else:  # proposals that already meet every row and the box pass; the rest need a QP
            actions = np.empty_like(U)
            for c in range(m):
                good &= (U[:, c] >= low[c]) & (U[:, c] <= high[c])
            for j in range(k):
                good &= G[:, j, :] * U @ np.ones(m) <= b[:, j]
            actions[good] = U[good]
        return self._finish_batch(X, U, t0, values, actions, good)

    def _filter_batch_flat(self, X: Array, U: Array, t0: float) -> BatchFilterResult:
        """One input, the flat terms of the whole batch: each state decided as :meth:`filter`.

        ``SafetySpec.fused_terms_flat`` gives every state's terms in one call, and
        :func:`_one_input_batch_decisions` runs :meth:`_filter_flat`'s compiled decision
        on each row (the same operations: every action, value and flag equal to the
        single call's to the bit, tested); what it cannot decide goes to :meth:`filter`.
        """
        T = self._flat_terms(X)  # type: ignore[misc]
        act, good = _one_input_batch_decisions(
            T, np.ascontiguousarray(U[:, 0]), self._low_list[0], self._high_list[0],
            self._linear_cap, float(self._alpha_gain), self._use_worst, self._half_dt, ROW_TOL,
        )  # fmt: skip
        good &= np.isfinite(X @ np.ones(X.shape[1]))  # as filter(): a non-finite state falls back
        return self._finish_batch(X, U, t0, T[:, : self.k], act[:, None], good)

    def _finish_batch(
        self, X: Array, U: Array, t0: float, values: Array, actions: Array, good: Array
    ) -> BatchFilterResult:
        """The batch's result: the states not ``good`` are filtered one by one."""
        n_states, m = U.shape
        feasible = good.copy()
        fallback = np.zeros(n_states, dtype=bool)
        details: dict[int, FilterResult] = {}
        for i in np.flatnonzero(~good).tolist():  # QPs, fallbacks, rejected answers: filter()
            res = details[i] = self.filter(X[i], U[i])
            actions[i] = res.action
            fallback[i] = res.fallback is not None
            feasible[i] = res.feasible and res.fallback is None
        diff = actions - U
        if m == 1:
            corr = np.abs(diff[:, 0])  # as filter(): |u* - u_ref|
        else:
            corr = np.sqrt(diff * diff @ np.ones(m))
            for i in np.flatnonzero(np.isinf(corr)).tolist():  # the squares overflowed
                corr[i] = math.hypot(*diff[i].tolist())
        intervened = (corr > 0.0) | ~np.isfinite(corr)
        for i, res in details.items():  # exactly as the single call reports them
            corr[i], intervened[i] = res.correction_norm, res.intervened
            values[i] = res.values  # (nan for a non-finite state, as filter() says)
        return BatchFilterResult(
            actions=actions, intervened=intervened, feasible=feasible, correction_norm=corr,
            barrier_values=values, fallback=fallback, solve_time=time.perf_counter() - t0,
            details=details,
        )  # fmt: skip

    def _terms_batch(self, X: Array) -> tuple[Array, Array, Array]:
        """Vectorized :meth:`_rows`: values ``(N, k)``, ``G`` ``(N, k, m)``, ``b`` ``(N, k)``.

        The contractions ``L_f h = grad h . f`` and ``L_g h = grad h . g`` run in one
        compiled pass (:func:`_lie_derivatives`): numpy reductions along short trailing
        axes, or a few whole-column operations per state dimension, cost far more.
        """
        spec = self.spec
        values, grads = spec.barrier_values_and_grads(X)  # (N, k), (N, k, n)
        fx, gx = spec.f(X), spec.g(X)  # (N, n), (N, n, m)
        lf, G = _lie_derivatives(_c64(grads), _c64(fx), _c64(gx))
        rhs = lf + self._gains_array(values)
        if self._use_worst:
            rhs += spec.disturbance.worst_case(grads)  # type: ignore[union-attr]
        if self.sampled_data:
            dt = spec.dt
            for j, barrier in enumerate(self.barriers):
                rhs[:, j] -= 0.5 * dt * barrier.rate_bound(X, dt)  # type: ignore[misc]
        return values, G, rhs

    def _gains_array(self, h: Array) -> Array:
        """Vectorized :meth:`_gains` for arrays of barrier values."""
        a = self.alpha(h)
        dt = self.spec.dt
        if self.form == "reciprocal":
            with np.errstate(invalid="ignore"):
                factor = h * h if self.reciprocal_barrier == "inverse" else h * (1.0 + h)
            a = a * factor
            return np.minimum(a, 0.5 * h / dt) if self.sampled_data else a
        if self.sampled_data:
            return np.where(h >= 0.0, np.minimum(a, h / dt), a)
        return a

    def _loop_batch(self, X: Array, U: Array, t0: float) -> BatchFilterResult:
        results = [self.filter(x, u) for x, u in zip(X, U, strict=True)]
        return BatchFilterResult(
            actions=np.stack([r.action for r in results]),
            intervened=np.array([r.intervened for r in results]),
            feasible=np.array([r.feasible and r.fallback is None for r in results]),
            correction_norm=np.array([r.correction_norm for r in results]),
            barrier_values=np.stack([r.barrier_values for r in results]),
            fallback=np.array([r.fallback is not None for r in results]),
            solve_time=time.perf_counter() - t0,
            details=dict(enumerate(results)),
        )


_clock = time.perf_counter
_isfinite = math.isfinite
_ndarray = np.ndarray
_float64 = np.dtype(np.float64)


def _all_finite(values: list) -> bool:
    """Whether every number is finite (a finite sum proves it; otherwise look closer)."""
    return _isfinite(sum(values)) or all(map(_isfinite, values))


def _satisfies_scalar(v: float, rows: list, rhs: list, low: float, high: float) -> bool:
    """:func:`_satisfies` for one input (the 1-input hot path)."""
    if not low <= v <= high:
        return False
    for row, bj in zip(rows, rhs):
        if row[0] * v > bj:
            return False
    return True


def _satisfies(u: list, rows: list, rhs: list, low: list, high: list) -> bool:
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


def _active_rows(act: list, rows: list, rhs: list) -> tuple[int, ...]:
    out = []
    for j, (row, bj) in enumerate(zip(rows, rhs)):
        s = 0.0
        for g, a in zip(row, act):
            s += g * a
        if s - bj >= -1e-9 * (1.0 + abs(bj)):
            out.append(j)
    return tuple(out)


def _generic_terms(spec: SafetySpec, barriers: Sequence[Barrier], x: Array) -> tuple:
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


def _backend_names() -> list[str]:
    from wrappers.qp import available_backends

    return [b for b in available_backends() if b != "auto"]
