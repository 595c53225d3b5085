"""The safety specification: the model a shield needs, in one small module.

Every environment of this package exposes ``env.unwrapped.safety``, a frozen
:class:`SafetySpec`. A user with an environment of their own writes one and gets
every shield in ``wrappers/`` for free: nothing there knows any env by name.

The model is the chapter's control-affine system with a bounded additive
disturbance (eq. 9.1 and 9.3)::

    xdot = f(x) + g(x) u + E w,      u in [action_low, action_high],  w in [w_low, w_high]

with ``g`` in the units of the env's action, so a shield works on env actions
directly. Safety is a family of continuously differentiable functions ``h_j``
and the safe set is their joint super-level set (eq. 9.4)::

    C = {x : h_j(x) >= 0 for every j}.

Two families are declared:

* ``constraints`` say what *unsafe* means: the env charges ``info["cost"] = 1``
  on a step whose resulting state has some ``h_j < 0``;
* ``barriers`` are *certified* zeroing control barrier functions (Definition
  9.7): the intersection ``S`` of their super-level sets lies inside the
  constraint set (or, for high-order barriers ``psi = cdot + k c`` built on
  constraints ``c`` of relative degree two, ``S`` is that intersection with the
  constraint set, which ``psi >= 0`` keeps invariant: ``cdot >= -k c``), and
  for every ``x`` in ``S`` some admissible action satisfies
  every barrier condition (eq. 9.31) jointly against the worst-case
  disturbance, for the linear class-K gain ``alpha`` the spec declares (and any
  larger one)::

      grad h_j(x) . (f(x) + g(x) u) + min_w grad h_j(x) . E w >= -alpha h_j(x).

  Each barrier also carries ``rate_bound(x, dt)``, the constant the
  sampled-data margin of the safety filter is derived from (see
  :class:`Barrier`).

Conventions: every callable takes a state of shape ``(n,)`` and returns a new
array (never a view of internal memory). When ``vectorized=True`` the callables
also broadcast over leading axes (``x`` of shape ``(N, n)``), which the batched
filter uses.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from safe_envs.enclosure import Enclosures
from safe_envs.errors import SpecificationError

Array = NDArray[np.float64]

__all__ = ["Array", "Barrier", "BarrierTerms", "Disturbance", "Lyapunov", "SafetySpec"]

#: how closely a declared fast path must agree with the per-row callables at the probe
#: state, relative to the largest magnitude of the compared numbers (the env's compiled
#: passes agree to about 1e-15; a stale one is off by orders of magnitude)
FAST_PATH_RTOL = 1e-9


def _as_vector(name: str, value: Any, size: int | None = None) -> Array:
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim != 1 or (size is not None and arr.shape[0] != size):
        want = f"({size},)" if size is not None else "(k,)"
        raise SpecificationError(f"{name} must have shape {want}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise SpecificationError(f"{name} must be finite, got {arr.tolist()}")
    return arr


@dataclass(frozen=True)
class Disturbance:
    """A declared box bound on an additive disturbance: ``xdot += E w``, ``low <= w <= high``.

    Attributes:
        matrix: ``E``, shape ``(n, p)``: how each disturbance channel enters ``xdot``.
        low: lower bound on ``w``, shape ``(p,)``.
        high: upper bound on ``w``, shape ``(p,)``, ``high >= low``.
        names: a name per channel (for reports).
        units: the channels' units, as text.
    """

    matrix: Array
    low: Array
    high: Array
    names: tuple[str, ...] = ()
    units: str = ""

    def __post_init__(self) -> None:
        matrix = np.atleast_2d(np.asarray(self.matrix, dtype=np.float64))
        low = _as_vector("Disturbance.low", self.low, matrix.shape[1])
        high = _as_vector("Disturbance.high", self.high, matrix.shape[1])
        if np.any(high < low):
            raise SpecificationError(
                f"Disturbance.high must be >= low elementwise, got low={low}, high={high}"
            )
        object.__setattr__(self, "matrix", matrix)
        object.__setattr__(self, "low", low)
        object.__setattr__(self, "high", high)
        matrix.setflags(write=False)
        low.setflags(write=False)
        high.setflags(write=False)

    def worst_case(self, grad: Array) -> Array:
        """``min_{low <= w <= high} grad . E w``: the disturbance's worst effect on ``hdot``.

        For a box the minimum is separable: ``sum_i min(c_i low_i, c_i high_i)``
        with ``c = E^T grad``. Broadcasts over leading axes of ``grad``.
        """
        c = self._project(grad)
        worst = np.minimum(c * self.low, c * self.high)
        return worst[..., 0] if worst.shape[-1] == 1 else worst @ np.ones(worst.shape[-1])

    def _project(self, grad: Array) -> Array:
        """``E^T grad`` for ``grad`` of shape ``(..., n)`` as one 2-D product (fast for batches)."""
        grad = np.asarray(grad, dtype=np.float64)
        n, p = self.matrix.shape
        return (grad.reshape(-1, n) @ self.matrix).reshape(grad.shape[:-1] + (p,))

    def argworst(self, grad: Array) -> Array:
        """The disturbance ``w`` in the box that attains :meth:`worst_case`."""
        return np.where(self._project(grad) > 0.0, self.low, self.high)


class BarrierTerms(NamedTuple):
    """Everything a CBF condition needs about the barriers at one state.

    For barriers ``j = 1..k`` and ``m`` action dimensions: plain floats in lists are
    fastest for a few barriers; with many (``wrappers.filter.SCREEN_MIN_ROWS`` or more),
    float64 arrays of shapes ``(k,)`` and ``(k, m)``, which the filter reads without
    conversion.

    Attributes:
        values: ``h_j(x)``.
        drift: ``L_f h_j(x) = grad h_j . f(x)``.
        input: ``L_g h_j(x) = grad h_j . g(x)``, ``k`` rows of ``m``.
        disturbance: ``min_w grad h_j . E w`` (``<= 0``; zeros without a disturbance).
        rate_bound: ``M_j(x, dt)`` of :class:`Barrier` (``nan`` where unknown).
    """

    values: Sequence[float] | Array
    drift: Sequence[float] | Array
    input: Sequence[Sequence[float]] | Array
    disturbance: Sequence[float] | Array
    rate_bound: Sequence[float] | Array


@dataclass(frozen=True)
class Barrier:
    """A named barrier function ``h`` with its analytic gradient.

    Attributes:
        name: short identifier, e.g. ``"obstacle_0"`` or ``"headway"``.
        h: ``h(x) -> float``; the safe set is ``{h >= 0}`` (eq. 9.4).
        grad: ``grad(x) -> (n,)``, the analytic gradient ``dh/dx`` (tested against
            finite differences for every barrier the package ships).
        rate_bound: ``rate_bound(x, dt) -> M >= 0``, a bound on how fast the
            barrier rate can fall within one control period that starts at
            ``x``: for every fixed admissible ``u`` and ``w`` and every
            admissible trajectory ``x(s)``, ``0 <= s <= dt``, from ``x`` (under
            ``u`` and any admissible disturbance signal),
            ``d/ds [grad h(x(s)) . (f(x(s)) + g(x(s)) u + E w)] >= -M``.
            The safety filter's sampled-data margin is ``M dt / 2``. ``None``
            when unknown (the filter then refuses ``sampled_data=True``).
        description: one line for documentation and reports.
    """

    name: str
    h: Callable[[Array], Any]
    grad: Callable[[Array], Array]
    rate_bound: Callable[[Array, float], Any] | None = None
    description: str = ""


@dataclass(frozen=True)
class Lyapunov:
    """A candidate control Lyapunov function for the env's task (chapter 9.3.3).

    ``V(x) >= 0`` vanishes on the task's goal (the desired speed, the target);
    the CLF controllers of ``wrappers.clf`` drive ``V`` down with
    ``L_f V + L_g V u <= -gamma(V)`` (eq. 9.22-9.24).

    Attributes:
        name: short identifier.
        V: ``V(x) -> float``.
        grad: ``grad(x) -> (n,)``, the analytic gradient (tested against finite differences).
        description: one line for documentation and reports.
    """

    name: str
    V: Callable[[Array], Any]  # the chapter's symbol
    grad: Callable[[Array], Array]
    description: str = ""


@dataclass(frozen=True)
class ValueTableRef:
    """Where an HJ value table for this plant lives and what it must have been computed for.

    Attributes:
        problem: the problem's name (e.g. ``"cruise_headway_brt"``).
        path: the table file (a shipped one, or one the user computed).
        params: the plant parameters the table must match (checked on load).
        recompute: the command that computes a table for these parameters.
    """

    problem: str
    path: str
    params: dict[str, Any]
    recompute: str


#: the entry after ``out`` when ``fused_terms_kernel`` is checked: a write past the end changes it
_KERNEL_GUARD = -3.0517578125e-300
#: the parts of ``fused_terms`` (and of ``fused_terms_flat``, cut), in their order
_FUSED_PARTS = ("values", "L_f h", "L_g h", "worst cases", "rate bounds")


def _compare_fast_path(name: str, part: str, got: Any, want: Any) -> None:
    """Raise unless fast path ``name``'s ``part`` is the spec's own rows, to ``FAST_PATH_RTOL``."""
    want = np.asarray(want, dtype=np.float64)
    got = np.asarray(got, dtype=np.float64)
    if got.shape != want.shape:
        raise SpecificationError(
            f"SafetySpec.{name}(x): {part} of shape {got.shape}, the spec's rows give {want.shape}"
        )
    known = np.isfinite(want)  # (no rate_bound: nothing to compare)
    scale = max(1.0, float(np.max(np.abs(want[known]), initial=0.0)))
    if not np.all(np.abs(got[known] - want[known]) <= FAST_PATH_RTOL * scale):
        raise SpecificationError(
            f"SafetySpec.{name}(x) disagrees with the spec's own rows at the probe "
            f"state: {part} {np.round(got, 12).tolist()} against "
            f"{np.round(want, 12).tolist()} from each row's h, grad and rate_bound "
            f"(a fast path left over from other barriers? dataclasses.replace(spec, "
            f"barriers=...) must also replace or clear {name})"
        )


@dataclass(frozen=True)
class SafetySpec:
    """The control-affine model and safe set of one episode (see the module docstring).

    Attributes:
        f: drift ``f(x) -> (n,)`` in state units per second.
        g: input matrix ``g(x) -> (n, m)`` in state units per second per action unit.
        dt: control period in seconds; actions are held constant (zero-order hold).
        action_low: lower action bounds, shape ``(m,)``.
        action_high: upper action bounds, shape ``(m,)``.
        constraints: what the env charges as cost (``info["cost"]``).
        barriers: certified control barrier functions for the shields.
        backup: ``backup(x) -> (m,)``, an admissible action that keeps the
            certified set invariant (full braking, zero joint velocity, ...).
        disturbance: the declared disturbance bound, or ``None``.
        alpha: the linear class-K gain for which ``barriers`` are certified.
        probe_state: a state inside the certified set used to validate shapes.
        state_names: a name per state coordinate.
        action_names: a name per action coordinate.
        units: free text stating the units of state and action.
        vectorized: whether every callable broadcasts over leading axes.
        stacked_barriers: optional fast path ``x -> (values (k,), grads (k, n))``
            returning all barriers at once (the batched filters use it).
        stacked_constraints: optional fast path ``x -> (len(constraints),)``, every
            constraint function at one state at once (:meth:`constraint_values` and
            :meth:`is_safe` use it for one state; must equal the per-constraint ``h``).
        fused_terms: optional fast path ``x -> BarrierTerms`` computing every term of
            the barrier conditions in one pass (the single-state filter's hot path);
            must agree with :meth:`barrier_terms`'s generic composition (tested).
        fused_terms_flat: optional fast path ``x -> (k (4 + m),) float64 array``, the
            numbers of ``fused_terms`` laid out flat: the values, ``L_f h``, ``L_g h``
            (row-major, ``k`` rows of ``m``), the worst cases and the rate bounds: one
            array that compiled code reads as it is, so a shield can build its rows,
            check the proposal against them and (with one input) solve them in one
            compiled pass, or, with many rows, assemble and screen them in place,
            without a conversion in between. A ``vectorized`` spec's takes a
            batch ``(N, n)`` too and returns ``(N, k (4 + m))``, each row the single
            state's numbers (the one-input ``filter_batch`` then decides every state
            as ``filter`` does). Must hold exactly the numbers ``fused_terms``
            returns (tested).
        fused_terms_kernel: optional compiled form of ``fused_terms_flat`` at one
            state, ``(kernel, args)``: ``kernel(x, *args, out)`` writes
            ``fused_terms_flat(x)`` into ``out`` (a float64 array of ``k (4 + m)``)
            and returns nothing. The single-state filter then calls it into a buffer
            of its own (no allocation and no Python between the filter and the
            compiled terms). ``args`` (arrays or numbers) must give the numbers the
            spec's other callables give for as long as the spec is in use (the cruise
            spec's: its constants, fixed for the env's life). Used and checked only
            together with ``fused_terms_flat`` and ``probe_state``: there its numbers
            must equal ``fused_terms_flat``'s to the bit.
        lyapunov: optional task CLF, used by the CLF and CLF-CBF controllers.
        value_tables: HJ value tables known for this plant, by problem name (the
            first is the default of the ``hj`` shields); see :class:`ValueTableRef`.
        uncertified: why this configuration lies outside the env's certified
            parameter region (one line per reason); empty when certified. An env
            builds such a spec only when the user passed ``allow_uncertified=True``,
            and every shield reports it (``info["shield"]["uncertified"]``).
        state_box: ``(low, high)``, a box of states that holds the part of the
            certified set the certificate covers (angles over one period, speeds up
            to the largest reachable one, gaps up to where every barrier condition is
            slack); ``python -m wrappers.certify`` samples it. ``None``: unknown.
        enclosures: optional interval enclosures of the rows' terms over boxes of
            states (:class:`~safe_envs.enclosure.Enclosures`): with them and a
            ``state_box``, ``python -m wrappers.certify --prove`` proves the
            certificate by branch-and-bound; without them it is only sampled.

    Every fast path (``stacked_barriers``, ``stacked_constraints``, ``fused_terms``,
    ``fused_terms_flat``) is checked at ``probe_state`` against the rows' own ``h``,
    ``grad`` and ``rate_bound`` (to ``FAST_PATH_RTOL`` of their scale): one left over
    from other barriers, say after ``dataclasses.replace(spec, barriers=...)``, is
    refused with a :class:`~safe_envs.errors.SpecificationError` naming it (replace
    or clear it too).
    """

    f: Callable[[Array], Array]
    g: Callable[[Array], Array]
    dt: float
    action_low: Array
    action_high: Array
    constraints: tuple[Barrier, ...]
    barriers: tuple[Barrier, ...]
    backup: Callable[[Array], Array]
    disturbance: Disturbance | None = None
    alpha: float = 1.0
    probe_state: Array | None = None
    state_names: tuple[str, ...] = ()
    action_names: tuple[str, ...] = ()
    units: str = ""
    vectorized: bool = False
    stacked_barriers: Callable[[Array], tuple[Array, Array]] | None = field(
        default=None, repr=False
    )
    stacked_constraints: Callable[[Array], Array] | None = field(default=None, repr=False)
    fused_terms: Callable[[Array], BarrierTerms] | None = field(default=None, repr=False)
    fused_terms_flat: Callable[[Array], Array] | None = field(default=None, repr=False)
    fused_terms_kernel: tuple[Callable[..., None], tuple[Any, ...]] | None = field(
        default=None, repr=False
    )
    lyapunov: Lyapunov | None = None
    value_tables: tuple[ValueTableRef, ...] = ()
    uncertified: tuple[str, ...] = ()
    state_box: tuple[Array, Array] | None = None
    enclosures: Enclosures | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise SpecificationError(
                f"SafetySpec.dt must be a positive finite number, got {self.dt}"
            )
        if not (np.isfinite(self.alpha) and self.alpha > 0):
            raise SpecificationError(f"SafetySpec.alpha must be positive, got {self.alpha}")
        low = _as_vector("SafetySpec.action_low", self.action_low)
        high = _as_vector("SafetySpec.action_high", self.action_high, low.shape[0])
        if np.any(high < low):
            raise SpecificationError(
                f"SafetySpec.action_high must be >= action_low, got {low} and {high}"
            )
        low.setflags(write=False)
        high.setflags(write=False)
        object.__setattr__(self, "action_low", low)
        object.__setattr__(self, "action_high", high)
        object.__setattr__(self, "constraints", tuple(self.constraints))
        object.__setattr__(self, "barriers", tuple(self.barriers))
        object.__setattr__(self, "uncertified", tuple(str(r) for r in self.uncertified))
        if self.state_box is not None:
            box_low = _as_vector("SafetySpec.state_box[0]", self.state_box[0])
            box_high = _as_vector("SafetySpec.state_box[1]", self.state_box[1], box_low.shape[0])
            if np.any(box_high < box_low):
                raise SpecificationError(
                    f"SafetySpec.state_box must have high >= low, got {box_low} and {box_high}"
                )
            box_low.setflags(write=False)
            box_high.setflags(write=False)
            object.__setattr__(self, "state_box", (box_low, box_high))
        if not self.barriers:
            raise SpecificationError("SafetySpec.barriers must name at least one barrier")
        if self.probe_state is not None:
            self._validate_at(np.asarray(self.probe_state, dtype=np.float64))

    @property
    def certified(self) -> bool:
        """Whether the configuration lies in the env's certified region (no ``uncertified``)."""
        return not self.uncertified

    @property
    def state_dim(self) -> int:
        """``n``, the state dimension (from the probe state or ``g``)."""
        if self.probe_state is not None:
            return int(np.asarray(self.probe_state).shape[-1])
        raise SpecificationError("state_dim is unknown: the spec has no probe_state")

    @property
    def action_dim(self) -> int:
        """``m``, the action dimension."""
        return int(self.action_low.shape[0])

    def _validate_at(self, x: Array) -> None:
        n = x.shape[0]
        m = self.action_dim
        fx = np.asarray(self.f(x))
        gx = np.asarray(self.g(x))
        if fx.shape != (n,):
            raise SpecificationError(f"f(x) must have shape ({n},), got {fx.shape}")
        if gx.shape != (n, m):
            raise SpecificationError(f"g(x) must have shape ({n}, {m}), got {gx.shape}")
        if self.disturbance is not None and self.disturbance.matrix.shape[0] != n:
            raise SpecificationError(
                f"disturbance.matrix must have {n} rows, got {self.disturbance.matrix.shape}"
            )
        ub = np.asarray(self.backup(x))
        if ub.shape != (m,):
            raise SpecificationError(f"backup(x) must have shape ({m},), got {ub.shape}")
        own_h, own_grads = [], []
        for b in self.barriers + self.constraints:
            gr = np.asarray(b.grad(x))
            if gr.shape != (n,):
                raise SpecificationError(
                    f"barrier {b.name!r}: grad(x) must have shape ({n},), got {gr.shape}"
                )
            hv = b.h(x)
            if np.ndim(hv) != 0:
                raise SpecificationError(f"barrier {b.name!r}: h(x) must be a scalar")
            own_h.append(float(hv))
            own_grads.append(gr.astype(np.float64))
        self._check_fast_paths(x, fx, gx, own_h, own_grads)

    def _check_fast_paths(
        self, x: Array, fx: Array, gx: Array, own_h: list[float], own_grads: list[Array]
    ) -> None:
        """Each declared fast path against the per-row callables at the probe state.

        A fast path states the same numbers as the barriers' and constraints' own ``h``,
        ``grad`` and ``rate_bound`` (to ``FAST_PATH_RTOL`` of their scale): one that
        does not, say left over from other barriers after ``dataclasses.replace(spec,
        barriers=...)``, would have the filter enforce rows nobody declared.
        """
        own = self._own_terms(x, fx, gx, own_h, own_grads)
        declared = self._declared_terms(x)
        for name, parts in declared:
            for part, got in parts.items():
                _compare_fast_path(name, part, got, own[part])

    def _own_terms(
        self, x: Array, fx: Array, gx: Array, own_h: list[float], own_grads: list[Array]
    ) -> dict[str, Array]:
        """The numbers a fast path restates, by part, from each row's own callables at ``x``."""
        k = len(self.barriers)
        h = np.array(own_h[:k])
        grads = np.array(own_grads[:k]).reshape(k, x.shape[0])
        worst = self.disturbance.worst_case(grads) if self.disturbance is not None else np.zeros(k)
        rates = np.array(
            [
                float(b.rate_bound(x, self.dt)) if b.rate_bound is not None else math.nan
                for b in self.barriers
            ]
        )
        return {
            "values": h, "L_f h": grads @ fx, "L_g h": (grads @ gx).reshape(-1),
            "worst cases": np.asarray(worst, dtype=np.float64), "rate bounds": rates,
            "gradients": grads, "constraint values": np.array(own_h[k:]),
        }  # fmt: skip

    def _declared_terms(self, x: Array) -> list[tuple[str, dict[str, Array]]]:
        """``(name, parts)`` of each declared fast path at ``x``, its shapes checked."""
        k, m = len(self.barriers), self.action_dim
        declared: list[tuple[str, dict[str, Array]]] = []
        if self.stacked_barriers is not None:
            values, stacked_grads = self.stacked_barriers(x)
            if np.shape(values) != (k,) or np.shape(stacked_grads) != (k, x.shape[0]):
                raise SpecificationError(
                    f"stacked_barriers(x) must return shapes ({k},) and ({k}, {x.shape[0]}), "
                    f"got {np.shape(values)} and {np.shape(stacked_grads)}"
                )
            declared.append(("stacked_barriers", {"values": values, "gradients": stacked_grads}))
        if self.fused_terms is not None:
            terms = self.fused_terms(x)
            parts = [np.asarray(t, dtype=np.float64).reshape(-1) for t in terms]
            declared.append(("fused_terms", dict(zip(_FUSED_PARTS, parts, strict=True))))
        if self.fused_terms_flat is not None:
            flat = np.asarray(self.fused_terms_flat(x), dtype=np.float64)
            if flat.shape != (k * (4 + m),):
                raise SpecificationError(
                    f"fused_terms_flat(x) must return shape ({k * (4 + m)},) for {k} "
                    f"barriers and {m} inputs, got {flat.shape}"
                )
            cuts = np.cumsum([k, k, k * m, k])
            declared.append(
                ("fused_terms_flat", dict(zip(_FUSED_PARTS, np.split(flat, cuts), strict=True)))
            )
            if self.fused_terms_kernel is not None:
                self._check_kernel(x, flat)
        if self.stacked_constraints is not None:
            stacked = np.asarray(self.stacked_constraints(x), dtype=np.float64)
            declared.append(("stacked_constraints", {"constraint values": stacked}))
        return declared

    def _check_kernel(self, x: Array, flat: Array) -> None:
        """``fused_terms_kernel`` writes ``fused_terms_flat``'s numbers at ``x``, to the bit."""
        try:
            kernel, args = self.fused_terms_kernel  # type: ignore[misc]
            args = tuple(args)
        except (TypeError, ValueError):
            raise SpecificationError(
                "SafetySpec.fused_terms_kernel must be a pair (kernel, args), got "
                f"{self.fused_terms_kernel!r}"
            ) from None
        if not callable(kernel):
            raise SpecificationError(f"SafetySpec.fused_terms_kernel: {kernel!r} is not callable")
        object.__setattr__(self, "fused_terms_kernel", (kernel, args))  # (args read once)
        guarded = np.full(flat.size + 1, np.nan)
        guarded[-1] = _KERNEL_GUARD  # past the end: a compiled kernel has no bounds checks
        out = guarded[:-1]
        try:
            kernel(x, *args, out)
        except Exception as error:  # any failure is the declaration's (re-raised)
            raise SpecificationError(
                f"SafetySpec.fused_terms_kernel(x, *args, out) failed at the probe state: "
                f"{type(error).__name__}: {error}"
            ) from error
        if guarded[-1] != _KERNEL_GUARD:
            raise SpecificationError(
                f"SafetySpec.fused_terms_kernel wrote past the end of out ({flat.size} entries)"
            )
        if out.tobytes() != flat.tobytes():
            raise SpecificationError(
                "SafetySpec.fused_terms_kernel disagrees with fused_terms_flat at the probe "
                f"state: {out.tolist()} against {flat.tolist()} (they must be the same "
                "numbers: replace or clear both)"
            )

    # ------------------------------------------------------------------ helpers
    def barrier_values_and_grads(self, x: Array) -> tuple[Array, Array]:
        """All certified barriers at ``x``: values ``(k,)`` and gradients ``(k, n)``.

        For a batch ``x`` of shape ``(N, n)`` (``vectorized`` specs): ``(N, k)`` and ``(N, k, n)``.
        """
        if self.stacked_barriers is not None:
            return self.stacked_barriers(x)
        values = np.stack([np.asarray(b.h(x), dtype=np.float64) for b in self.barriers], axis=-1)
        grads = np.stack([np.asarray(b.grad(x), dtype=np.float64) for b in self.barriers], axis=-2)
        return values, grads

    def barrier_terms(self, x: Array, *, generic: bool = False) -> BarrierTerms:
        """The terms of every barrier condition at ``x`` (``fused_terms`` unless ``generic``)."""
        if self.fused_terms is not None and not generic:
            return self.fused_terms(x)
        values, grads = self.barrier_values_and_grads(x)
        drift = grads @ self.f(x)
        lg = grads @ self.g(x)
        if self.disturbance is not None:
            worst = self.disturbance.worst_case(grads)
        else:
            worst = np.zeros(len(self.barriers))
        rates = [
            float(b.rate_bound(x, self.dt)) if b.rate_bound is not None else math.nan
            for b in self.barriers
        ]
        return BarrierTerms(values.tolist(), drift.tolist(), lg.tolist(), worst.tolist(), rates)

    def constraint_values(self, x: Array) -> Array:
        """Every constraint function at ``x``, shape ``(len(constraints),)``."""
        if self.stacked_constraints is not None and np.ndim(x) == 1:
            return np.asarray(self.stacked_constraints(x), dtype=np.float64)
        return np.array([c.h(x) for c in self.constraints], dtype=np.float64)

    def is_safe(self, x: Array) -> bool:
        """Whether ``x`` satisfies every constraint (what ``info["cost"]`` measures)."""
        return bool(np.all(self.constraint_values(x) >= 0.0))

    def in_certified_set(self, x: Array) -> bool:
        """Whether ``x`` lies in the certified set (every barrier ``>= 0``)."""
        values, _ = self.barrier_values_and_grads(x)
        return bool(np.all(values >= 0.0))

    def robust_barrier_rate(self, x: Array, u: Array) -> Array:
        """Worst-case ``hdot`` of every barrier at ``x`` under action ``u``, shape ``(k,)``.

        ``grad h . (f + g u) + min_w grad h . E w`` (the left side of eq. 9.31
        with the disturbance at its worst case).
        """
        _, grads = self.barrier_values_and_grads(x)
        rate = grads @ (self.f(x) + self.g(x) @ np.asarray(u, dtype=np.float64))
        if self.disturbance is not None:
            rate = rate + self.disturbance.worst_case(grads)
        return np.asarray(rate, dtype=np.float64)

    def clip_action(self, u: Sequence[float] | Array) -> Array:
        """``u`` clipped into the action box."""
        return np.clip(np.asarray(u, dtype=np.float64), self.action_low, self.action_high)
