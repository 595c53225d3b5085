r"""The filter's compiled kernels: its rows, their test and the one-input solve in one pass.

Each kernel builds the rows ``G u <= b`` of the CBF-QP (chapter eq. 9.33, written
out in :mod:`wrappers.filter.rows`) at a state, from the spec's flat terms ``t``
(``SafetySpec.fused_terms_flat``: the values ``h_j``, ``L_f h_j``, ``L_g h_j``
(``k`` rows of ``m``), the worst cases ``min_w grad h_j . E w`` and the rate
bounds ``M_j``)::

    b_j = L_f h_j + alpha_dt(h_j) [+ min_w grad h_j . E w] [- M_j dt / 2]
    G_j = -L_g h_j

with the linear zeroing gain ``alpha_dt(h) = cap h`` for ``h >= 0`` and ``gain h``
below, by the operations of :meth:`~wrappers.filter.SafetyFilter._rows` in the same
order (each number equal to the general path's to the bit, tested), then decides:

* :func:`_one_input_decision` (one input, one state): the proposal that meets the
  box and every row, or the checked projection onto the interval
  ``{u in [lo, hi] : g_j u <= b_j}`` (the QP's exact answer for ``m = 1``);
* :func:`_one_input_batch_decisions`: the same for every state of a batch;
* :func:`_rows_met` (any number of inputs): whether the proposal meets them all.

:func:`_one_input_batch` and :func:`_lie_derivatives` serve the batch path of specs
without flat terms. A compiled kernel passes a few arrays, not many numbers: each
argument of a compiled call costs more to pass than the arithmetic it feeds.
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

from wrappers.qp import ROW_TOL

Array = NDArray[np.float64]

__all__: list[str] = []  # (private: the scalar and batch paths import them)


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
    meets every row and the box passes unchanged (as in
    :meth:`~wrappers.filter.SafetyFilter.filter`); otherwise the projection onto the
    rows' interval and the box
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

    The operations of :meth:`~wrappers.filter.SafetyFilter._rows` (linear zeroing
    gain), of :func:`~wrappers.filter.rows.satisfies_scalar` and of
    :func:`wrappers.qp.solve`'s inlined interval solve and check, in the same order:
    ``rhs`` receives ``b_j = L_f h_j + alpha_dt(h_j) [+ worst_j] [- M_j dt / 2]`` and
    ``g`` the rows ``G_j = -L_g h_j`` (both the caller's: nothing is allocated).
    Returns ``(0, u)`` when the proposal meets the box and every row, ``(1, v)`` for
    the checked interval answer ``v``, and ``(2, nan)`` for everything else (a
    non-finite number, an empty interval, a rejected answer), which the caller's
    general path decides.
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
    so even the sign of a zero bound is the single call's. One compiled pass, whose
    loops share the per-state arrays.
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
    rows come from ``t`` (``SafetySpec.fused_terms_flat``) by the operations of
    :meth:`~wrappers.filter.SafetyFilter._rows` (linear zeroing gain) into ``G``
    ``(k, m)`` and ``b`` ``(k,)`` (the caller's: nothing is allocated), ``b_j = L_f h_j
    + alpha_dt(h_j) [+ worst_j] [- M_j dt / 2]`` and ``G_j = -L_g h_j``; the check is
    :func:`~wrappers.filter.rows.satisfies`'s, each ``sum_i G_ji u_i`` accumulated from
    ``0.0`` in order.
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
