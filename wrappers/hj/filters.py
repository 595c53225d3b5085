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
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from safe_envs.errors import (
    ConfigurationError,
    ConfigurationTypeError,
    check_bool,
    check_range,
    strict_keywords,
)
from safe_envs.spec import SafetySpec
from wrappers.filter import FilterResult
from wrappers.hj.table import ValueTable, check_control_period
from wrappers.qp import QPProblem, bounded_reference, select_backends, solve

__all__ = [
    "HJBarrierFilter",
    "HJSwitchFilter",
    "check_hj_cbf_options",
    "check_hj_options",
    "hj_cbf_filter",
    "hj_filter",
    "resolve_table",
]


def _check_table(table: Any) -> None:
    """``table`` is ``None``, a :class:`ValueTable` or the path of an existing file."""
    if table is None or isinstance(table, ValueTable):
        return
    if not isinstance(table, str | Path):
        raise ConfigurationTypeError(
            f"table must be a ValueTable or a path, got {type(table).__name__}"
        )
    if not Path(table).is_file():
        reason = "is a folder" if Path(table).is_dir() else "does not exist"
        raise ConfigurationError(
            f"table={str(table)!r} {reason}: give a value table file (python -m wrappers.hj "
            "compute writes one)"
        )


def _check_table_options(options: Mapping[str, Any]) -> dict[str, Any]:
    """Check ``table`` and ``problem``; the other options."""
    rest = dict(options)
    _check_table(rest.pop("table", None))
    problem = rest.pop("problem", None)
    if problem is not None and not isinstance(problem, str):
        raise ConfigurationTypeError(
            f"problem must be a reachability problem's name, got {type(problem).__name__}"
        )
    return rest


def check_hj_options(options: Mapping[str, Any]) -> None:
    """Check the values of the ``hj`` shield's options that need no spec.

    Raises:
        ConfigurationError: a table path that is no file, a negative ``threshold``, ...
    """
    rest = _check_table_options(options)
    if "threshold" in rest:
        check_range("threshold", rest["threshold"], 0.0)
    if "sampled_data" in rest:
        check_bool("sampled_data", rest["sampled_data"])


def check_hj_cbf_options(options: Mapping[str, Any]) -> None:
    """Check the values of the ``hj_cbf`` shield's options that need no spec.

    Raises:
        ConfigurationError: a table path that is no file, a non-positive ``alpha``, ...
    """
    rest = _check_table_options(options)
    if rest.get("alpha") is not None:
        check_range("alpha", rest["alpha"], 0.0, low_inclusive=False)
    if "margin" in rest:
        check_range("margin", rest["margin"], 0.0)
    if "robust" in rest:
        check_bool("robust", rest["robust"])


def _as_table(table: ValueTable | str | Path, spec: SafetySpec) -> ValueTable:
    if isinstance(table, str | Path):
        table = ValueTable.load(table)
    if not isinstance(table, ValueTable):
        raise ConfigurationTypeError(
            f"table must be a ValueTable or a path, got {type(table).__name__}"
        )
    n = len(np.asarray(spec.probe_state)) if spec.probe_state is not None else table.values.ndim
    if table.values.ndim != n:
        raise ConfigurationError(
            f"the {table.problem} table is {table.values.ndim}-D, the spec's state has {n} entries"
        )
    return table


