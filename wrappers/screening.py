r"""Compiled assembly and screening of many barrier rows (the filter's hot path).

For a spec with many barriers (``wrappers.filter.SCREEN_MIN_ROWS`` or more, e.g.
a cover of several links by points times several obstacles), the filter writes
every barrier condition as a row of ``G u <= b`` (module docstring of
:mod:`wrappers.filter`)::

    G_j = -L_g h_j,
    b_j = L_f h_j + alpha_dt(h_j) [+ min_w grad h_j . E w] [- m_j dt / 2],

and keeps for the QP only the rows that some action of the box could violate:
row ``j`` is met by every ``u`` in the box when ``b_j > r_j (1 + M) / (1 - M)``
with ``r_j = sum_i |G_ji| max(|lo_i|, |hi_i|)`` (``M`` = ``SCREEN_MARGIN``, far
above the rounding of either side). :func:`assemble_and_screen` does this in one
compiled pass: the same floating-point operations in the same order as the plain
filter's :meth:`~wrappers.filter.SafetyFilter._rows` (so ``b`` is bit for bit the
same), into the caller's arrays, without numpy's per-call overhead, which for
tens of rows costs more than the arithmetic. Compiled with numba (``cache=True``:
the first call in a fresh install compiles for a few seconds, later processes load
the cache).
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["assemble_and_screen", "assemble_and_screen_flat"]


@numba.njit(cache=True, nogil=True)
def assemble_and_screen(
    values: np.ndarray,
    drift: np.ndarray,
    inputs: np.ndarray,
    worst: np.ndarray,
    rates: np.ndarray,
    gains: np.ndarray,
    linear: bool,
    cap: float,
    gain: float,
    robust: bool,
    half_dt: float,
    reach: np.ndarray,
    factor: float,
    G: np.ndarray,
    b: np.ndarray,
    binding: np.ndarray,
) -> int:
    """The rows above written into ``G`` and ``b``, and the count of those that may bind.

    Args:
        values: ``h_j``, shape ``(k,)``.
        drift: ``L_f h_j``, shape ``(k,)``.
        inputs: ``L_g h_j``, shape ``(k, m)``.
        worst: the disturbance's worst case ``min_w grad h_j . E w``, shape ``(k,)``.
        rates: the sampled-data rate bounds ``m_j``, shape ``(k,)``.
        gains: ``alpha_dt(h_j)``, read unless ``linear``.
        linear: the linear zeroing gain: ``cap h`` for ``h >= 0``, ``gain h`` below.
        cap: the gain for ``h >= 0`` (``min(alpha, 1/dt)`` with the sampled-data cap).
        gain: the gain for ``h < 0``.
        robust: add the worst case.
        half_dt: ``dt / 2`` (``0``: no sampled-data margin).
        reach: ``max(|lo_i|, |hi_i|)`` per input, shape ``(m,)``.
        factor: ``(1 + M) / (1 - M)``.
        G: the caller's ``(k, m)`` array, filled with the rows (nothing is allocated or
            boxed: the filter calls this once per step).
        b: the caller's ``(k,)`` array, filled with the right-hand sides.
        binding: the caller's ``(k,)`` integers; the first entries receive the indices
            of the rows that may bind.

    Returns:
        How many rows may bind, or ``-1`` when some number of ``G`` or ``b`` is not
        finite (then ``binding`` is meaningless and the caller's checks act).
    """
    k, m = inputs.shape
    count = 0
    finite = True
    for j in range(k):
        h = values[j]
        if linear:
            a = cap * h if h >= 0.0 else gain * h
        else:
            a = gains[j]
        bj = drift[j] + a
        if robust:
            bj += worst[j]
        if half_dt != 0.0:
            bj -= half_dt * rates[j]
        b[j] = bj
        r = 0.0
        for i in range(m):
            g = inputs[j, i]
            G[j, i] = -g
            r += abs(g) * reach[i]
        if not np.isfinite(bj + r):
            finite = False
        if bj <= r * factor:
            binding[count] = j
            count += 1
    return count if finite else -1


@numba.njit(cache=True, nogil=True)
def assemble_and_screen_flat(
    t: np.ndarray, options: tuple, G: np.ndarray, b: np.ndarray, binding: np.ndarray
) -> int:
    """:func:`assemble_and_screen` of flat terms (the same pass, the same result).

    ``t`` holds the terms as ``SafetySpec.fused_terms_flat`` lays them out (``k (4 +
    m)`` floats: values, drift, inputs row-major, worst cases, rates), with ``k, m =
    G.shape``; ``options`` are :func:`assemble_and_screen`'s arguments from ``gains``
    to ``factor``.
    """
    k, m = G.shape
    return assemble_and_screen(
        t[0:k], t[k : 2 * k], t[2 * k : (2 + m) * k].reshape((k, m)),
        t[(2 + m) * k : (3 + m) * k], t[(3 + m) * k : (4 + m) * k], *options, G, b, binding,
    )  # fmt: skip
