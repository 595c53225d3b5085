r"""The safety filter itself: :class:`SafetyFilter`, the closest safe action at one state.

At the current state ``x`` and for the policy's proposal ``u_ref`` the filter
solves the CBF-QP (chapter eq. 9.33, zeroing form eq. 9.31 or reciprocal form
eq. 9.29; its rows ``G u <= b`` are written out, robustness, sampled-data margin
and reciprocal gains included, in :mod:`wrappers.filter.rows`)::

    u*(x) = argmin_u  1/2 ||u - u_ref||^2
            s.t.      G(x) u <= b(x),   u_min <= u <= u_max

through the one checked boundary :func:`wrappers.qp.solve`.

**Infeasibility** never raises: ``relax="backup"`` returns the spec's backup
action; ``relax="slack"`` solves the relaxed QP over ``z = (u, s)``::

    min 1/2 ||u - u_ref||^2 + rho/2 ||s||^2   s.t.   G u - s <= b,   s >= 0

Either way ``feasible=False`` and the action is finite and within the bounds. A
non-finite ``u_ref`` or a solver failure also ends at the backup action,
flagged in ``fallback``.

**Every answer is checked** (:func:`wrappers.qp.solve`): finite, inside the
box, every row met to ``wrappers.qp.ROW_TOL``; a rejected answer hands over to
the next backend and then to the fallback, never out as feasible. A proposal
whose clipped point already meets the rows gets that point (the exact
projection, however large the proposal); one further than
``REFERENCE_LIMIT (1 + box width)`` outside the box is pulled back along its
ray first (``fallback="rescaled_reference"``, still a checked answer of the
QP; see :mod:`wrappers.qp`).

**One compiled pass** where the spec offers its terms flat
(``SafetySpec.fused_terms_flat``) and the gain is linear: with one input the
rows, the proposal's test and the interval solve (:func:`_one_input_decision`),
otherwise the rows and the proposal's test (:func:`_rows_met`), in
:mod:`wrappers.filter.kernels`; the same numbers as the general path, to the bit
(tested), which decides whatever the pass leaves undecided.

**Many rows** (``SCREEN_MIN_ROWS`` or more, e.g. a cover of several links by
several obstacles). The rows are built with whole-array operations (the spec's
terms may come as arrays) and screened: a row that no action in the box can
violate (``b_j`` above ``sum_i |G_ji| max(|lo_i|, |hi_i|)`` by a relative
``SCREEN_MARGIN``) cannot change the projection, so the proposal, its clip and
the QP see only the others; the result still reports every row. The exact
solvers then start from the previous answer's active set
(:func:`wrappers.qp.solve_on_active_set`, taken only when the KKT conditions
certify it as the optimum; along a trajectory it rarely changes), else solve from
scratch; a proposal further than one box width outside the box is always solved
from scratch (the two answers differ by rounding of the proposal's size). Both
change the cost, not the answer (tested against the plain path).

**Relative degree.** A barrier with ``L_g h = 0`` everywhere (a position
barrier of a force-controlled plant) leaves the QP nothing to act on; the
filter refuses a spec whose barrier has ``L_g h = 0`` at the probe state and
at every one of ``RELATIVE_DEGREE_PROBES`` states around it (use a
braking-aware barrier, like AdaptiveCruise's, or a high-order CBF;
:func:`wrappers.filter.options.check_relative_degree`).

Many states at once: :meth:`SafetyFilter.filter_batch` (:mod:`wrappers.filter.batch`).
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from safe_envs.errors import (
    ConfigurationError,
    ConfigurationTypeError,
    check_bool,
    check_choice,
    check_range,
    refuse_uncertified,
    strict_keywords,
)
from safe_envs.spec import Barrier, SafetySpec
from wrappers.filter.batch import batch_filter, terms_batch
from wrappers.filter.kernels import _decision_constants, _one_input_decision, _rows_met
from wrappers.filter.options import (
    FORMS,
    RECIPROCALS,
    RELAXATIONS,
    SCREEN_MARGIN,
    SCREEN_MIN_ROWS,
    Form,
    Relax,
    backend_names,
    check_relative_degree,
    resolve_alpha,
    resolve_barriers,
)
from wrappers.filter.results import Array, BatchFilterResult, FilterResult, active_rows
from wrappers.filter.rows import (
    all_finite,
    barrier_gains,
    barrier_rows,
    generic_terms,
    satisfies,
    satisfies_scalar,
    screened_rows,
)
from wrappers.qp import (
    EXACT_MAX_SIZE,
    ExactQP,
    IntervalQP,
    QPProblem,
    QPResult,
    bounded_reference,
    select_backends,
    solve,
    solve_on_active_set,
)

__all__ = ["SafetyFilter"]

# the hot path reads these as module globals
_clock = time.perf_counter
_isfinite = math.isfinite
_ndarray = np.ndarray
_float64 = np.dtype(np.float64)


class SafetyFilter:
    """CBF-QP safety filter for any :class:`~safe_envs.spec.SafetySpec` (see the module docstring).

    Args:
        spec: the plant's safety specification.
        barriers: which barriers to enforce: ``None`` (all of ``spec.barriers``),
            names from ``spec.barriers``/``spec.constraints``, or
            :class:`~safe_envs.spec.Barrier` objects.
        form: ``"zeroing"`` (eq. 9.31) or ``"reciprocal"`` (eq. 9.29).
        reciprocal_barrier: ``"inverse"`` (``B = 1/h``, eq. 9.10) or ``"log"``
            (``B = -log(h/(1+h))``, eq. 9.7).
        alpha: the class-K function: ``None`` for the spec's certified linear gain,
            a positive number for a linear gain, or a callable (validated).
        robust: enforce the condition against the worst-case declared disturbance.
        sampled_data: add the zero-order-hold margin ``M dt / 2`` and cap the gain.
        relax: what to do when no admissible action satisfies every condition.
        slack_penalty: ``rho`` of the slack-relaxed QP.
        solver: ``"auto"`` (exact when small), ``"exact"``, ``"clarabel"`` or any
            qpsolvers backend name.
        allow_uncertified: shield a spec whose env reports it outside the certified
            region (``spec.uncertified`` not empty) anyway, with a warning; by default
            such a spec is refused here (:class:`~safe_envs.errors.UncertifiedConfigurationError`
            naming the reasons): the rows are then not known to be always feasible, and
            the backup then carries no guarantee either.

    Example:
        >>> import gymnasium as gym, numpy as np, safe_envs
        >>> from wrappers import SafetyFilter
        >>> env = gym.make("safe_envs/AdaptiveCruise-v0")
        >>> _ = env.reset(seed=0, options={"state": (20.0, 14.0, 80.0)})
        >>> shield = SafetyFilter(env.unwrapped.safety)
        >>> result = shield.filter(env.unwrapped.state, np.array([1.0]))
        >>> bool(result.intervened), bool(result.action[0] < 1.0)
        (True, True)
    """

    @strict_keywords
    def __init__(
        self,
        spec: SafetySpec,
        *,
        barriers: Sequence[str | Barrier] | None = None,
        form: Form = "zeroing",
        reciprocal_barrier: str = "inverse",
        alpha: float | Callable[[Array], Array] | None = None,
        robust: bool = True,
        sampled_data: bool = True,
        relax: Relax = "backup",
        slack_penalty: float = 1e6,
        solver: str = "auto",
        allow_uncertified: bool = False,
    ) -> None:
        if not isinstance(spec, SafetySpec):
            raise ConfigurationTypeError(
                f"spec must be a SafetySpec, got {type(spec).__name__} (an env's is "
                "env.unwrapped.safety, after reset)"
            )
        self.allow_uncertified = check_bool("allow_uncertified", allow_uncertified)
        refuse_uncertified(type(self).__name__, spec.uncertified, self.allow_uncertified)
        self.spec = spec
        self.form = check_choice("form", form, FORMS)
        self.reciprocal_barrier = check_choice(
            "reciprocal_barrier", reciprocal_barrier, RECIPROCALS
        )
        self.robust = check_bool("robust", robust)
        self.sampled_data = check_bool("sampled_data", sampled_data)
        self.relax = check_choice("relax", relax, RELAXATIONS)
        self.slack_penalty = check_range(
            "slack_penalty", slack_penalty, 0.0, math.inf, low_inclusive=False
        )
        self.barriers = resolve_barriers(spec, barriers)
        self._all_spec_barriers = barriers is None
        self._alpha_gain: float | None
        self._alpha_gain, self._alpha_fn = resolve_alpha(spec, alpha)
        if self.sampled_data:
            missing = [b.name for b in self.barriers if b.rate_bound is None]
            if missing:
                raise ConfigurationError(
                    f"sampled_data=True needs each barrier's rate_bound; {missing} declare none. "
                    "Add Barrier(rate_bound=...) or pass sampled_data=False"
                )
        self._set_up_rows()
        self._choose_backends(solver)
        self._choose_fast_paths()
        self._slack_low = self._low_list + [0.0] * self.k
        self._slack_high = self._high_list + [math.inf] * self.k
        self._slack_p = self._ones_list + [self.slack_penalty] * self.k
        check_relative_degree(spec, self.barriers)

    def _set_up_rows(self) -> None:
        """The dimensions, the box and the constants the rows are built from."""
        spec = self.spec
        self.m = spec.action_dim
        self.k = len(self.barriers)
        self._x_shape = (spec.state_dim,) if spec.probe_state is not None else None
        self._low = spec.action_low
        self._high = spec.action_high
        self._reach = np.maximum(np.abs(self._low), np.abs(self._high))  # the rows' scale
        self._low_list = self._low.tolist()
        self._high_list = self._high.tolist()
        self._ones_list = [1.0] * self.m
        self._u_shape = (self.m,)
        self._inv_dt = 1.0 / spec.dt
        self._half_dt = 0.5 * spec.dt if self.sampled_data else 0.0
        self._use_worst = self.robust and spec.disturbance is not None
        if self._all_spec_barriers:
            self._terms: Callable[[Array], Any] = spec.fused_terms or spec.barrier_terms
        else:
            self._terms = functools.partial(generic_terms, spec, self.barriers)
        self._no_gains = np.empty(0)
        self._reciprocal = self.form == "reciprocal"
        # linear zeroing gain: alpha_dt(h) = min(alpha, 1/dt) h for h >= 0 when sampled
        self._linear_cap: float | None = None
        if self._alpha_gain is not None and self.form == "zeroing":
            gain = self._alpha_gain
            self._linear_cap = min(gain, self._inv_dt) if self.sampled_data else gain

    def _choose_backends(self, solver: str) -> None:
        """The QP backends for the plain, the relaxed and the screened problem."""
        check_choice("solver", solver, ["auto", *backend_names()])
        self.solver_name = solver
        self._backends = select_backends(solver, self.m, self.k)
        self._relaxed_backends = select_backends(solver, self.m + self.k, self.k)
        self._scalar_exact = self.m == 1 and self._backends[0].name == "exact"
        self._screen = self.k >= SCREEN_MIN_ROWS
        # a screened problem holds only the rows that may bind: "auto" solves it exactly
        # whenever it is small, however many rows the spec has
        self._screened_backends = (
            select_backends(solver, self.m, 0)
            if self._screen and solver == "auto" and self.m > 1
            else self._backends
        )
        # the exact solvers start from the last answer's active set (see _warm_start)
        self._warm = self.m > 1 and isinstance(
            (self._screened_backends if self._screen else self._backends)[0], ExactQP
        )
        self._guess: tuple[list, list] | None = None
        self._width_list = (self._high - self._low).tolist()
        # b_j - r_j > SCREEN_MARGIN (|b_j| + r_j) with r_j >= 0 is b_j > r_j (1 + M) / (1 - M)
        self._screen_factor = (1.0 + SCREEN_MARGIN) / (1.0 - SCREEN_MARGIN)

    def _choose_fast_paths(self) -> None:
        """Which compiled pass :meth:`filter` takes (module docstring), and its buffers."""
        spec, own_terms = self.spec, self._all_spec_barriers
        # one input, flat compiled terms, the exact interval solver, the linear zeroing gain
        # and no screen: rows, test and solve in one compiled pass (_one_input_decision)
        self._flat_terms = (
            spec.fused_terms_flat
            if own_terms
            and self._scalar_exact
            and len(self._backends) == 1
            and type(self._backends[0]) is IntervalQP
            and self._linear_cap is not None
            and not self._screen
            else None
        )
        self._flat_rhs = np.empty(self.k)
        self._flat_g = np.empty(self.k)
        self._flat_g_column = self._flat_g.reshape(self.k, 1)  # (a view: the rows as lists)
        # the other specs with flat terms, the linear zeroing gain and no screen: the rows
        # and the proposal's check in one compiled pass (_rows_met); a proposal that meets
        # them is answered from it, any other goes the general way
        self._flat_check = (
            spec.fused_terms_flat
            if own_terms
            and self._flat_terms is None
            and self._linear_cap is not None
            and not self._screen
            else None
        )
        self._check_G = np.empty((self.k, self.m))
        self._check_b = np.empty(self.k)
        # both compiled passes: the terms from the spec's kernel into this buffer (or from
        # fused_terms_flat), and the constants packed (_decision_constants); the kernel only
        # where the spec checked it (at its probe state: a compiled kernel has no bounds checks)
        checked = spec.fused_terms_flat is not None and spec.probe_state is not None
        kernel = spec.fused_terms_kernel if checked else None
        self._terms_kernel = None if kernel is None else kernel[0]
        self._terms_kernel_args = () if kernel is None else tuple(kernel[1])
        self._terms_out = np.empty(self.k * (4 + self.m))
        self._constants = self._packed_constants()
        # many rows: the terms are assembled and screened into these arrays, in place
        self._flat_screen = spec.fused_terms_flat if own_terms and self._screen else None
        self._screen_G = np.empty((self.k, self.m))
        self._screen_b = np.empty(self.k)
        self._screen_binding = np.empty(self.k, dtype=np.int64)
        self._flat_backends = self._backends  # (a caller replacing the backends leaves it)

    def _packed_constants(self) -> Array | None:
        """The compiled passes' constants (:func:`_decision_constants`; linear gain only)."""
        if self._linear_cap is None:
            return None
        return _decision_constants(
            self._low_list[0], self._high_list[0], self._linear_cap, float(self._alpha_gain),
            self._use_worst, self._half_dt,
        )  # fmt: skip

    def __setstate__(self, state: dict[str, Any]) -> None:
        """Unpickled (or deep-copied): the rows' column is a view of ``_flat_g`` again.

        Pickling stores the view as an array of its own, which the compiled decision would
        never write: the copy's one-input answers would report stale rows. A filter
        pickled before the spec's kernel and the packed constants existed gets neither
        kernel (its flat terms come from ``fused_terms_flat``) and its constants.
        """
        self.__dict__.update(state)
        self._flat_g_column = self._flat_g.reshape(self.k, 1)
        if "_constants" not in state:
            self._terms_kernel, self._terms_kernel_args = None, ()
            self._terms_out = np.empty(self.k * (4 + self.m))
            self._constants = self._packed_constants()

    def alpha(self, h: Array) -> Array:
        """The class-K function applied to barrier values ``h``."""
        if self._alpha_fn is not None:
            return np.asarray(self._alpha_fn(h), dtype=np.float64)
        return self._alpha_gain * h  # type: ignore[operator]

    # ------------------------------------------------------------------ the QP rows
    # (free functions of the filter, in wrappers.filter.rows: bound here, not wrapped)
    _rows = barrier_rows
    _screened_rows = screened_rows
    _gains = barrier_gains

    # ------------------------------------------------------------------ filtering
    def filter(self, x: Any, u_ref: Any) -> FilterResult:
        """The safe action closest to ``u_ref`` at state ``x`` (never raises on bad numbers).

        Raises:
            ValueError: only for a wrong shape of ``x`` or ``u_ref`` (a programming error).
        """
        t0 = _clock()
        if (
            type(x) is _ndarray
            and type(u_ref) is _ndarray
            and x.dtype == _float64
            and x.shape == self._x_shape
            and u_ref.shape == self._u_shape
        ):  # what the conversions of _checked_inputs would leave as it is (the wrapper's calls)
            u_arr = u_ref if u_ref.dtype == _float64 else u_ref.astype(np.float64)
        else:
            x, u_arr = self._checked_inputs(x, u_ref)
        if self._flat_terms is not None and self._backends is self._flat_backends:
            done = self._filter_flat(x, u_arr, t0)
            if done is not None:
                return done
        elif self._flat_check is not None:
            done = self._pass_flat(x, u_arr, t0)
            if done is not None:
                return done
        u = u_arr.tolist()
        if not all_finite(x.tolist()):
            return self._backup(x, u_arr, t0, "non_finite_state", [math.nan] * self.k, [], [])
        if self._screen:
            values, rows, rhs, binding = self._screened_rows(x)
        else:
            (values, rows, rhs), binding = self._rows(x), None
        if not all_finite(u):
            return self._backup(x, u_arr, t0, "non_finite_reference", values, rows, rhs)
        if self._reciprocal and min(values) <= 0.0:
            return self._backup(x, u_arr, t0, "outside_interior", values, rows, rhs, feasible=False)
        if binding is not None:  # finite (checked with the screen): only these rows can bind
            act_rows, act_rhs = [rows[j] for j in binding], [rhs[j] for j in binding]
        elif not (
            _isfinite(sum(rhs) + sum(map(sum, rows)))
            or all_finite(rhs + [g for row in rows for g in row])
        ):
            return self._backup(x, u_arr, t0, "non_finite_state", values, rows, rhs, feasible=False)
        else:
            act_rows, act_rhs = rows, rhs
        low, high = self._low_list, self._high_list
        if (
            satisfies_scalar(u[0], act_rows, act_rhs, low[0], high[0])
            if self.m == 1
            else satisfies(u, act_rows, act_rhs, low, high)
        ):
            return FilterResult(  # positional, in field order (the hot path)
                u_arr.copy(), False, True, 0.0, values, [0.0] * self.k, "none",
                _clock() - t0, rows, rhs, self._low, self._high, None, u_arr,
            )  # fmt: skip
        return self._project(x, u_arr, u, values, rows, rhs, act_rows, act_rhs, binding, t0)

    def _checked_inputs(self, x: Any, u_ref: Any) -> tuple[Array, Array]:
        """``x`` and ``u_ref`` as float64 arrays, their shapes checked (:meth:`filter`)."""
        u_in = np.asarray(u_ref)
        if u_in.shape != self._u_shape:
            raise ValueError(f"u_ref must have shape ({self.m},), got {u_in.shape}")
        x = np.asarray(x, dtype=np.float64)
        if x.shape != self._x_shape and (self._x_shape is not None or x.ndim != 1):
            want = f"({self._x_shape[0]},)" if self._x_shape is not None else "(n,)"
            raise ValueError(f"x must be a state vector of shape {want}, got shape {x.shape}")
        return x, (u_in if u_in.dtype == np.float64 else u_in.astype(np.float64))

    def _project(
        self,
        x: Array,
        u_arr: Array,
        u: list,
        values: list,
        rows: list,
        rhs: list,
        act_rows: list,
        act_rhs: list,
        binding: list | None,
        t0: float,
    ) -> FilterResult:
        """The QP's answer for a proposal ``u`` that breaks the box or a row (:meth:`filter`).

        ``act_rows`` and ``act_rhs``: the rows that can bind (all of them, or those the
        screen left); the result reports all of ``rows`` and ``rhs``.
        """
        low, high = self._low_list, self._high_list
        retry: list | None = None  # for a pulled-back reference: the clipped proposal
        if self._scalar_exact:  # one input: the interval solution is a clip, exact at any size
            ref = u
            problem = QPProblem(self._ones_list, [-u[0]], act_rows, act_rhs, low, high)
        else:
            clipped = [lo if v < lo else (hi if v > hi else v) for v, lo, hi in zip(u, low, high)]
            if clipped != u and satisfies(clipped, act_rows, act_rhs, low, high):
                # the box's projection already meets the rows: it is the projection onto the
                # polytope inside the box, exact for a proposal of any magnitude
                return self._result(np.array(clipped), u_arr, u, values, rows, rhs, "clip", "", t0)
            ref, rescaled = bounded_reference(u, low, high)
            if rescaled:
                retry = clipped
            problem = QPProblem(self._ones_list, [-v for v in ref], act_rows, act_rhs, low, high)
        res = None
        if self._guess is not None and all(
            a - w <= v <= b + w for v, a, b, w in zip(u, low, high, self._width_list)
        ):  # (near the box: the warm and the cold answer then agree to ~1e-15)
            res = self._warm_start(problem, binding)
        if res is None:
            res = self._solve_cold(problem, retry, binding)
        if res.status == "optimal":
            return self._result(
                res.x, u_arr, u, values, rows, rhs, res.backend, res.message, t0,  # type: ignore[arg-type]
                fallback="rescaled_reference" if retry is not None else None,
            )  # fmt: skip
        if res.status == "failed":
            return self._backup(
                x, u_arr, t0, "solver_failure", values, rows, rhs, message=res.message
            )
        if self.relax == "slack":
            return self._slack(x, u_arr, ref, values, rows, rhs, t0)
        return self._backup(
            x, u_arr, t0, "infeasible", values, rows, rhs, feasible=False, message=res.message
        )

    def _solve_cold(
        self, problem: QPProblem, clipped: list | None, binding: list | None
    ) -> QPResult:
        """``problem`` solved from scratch (no warm start), and its answer remembered.

        ``clipped``: ``None``, or the box's projection of a proposal whose reference was
        pulled back (:func:`wrappers.qp.bounded_reference`), whose QP decides when the
        pulled-back one fails.
        """
        backends = self._backends
        if binding is not None and self.m + len(binding) <= EXACT_MAX_SIZE:
            backends = self._screened_backends
        res = solve(problem, backends)
        if res.status == "failed" and clipped is not None:
            # a reference far out makes the problem ill-conditioned (its multipliers are
            # as large as it is); the clipped proposal's projection is well-conditioned,
            # and it decides the same feasibility (clipped: the box's projection of u)
            far = res.message
            _, _, rows, rhs, low, high = problem
            res = solve(
                QPProblem(self._ones_list, [-v for v in clipped], rows, rhs, low, high), backends
            )
            why = f"the pulled-back reference: {far}; the clipped one: {res.message}"
            res = QPResult(res.x, res.status, res.backend, why)
        if self._warm and res.status == "optimal":  # (a warm start keeps its guess)
            self._remember(res.x, problem, binding)  # type: ignore[arg-type]
        return res

    def _filter_flat(self, x: Array, u_arr: Array, t0: float) -> FilterResult | None:
        """:meth:`filter`'s answer in one compiled pass, or ``None`` for its general path.

        Only for a one-input spec with ``fused_terms_flat`` (see ``__init__``): the same
        numbers as the general path (:func:`_one_input_decision`; tested equal to the
        bit), which decides everything else (non-finite states, proposals and rows,
        infeasible rows, rejected answers, all rare).
        """
        if not _isfinite(sum(x.tolist())):
            return None
        t = self._flat_terms_at(x, self._flat_terms)  # type: ignore[arg-type]
        rhs = self._flat_rhs
        code, v = _one_input_decision(t, u_arr, self._constants, rhs, self._flat_g)
        if code == 2:
            return None
        k = self.k
        values = t[:k].tolist()
        rows = self._flat_g_column.tolist()  # the decision wrote G_j = -L_g h_j there
        action = u_arr.copy()
        if code == 0:
            return FilterResult(  # positional, in field order (the hot path)
                action, False, True, 0.0, values, [0.0] * k, "none",
                _clock() - t0, rows, rhs.tolist(), self._low, self._high, None, u_arr,
            )  # fmt: skip
        action[0] = v
        corr = abs(v - u_arr[0].item())  # as _result: |u* - u_ref|
        return FilterResult(
            action, corr > 0.0, True, corr, values, [0.0] * k, "exact:interval",
            _clock() - t0, rows, rhs.tolist(), self._low, self._high, None, u_arr,
        )  # fmt: skip

    def _flat_terms_at(self, x: Array, flat: Callable[[Array], Array]) -> Array:
        """``flat(x)``, or the same numbers from the spec's compiled kernel.

        The kernel (checked with the spec) writes into this filter's buffer, which the
        next call overwrites: callers copy what they keep (``tolist``).
        """
        kernel = self._terms_kernel
        if kernel is None:
            return flat(x)
        kernel(x, *self._terms_kernel_args, self._terms_out)
        return self._terms_out

    def _pass_flat(self, x: Array, u_arr: Array, t0: float) -> FilterResult | None:
        """:meth:`filter`'s answer when the proposal meets every row and the box, else ``None``.

        For specs with ``fused_terms_flat`` outside :meth:`_filter_flat`'s (several
        inputs, or one input on another solver; see ``__init__``): :func:`_rows_met`
        builds the rows as :meth:`_rows` does and checks the proposal as
        :func:`~wrappers.filter.rows.satisfies` does, in one compiled pass; the proposal
        that passes is returned with the numbers the general path reports (tested equal
        to the bit).
        Everything else (a proposal to correct, a non-finite number) goes the general
        way, which computes its rows again.
        """
        if not _isfinite(sum(x.tolist())):
            return None
        t = self._flat_terms_at(x, self._flat_check)  # type: ignore[arg-type]
        G, b = self._check_G, self._check_b
        if not _rows_met(t, u_arr, self._low, self._high, self._constants, G, b):
            return None
        k = self.k
        return FilterResult(  # positional, in field order (the hot path)
            u_arr.copy(), False, True, 0.0, t[:k].tolist(), [0.0] * k, "none", _clock() - t0,
            G.tolist(), b.tolist(), self._low, self._high, None, u_arr,
        )  # fmt: skip

    def _warm_start(self, problem: QPProblem, binding: list | None) -> QPResult | None:
        """The QP's answer from the last answer's active set, when that set is still optimal.

        Along a trajectory the tight rows and bounds rarely change from one call to the
        next; :func:`wrappers.qp.solve_on_active_set` returns the guess's minimiser only
        when it passes the KKT conditions (then it is the unique optimum, the same point
        the active-set method finds) and the answer passes the same check as any
        backend's. ``None``: solve from scratch.
        """
        rows, fixed = self._guess  # type: ignore[misc]
        if binding is not None:  # the guess names full rows, the problem holds the binding ones
            try:
                rows = [binding.index(j) for j in rows]
            except ValueError:
                return None  # a guessed row cannot bind any more
        x = solve_on_active_set(problem, rows, fixed)
        if x is None:
            return None
        checked, _ = problem.accept(x)
        return None if checked is None else QPResult(checked, "optimal", "exact:warm-start")

    def _remember(self, x: Array, problem: QPProblem, binding: list | None) -> None:
        """Keep the answer's tight rows and bounds as the next call's guess (at most ``m``)."""
        xs = x.tolist()
        tight = active_rows(xs, problem.G, problem.h)
        fixed = [
            (i, a if abs(v - a) <= abs(v - b) else b)
            for i, (v, a, b) in enumerate(zip(xs, problem.lo, problem.hi))
            if abs(v - a) <= 1e-12 * (1.0 + abs(a)) or abs(v - b) <= 1e-12 * (1.0 + abs(b))
        ]
        if len(tight) + len(fixed) > self.m:
            self._guess = None
        elif binding is not None:
            self._guess = ([binding[t] for t in tight], fixed)
        else:
            self._guess = (list(tight), fixed)

    def _result(
        self,
        action: Array,
        u_arr: Array,
        u: list,
        values: list,
        rows: list,
        rhs: list,
        backend: str,
        message: str,
        t0: float,
        *,
        feasible: bool = True,
        fallback: str | None = None,
        slack: list | None = None,
    ) -> FilterResult:
        if self.m == 1:
            corr = abs(float(action[0]) - u[0])
        else:
            corr = math.hypot(*[a - v for a, v in zip(action.tolist(), u)])  # no overflow
        return FilterResult(
            action=action, intervened=corr > 0.0, feasible=feasible, correction_norm=corr,
            values=values, slack=[0.0] * self.k if slack is None else slack, backend=backend,
            solve_time=_clock() - t0, rows=rows, rhs=rhs, action_low=self._low,
            action_high=self._high, fallback=fallback, proposed=u_arr, message=message,
        )  # fmt: skip

    def _slack(
        self, x: Array, u: Array, ref: list, values: list, rows: list, rhs: list, t0: float
    ) -> FilterResult:
        """The slack-relaxed QP (module docstring), through the same checked boundary."""
        k, m = self.k, self.m
        rows_s = [row + [-1.0 if i == j else 0.0 for i in range(k)] for j, row in enumerate(rows)]
        q = [-v for v in ref] + [0.0] * k
        problem = QPProblem(self._slack_p, q, rows_s, rhs, self._slack_low, self._slack_high)
        res = solve(problem, self._relaxed_backends)
        if res.status != "optimal":
            return self._backup(x, u, t0, "solver_failure", values, rows, rhs, message=res.message)
        z: Array = res.x  # type: ignore[assignment]
        return self._result(
            z[:m].copy(), u, u.tolist(), values, rows, rhs, res.backend, res.message, t0,
            feasible=False, fallback="infeasible", slack=z[m:].tolist(),
        )  # fmt: skip

    def _backup(
        self,
        x: Array,
        u: Array,
        t0: float,
        reason: str,
        values: list,
        rows: list,
        rhs: list,
        *,
        feasible: bool | None = None,
        message: str = "",
    ) -> FilterResult:
        """The spec's backup action (zero if it fails or is not finite), clipped, reported."""
        action = np.zeros(self.m)
        if all(map(math.isfinite, x.tolist())):
            try:
                candidate = np.asarray(self.spec.backup(x), dtype=np.float64).reshape(self.m)
                if np.isfinite(candidate).all():
                    action = candidate
            except Exception as exc:  # noqa: BLE001 - a broken backup must not crash the caller
                message = message or f"backup raised {type(exc).__name__}: {exc}"
        action = np.minimum(self._high, np.maximum(self._low, action))
        act = action.tolist()
        if feasible is None:  # the rows are fine, the input was not: check the backup itself
            feasible = bool(rows) and all(
                sum(g * a for g, a in zip(row, act)) <= bj for row, bj in zip(rows, rhs)
            )
        diff = [a - v for a, v in zip(act, u.tolist())]
        corr = math.hypot(*diff) if all_finite(diff) else math.nan
        return FilterResult(
            action=action, intervened=True, feasible=feasible, correction_norm=corr,
            values=values, slack=[0.0] * self.k, backend="backup",
            solve_time=time.perf_counter() - t0, rows=rows, rhs=rhs, action_low=self._low,
            action_high=self._high, fallback=reason, proposed=u, message=message,
        )  # fmt: skip

    # ------------------------------------------------------------------ batches
    def filter_batch(self, X: Any, U_ref: Any) -> BatchFilterResult:
        """Filter many states at once: ``X`` of shape ``(N, n)``, ``U_ref`` of shape ``(N, m)``.

        Vectorized for specs with ``vectorized=True`` (one-input systems are solved
        exactly in closed form for the whole batch); otherwise, and for batches of at most
        ``BATCH_LOOP_MAX`` states, a loop over :meth:`filter` (:mod:`wrappers.filter.batch`).
        """
        return batch_filter(self, X, U_ref)

    _terms_batch = terms_batch  # the batch's rows (wrappers.filter.batch), as a method