class _TableFilter:
    """What both HJ filters share: the table, the action box, input checks, the backup."""

    backend = "hj"

    def __init__(self, spec: SafetySpec, table: ValueTable | str | Path) -> None:
        self.spec = spec
        self.table = _as_table(table, spec)
        check_control_period(self.table.params, spec.dt, self.table.problem)
        self._low = np.asarray(spec.action_low, dtype=np.float64)
        self._high = np.asarray(spec.action_high, dtype=np.float64)
        self._low_l, self._high_l = self._low.tolist(), self._high.tolist()
        self.m = self._low.size

    def _model_on_grid(self) -> tuple[np.ndarray, np.ndarray]:
        """``f`` and ``g`` at every grid node, shapes ``(N, n)`` and ``(N, n, m)`` (C order)."""
        pts = self.table.grid_points()
        if self.spec.vectorized:
            return np.asarray(self.spec.f(pts)), np.asarray(self.spec.g(pts))
        return (np.array([self.spec.f(p) for p in pts]), np.array([self.spec.g(p) for p in pts]))

    def _inputs(self, x: Any, u_ref: Any) -> tuple[np.ndarray, np.ndarray, list, list]:
        """``x`` and ``u_ref`` as float64 arrays and lists; a wrong shape raises."""
        x = np.asarray(x, dtype=np.float64)
        u = np.asarray(u_ref, dtype=np.float64).reshape(-1)
        if u.shape != (self.m,):
            raise ValueError(f"u_ref must have shape ({self.m},), got {u.shape}")
        return x, u, x.tolist(), u.tolist()

    def _result(
        self,
        u: np.ndarray,
        action: np.ndarray,
        values: list,
        t0: float,
        fallback: str | None,
        rows: list | None = None,
        rhs: list | None = None,
        feasible: bool = True,
        backend: str | None = None,
        message: str = "",
    ) -> FilterResult:
        diff = (action - u).tolist()
        finite = all(map(math.isfinite, diff))
        corr = math.hypot(*diff) if finite else math.nan
        return FilterResult(
            action=action,
            intervened=(not finite) or corr > 0.0,
            feasible=feasible,
            correction_norm=corr,
            values=values,
            slack=[0.0],
            backend=backend or self.backend,
            solve_time=time.perf_counter() - t0,
            rows=rows or [],
            rhs=rhs or [],
            action_low=self._low,
            action_high=self._high,
            fallback=fallback,
            proposed=u,
            message=message,
        )

    def _backup(
        self,
        x: np.ndarray,
        u: np.ndarray,
        values: list,
        t0: float,
        reason: str,
        rows: list | None = None,
        rhs: list | None = None,
        message: str = "",
    ) -> FilterResult:
        """The spec's backup action (zero if it fails or is not finite), clipped, reported."""
        try:
            action = np.asarray(self.spec.backup(x), dtype=np.float64).reshape(self.m)
        except Exception:  # noqa: BLE001 -- a broken backup must not crash the caller
            action = np.zeros(self.m)
        if not np.isfinite(action).all():
            action = np.zeros(self.m)
        action = np.clip(action, self._low, self._high)
        feasible = reason not in ("outside_table", "non_finite_state", "infeasible")
        if feasible and rows:  # the rows are fine, the input was not: does the backup meet them?
            act = action.tolist()
            feasible = all(
                sum(g * a for g, a in zip(row, act, strict=True)) <= bj
                for row, bj in zip(rows, rhs or [], strict=True)
            )
        return self._result(u, action, values, t0, reason, rows, rhs, feasible, "backup", message)


class HJSwitchFilter(_TableFilter):
    """The least-restrictive HJ safety filter of eq. 9.52 (see the module docstring).

    Args:
        spec: the plant's specification (dynamics, action box, disturbance, backup).
        table: the value table (or its path); ``V >= 0`` certified.
        threshold: ``epsilon_BRAT`` of eq. 9.52, in the value's units (``>= 0``).
        sampled_data: add the one-period term ``dt * R(x)`` to the switching level.

    One interpolation per call gives ``V``, ``grad V . g`` (for eq. 9.49) and the
    switching level ``eps(x)``, all prepared as node data at construction.
    """

    backend = "hj_switch"

    @strict_keywords
    def __init__(
        self,
        spec: SafetySpec,
        table: ValueTable | str | Path,
        threshold: float = 0.0,
        sampled_data: bool = True,
    ) -> None:
        super().__init__(spec, table)
        self.threshold = check_range("threshold", threshold, 0.0)
        self.sampled_data = check_bool("sampled_data", sampled_data)
        shape = self.table.values.shape
        grads = self.table.node_gradients().reshape(-1, len(shape))
        f, g = self._model_on_grid()
        level = self.threshold + 0.5 * np.abs(grads) @ self.table.steps
        if self.sampled_data:  # dt * sum_i |dV/dx_i| max_{u,w} |xdot_i|
            u_span = np.maximum(np.abs(self._low), np.abs(self._high))
            dist = spec.disturbance
            w_abs = (
                np.abs(dist.matrix) @ np.maximum(np.abs(dist.low), np.abs(dist.high))
                if dist is not None
                else 0.0
            )
            speed = np.abs(f) + np.abs(g) @ u_span + w_abs
            level = level + spec.dt * np.einsum("ni,ni->n", np.abs(grads), speed)
        lg = np.einsum("ni,nij->nj", grads, g)
        values = self.table.values.reshape(-1, 1).astype(np.float64)
        channels = np.concatenate([values, lg, level[:, None]], axis=1)
        self._at = self.table.interpolator(channels.reshape(shape + (-1,)))

    def filter(self, x: Any, u_ref: Any) -> FilterResult:
        """``u_ref`` inside the certified set's interior, the optimal safe control near its edge.

        ``u_ref`` outside the action box is clipped to it (as the plant would).
        """
        t0 = time.perf_counter()
        x, u, xl, ul = self._inputs(x, u_ref)
        if not all(map(math.isfinite, xl)):
            return self._backup(x, u, [math.nan], t0, "non_finite_state")
        out, inside = self._at(xl)
        value = float(out[0])
        if not inside:
            return self._backup(x, u, [value], t0, "outside_table")
        finite = all(map(math.isfinite, ul))
        clipped = (
            [min(max(a, lo), hi) for a, lo, hi in zip(ul, self._low_l, self._high_l)]
            if finite
            else [0.0] * self.m
        )
        if finite and value >= out[-1]:
            if clipped == ul:  # the common case: pass u_ref through untouched
                return FilterResult(
                    action=u.copy(),
                    intervened=False,
                    feasible=True,
                    correction_norm=0.0,
                    values=[value],
                    slack=[0.0],
                    backend=self.backend,
                    solve_time=time.perf_counter() - t0,
                    rows=[],
                    rhs=[],
                    action_low=self._low,
                    action_high=self._high,
                    proposed=u,
                )
            return self._result(u, np.array(clipped), [value], t0, None)
        # eq. 9.49 for a box: bang-bang on the sign of (interpolated) grad V . g(x)
        action = np.array(
            [
                hi if c > 0.0 else lo if c < 0.0 else a
                for c, lo, hi, a in zip(out[1:-1].tolist(), self._low_l, self._high_l, clipped)
            ]
        )
        return self._result(u, action, [value], t0, None if finite else "non_finite_reference")


