r"""Control Lyapunov functions: Sontag's formula, the CLF-QP and the CLF-CBF QP (9.3.3, 9.3.5).

For ``xdot = f(x) + g(x) u`` and a CLF candidate ``V`` (positive definite about
the goal), the stabilising controls at ``x`` are (eq. 9.22-9.24)::

    K_clf(x) = {u in U : L_f V(x) + L_g V(x) u <= -gamma(V(x))}.

**Sontag's universal formula** (eq. 9.26, here in its multi-input form, with
``a = L_f V`` and ``b = L_g V`` a row vector)::

    k(x) = -(a + sqrt(a^2 + ||b||^4)) / ||b||^2 * b^T    if b != 0,      0 otherwise,

which gives ``Vdot = -sqrt(a^2 + ||b||^4) < 0`` wherever ``b != 0`` (and
``Vdot = a`` where ``b = 0``, negative for a CLF by eq. 9.25). It ignores
input bounds.

**The CLF-CBF QP** (eq. 9.34), with decision ``(u, delta)``, a diagonal weight
``H(x)``, the relaxation ``delta >= 0`` penalised by ``p > 0``, and the CBF
conditions and input bounds hard (the rows of :class:`~wrappers.filter.SafetyFilter`,
robust and sampled-data as configured there)::

    (u*, delta*) = argmin  1/2 (u - u_ref)^T H(x) (u - u_ref) + 1/2 p delta^2
                   s.t.    L_f V + L_g V u - delta <= -gamma(V)          (CLF, relaxed)
                           G_cbf(x) u <= b_cbf(x)                        (CBF, hard)
                           u_min <= u <= u_max,  delta >= 0

``u_ref = 0`` is eq. 9.34 exactly; a nonzero ``u_ref`` (a feedforward, or an
agent's action when used as a shield) shifts the objective's centre. Because
``delta`` is free above zero the CLF row can always be met, so the QP is
infeasible only when the CBF rows and the box are, and then the safety
filter's fallback acts. ``FilterResult.relaxation`` reports ``delta*``:
positive exactly when the CLF and a CBF (or the bounds) conflict.
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from safe_envs.errors import (
    ConfigurationError,
    ConfigurationTypeError,
    check_keywords,
    check_range,
    keyword_names,
)
from safe_envs.spec import Array, Barrier, Lyapunov, SafetySpec
from wrappers.filter import FilterResult, SafetyFilter
from wrappers.filter.options import check_barriers_option, check_filter_options
from wrappers.qp import QPProblem, bounded_reference, select_backends, solve

__all__ = [
    "CLFCBFController",
    "CLFController",
    "check_clf_cbf_options",
    "clf_terms",
    "sontag",
]


def clf_terms(
    f: Callable[[Array], Array], g: Callable[[Array], Array], clf: Lyapunov, x: Array
) -> tuple[float, float, Array]:
    """``(V(x), L_f V(x), L_g V(x))`` for ``xdot = f(x) + g(x) u``."""
    grad = np.asarray(clf.grad(x), dtype=np.float64)
    return float(clf.V(x)), float(grad @ f(x)), grad @ g(x)


def sontag(lf_v: float, lg_v: Array) -> Array:
    """Sontag's universal formula (eq. 9.26) for ``a = L_f V`` and the row ``b = L_g V``."""
    b = np.atleast_1d(np.asarray(lg_v, dtype=np.float64))
    bb = float(b @ b)
    if bb == 0.0:
        return np.zeros_like(b)
    return -(lf_v + math.sqrt(lf_v * lf_v + bb * bb)) / bb * b


def _weights(weight: Any, m: int) -> Callable[[Array], Array]:
    """``H(x)`` as a (picklable) callable returning the ``m`` positive diagonal entries."""
    if callable(weight):
        return functools.partial(_called_weight, weight, m)
    w = np.broadcast_to(np.asarray(1.0 if weight is None else weight, dtype=np.float64), (m,))
    if w.ndim != 1 or not np.all(np.isfinite(w)) or np.any(w <= 0):
        raise ConfigurationError(
            f"weight must be a positive scalar or {m} positive diagonal entries of H, "
            f"got {weight!r}"
        )
    return functools.partial(_constant_weight, w.copy())


#: :class:`CLFCBFController`'s own options (the rest are the safety filter's)
_OWN_OPTIONS = ("clf", "weight", "relaxation_penalty", "clf_rate", "feedforward", "barriers")


