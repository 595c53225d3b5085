r"""Interval arithmetic over numpy arrays, rounded outward: the enclosures of a spec speak it.

An :class:`Interval` is a pair of float64 arrays ``lo <= hi`` of one shape (a batch of
boxes: ``(N, n)`` for ``N`` boxes of states); every operation returns an interval that
contains every value the real-number operation takes on the real intervals given.

**What soundness means in floating point.** IEEE 754 rounds each basic operation
(``+ - * /`` and ``sqrt``) to nearest, so the float result ``r`` of a real result
``z`` satisfies ``|r - z| <= ulp(r) / 2``. Each operation here computes its end
points in round-to-nearest and then moves the lower one a whole ulp down and the
upper one a whole ulp up (``np.nextafter``): the true end point lies between them.
So, for expressions built from these operations and float constants, the enclosure
contains the range of the *real-number* expression over the *real* box (the floats
``lo``, ``hi`` taken as exact reals). What this does not cover: library functions
that are not correctly rounded (``sin``, ``exp``: a few ulps; an enclosure that uses
them widens by :meth:`Interval.widen`), and constants that are themselves rounded
(``c g``, ``1 / dt``): the proof is about the model with the float constants the
spec holds, exactly. Overflow goes to ``inf``, which is still an enclosure; ``nan``
(``0 * inf``, ``inf - inf``) fails :meth:`Interval.check` and a prover treats it
as "not proved".

(No interval library in the package index fits: ``mpmath.iv`` is exact but one
Python object per number, about 1000 times slower than numpy over a batch of boxes;
``immrax`` and ``python-flint`` are not installed here. A branch-and-bound evaluates
thousands of boxes at once, which numpy does in one pass.)
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

__all__ = ["Interval", "hull", "stack"]

_INF = np.inf


def _down(x: Array) -> Array:
    """One ulp toward ``-inf`` (a round-to-nearest lower end becomes a lower bound)."""
    return np.nextafter(x, -_INF)


def _up(x: Array) -> Array:
    """One ulp toward ``+inf``."""
    return np.nextafter(x, _INF)


def _as(value: Any) -> Interval:
    """``value`` as an interval: an :class:`Interval` as it is, a number or array as a point."""
    if isinstance(value, Interval):
        return value
    arr = np.asarray(value, dtype=np.float64)
    return Interval(arr, arr)


class Interval:
    """A batch of real intervals ``[lo, hi]`` (arrays of one shape), rounded outward.

    Arithmetic with another interval or a float (taken as an exact point) returns the
    outward-rounded enclosure of the real result (module docstring). Indexing selects
    from both ends (``X[..., 0]``: the first coordinate of every box).
    """

    __slots__ = ("hi", "lo")
    __array_priority__ = 1000  # numpy defers to our operators: float_array * Interval works

    def __init__(self, lo: Any, hi: Any) -> None:
        lo = np.asarray(lo, dtype=np.float64)
        hi = np.asarray(hi, dtype=np.float64)
        self.lo, self.hi = np.broadcast_arrays(lo, hi)

    # ------------------------------------------------------------------ construction
    @classmethod
    def point(cls, x: Any) -> Interval:
        """The degenerate interval ``[x, x]``."""
        x = np.asarray(x, dtype=np.float64)
        return cls(x, x)

    @property
    def shape(self) -> tuple[int, ...]:
        """The shape of both ends."""
        return tuple(self.lo.shape)

    def __getitem__(self, key: Any) -> Interval:
        return Interval(self.lo[key], self.hi[key])

    def __repr__(self) -> str:
        return f"Interval(lo={self.lo!r}, hi={self.hi!r})"

    # ------------------------------------------------------------------ queries
    @property
    def mid(self) -> Array:
        """The midpoints (rounded: a point inside, not an enclosure)."""
        return np.clip(0.5 * self.lo + 0.5 * self.hi, self.lo, self.hi)

    @property
    def width(self) -> Array:
        """``hi - lo`` rounded up."""
        return _up(self.hi - self.lo)

    def check(self) -> NDArray[np.bool_]:
        """Whether each interval is well formed (no ``nan``, ``lo <= hi``)."""
        return ~(np.isnan(self.lo) | np.isnan(self.hi)) & (self.lo <= self.hi)

    def contains(self, values: Any) -> NDArray[np.bool_]:
        """Whether each value lies in its interval (``lo <= value <= hi``)."""
        values = np.asarray(values, dtype=np.float64)
        return (self.lo <= values) & (values <= self.hi)

    # ------------------------------------------------------------------ arithmetic
    def __neg__(self) -> Interval:
        return Interval(-self.hi, -self.lo)  # exact

    def __add__(self, other: Any) -> Interval:
        o = _as(other)
        return Interval(_down(self.lo + o.lo), _up(self.hi + o.hi))

    __radd__ = __add__

    def __sub__(self, other: Any) -> Interval:
        o = _as(other)
        return Interval(_down(self.lo - o.hi), _up(self.hi - o.lo))

    def __rsub__(self, other: Any) -> Interval:
        return _as(other) - self

    def __mul__(self, other: Any) -> Interval:
        o = _as(other)
        with np.errstate(invalid="ignore"):  # 0 * inf: nan, caught by check()
            p = np.stack(np.broadcast_arrays(self.lo * o.lo, self.lo * o.hi,
                                             self.hi * o.lo, self.hi * o.hi))  # fmt: skip
        return Interval(_down(p.min(axis=0)), _up(p.max(axis=0)))

    __rmul__ = __mul__

    def reciprocal(self) -> Interval:
        """``1 / x``, for intervals that do not contain zero (those give ``[-inf, inf]``)."""
        bad = (self.lo <= 0.0) & (self.hi >= 0.0)
        with np.errstate(divide="ignore"):
            lo = np.where(bad, -_INF, _down(1.0 / self.hi))
            hi = np.where(bad, _INF, _up(1.0 / self.lo))
        return Interval(lo, hi)

    def __truediv__(self, other: Any) -> Interval:
        o = _as(other)
        if not isinstance(other, Interval) and np.all(o.lo != 0.0):  # by exact constants
            with np.errstate(invalid="ignore"):
                p = np.stack(np.broadcast_arrays(self.lo / o.lo, self.hi / o.lo))
            return Interval(_down(p.min(axis=0)), _up(p.max(axis=0)))
        return self * o.reciprocal()

    def __rtruediv__(self, other: Any) -> Interval:
        return _as(other) / self

    def sqr(self) -> Interval:
        """``x^2`` (tighter than ``x * x``: one variable, not two)."""
        lo2, hi2 = self.lo * self.lo, self.hi * self.hi
        low = np.where(self.lo >= 0.0, lo2, np.where(self.hi <= 0.0, hi2, 0.0))
        high = np.maximum(lo2, hi2)
        return Interval(np.maximum(_down(low), 0.0), _up(high))

    def minimum(self, other: Any) -> Interval:
        """The elementwise ``min`` of two functions enclosed by ``self`` and ``other``."""
        o = _as(other)
        return Interval(np.minimum(self.lo, o.lo), np.minimum(self.hi, o.hi))  # exact

    def maximum(self, other: Any) -> Interval:
        """The elementwise ``max`` of two functions enclosed by ``self`` and ``other``."""
        o = _as(other)
        return Interval(np.maximum(self.lo, o.lo), np.maximum(self.hi, o.hi))  # exact

    def clip_below(self, floor: float) -> Interval:
        """The interval met with ``[floor, inf)`` (e.g. ``h >= 0`` on the certified set).

        An interval wholly below ``floor`` becomes ``[floor, floor]``: callers that need
        to know (a barrier provably negative) test :attr:`hi` first.
        """
        return Interval(np.maximum(self.lo, floor), np.maximum(self.hi, floor))

    def widen(self, ulps: int) -> Interval:
        """Each end moved ``ulps`` more ulps outward (for functions not correctly rounded)."""
        lo, hi = self.lo, self.hi
        for _ in range(ulps):
            lo, hi = _down(lo), _up(hi)
        return Interval(lo, hi)


def stack(parts: Sequence[Interval], axis: int = -1) -> Interval:
    """``np.stack`` of both ends."""
    return Interval(np.stack([p.lo for p in parts], axis), np.stack([p.hi for p in parts], axis))


def hull(a: Interval, b: Interval) -> Interval:
    """The smallest interval containing both (elementwise)."""
    return Interval(np.minimum(a.lo, b.lo), np.maximum(a.hi, b.hi))
