"""Value tables: an HJ value function on a regular grid, saved small and versioned, read fast.

A :class:`ValueTable` holds ``V`` on a rectilinear grid (``values``, one
coordinate vector per axis), the parameters of the plant it was computed for,
and how it was computed. The safety convention is the same for every table:
``V(x) >= 0`` is the certified set (for the BRT of eq. 9.47 the complement of
the tube; for the reach-avoid tube of eq. 9.48-9.50 the table stores
``-G~`` so that ``V >= 0`` is the tube). The control maximises ``V``.

Online use is numpy only: :meth:`ValueTable.value_and_grad` interpolates ``V``
and its gradient multilinearly (the gradient is a central-difference table,
itself interpolated, so it is continuous across cells; tested against
``scipy.interpolate.RegularGridInterpolator``).

**Outside the grid** (documented conservative behaviour): a periodic axis
wraps. On a non-periodic axis a coordinate beyond an edge is clamped to the
edge only when that is conservative, i.e. when ``V`` is known not to increase
beyond it (``monotone[i] = +1``: ``V`` is nondecreasing in ``x_i``, so
clamping from above is safe; ``-1``: nonincreasing, clamping from below is
safe). Anything else is *unknown*: ``value_and_grad`` returns ``inside=False``
and the filters apply the spec's backup action and report it.

Files are ``.npz`` with the arrays and one JSON header (format version,
problem, parameters, grid, horizon, accuracy, compute time, library versions)
and a SHA-256 over the arrays and the header, checked on load.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from safe_envs.errors import ConfigurationError

__all__ = ["FORMAT_VERSION", "ValueTable", "check_control_period", "check_parameters"]

FORMAT_VERSION = 2  # 2: params record the control period dt


def _digest(values: np.ndarray, coords: Sequence[np.ndarray], header: dict[str, Any]) -> str:
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(values, dtype=np.float32).tobytes())
    for c in coords:
        h.update(np.ascontiguousarray(c, dtype=np.float64).tobytes())
    h.update(json.dumps(header, sort_keys=True).encode())
    return h.hexdigest()


def check_parameters(
    table_params: dict[str, Any], env_params: dict[str, Any], problem: str, recompute: str
) -> None:
    """Raise naming the first parameter whose value differs (numbers compared to 1e-9).

    ``dt`` is the exception: the table's filters are certified for control periods
    up to the one it records (see :func:`check_control_period`).
    """
    for key in sorted(set(table_params) | set(env_params)):
        a, b = table_params.get(key), env_params.get(key)
        if key == "dt":
            check_control_period(table_params, float(b) if b is not None else math.nan, problem)
            continue
        same = a == b
        if isinstance(a, int | float) and isinstance(b, int | float):
            same = math.isclose(float(a), float(b), rel_tol=1e-9, abs_tol=1e-12)
        if isinstance(a, list) and isinstance(b, list | tuple):
            same = np.allclose(np.asarray(a, dtype=float), np.asarray(b, dtype=float))
        if not same:
            raise ConfigurationError(
                f"the {problem} value table was computed for {key}={a!r}, but the env has "
                f"{key}={b!r}; recompute it with: {recompute}"
            )


def check_control_period(table_params: dict[str, Any], dt: float, problem: str) -> None:
    """Refuse a control period longer than the one the table records (or a table without one).

    The HJ filters' sampled-data terms (the switch's one-period level, the grid
    term) are argued to first order in ``dt`` and tested by the break-the-filter
    campaigns at the table's period; a longer period is not covered.
    """
    recorded = table_params.get("dt")
    if recorded is None:
        raise ConfigurationError(
            f"the {problem} value table records no control period (dt), so no period is "
            "certified for it; recompute it with `python -m wrappers.hj compute` (tables record "
            "the env's dt since format 2)"
        )
    if not (dt <= float(recorded) * (1.0 + 1e-9)):
        raise ConfigurationError(
            f"the {problem} value table is certified for control periods dt <= {recorded} s, "
            f"but the env has dt={dt} s; use dt <= {recorded} or compute a table for this dt "
            "(python -m wrappers.hj compute ... --env-kwargs dt:VALUE) and check it with the "
            "break-the-filter campaigns"
        )


@dataclass
class ValueTable:
    """An HJ value function on a grid (see the module docstring for the conventions).

    Attributes:
        values: ``V`` on the grid, shape ``(n_1, ..., n_d)``.
        coords: the grid's coordinate vectors, strictly increasing and evenly spaced.
        periodic: per axis, whether it wraps (its period is ``n_i * spacing_i``).
        monotone: per axis, ``+1``/``-1`` when ``V`` is known to be nondecreasing /
            nonincreasing along it (makes clamping conservative), else ``0``.
        problem: the problem's name, e.g. ``"cruise_headway_brt"``.
        params: the plant parameters the table is valid for.
        meta: how it was computed (horizon, accuracy, compute time, versions).
    """

    values: np.ndarray
    coords: list[np.ndarray]
    periodic: list[bool]
    monotone: list[int]
    problem: str
    params: dict[str, Any]
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.values = np.asarray(self.values, dtype=np.float32)
        self.coords = [np.asarray(c, dtype=np.float64) for c in self.coords]
        d = self.values.ndim
        if len(self.coords) != d or len(self.periodic) != d or len(self.monotone) != d:
            raise ConfigurationError(f"a {d}-D table needs {d} coordinate vectors and flags")
        for i, c in enumerate(self.coords):
            if c.shape != (self.values.shape[i],) or c.size < 2 or np.any(np.diff(c) <= 0):
                raise ConfigurationError(f"axis {i}: coordinates must increase, one per cell")
            if not np.allclose(np.diff(c), c[1] - c[0], rtol=1e-4):
                raise ConfigurationError(f"axis {i}: the grid must be evenly spaced")
        self._prepare()

    # ------------------------------------------------------------------ interpolation
    def _prepare(self) -> None:
        d = self.values.ndim
        v = self.values.astype(np.float64)
        self._lo = np.array([c[0] for c in self.coords])
        self._step = np.array([c[1] - c[0] for c in self.coords])
        self._n = np.array(self.values.shape)
        grads = []
        for i in range(d):
            if self.periodic[i]:
                g = (np.roll(v, -1, axis=i) - np.roll(v, 1, axis=i)) / (2 * self._step[i])
            else:
                g = np.gradient(v, self._step[i], axis=i)
            grads.append(g)
        self._grads = np.stack(grads, axis=-1)
        self._lo_l, self._step_l = self._lo.tolist(), self._step.tolist()
        self._n_l = self._n.tolist()
        self._flat, self._offsets = self._pack(np.concatenate([v[..., None], self._grads], -1))

    def _pack(self, channels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Node data ``(..., c)`` as a flat ``(N', c)`` array plus the ``2^d`` corner offsets.

        Periodic axes get their first layer appended, so every cell has all its corners.
        """
        d = self.values.ndim
        for i in range(d):
            if self.periodic[i]:
                channels = np.concatenate([channels, np.take(channels, [0], axis=i)], axis=i)
        shape = channels.shape[:-1]
        strides = [int(np.prod(shape[i + 1 :])) for i in range(d)]
        offsets = np.array(
            [sum(((c >> i) & 1) * strides[i] for i in range(d)) for c in range(2**d)]
        )
        self._strides = strides
        return np.ascontiguousarray(channels.reshape(-1, channels.shape[-1])), offsets

    def node_gradients(self) -> np.ndarray:
        """The central-difference gradient at every node, shape ``(*values.shape, d)``."""
        return self._grads

    def interpolator(self, channels: np.ndarray) -> Any:
        """``x -> (channels at x (c,), inside)`` for extra node data ``(*values.shape, c)``."""
        flat, offsets = self._pack(np.asarray(channels, dtype=np.float64))

        def at(x: Sequence[float] | np.ndarray) -> tuple[np.ndarray, bool]:
            base, weights, inside = self._corners(x)
            return np.dot(weights, flat.take(offsets + base, axis=0)), inside

        return at

    def _corners(self, x: Sequence[float] | np.ndarray) -> tuple[int, list[float], bool]:
        """Flat index of the cell's first corner, the ``2^d`` multilinear weights, inside.

        Corner ``c`` has bit ``i`` set when it is the upper corner along axis ``i``.
        """
        idx, frac, inside = self.locate(x)
        base = 0
        for k, stride in zip(idx, self._strides):
            base += k * stride
        if len(frac) == 3:  # the common cases unrolled (a few microseconds per call)
            f0, f1, f2 = frac
            g0, g1, g2 = 1.0 - f0, 1.0 - f1, 1.0 - f2
            a, b, c, d = g1 * g2, f1 * g2, g1 * f2, f1 * f2
            return base, [g0 * a, f0 * a, g0 * b, f0 * b, g0 * c, f0 * c, g0 * d, f0 * d], inside
        if len(frac) == 2:
            f0, f1 = frac
            g0, g1 = 1.0 - f0, 1.0 - f1
            return base, [g0 * g1, f0 * g1, g0 * f1, f0 * f1], inside
        weights = [1.0]
        for f in frac:
            g = 1.0 - f
            weights = [w * g for w in weights] + [w * f for w in weights]
        return base, weights, inside

    def locate(self, x: Sequence[float] | np.ndarray) -> tuple[list[int], list[float], bool]:
        """Cell indices and fractions for ``x`` (wrapped or conservatively clamped)."""
        idx, frac, inside = [], [], True
        if isinstance(x, np.ndarray):
            x = x.tolist()
        for i, xi in enumerate(x):
            lo, step, n = self._lo_l[i], self._step_l[i], self._n_l[i]
            s = (xi - lo) / step
            if self.periodic[i]:
                s %= n
                k = min(int(s), n - 1)
            else:
                if s < 0.0:
                    if self.monotone[i] >= 0:
                        inside = False
                    s = 0.0
                elif s > n - 1:
                    if self.monotone[i] <= 0:
                        inside = False
                    s = float(n - 1)
                k = min(int(s), n - 2)
            idx.append(k)
            frac.append(s - k)
        return idx, frac, inside

    def value_and_grad(self, x: Sequence[float] | np.ndarray) -> tuple[float, np.ndarray, bool]:
        """``(V(x), grad V(x), inside)`` by multilinear interpolation (see module docstring)."""
        base, weights, inside = self._corners(x)
        out = np.dot(weights, self._flat.take(self._offsets + base, axis=0))
        return float(out[0]), out[1:], inside

    def value(self, x: Sequence[float] | np.ndarray) -> float:
        """``V(x)`` (``-inf`` where the table cannot vouch for ``x``)."""
        v, _, inside = self.value_and_grad(x)
        return v if inside else -math.inf

    def values_at(self, points: np.ndarray, channel: int = 0) -> np.ndarray:
        """``V`` (``channel=0``) or ``dV/dx_i`` (``channel=1+i``) at many points ``(N, d)``.

        Vectorised; where the table cannot vouch for a point the result is ``-inf``.
        """
        pts = np.atleast_2d(np.asarray(points, dtype=np.float64))
        s = (pts - self._lo) / self._step
        ok = np.ones(len(pts), dtype=bool)
        d = pts.shape[1]
        base = np.zeros(len(pts), dtype=np.int64)
        weights = np.ones((len(pts), 1))
        for i in range(d):
            n = self._n_l[i]
            if self.periodic[i]:
                s[:, i] %= n
                k = np.minimum(np.floor(s[:, i]).astype(np.int64), n - 1)
            else:
                if self.monotone[i] >= 0:
                    ok &= s[:, i] >= 0
                if self.monotone[i] <= 0:
                    ok &= s[:, i] <= n - 1
                s[:, i] = np.clip(s[:, i], 0, n - 1)
                k = np.minimum(np.floor(s[:, i]).astype(np.int64), n - 2)
            f = (s[:, i] - k)[:, None]
            base += k * self._strides[i]
            weights = np.concatenate([weights * (1.0 - f), weights * f], axis=1)
        out = np.einsum("nc,nc->n", weights, self._flat[base[:, None] + self._offsets, channel])
        out[~ok] = -np.inf
        return out

    @property
    def steps(self) -> np.ndarray:
        """The grid spacing per axis."""
        return self._step

    # ------------------------------------------------------------------ grid facts
    @property
    def cell_volume(self) -> float:
        """The volume of one grid cell."""
        return float(np.prod(self._step))

    def grid_points(self) -> np.ndarray:
        """Every grid node, shape ``(N, d)`` (C order, matching ``values.ravel()``)."""
        mesh = np.meshgrid(*self.coords, indexing="ij")
        return np.stack([m.ravel() for m in mesh], axis=1)

    # ------------------------------------------------------------------ files
    def header(self) -> dict[str, Any]:
        """The JSON header saved with the arrays."""
        return {
            "format_version": FORMAT_VERSION,
            "problem": self.problem,
            "params": self.params,
            "periodic": [bool(p) for p in self.periodic],
            "monotone": [int(m) for m in self.monotone],
            "meta": self.meta,
        }

    @property
    def digest(self) -> str:
        """SHA-256 over the arrays and the header."""
        return _digest(self.values, self.coords, self.header())

    def save(self, path: str | Path) -> Path:
        """Write ``path`` (``.npz``)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        header = self.header()
        arrays: dict[str, Any] = {f"coord_{i}": c for i, c in enumerate(self.coords)}
        arrays["values"] = self.values
        arrays["header"] = np.array(json.dumps(header))
        arrays["sha256"] = np.array(_digest(self.values, self.coords, header))
        np.savez_compressed(path, **arrays)
        return path

    @classmethod
    def load(cls, path: str | Path) -> ValueTable:
        """Read and verify a table written by :meth:`save`."""
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as data:
                header = json.loads(str(data["header"]))
                values = data["values"]
                coords = [data[f"coord_{i}"] for i in range(values.ndim)]
                stored = str(data["sha256"])
        except (OSError, KeyError, ValueError) as exc:
            raise ConfigurationError(f"cannot read the value table {path}: {exc}") from None
        if header.get("format_version") != FORMAT_VERSION:
            raise ConfigurationError(
                f"{path} has table format {header.get('format_version')}, this safe-envs reads "
                f"format {FORMAT_VERSION}; recompute it"
            )
        if _digest(values, coords, header) != stored:
            raise ConfigurationError(f"{path} is corrupt: its SHA-256 does not match its content")
        return cls(
            values=values,
            coords=coords,
            periodic=header["periodic"],
            monotone=header["monotone"],
            problem=header["problem"],
            params=header["params"],
            meta=header["meta"],
        )
