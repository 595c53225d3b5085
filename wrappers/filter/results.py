"""What a safety filter reports: :class:`FilterResult` per state, :class:`BatchFilterResult`.

Every shield of the package (the CBF filter, the CLF-CBF controllers, the HJ
filters) answers ``filter(x, u_ref)`` with a :class:`FilterResult`: the action and
everything needed to check it independently, the enforced rows ``G u <= b`` of its
QP (chapter eq. 9.33) and the box among them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

__all__ = ["BatchFilterResult", "FilterResult", "active_rows"]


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
    def G(self) -> Array:  # (the matrix of G u <= b)
        """The enforced rows, shape ``(k, m)``."""
        return np.asarray(self.rows, dtype=np.float64).reshape(len(self.rhs), self.action.shape[0])

    @property
    def b(self) -> Array:
        """The right-hand sides, shape ``(k,)``."""
        return np.asarray(self.rhs, dtype=np.float64)

    @property
    def active(self) -> tuple[int, ...]:
        """Indices of the barrier rows active (tight within 1e-9) at ``action``."""
        return active_rows(self.action.tolist(), self.rows, self.rhs)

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
    """:meth:`~wrappers.filter.SafetyFilter.filter_batch` output: one row per state.

    ``feasible`` is true where the plain QP answer was used: ``feasible and fallback
    is None`` of the single-state :class:`FilterResult` (a non-finite proposal is never
    counted feasible here, whether or not the backup happens to meet the rows).

    Rows the batch answers itself are the proposals that meet every row and the box
    (passed unchanged, as :meth:`~wrappers.filter.SafetyFilter.filter` passes them:
    backend ``"none"``) and, for one input, the closed-form projection onto the rows
    and the box (the interval solution :meth:`~wrappers.filter.SafetyFilter.filter`
    finds: ``"exact:interval"``). Every other row goes through
    :meth:`~wrappers.filter.SafetyFilter.filter` (QPs of several inputs, non-finite
    numbers, infeasible rows, answers the batch's check rejected); its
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
            :meth:`~wrappers.filter.SafetyFilter.filter` (empty when the batch answered every row).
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


def active_rows(act: list, rows: list, rhs: list) -> tuple[int, ...]:
    """Indices of the rows ``row . act <= rhs`` that are tight at ``act`` (within 1e-9)."""
    out = []
    for j, (row, bj) in enumerate(zip(rows, rhs)):
        s = 0.0
        for g, a in zip(row, act):
            s += g * a
        if s - bj >= -1e-9 * (1.0 + abs(bj)):
            out.append(j)
    return tuple(out)
