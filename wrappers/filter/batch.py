r"""The batch path: the CBF-QP of many states at once, each answered as a single call.

:meth:`~wrappers.filter.SafetyFilter.filter_batch` solves, for every state ``x_i``
of a batch and its proposal ``u_ref_i``, the QP of one state (chapter eq. 9.33,
rows written out in :mod:`wrappers.filter.rows`)::

    u_i* = argmin_u  1/2 ||u - u_ref_i||^2
           s.t.      G(x_i) u <= b(x_i),   u_min <= u <= u_max

with the rows of all states built at once (``(N, k, m)`` and ``(N, k)``:
:func:`terms_batch`, or the spec's flat terms). The batch answers itself what
needs no QP of several inputs: a proposal that meets every row and the box passes,
and for one input the projection is the clip onto an interval (a compiled pass,
:mod:`wrappers.filter.kernels`, every number the single call's to the bit). Every
other state goes through :meth:`~wrappers.filter.SafetyFilter.filter`, whose
:class:`~wrappers.filter.FilterResult` the batch keeps.
"""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from wrappers.filter.kernels import _lie_derivatives, _one_input_batch, _one_input_batch_decisions
from wrappers.filter.results import BatchFilterResult, FilterResult
from wrappers.qp import ROW_TOL

if TYPE_CHECKING:
    from wrappers.filter.scalar import SafetyFilter

Array = NDArray[np.float64]

__all__ = ["BATCH_LOOP_MAX", "batch_filter", "gains_array", "terms_batch"]

#: filter_batch answers batches of at most this many states with one filter() call each (numpy's
#: per-call cost exceeds the arithmetic of a few states; the answers are filter()'s anyway)
BATCH_LOOP_MAX = 8


def batch_filter(shield: SafetyFilter, X: Any, U_ref: Any) -> BatchFilterResult:
    """:meth:`~wrappers.filter.SafetyFilter.filter_batch` of ``shield`` (see there).

    The shapes checked, then a loop over ``shield.filter`` (a spec that is not
    ``vectorized``, barriers of the caller's choice, at most ``BATCH_LOOP_MAX``
    states) or the vectorized pass.
    """
    t0 = time.perf_counter()
    X = np.asarray(X, dtype=np.float64)
    U = np.asarray(U_ref, dtype=np.float64)
    if X.ndim != 2 or U.shape != (X.shape[0], shield.m):
        raise ValueError(
            f"expected X of shape (N, n) and U_ref of shape (N, {shield.m}), "
            f"got {X.shape} and {U.shape}"
        )
    if X.shape[0] == 0:
        empty = np.zeros(0, dtype=bool)
        return BatchFilterResult(
            actions=np.zeros((0, shield.m)), intervened=empty, feasible=empty.copy(),
            correction_norm=np.zeros(0), barrier_values=np.zeros((0, shield.k)),
            fallback=empty.copy(), solve_time=time.perf_counter() - t0,
        )  # fmt: skip
    if shield._x_shape is not None and X.shape[1:] != shield._x_shape:
        raise ValueError(f"expected X of shape (N, {shield._x_shape[0]}), got {X.shape}")
    if not shield.spec.vectorized or not shield._all_spec_barriers or X.shape[0] <= BATCH_LOOP_MAX:
        return _loop_batch(shield, X, U, t0)
    with np.errstate(over="ignore", invalid="ignore"):  # overflows only fail the checks
        return _filter_batch(shield, X, U, t0)


