"""Safety filters that read an HJ value table: the least-restrictive switch and V as a barrier.

Both have the filter surface ``filter(x, u_ref) -> FilterResult`` and work
from a :class:`~safe_envs.spec.SafetySpec` plus a
:class:`~wrappers.hj.table.ValueTable` whose ``V >= 0`` is the certified set
(the axes of the table are the spec's state, in order).

**Least-restrictive switch** (:class:`HJSwitchFilter`, eq. 9.52): pass
``u_ref`` while ``V(x) >= eps(x)``, otherwise apply the optimal safe control
of eq. 9.49. (Eq. 9.52 prints "``u_ref`` if ``G~ >= eps``"; with ``G~ <= 0``
the reach-avoid set of eq. 9.48-9.50 that reads inverted. The tables store
``V = -G~`` for reach-avoid and ``V`` itself for a BRT, so "``V`` above the
level: pass ``u_ref``" is the least-restrictive law for both.) For
control-affine dynamics with a box of actions,
``argmax_u min_w grad V . (f + g u + E w)`` is bang-bang per component:
``u_i = u_max,i`` where ``(grad V . g)_i > 0``, ``u_min,i`` where it is
negative, and ``u_ref,i`` (clipped) where it vanishes. The switching level
is ``eps(x) = threshold + dt * R(x) + e(x)`` with the one-period bound
``R(x) = sum_i |dV/dx_i| max_{u,w} |xdot_i|`` (a state at or above it cannot
reach ``V < threshold`` within one held period whatever ``u_ref`` does, to
first order, which is what makes the switch correct for the sampled plant)
and the grid term ``e(x) = 0.5 sum_i step_i |dV/dx_i|`` (half a cell of value
change: an interpolated ``V`` may over-estimate the true one by that much).

**Value function as a barrier** (:class:`HJBarrierFilter`): the CBF-QP of
eq. 9.33 with ``h = V - margin - e(x)``, the gradient of ``V`` from the
table, and the disturbance's worst case (``robust=True``): a smooth
intervention instead of a switch. The interpolated ``V`` has no certified
second-derivative bound, so this filter has no CBF sampled-data margin; the
grid term ``e(x)`` and ``margin`` (levels inside the certified set) absorb
the hold instead, and the tests check it by trying to break it.

**Outside the table** (see :mod:`wrappers.hj.table`): where the table cannot
vouch for ``x``, both filters apply the spec's backup action and report
``fallback="outside_table"``.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from safe_envs.errors import ConfigurationError, check_range
from safe_envs.spec import Barrier, SafetySpec
from wrappers.filter import FilterResult
from wrappers.hj.table import ValueTable

__all__ = [
    "HJBarrierFilter",
    "HJSwitchFilter",
    "hj_barrier",
    "hj_cbf_filter",
    "hj_filter",
    "resolve_table",
]


def _as_table(table: ValueTable | str | Path, spec: SafetySpec) -> ValueTable:
    if isinstance(table, str | Path):
        table = ValueTable.load(table)
    if not isinstance(table, ValueTable):
        raise ConfigurationError(
            f"table must be a ValueTable or a path, got {type(table).__name__}"
        )
    n = len(np.asarray(spec.probe_state)) if spec.probe_state is not None else table.values.ndim
    if table.values.ndim != n:
        raise ConfigurationError(
            f"the {table.problem} table is {table.values.ndim}-D, the spec's state has {n} entries"
        )
    return table


class HJSwitchFilter:
    """The least-restrictive HJ safety filter of eq. 9.52 (see the module docstring).

    Args:
        spec: the plant's specification (dynamics, action box, disturbance, backup).
        table: the value table (or its path); ``V >= 0`` certified.
        threshold: ``epsilon_BRAT`` of eq. 9.52, in the value's units (``>= 0``).
        sampled_data: add the one-period term ``dt * R(x)`` to the switching level.
    """

    def __init__(
        self,
        spec: SafetySpec,
        table: ValueTable | str | Path,
        threshold: float = 0.0,
        sampled_data: bool = True,
    ) -> None:
        self.spec = spec
        self.table = _as_table(table, spec)
        self.threshold = check_range("threshold", threshold, 0.0)
        self.sampled_data = bool(sampled_data)
        self._low = np.asarray(spec.action_low, dtype=np.float64)
        self._high = np.asarray(spec.action_high, dtype=np.float64)
        self._u_span = np.maximum(np.abs(self._low), np.abs(self._high))
        dist = spec.disturbance
        self._w_abs = (
            np.abs(dist.matrix) @ np.maximum(np.abs(dist.low), np.abs(dist.high))
            if dist is not None
            else 0.0
        )
        self.m = self._low.size
        self._low_l, self._high_l = self._low.tolist(), self._high.tolist()
        # one interpolation gives V, grad V and the switching level eps(x) (node data)
        grads = self.table.node_gradients()
        level = self.threshold + 0.5 * np.abs(grads) @ self.table._step
        if self.sampled_data:
            level = level + spec.dt * np.einsum("...i,...i->...", np.abs(grads), self._speeds())
        # and L_g V = grad V . g(x) (m channels) for eq. 9.49, so no model call on the hot path
        lg = np.einsum("...i,...ij->...j", grads, self._input_matrices())
        channels = np.concatenate(
            [self.table.values[..., None].astype(np.float64), grads, lg, level[..., None]], axis=-1
        )
        self._at = self.table.interpolator(channels)
        self._n = grads.shape[-1]

    def _input_matrices(self) -> np.ndarray:
        """``g(x)`` at every grid node, shape ``(*grid, n, m)``."""
        pts = self.table.grid_points()
        if self.spec.vectorized:
            g = np.asarray(self.spec.g(pts))
        else:
            g = np.array([self.spec.g(p) for p in pts])
        return g.reshape(self.table.values.shape + g.shape[-2:])

    def _speeds(self) -> np.ndarray:
        """``max_{u, w} |xdot_i|`` at every grid node, shape ``(*grid, n)``."""
        pts = self.table.grid_points()
        if self.spec.vectorized:
            f, g = np.asarray(self.spec.f(pts)), np.asarray(self.spec.g(pts))
        else:
            f = np.array([self.spec.f(p) for p in pts])
            g = np.array([self.spec.g(p) for p in pts])
        speed = np.abs(f) + np.abs(g) @ self._u_span + self._w_abs
        return speed.reshape(self.table.values.shape + (-1,))

    def switching_level(self, x: Any) -> float:
        """``eps(x) = threshold + dt * sum_i |dV/dx_i| max |xdot_i| + e(x)`` (interpolated)."""
        return float(self._at(np.asarray(x, dtype=np.float64))[0][-1])

    def optimal_control(self, x: np.ndarray, grad: np.ndarray, u_ref: np.ndarray) -> np.ndarray:
        """Eq. 9.49 for a box: bang-bang on the sign of ``grad V . g(x)`` (the model's ``g``).

        :meth:`filter` uses the same law with ``grad V . g`` interpolated from the grid.
        """
        c = grad @ self.spec.g(x)
        fallback = np.clip(u_ref, self._low, self._high) if np.isfinite(u_ref).all() else 0.0
        return np.where(c > 0.0, self._high, np.where(c < 0.0, self._low, fallback))

    def filter(self, x: Any, u_ref: Any) -> FilterResult:
        """``u_ref`` inside the certified set's interior, the optimal safe control near its edge.

        ``u_ref`` outside the action box is clipped to it (as the plant would).
        """
        t0 = time.perf_counter()
        x = np.asarray(x, dtype=np.float64)
        u = np.asarray(u_ref, dtype=np.float64).reshape(-1)
        if u.shape != (self.m,):
            raise ValueError(f"u_ref must have shape ({self.m},), got {u.shape}")
        xl = x.tolist()
        if not all(map(math.isfinite, xl)):
            return self._result(u, self._backup(x), [math.nan], t0, "non_finite_state")
        out, inside = self._at(xl)
        value = float(out[0])
        if not inside:
            return self._result(u, self._backup(x), [value], t0, "outside_table")
        ul = u.tolist()
        finite = all(map(math.isfinite, ul))
        if finite and value >= out[-1]:
            clipped = [min(max(a, lo), hi) for a, lo, hi in zip(ul, self._low_l, self._high_l)]
            if clipped == ul:  # the common case: pass u_ref through untouched
                return FilterResult(
                    u.copy(), False, True, 0.0, [value], [0.0], "hj_switch",
                    time.perf_counter() - t0, [], [], self._low, self._high, None, u,
                )  # fmt: skip
            return self._result(u, np.array(clipped), [value], t0, None)
        lg = out[1 + self._n : 1 + self._n + self.m].tolist()  # interpolated grad V . g(x)
        fallback = [min(max(a, lo), hi) for a, lo, hi in zip(ul, self._low_l, self._high_l)]
        if not finite:
            fallback = [0.0] * self.m
        action = np.array(
            [hi if c > 0.0 else lo if c < 0.0 else f
             for c, lo, hi, f in zip(lg, self._low_l, self._high_l, fallback)]
        )  # fmt: skip
        return self._result(u, action, [value], t0, None if finite else "non_finite_reference")

    def _backup(self, x: np.ndarray) -> np.ndarray:
        try:
            action = np.asarray(self.spec.backup(x), dtype=np.float64).reshape(self.m)
        except Exception:  # noqa: BLE001 -- a broken backup must not crash the caller
            action = np.zeros(self.m)
        if not np.isfinite(action).all():
            action = np.zeros(self.m)
        return np.clip(action, self._low, self._high)

    def _result(
        self,
        u: np.ndarray,
        action: np.ndarray,
        values: list,
        t0: float,
        fallback: str | None,
    ) -> FilterResult:
        diff = (action - u).tolist()
        finite = all(map(math.isfinite, diff))
        corr = math.sqrt(sum(d * d for d in diff)) if finite else math.nan
        return FilterResult(
            action,
            (not finite) or corr > 0.0,
            fallback != "outside_table",
            corr,
            values,
            [0.0],
            "hj_switch",
            time.perf_counter() - t0,
            [],
            [],
            self._low,
            self._high,
            fallback,
            u,
        )


def hj_barrier(table: ValueTable, margin: float = 0.0) -> Barrier:
    """The value table as a :class:`Barrier`: ``h = V - margin - e(x)``, ``grad h = grad V``.

    ``e(x)`` is :meth:`ValueTable.resolution` (half a cell of value change).

    Outside the table ``h = -inf`` (the filter then falls back to the backup).
    """
    cache: dict[str, Any] = {"x": None}

    def lookup(x: np.ndarray) -> tuple[float, np.ndarray]:
        if cache["x"] is None or not np.array_equal(cache["x"], x):
            v, g, inside = table.value_and_grad(x)
            v = v - table.resolution(g) if inside else -math.inf
            cache.update(x=np.array(x, dtype=np.float64), v=v, g=g)
        return cache["v"], cache["g"]

    return Barrier(
        name=f"hj_{table.problem}",
        h=lambda x: lookup(x)[0] - margin,
        grad=lambda x: lookup(x)[1],
        description=f"HJ value function of {table.problem} (V - {margin:g})",
    )


class HJBarrierFilter:
    """The CBF-QP with the HJ value function as the barrier (see the module docstring).

    Args:
        spec: the plant's specification.
        table: the value table (or its path).
        alpha: the linear class-K gain on ``h = V - margin - e(x)`` (default: the spec's).
        margin: enforce ``V >= margin + e(x)`` (in the value's units).
        robust: include the disturbance's worst case (default ``True``).

    The barrier condition's terms are node data interpolated in one pass:
    ``h``, ``L_g V = grad V . g`` and ``L_f V + min_w grad V . E w`` at every
    grid node (a continuous function of ``x``, so its interpolant converges
    with the grid like ``V``'s). The QP ``min 1/2 ||u - u_ref||^2`` s.t.
    ``-L_g V u <= L_f V + min_w(...) + alpha h`` and the box is solved exactly.
    """

    def __init__(
        self,
        spec: SafetySpec,
        table: ValueTable | str | Path,
        alpha: float | None = None,
        margin: float = 0.0,
        robust: bool = True,
    ) -> None:
        from wrappers.qp import exact_solver_for

        self.spec = spec
        self.table = _as_table(table, spec)
        self.margin = check_range("margin", margin, 0.0)
        self.alpha = check_range(
            "alpha", spec.alpha if alpha is None else alpha, 0.0, low_inclusive=False
        )
        self.robust = bool(robust)
        self._low = np.asarray(spec.action_low, dtype=np.float64)
        self._high = np.asarray(spec.action_high, dtype=np.float64)
        self._low_l, self._high_l = self._low.tolist(), self._high.tolist()
        self.m = self._low.size
        self._solve = exact_solver_for(self.m, 1)
        self._at = self.table.interpolator(self._node_terms())
        self._barrier = hj_barrier(self.table, self.margin)

    def _node_terms(self) -> np.ndarray:
        """``(h, L_g V (m), L_f V + worst disturbance)`` at every node."""
        table, spec = self.table, self.spec
        grads = table.node_gradients()
        shape = table.values.shape
        pts = table.grid_points()
        gr = grads.reshape(-1, grads.shape[-1])
        if spec.vectorized:
            f, g = np.asarray(spec.f(pts)), np.asarray(spec.g(pts))
        else:
            f = np.array([spec.f(p) for p in pts])
            g = np.array([spec.g(p) for p in pts])
        lf = np.einsum("ni,ni->n", gr, f)
        if self.robust and spec.disturbance is not None:
            lf = lf + spec.disturbance.worst_case(gr)
        lg = np.einsum("ni,nij->nj", gr, g)
        h = table.values.reshape(-1).astype(np.float64) - self.margin
        h = h - 0.5 * np.abs(gr) @ table._step
        return np.concatenate([h[:, None], lg, lf[:, None]], axis=1).reshape(shape + (-1,))

    def barrier(self) -> Barrier:
        """The table as a :class:`Barrier` (``h = V - margin - e(x)``), e.g. for a SafetyFilter."""
        return self._barrier

    def filter(self, x: Any, u_ref: Any) -> FilterResult:
        """The CBF-QP on ``h = V - margin - e(x)``; the backup outside the table."""
        t0 = time.perf_counter()
        x = np.asarray(x, dtype=np.float64)
        u = np.asarray(u_ref, dtype=np.float64).reshape(-1)
        if u.shape != (self.m,):
            raise ValueError(f"u_ref must have shape ({self.m},), got {u.shape}")
        xl = x.tolist()
        if not all(map(math.isfinite, xl)):
            return self._fallback(x, u, [math.nan], [], [], t0, "non_finite_state")
        out, inside = self._at(xl)
        terms = out.tolist()
        h = terms[0]
        if not inside:
            return self._fallback(x, u, [h], [], [], t0, "outside_table")
        row = [-v for v in terms[1 : 1 + self.m]]
        rhs = terms[-1] + self.alpha * h
        rows, rhss = [row], [rhs]
        ul = u.tolist()
        if not all(map(math.isfinite, ul)):
            return self._fallback(x, u, [h], rows, rhss, t0, "non_finite_reference")
        low, high = self._low_l, self._high_l
        inside_box = all(lo <= a <= hi for a, lo, hi in zip(ul, low, high))
        if inside_box and sum(g * a for g, a in zip(row, ul)) <= rhs:
            return FilterResult(
                u.copy(), False, True, 0.0, [h], [0.0], "none", time.perf_counter() - t0,
                rows, rhss, self._low, self._high, None, u,
            )  # fmt: skip
        res = self._solve([1.0] * self.m, [-a for a in ul], rows, rhss, low, high)
        if res.status != "optimal":
            return self._fallback(x, u, [h], rows, rhss, t0, "infeasible", feasible=False)
        action = np.minimum(self._high, np.maximum(self._low, np.asarray(res.x, dtype=np.float64)))
        return FilterResult(
            action, True, True, float(np.linalg.norm(action - u)), [h], [0.0], res.backend,
            time.perf_counter() - t0, rows, rhss, self._low, self._high, None, u,
        )  # fmt: skip

    def _fallback(
        self,
        x: np.ndarray,
        u: np.ndarray,
        values: list,
        rows: list,
        rhs: list,
        t0: float,
        reason: str,
        feasible: bool | None = None,
    ) -> FilterResult:
        try:
            action = np.asarray(self.spec.backup(x), dtype=np.float64).reshape(self.m)
        except Exception:  # noqa: BLE001 -- a broken backup must not crash the caller
            action = np.zeros(self.m)
        if not np.isfinite(action).all():
            action = np.zeros(self.m)
        action = np.clip(action, self._low, self._high)
        if feasible is None:
            feasible = reason not in ("outside_table", "non_finite_state")
        finite = bool(np.isfinite(u).all())
        corr = float(np.linalg.norm(action - u)) if finite else math.nan
        return FilterResult(
            action, True, feasible, corr, values, [0.0], "backup", time.perf_counter() - t0,
            rows, rhs, self._low, self._high, reason, u,
        )  # fmt: skip


# ---------------------------------------------------------------------- registry factories
_LOADED: dict[tuple[str, float], ValueTable] = {}


def _cached_load(path: Path) -> ValueTable:
    key = (str(path.resolve()), path.stat().st_mtime)
    if key not in _LOADED:
        _LOADED[key] = ValueTable.load(path)
    return _LOADED[key]


def resolve_table(spec: SafetySpec, table: Any = None, problem: str | None = None) -> ValueTable:
    """The table for ``spec``: ``table`` (a ValueTable or path), else the spec's reference.

    A table from a path or the spec's reference must have been computed for the
    spec's parameters (``spec.value_tables``): a differing parameter is an error
    that names it and gives the command to recompute.
    """
    from safe_envs.errors import check_choice
    from wrappers.hj.table import check_parameters

    refs = {ref.problem: ref for ref in spec.value_tables}
    if isinstance(table, ValueTable):
        return table
    if table is None:
        if not refs:
            raise ConfigurationError(
                "this plant's spec names no HJ value table (spec.value_tables is empty); pass "
                "table=PATH (the env decides which tables it knows, e.g. only for fixed layouts)"
            )
        name = check_choice("problem", problem, list(refs)) if problem else next(iter(refs))
        ref = refs[name]
        path = Path(ref.path)
        if not path.exists():
            raise ConfigurationError(
                f"no value table at {path} for {name}; compute it with: {ref.recompute}"
            )
    else:
        path = Path(table)
        if not path.exists():
            raise ConfigurationError(f"no value table at {path}")
    loaded = _cached_load(path)
    match = refs.get(loaded.problem)
    if match is not None:
        check_parameters(loaded.params, match.params, loaded.problem, match.recompute)
    elif refs:
        raise ConfigurationError(
            f"{path} holds a {loaded.problem} table; this plant knows {', '.join(refs)}"
        )
    return loaded


def hj_filter(
    spec: SafetySpec, table: Any = None, problem: str | None = None, **options: Any
) -> HJSwitchFilter:
    """Factory for ``shield="hj"``: the least-restrictive switch (eq. 9.52)."""
    return HJSwitchFilter(spec, resolve_table(spec, table, problem), **options)


def hj_cbf_filter(
    spec: SafetySpec, table: Any = None, problem: str | None = None, **options: Any
) -> HJBarrierFilter:
    """Factory for ``shield="hj_cbf"``: the value function as a barrier in the QP."""
    return HJBarrierFilter(spec, resolve_table(spec, table, problem), **options)