class HJBarrierFilter(_TableFilter):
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

    backend = "hj_cbf"

    @strict_keywords
    def __init__(
        self,
        spec: SafetySpec,
        table: ValueTable | str | Path,
        alpha: float | None = None,
        margin: float = 0.0,
        robust: bool = True,
    ) -> None:
        super().__init__(spec, table)
        self.margin = check_range("margin", margin, 0.0)
        self.alpha = check_range(
            "alpha", spec.alpha if alpha is None else alpha, 0.0, low_inclusive=False
        )
        self.robust = check_bool("robust", robust)
        self._backends = select_backends("auto", self.m, 1)
        shape = self.table.values.shape
        grads = self.table.node_gradients().reshape(-1, len(shape))
        f, g = self._model_on_grid()
        lf = np.einsum("ni,ni->n", grads, f)
        if self.robust and spec.disturbance is not None:
            lf = lf + spec.disturbance.worst_case(grads)
        lg = np.einsum("ni,nij->nj", grads, g)
        h = self.table.values.reshape(-1).astype(np.float64) - self.margin
        h = h - 0.5 * np.abs(grads) @ self.table.steps
        terms = np.concatenate([h[:, None], lg, lf[:, None]], axis=1)
        self._at = self.table.interpolator(terms.reshape(shape + (-1,)))

    def filter(self, x: Any, u_ref: Any) -> FilterResult:
        """The CBF-QP on ``h = V - margin - e(x)``; the backup outside the table."""
        t0 = time.perf_counter()
        x, u, xl, ul = self._inputs(x, u_ref)
        if not all(map(math.isfinite, xl)):
            return self._backup(x, u, [math.nan], t0, "non_finite_state")
        out, inside = self._at(xl)
        terms = out.tolist()
        h = terms[0]
        if not inside:
            return self._backup(x, u, [h], t0, "outside_table")
        row = [-v for v in terms[1 : 1 + self.m]]
        rhs = terms[-1] + self.alpha * h
        rows, rhss = [row], [rhs]
        if not all(map(math.isfinite, ul)):
            return self._backup(x, u, [h], t0, "non_finite_reference", rows, rhss)
        low, high = self._low_l, self._high_l
        inside_box = all(lo <= a <= hi for a, lo, hi in zip(ul, low, high))
        if inside_box and sum(g * a for g, a in zip(row, ul)) <= rhs:
            return FilterResult(
                action=u.copy(),
                intervened=False,
                feasible=True,
                correction_norm=0.0,
                values=[h],
                slack=[0.0],
                backend="none",
                solve_time=time.perf_counter() - t0,
                rows=rows,
                rhs=rhss,
                action_low=self._low,
                action_high=self._high,
                proposed=u,
            )
        ref, rescaled = (ul, False) if self.m == 1 else bounded_reference(ul, low, high)
        problem = QPProblem([1.0] * self.m, [-a for a in ref], rows, rhss, low, high)
        res = solve(problem, self._backends)  # the package's one checked QP boundary
        if res.status == "failed":
            return self._backup(x, u, [h], t0, "solver_failure", rows, rhss, res.message)
        if res.status != "optimal":
            return self._backup(x, u, [h], t0, "infeasible", rows, rhss, res.message)
        fallback = "rescaled_reference" if rescaled else None
        action: np.ndarray = res.x  # type: ignore[assignment]  # checked: optimal carries x
        return self._result(u, action, [h], t0, fallback, rows, rhss, backend=res.backend)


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
