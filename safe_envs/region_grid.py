"""The grid an env declares for the map of its certified region (``python -m eval.region_map``).

An env's :meth:`~safe_envs.interface.SafeEnv.region_map_grid` returns a
:class:`RegionGrid`: plain data that names constructor kwargs, nothing the map's tool
has to know about the env.

- :class:`Sweep`: parameters varied one at a time from one base configuration (a
  table of the map: one row per point);
- :class:`GridSlice`: two parameters varied together (a heat map of the map: one cell
  per pair);
- the episode length the map's shield check runs (``episode_seconds``) and a note on
  what every point shares beyond the defaults.

:func:`sweep` and :func:`grid_slice` build them from value lists; a parameter that is
no constructor argument of its own (an obstacle's radius, a scale of the torque limits)
gives a function ``value -> kwargs``. Every point must build: each value lies in its
parameter's documented range (the env's Arguments table).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

__all__ = ["GridPoint", "GridSlice", "RegionGrid", "Sweep", "grid_slice", "sweep"]

#: ``value -> constructor kwargs`` of a parameter that is not a constructor argument itself
KwargsOf = Callable[[Any], Mapping[str, Any]]


@dataclass(frozen=True)
class GridPoint:
    """One configuration of a sweep.

    Attributes:
        parameter: what the row varies (a constructor argument, or a name such as
            ``"max_torque x"`` for a parameter made of several).
        value: its value as the table prints it.
        kwargs: the constructor kwargs that build it (the sweep's base included).
    """

    parameter: str
    value: Any
    kwargs: Mapping[str, Any]


@dataclass(frozen=True)
class Sweep:
    """Parameters varied one at a time from one base configuration.

    Attributes:
        title: what the base is (``"from the defaults"``).
        base: the kwargs every point shares (already inside each point's kwargs).
        points: the points, parameter by parameter.
    """

    title: str
    base: Mapping[str, Any]
    points: tuple[GridPoint, ...]


@dataclass(frozen=True)
class GridSlice:
    """Two parameters varied together: ``cells[j][i]`` is at ``(x_values[i], y_values[j])``.

    Attributes:
        name: the file-name stem of its figure (letters, digits, ``_``).
        title: the figure's title (what else is fixed).
        x: the horizontal parameter's label.
        x_values: its values.
        y: the vertical parameter's label.
        y_values: its values.
        cells: the constructor kwargs of each cell, one row per ``y`` value.
    """

    name: str
    title: str
    x: str
    x_values: tuple[Any, ...]
    y: str
    y_values: tuple[Any, ...]
    cells: tuple[tuple[Mapping[str, Any], ...], ...]

    def points(self) -> list[tuple[int, int, Mapping[str, Any]]]:
        """``(i, j, kwargs)`` of every cell, row by row."""
        return [(i, j, kw) for j, row in enumerate(self.cells) for i, kw in enumerate(row)]


@dataclass(frozen=True)
class RegionGrid:
    """What the region map sweeps for one env.

    Attributes:
        sweeps: its tables (one-parameter sweeps).
        slices: its heat maps (two-parameter slices).
        episode_seconds: how long the shield check's episodes last in simulated time
            (the tool turns it into steps of the point's period, within its step
            bounds); ``None``: the tool's step count.
        note: what every point shares beyond the defaults, and why (one paragraph).
    """

    sweeps: tuple[Sweep, ...]
    slices: tuple[GridSlice, ...] = ()
    episode_seconds: float | None = None
    note: str = ""

    def points(self) -> list[Mapping[str, Any]]:
        """The kwargs of every point of every sweep and slice."""
        out = [p.kwargs for s in self.sweeps for p in s.points]
        return out + [kw for s in self.slices for _, _, kw in s.points()]


def _kwargs(parameter: str, value: Any, kwargs_of: Mapping[str, KwargsOf]) -> dict[str, Any]:
    make = kwargs_of.get(parameter)
    return dict(make(value)) if make is not None else {parameter: value}


def sweep(
    title: str,
    values: Mapping[str, Sequence[Any]],
    *,
    base: Mapping[str, Any] | None = None,
    kwargs_of: Mapping[str, KwargsOf] | None = None,
) -> Sweep:
    """A :class:`Sweep`: each parameter of ``values`` over its values, the rest at ``base``.

    Args:
        title: the table's title.
        values: parameter -> its values (a parameter's kwargs are ``{parameter: value}``
            unless ``kwargs_of`` says otherwise).
        base: kwargs every point shares (the defaults beyond them).
        kwargs_of: parameter -> ``value -> kwargs`` for a parameter that is no constructor
            argument of its own.
    """
    shared, makers = dict(base or {}), dict(kwargs_of or {})
    points = tuple(
        GridPoint(name, value, {**shared, **_kwargs(name, value, makers)})
        for name, options in values.items()
        for value in options
    )
    return Sweep(title, shared, points)


def grid_slice(
    name: str,
    title: str,
    x: tuple[str, Sequence[Any]],
    y: tuple[str, Sequence[Any]],
    *,
    base: Mapping[str, Any] | None = None,
    kwargs_of: Mapping[str, KwargsOf] | None = None,
) -> GridSlice:
    """A :class:`GridSlice` of ``x = (parameter, values)`` against ``y``, the rest at ``base``."""
    shared, makers = dict(base or {}), dict(kwargs_of or {})
    (xp, xs), (yp, ys) = x, y
    cells = tuple(
        tuple({**shared, **_kwargs(xp, xv, makers), **_kwargs(yp, yv, makers)} for xv in xs)
        for yv in ys
    )
    return GridSlice(name, title, xp, tuple(xs), yp, tuple(ys), cells)
