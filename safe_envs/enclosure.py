r"""Interval enclosures of a spec's terms over boxes of states: what a prover needs.

A :class:`~safe_envs.spec.SafetySpec` may declare ``enclosures``, an
:class:`Enclosures`: functions of a batch of boxes ``X`` (an
:class:`~safe_envs.intervals.Interval` of shape ``(N, n)``) that return intervals
containing, for every state ``x`` in each box, the numbers the spec's callables give
(as real numbers; see :mod:`safe_envs.intervals` for what that means in floating
point):

* :attr:`Enclosures.terms`: every term of the barrier conditions, a
  :class:`TermEnclosure` (the interval form of :class:`~safe_envs.spec.BarrierTerms`):
  ``h_j(x)``, ``L_f h_j(x)``, ``L_g h_j(x)``, ``min_w grad h_j(x) . E w`` and
  ``rate_bound_j(x, dt)``;
* :attr:`Enclosures.flow`: ``xdot = f(x) + g(x) u + E w`` over the box, every ``u`` of
  a box of actions and every ``w`` of a box of disturbances (the prover passes the
  spec's own boxes), from which a one-period reach box is built;
* :attr:`Enclosures.rate`: for each barrier, ``d/ds phi_j(x(s))`` where ``phi_j =
  grad h_j . (f + g u + E w)`` with ``u`` and ``w`` held and the trajectory under any
  disturbance ``w'`` (the quantity the barrier's ``rate_bound`` bounds from below),
  over a box of states, actions, held disturbances and signal disturbances;
* :attr:`Enclosures.constraints` (optional): the constraint values, for specs whose
  certified set is also cut by constraints (high-order barriers).

A spec without enclosures is certified by sampling only; with them,
``python -m wrappers.certify --prove`` proves it by branch-and-bound. Each env tests
its enclosures against dense sampling (every sampled value inside its enclosure),
and the prover checks them against the spec's callables at states of the box before
it uses them (an enclosure left over from other barriers is refused).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

from safe_envs.intervals import Interval

__all__ = ["Enclosures", "TermEnclosure"]


class TermEnclosure(NamedTuple):
    """Enclosures of every term of the barrier conditions over ``N`` boxes (``k`` barriers).

    Attributes:
        values: ``h_j``, shape ``(N, k)``.
        drift: ``L_f h_j``, ``(N, k)``.
        input: ``L_g h_j``, ``(N, k, m)``.
        disturbance: ``min_w grad h_j . E w`` over the spec's disturbance box, ``(N, k)``.
        rate_bound: ``rate_bound_j(x, dt)`` at the spec's ``dt``, ``(N, k)``.
    """

    values: Interval
    drift: Interval
    input: Interval
    disturbance: Interval
    rate_bound: Interval


@dataclass(frozen=True)
class Enclosures:
    """Interval enclosures of a spec's terms (module docstring).

    Attributes:
        terms: ``terms(X) -> TermEnclosure`` for boxes ``X`` of shape ``(N, n)``.
        flow: ``flow(X, U, W) -> (N, n)``: ``f + g u + E w`` over ``X``, the action box
            ``U`` ``(m,)`` and the disturbance box ``W`` ``(p,)`` (``(0,)`` without one).
        rate: ``rate(X, U, W, W2) -> (N, k)``: ``d/ds phi_j`` over ``X``, ``U``, the held
            ``w`` in ``W`` and the signal ``w'`` in ``W2``.
        constraints: ``constraints(X) -> (N, c)``, the constraint values, or ``None``
            where the certified set is the barriers' alone.
        description: one line: how the enclosures were built.
    """

    terms: Callable[[Interval], TermEnclosure]
    flow: Callable[[Interval, Interval, Interval], Interval]
    rate: Callable[[Interval, Interval, Interval, Interval], Interval]
    constraints: Callable[[Interval], Interval] | None = None
    description: str = ""
