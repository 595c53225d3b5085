r"""One cell's verdict from the enclosures: empty, proved by a witness, or neither.

For a batch of cells (boxes of states) and one candidate action per cell,
:func:`assess` returns what the prover and the checker both need: whether each cell
holds no state of ``S`` (some barrier or constraint provably negative), the worst lower
bound over the rows ``r_j(x, u)`` for the witness (:mod:`wrappers.prove.rows`) and the
worst rate-bound slack (:mod:`wrappers.prove.reach`). A cell is **proved** when it is
not empty and both numbers are ``>= 0``: then at every state of the cell in ``S`` the
witness meets every row of the filter jointly, and the rows' sampled-data margin is
sound (the rate bounds hold over the period).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from safe_envs.enclosure import Enclosures, TermEnclosure
from safe_envs.errors import SpecificationError
from safe_envs.intervals import Interval
from safe_envs.spec import SafetySpec
from wrappers.prove.reach import rate_slack
from wrappers.prove.rows import RowSetting, empty_cells, row_bounds

Array = NDArray[np.float64]

__all__ = ["Assessment", "assess", "check_enclosures", "row_slack"]

#: how far a point value may sit outside its point enclosure (relative to its scale):
#: the spec's callables round to nearest, the enclosure contains the real value
ENCLOSURE_RTOL = 1e-9


class Assessment(NamedTuple):
    """What the enclosures say about ``N`` cells.

    Attributes:
        empty: ``(N,)``: no state of ``S`` in the cell.
        rows: ``(N,)``: ``min_j inf r_j(X, u)`` for the witness (``-inf``: not finite).
        rates: ``(N,)``: the rate-bound slack (``-inf``: no reach box).
    """

    empty: NDArray[np.bool_]
    rows: Array
    rates: Array

    @property
    def proved(self) -> NDArray[np.bool_]:
        """Not empty, every row and every rate bound proved."""
        return ~self.empty & (self.rows >= 0.0) & (self.rates >= 0.0)


def row_slack(terms: TermEnclosure, setting: RowSetting, u: Array) -> Array:
    """``min_j inf r_j(X, u)`` per cell (``-inf`` where an enclosure is not finite)."""
    bounds = row_bounds(terms, setting, u)
    low = np.where(np.isnan(bounds.lo), -np.inf, bounds.lo)
    return low.min(axis=-1)


def assess(
    spec: SafetySpec,
    enc: Enclosures,
    setting: RowSetting,
    cells: Interval,
    witness: Array,
    *,
    rates: bool = True,
) -> tuple[Assessment, TermEnclosure]:
    """The :class:`Assessment` of ``cells`` ``(N, n)`` for witnesses ``(N, m)``, and the terms.

    ``rates=False`` skips the rate check (its slack then reads ``+inf``).
    """
    terms = enc.terms(cells)
    constraints = enc.constraints(cells) if enc.constraints is not None else None
    empty = empty_cells(terms, constraints)
    rows = row_slack(terms, setting, witness)
    slack = rate_slack(spec, enc, cells, terms) if rates else np.full(len(rows), np.inf)
    return Assessment(empty, rows, slack), terms


def check_enclosures(spec: SafetySpec, states: Array) -> None:
    """Refuse enclosures that do not hold the spec's own terms at ``states`` ``(N, n)``.

    Each state's point enclosure must contain what the spec's callables give there
    (:meth:`~safe_envs.spec.SafetySpec.barrier_terms`, the generic composition), to
    ``ENCLOSURE_RTOL``: an enclosure left over from other barriers (after
    ``dataclasses.replace(spec, barriers=...)``) would prove rows nobody declared.

    Raises:
        SpecificationError: naming the term, the state and both numbers.
    """
    enc = spec.enclosures
    assert enc is not None
    terms = enc.terms(Interval.point(states))
    for i, x in enumerate(states):
        own = spec.barrier_terms(x, generic=True)
        for name, box, value in zip(own._fields, terms, own, strict=True):
            value = np.asarray(value, dtype=np.float64).reshape(box.lo[i].shape)
            tol = ENCLOSURE_RTOL * (1.0 + np.abs(value))
            if not np.all((box.lo[i] - tol <= value) & (value <= box.hi[i] + tol)):
                raise SpecificationError(
                    f"spec.enclosures disagree with the spec's own {name} at {x.tolist()}: "
                    f"{np.round(value, 9).tolist()} not in [{np.round(box.lo[i], 9).tolist()}, "
                    f"{np.round(box.hi[i], 9).tolist()}] (left over from other barriers? replace "
                    "the enclosures with the barriers)"
                )
