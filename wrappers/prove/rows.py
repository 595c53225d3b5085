r"""The filter's rows over a box of states, in interval arithmetic: what one cell must meet.

The safety filter (:mod:`wrappers.filter.rows`, robust and sampled-data, its defaults)
enforces at a state ``x`` of the certified set ``S`` (every ``h_j(x) >= 0``), for every
barrier ``j`` (chapter eq. 9.31 with the input box, the disturbance at its worst and
the sampled-data margin)::

    r_j(x, u) = L_f h_j(x) + L_g h_j(x) u + min_w grad h_j(x) . E w
                + min(alpha, 1 / dt) h_j(x) - M_j(x) dt / 2  >=  0,     u in [u_lo, u_hi].

Over a cell ``X`` (a box of states) and a fixed action ``u`` (the cell's *witness*),
:func:`row_bounds` encloses each ``r_j(x, u)`` from the spec's declared
:class:`~safe_envs.enclosure.Enclosures`, with ``h_j`` met with ``[0, inf)`` (only
states of ``S`` matter). If every lower end is ``>= 0`` then ``u`` meets every row
jointly at every state of ``X`` in ``S``: the cell is **proved**. If some barrier's
enclosure lies below zero (``sup h_j < 0`` on ``X``), the cell holds no state of
``S``: it is **empty** (:func:`empty_cells`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from safe_envs.enclosure import TermEnclosure
from safe_envs.intervals import Interval
from safe_envs.spec import SafetySpec

Array = NDArray[np.float64]

__all__ = ["RowSetting", "empty_cells", "row_bounds", "row_setting"]


@dataclass(frozen=True)
class RowSetting:
    """The constants of the filter's rows: its gain cap, the margin factor, robustness.

    Attributes:
        cap: ``min(alpha, 1 / dt)``, the sampled-data cap on the linear gain.
        half_dt: ``dt / 2``, the sampled-data margin is ``M_j dt / 2``.
        robust: whether the disturbance's worst case enters (the spec declares one).
    """

    cap: float
    half_dt: float
    robust: bool


def row_setting(spec: SafetySpec) -> RowSetting:
    """The rows the filter enforces by default (robust, sampled-data, zeroing, ``spec.alpha``)."""
    return RowSetting(
        cap=min(float(spec.alpha), 1.0 / spec.dt),
        half_dt=0.5 * spec.dt,
        robust=spec.disturbance is not None,
    )


def row_bounds(terms: TermEnclosure, setting: RowSetting, u: Array) -> Interval:
    """Enclosures of ``r_j(x, u)`` over each cell, shape ``(N, k)``, for actions ``u`` ``(N, m)``.

    ``terms`` are the spec's enclosures over the ``N`` cells; ``u`` one action per cell
    (exact floats: a point each).
    """
    u = np.asarray(u, dtype=np.float64)
    total = terms.drift + setting.cap * terms.values.clip_below(0.0)
    for i in range(u.shape[-1]):
        total = total + terms.input[..., i] * u[:, None, i]
    if setting.robust:
        total = total + terms.disturbance
    return total - setting.half_dt * terms.rate_bound


def empty_cells(terms: TermEnclosure, constraints: Interval | None = None) -> NDArray[np.bool_]:
    """Cells where some barrier (or constraint) is provably negative: no state of ``S``."""
    empty = np.any(terms.values.hi < 0.0, axis=-1)
    if constraints is not None:
        empty |= np.any(constraints.hi < 0.0, axis=-1)
    return empty
