r"""The rate bounds over a cell: a one-period reach box, then ``d/ds phi_j >= -M_j`` on it.

The filter's sampled-data margin ``M_j dt / 2`` is sound when each barrier's
``rate_bound`` ``M_j(x_0)`` bounds how fast ``phi_j = grad h_j . (f + g u + E w)``
(``u``, ``w`` held) can fall along any trajectory from ``x_0`` over one period::

    d/ds phi_j(x(s)) >= -M_j(x_0),   0 <= s <= dt.

**Reach box** (:func:`reach_box`). A box ``B`` with ``X + [0, dt] F(B) ⊆ B``, where
``F(B)`` encloses ``f + g u + E w`` over ``B``, every ``u`` in the action box and
every ``w`` in the disturbance box, holds every trajectory from ``X`` for ``s`` in
``[0, dt]`` (the a-priori enclosure of validated ODE solvers: a trajectory that left
``B`` first at ``s* <= dt`` would satisfy ``x(s*) in X + s* F(B)``, inside ``B``'s
interior direction, a contradiction; formally Picard iteration on ``B``). Found by
iterating ``B <- X + [0, dt] F(B)`` from ``X`` with a small inflation, a few times.

**Rate check** (:func:`rate_slack`). With the spec's enclosure ``R_j(B)`` of ``d/ds
phi_j`` over ``B``, the action box, the held ``w`` and the signal ``w'`` in the
disturbance box, ``inf M_j(X) + inf R_j(B) >= 0`` proves the rate bound for every
start in ``X``: the returned slack.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from safe_envs.enclosure import Enclosures, TermEnclosure
from safe_envs.intervals import Interval
from safe_envs.spec import SafetySpec

Array = NDArray[np.float64]

__all__ = ["action_box", "action_pieces", "disturbance_box", "rate_slack", "reach_box"]

#: Picard iterations before a cell's reach box is given up (the rate bound unproved)
REACH_ITERATIONS = 8
#: the inflation of each iterate, relative to its width (plus an absolute floor)
REACH_INFLATION = 0.01
#: pieces per action dimension of the rate check (two above two actions)
RATE_ACTION_PIECES = 4


def action_box(spec: SafetySpec) -> Interval:
    """The action box ``[u_lo, u_hi]``, shape ``(m,)``."""
    return Interval(spec.action_low, spec.action_high)


def disturbance_box(spec: SafetySpec) -> Interval:
    """The disturbance box ``[w_lo, w_hi]``, shape ``(p,)`` (``(0,)`` without one)."""
    d = spec.disturbance
    if d is None:
        return Interval(np.zeros(0), np.zeros(0))
    return Interval(d.low, d.high)


def action_pieces(spec: SafetySpec, per_dim: int = RATE_ACTION_PIECES) -> list[Interval]:
    """The action box cut into ``per_dim`` equal pieces along each dimension (a grid).

    The rate check runs per piece: a trajectory under a braking action and one under
    an accelerating action then do not share one reach box (which would pair the
    slowest speeds with the strongest acceleration).
    """
    lo, hi = spec.action_low, spec.action_high
    m = lo.shape[0]
    per_dim = per_dim if m <= 2 else 2
    cuts = [np.linspace(lo[i], hi[i], per_dim + 1) for i in range(m)]
    cuts = [np.concatenate([[lo[i]], c[1:-1], [hi[i]]]) for i, c in enumerate(cuts)]
    pieces = []
    for index in np.ndindex(*([per_dim] * m)):
        low = np.array([cuts[i][j] for i, j in enumerate(index)])
        high = np.array([cuts[i][j + 1] for i, j in enumerate(index)])
        pieces.append(Interval(low, high))
    return pieces


def reach_box(
    spec: SafetySpec, enc: Enclosures, x: Interval, u: Interval
) -> tuple[Interval, NDArray[np.bool_]]:
    """A box holding every one-period trajectory from each cell under ``u``, and if found.

    ``x`` ``(N, n)``, ``u`` a box of actions ``(m,)``; returns ``B`` ``(N, n)`` and a mask
    (where ``False``, ``B`` is no enclosure and the rate bound stays unproved there).
    """
    w = disturbance_box(spec)
    period = Interval(0.0, spec.dt)
    b = x
    found = np.zeros(x.shape[0], dtype=bool)
    for _ in range(REACH_ITERATIONS):
        step = x + period * enc.flow(b, u, w)
        inside = np.all((b.lo <= step.lo) & (step.hi <= b.hi), axis=-1)
        found |= inside & np.all(step.check(), axis=-1)
        if found.all():
            break
        pad = REACH_INFLATION * (step.hi - step.lo) + 1e-12 * (1.0 + np.abs(step.lo))
        grown = Interval(step.lo - pad, step.hi + pad)
        b = Interval(np.where(found[:, None], b.lo, grown.lo),
                     np.where(found[:, None], b.hi, grown.hi))  # fmt: skip
    return b, found


def rate_slack(spec: SafetySpec, enc: Enclosures, x: Interval, terms: TermEnclosure) -> Array:
    """``min_j (inf M_j(X) + inf R_j(B))`` per cell, the worst over the action pieces.

    ``>= 0``: the rate bounds hold over the cell; ``-inf``: no reach box was found.
    """
    w = disturbance_box(spec)
    worst = np.full(x.shape[0], np.inf)
    for u in action_pieces(spec):
        b, found = reach_box(spec, enc, x, u)
        rates = enc.rate(b, u, w, w)
        slack = terms.rate_bound.lo + rates.lo
        slack = np.where(np.isnan(slack), -np.inf, slack)
        worst = np.minimum(worst, np.where(found, slack.min(axis=-1), -np.inf))
    return worst