def _check_weight(weight: Any) -> None:
    """``weight`` is ``None``, a callable or positive finite numbers (their count: the spec's)."""
    if weight is None or callable(weight):
        return
    try:
        w = np.asarray(weight, dtype=np.float64)
    except (TypeError, ValueError):
        w = np.asarray([np.nan])
    if w.ndim > 1 or w.size == 0 or not np.all(np.isfinite(w)) or np.any(w <= 0):
        raise ConfigurationError(
            f"weight={weight!r} must be a positive scalar, positive diagonal entries of H "
            "(one per action) or a callable x -> entries"
        )


def check_clf_cbf_options(options: Mapping[str, Any]) -> None:
    """Check the values of :class:`CLFCBFController`'s options that need no spec.

    Its own (``clf``, ``weight``, ``relaxation_penalty``, ``clf_rate``, ``feedforward``,
    ``barriers``) and the safety filter's (:func:`~wrappers.filter.options.check_filter_options`).

    Raises:
        ConfigurationError: the first invalid value, naming the option.
    """
    rest = dict(options)
    clf = rest.pop("clf", None)
    if clf is not None and not isinstance(clf, Lyapunov):
        raise ConfigurationTypeError(f"clf must be a Lyapunov (or None), got {type(clf).__name__}")
    _check_weight(rest.pop("weight", None))
    if "relaxation_penalty" in rest:
        check_range(
            "relaxation_penalty", rest.pop("relaxation_penalty"), 0.0, math.inf,
            low_inclusive=False,
        )  # fmt: skip
    rate = rest.pop("clf_rate", None)
    if rate is not None and not callable(rate):
        check_range("clf_rate", rate, 0.0, math.inf, low_inclusive=False)
    feedforward = rest.pop("feedforward", None)
    if feedforward is not None and not callable(feedforward):
        raise ConfigurationTypeError(
            f"feedforward must be a callable x -> u_ff (or None), got {type(feedforward).__name__}"
        )
    check_barriers_option(rest.pop("barriers", None), allow_empty=True)
    check_filter_options(rest)


def _called_weight(weight: Callable[[Array], Any], m: int, x: Array) -> Array:
    return np.broadcast_to(np.asarray(weight(x), dtype=np.float64), (m,))


def _constant_weight(w: Array, x: Array) -> Array:
    return w


def _linear_rate(rate: float, v: float) -> float:
    return rate * v


class CLFController:
    """The CLF-QP: the bounded control closest to ``u_ref`` in ``K_clf``, relaxed by ``delta``.

    The CLF-CBF QP without barriers (``CLFCBFController(..., barriers=())``); as a
    policy, :meth:`act` drives the task (e.g. the cruise speed) ignoring safety.
    """

    def __init__(self, spec: SafetySpec, clf: Lyapunov | None = None, **kwargs: Any) -> None:
        self._inner = CLFCBFController(spec, clf, barriers=(), **kwargs)

    def filter(self, x: Any, u_ref: Any) -> FilterResult:
        """The CLF-QP solution with the objective centred at ``u_ref``."""
        return self._inner.filter(x, u_ref)

    def act(self, x: Any) -> Array:
        """The control at ``x`` (objective centred at the feedforward)."""
        return self._inner.act(x)