def _filter_batch(shield: SafetyFilter, X: Array, U: Array, t0: float) -> BatchFilterResult:
    if shield._flat_terms is not None and shield._backends is shield._flat_backends:
        return _filter_batch_flat(shield, X, U, t0)
    values, G, b = terms_batch(shield, X)
    low, high = shield._low, shield._high
    n_states, k, m = G.shape
    # row sums are finite iff every entry is (an overflow only sends a row to the exact path)
    good = np.isfinite(U @ np.ones(m) + b @ np.ones(k) + G.reshape(n_states, -1) @ np.ones(k * m))
    if shield._reciprocal:
        for j in range(k):
            good &= values[:, j] > 0.0
    if m == 1:  # the closed-form projection (exact for any magnitude), checked like any answer
        act, answered = _one_input_batch(
            np.ascontiguousarray(U[:, 0]), np.ascontiguousarray(G[:, :, 0]),
            np.ascontiguousarray(b), float(low[0]), float(high[0]), float(shield._reach[0]),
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
    return _finish_batch(shield, X, U, t0, values, actions, good)


def _filter_batch_flat(shield: SafetyFilter, X: Array, U: Array, t0: float) -> BatchFilterResult:
    """One input, the flat terms of the whole batch: each state decided as ``filter`` does.

    ``SafetySpec.fused_terms_flat`` gives every state's terms in one call, and
    :func:`_one_input_batch_decisions` runs the compiled decision of
    :meth:`~wrappers.filter.SafetyFilter._filter_flat` on each row (the same
    operations: every action, value and flag equal to the single call's to the bit,
    tested); what it cannot decide goes to :meth:`~wrappers.filter.SafetyFilter.filter`.
    """
    T = shield._flat_terms(X)  # type: ignore[misc]
    act, good = _one_input_batch_decisions(
        T, np.ascontiguousarray(U[:, 0]), shield._low_list[0], shield._high_list[0],
        shield._linear_cap, float(shield._alpha_gain), shield._use_worst, shield._half_dt, ROW_TOL,
    )  # fmt: skip
    good &= np.isfinite(X @ np.ones(X.shape[1]))  # as filter(): a non-finite state falls back
    return _finish_batch(shield, X, U, t0, T[:, : shield.k], act[:, None], good)


def _finish_batch(
    shield: SafetyFilter, X: Array, U: Array, t0: float, values: Array, actions: Array, good: Array
) -> BatchFilterResult:
    """The batch's result: the states not ``good`` are filtered one by one."""
    n_states, m = U.shape
    feasible = good.copy()
    fallback = np.zeros(n_states, dtype=bool)
    details: dict[int, FilterResult] = {}
    for i in np.flatnonzero(~good).tolist():  # QPs, fallbacks, rejected answers: filter()
        res = details[i] = shield.filter(X[i], U[i])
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


def terms_batch(shield: SafetyFilter, X: Array) -> tuple[Array, Array, Array]:
    """Vectorized ``_rows``: values ``(N, k)``, ``G`` ``(N, k, m)``, ``b`` ``(N, k)``.

    The rows of :func:`~wrappers.filter.rows.barrier_rows`, for every state at once.

    The contractions ``L_f h = grad h . f`` and ``L_g h = grad h . g`` run in one
    compiled pass (:func:`_lie_derivatives`): numpy reductions along short trailing
    axes, or a few whole-column operations per state dimension, cost far more.
    """
    spec = shield.spec
    values, grads = spec.barrier_values_and_grads(X)  # (N, k), (N, k, n)
    fx, gx = spec.f(X), spec.g(X)  # (N, n), (N, n, m)
    lf, G = _lie_derivatives(_c64(grads), _c64(fx), _c64(gx))
    rhs = lf + gains_array(shield, values)
    if shield._use_worst:
        rhs += spec.disturbance.worst_case(grads)  # type: ignore[union-attr]
    if shield.sampled_data:
        dt = spec.dt
        for j, barrier in enumerate(shield.barriers):
            rhs[:, j] -= 0.5 * dt * barrier.rate_bound(X, dt)  # type: ignore[misc]
    return values, G, rhs


def gains_array(shield: SafetyFilter, h: Array) -> Array:
    """Vectorized :func:`~wrappers.filter.rows.barrier_gains` for arrays of barrier values."""
    a = shield.alpha(h)
    dt = shield.spec.dt
    if shield.form == "reciprocal":
        with np.errstate(invalid="ignore"):
            factor = h * h if shield.reciprocal_barrier == "inverse" else h * (1.0 + h)
        a = a * factor
        return np.minimum(a, 0.5 * h / dt) if shield.sampled_data else a
    if shield.sampled_data:
        return np.where(h >= 0.0, np.minimum(a, h / dt), a)
    return a


def _loop_batch(shield: SafetyFilter, X: Array, U: Array, t0: float) -> BatchFilterResult:
    results = [shield.filter(x, u) for x, u in zip(X, U, strict=True)]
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


def _c64(a: Any) -> Array:
    return np.ascontiguousarray(a, dtype=np.float64)