class CLFCBFController:
    """The CLF-CBF QP of eq. 9.34 with the safety filter's surface (see module docstring).

    Args:
        spec: the plant's specification; its ``lyapunov`` is the default CLF.
        clf: the CLF candidate (overrides ``spec.lyapunov``).
        weight: ``H(x)``: a positive scalar, ``m`` diagonal entries, or a callable of ``x``.
        relaxation_penalty: ``p > 0`` on ``delta^2``.
        clf_rate: ``gamma``: a positive linear gain on ``V`` or a callable class-K function.
        feedforward: ``u_ff(x)`` used by :meth:`act` as the objective's centre (default 0).
        barriers: which barriers to enforce (``None``: all of ``spec.barriers``; ``()``: none).
        **cbf_options: the :class:`~wrappers.filter.SafetyFilter` options for the CBF rows and
            the fallback (``alpha``, ``robust``, ``sampled_data``, ``relax``, ``form``, ...).
    """

    def __init__(
        self,
        spec: SafetySpec,
        clf: Lyapunov | None = None,
        *,
        weight: Any = None,
        relaxation_penalty: float = 10.0,
        clf_rate: float | Callable[[float], float] = 1.0,
        feedforward: Callable[[Array], Array] | None = None,
        barriers: Sequence[str | Barrier] | None = None,
        **cbf_options: Any,
    ) -> None:
        if cbf_options:  # the filter's names and this controller's own, listed together
            allowed = (keyword_names(SafetyFilter.__init__) or set()) | set(_OWN_OPTIONS)
            check_keywords(type(self).__name__, cbf_options, allowed - {"spec"})
        clf = clf if clf is not None else spec.lyapunov
        if clf is None:
            raise ConfigurationError(
                "the CLF-CBF controller needs a CLF: pass clf=Lyapunov(...) or give the spec one"
            )
        self.spec, self.clf = spec, clf
        self.m = spec.action_dim
        self._weight = _weights(weight, self.m)
        self.relaxation_penalty = check_range(
            "relaxation_penalty", relaxation_penalty, 0.0, math.inf, low_inclusive=False
        )
        if callable(clf_rate):
            self._gamma = clf_rate
        else:
            rate = check_range("clf_rate", clf_rate, 0.0, math.inf, low_inclusive=False)
            self._gamma = functools.partial(_linear_rate, rate)
        self.feedforward = feedforward
        self.enforces_barriers = barriers is None or len(barriers) > 0
        # the CBF rows, their checks and the fallback are the safety filter's: one QP machinery
        self.cbf = SafetyFilter(spec, barriers=barriers or None, **cbf_options)
        self._low, self._high = spec.action_low, spec.action_high
        k = self.cbf.k if self.enforces_barriers else 0
        self._backends = select_backends(self.cbf.solver_name, self.m + 1, k + 1)

    def act(self, x: Any) -> Array:
        """The CLF-CBF control at ``x`` with the objective centred at the feedforward."""
        u_ff = np.zeros(self.m) if self.feedforward is None else self.feedforward(np.asarray(x))
        return self.filter(x, u_ff).action

    __call__ = act

    def filter(self, x: Any, u_ref: Any) -> FilterResult:
        """Solve eq. 9.34 at ``x`` with the objective centred at ``u_ref``."""
        t0 = time.perf_counter()
        x = np.asarray(x, dtype=np.float64)
        safe = self.cbf.filter(x, u_ref)  # validates shapes, handles non-finite input, gives rows
        if safe.fallback not in (None, "infeasible", "rescaled_reference"):
            return safe  # non-finite input, solver failure, ...: the filter's fallback stands
        m = self.m
        u = np.asarray(safe.proposed, dtype=np.float64)
        # a huge proposal is pulled back toward the box first, as in the safety filter
        ref, rescaled = bounded_reference(u.tolist(), self._low.tolist(), self._high.tolist())
        v, lf_v, lg_v = clf_terms(self.spec.f, self.spec.g, self.clf, x)
        gamma = float(self._gamma(v))
        cbf_rows = [row + [0.0] for row in safe.rows] if self.enforces_barriers else []
        cbf_rhs = list(safe.rhs) if self.enforces_barriers else []
        rows = cbf_rows + [lg_v.tolist() + [-1.0]]
        rhs = cbf_rhs + [-gamma - lf_v]
        if not (np.isfinite(rhs[-1]) and np.all(np.isfinite(lg_v))):
            return safe  # the CLF is undefined here: keep the safety filter's answer
        h = self._weight(x)
        if not (np.all(np.isfinite(h)) and np.all(h > 0)):
            return safe  # an invalid weight here: keep the safety filter's answer
        p = h.tolist() + [self.relaxation_penalty]
        q = [-hi * ri for hi, ri in zip(h.tolist(), ref, strict=True)] + [0.0]
        low = self._low.tolist() + [0.0]
        high = self._high.tolist() + [math.inf]
        res = solve(QPProblem(p, q, rows, rhs, low, high), self._backends)  # checked answers
        if res.status != "optimal":
            return safe  # CBF rows and box infeasible, or no backend delivered: the filter's answer
        z: np.ndarray = res.x  # type: ignore[assignment]
        action = z[:m].copy()
        diff = (action - u).tolist()
        corr = math.hypot(*diff)
        return FilterResult(
            action=action,
            intervened=corr > 0.0,
            feasible=True,
            correction_norm=corr,
            values=safe.values,
            slack=safe.slack,
            backend=f"{res.backend}:clf-cbf",
            solve_time=time.perf_counter() - t0,
            rows=safe.rows if self.enforces_barriers else [],
            rhs=safe.rhs if self.enforces_barriers else [],
            action_low=self._low,
            action_high=self._high,
            fallback="rescaled_reference" if rescaled else None,
            proposed=u,
            message=res.message,
            lyapunov=v,
            relaxation=float(z[m]),
        )
