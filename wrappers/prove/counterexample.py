r"""Concrete counterexamples in a cell the prover could not prove: states, not intervals.

Two kinds, each checked on the spec's own callables at points (no enclosure involved):

* **Infeasible rows** (:func:`infeasible_states`): a state of ``S`` (every barrier and
  constraint ``>= 0``) where no action of the box meets every row of the filter jointly,
  the rows built by the filter itself (:class:`~wrappers.filter.SafetyFilter`, robust and
  sampled-data) and decided as ``python -m wrappers.certify`` decides them (box vertices
  and the backup, then a linear program). Where the filter refuses the spec outright (a
  barrier with ``L_g h = 0`` at its probe state) the rows are the filter's formula on
  the spec's generic terms: ``G_j = -L_g h_j``, ``b_j = L_f h_j + worst_j + min(alpha,
  1/dt) h_j - M_j dt / 2``.
* **A false rate bound** (:func:`rate_violations`): a state of ``S``, an action and a
  disturbance at vertices of their boxes, held for one period of the spec's model
  (RK4), along which ``phi_j(s) < phi_j(0) - M_j s``: the integrated form of the
  ``rate_bound`` contract fails, so the sampled-data margin does not cover the period.
"""

from __future__ import annotations

import itertools
import warnings
from typing import Any

import numpy as np
from numpy.typing import NDArray

from safe_envs.errors import ConfigurationError
from safe_envs.spec import SafetySpec
from wrappers.filter import SafetyFilter
from wrappers.point_rows import batch, constraints_met, jointly_feasible, values_and_grads
from wrappers.point_rows import filter_rows as shield_rows
from wrappers.prove.rows import row_setting

Array = NDArray[np.float64]

__all__ = ["filter_rows", "in_certified_set", "infeasible_states", "rate_violations"]

#: RK4 sub-steps of the one-period check of a rate bound
RATE_SUBSTEPS = 20
#: a drop counts as a violation beyond this (relative to 1 + |phi(0)| + M s)
RATE_TOL = 1e-9
_SHIELDS: dict[int, tuple[SafetySpec, SafetyFilter | None]] = {}


def in_certified_set(spec: SafetySpec, xs: Array) -> NDArray[np.bool_]:
    """Whether each state lies in ``S``: every barrier and every constraint ``>= 0``."""
    values, _ = values_and_grads(spec, xs)
    finite = np.all(np.isfinite(values), axis=-1)
    return np.all(values >= 0.0, axis=-1) & finite & constraints_met(spec, xs)


def _shield(spec: SafetySpec) -> SafetyFilter | None:
    """The filter of ``spec`` (robust, sampled-data), or ``None`` where it refuses the spec."""
    cached = _SHIELDS.get(id(spec))
    if cached is not None and cached[0] is spec:
        return cached[1]
    shield = _new_shield(spec)
    _SHIELDS.clear()  # one spec at a time: the prover's
    _SHIELDS[id(spec)] = (spec, shield)
    return shield


def _new_shield(spec: SafetySpec) -> SafetyFilter | None:
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return SafetyFilter(spec, sampled_data=True, robust=True, allow_uncertified=True)
    except ConfigurationError:
        return None


def filter_rows(spec: SafetySpec, xs: Array) -> tuple[Array, Array, str]:
    """The rows ``G`` ``(N, k, m)`` and ``b`` ``(N, k)`` at ``xs``, and who built them.

    ``"filter"``: the filter's own rows; ``"formula"``: the filter refuses the spec, the
    rows are its formula on the generic terms (module docstring).
    """
    shield = _shield(spec)
    if shield is not None:
        _, G, b = shield_rows(shield, xs)
        return G, b, "filter"
    s = row_setting(spec)
    Gs, bs = [], []
    for x in xs:
        t = spec.barrier_terms(x, generic=True)
        h = np.asarray(t.values, dtype=np.float64)
        b = np.asarray(t.drift) + s.cap * h - s.half_dt * np.asarray(t.rate_bound)
        if s.robust:
            b = b + np.asarray(t.disturbance)
        Gs.append(-np.asarray(t.input, dtype=np.float64).reshape(len(h), -1))
        bs.append(b)
    return np.array(Gs), np.array(bs), "formula"


def infeasible_states(spec: SafetySpec, xs: Array) -> tuple[NDArray[np.bool_], str]:
    """Which states lie in ``S`` with the rows jointly infeasible, and who built the rows."""
    xs = np.asarray(xs, dtype=np.float64).reshape(-1, spec.state_dim)
    inside = in_certified_set(spec, xs)
    bad = np.zeros(len(xs), dtype=bool)
    if not inside.any():
        return bad, "filter"
    G, b, source = filter_rows(spec, xs[inside])
    bad[inside] = ~jointly_feasible(spec, xs[inside], G, b)
    return bad, source


def _vertices(low: Array, high: Array) -> list[Array]:
    return [np.array(c) for c in itertools.product(*zip(low.tolist(), high.tolist(), strict=True))]


def _phi(spec: SafetySpec, x: Array, u: Array, ew: Array) -> Array:
    """``phi_j = grad h_j . (f + g u + E w)`` with ``u``, ``w`` held, ``(N, k)``."""
    _, grads = values_and_grads(spec, x)
    return np.einsum("nki,ni->nk", grads, _xdot(spec, x, u, ew))


def _xdot(spec: SafetySpec, x: Array, u: Array, ew: Array) -> Array:
    g = batch(spec.g, spec, x)
    return batch(spec.f, spec, x) + np.einsum("nij,j->ni", g, u) + ew


def _rates(spec: SafetySpec, xs: Array) -> Array:
    """Every barrier's ``rate_bound`` at ``xs``, ``(N, k)``."""
    return np.array(
        [[float(b.rate_bound(x, spec.dt)) for b in spec.barriers] for x in xs]  # type: ignore[misc]
    ).reshape(len(xs), len(spec.barriers))


def rate_violations(spec: SafetySpec, xs: Array) -> tuple[NDArray[np.bool_], list[dict[str, Any]]]:
    """States of ``S`` from which a held vertex ``(u, w)`` breaks a rate bound within a period.

    Returns a mask and, per violating state, the witness ``{"state", "action",
    "disturbance", "barrier", "time", "drop", "allowed"}`` (the drop
    ``phi(0) - phi(s)`` and the allowed ``M s``).
    """
    xs = np.asarray(xs, dtype=np.float64).reshape(-1, spec.state_dim)
    inside = in_certified_set(spec, xs)
    found: dict[int, dict[str, Any]] = {}
    if any(b.rate_bound is None for b in spec.barriers) or not inside.any():
        return np.zeros(len(xs), dtype=bool), []
    idx = np.flatnonzero(inside)
    x0 = xs[idx]
    rates = _rates(spec, x0)
    dist = spec.disturbance
    ws = _vertices(dist.low, dist.high) if dist is not None else [np.zeros(0)]
    h = spec.dt / RATE_SUBSTEPS
    for u in _vertices(spec.action_low, spec.action_high):
        for w in ws:
            ew = np.broadcast_to(dist.matrix @ w if dist is not None else 0.0, x0.shape)
            phi0 = _phi(spec, x0, u, ew)
            x = x0.copy()
            for step in range(1, RATE_SUBSTEPS + 1):
                k1 = _xdot(spec, x, u, ew)
                k2 = _xdot(spec, x + 0.5 * h * k1, u, ew)
                k3 = _xdot(spec, x + 0.5 * h * k2, u, ew)
                k4 = _xdot(spec, x + h * k3, u, ew)
                x = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
                s = step * h
                drop = phi0 - _phi(spec, x, u, ew)
                allowed = rates * s
                over = drop > allowed + RATE_TOL * (1.0 + np.abs(phi0) + allowed)
                for i, j in zip(*np.nonzero(over), strict=True):
                    if int(idx[i]) not in found:
                        found[int(idx[i])] = {
                            "state": x0[i].tolist(), "action": u.tolist(),
                            "disturbance": w.tolist(), "barrier": spec.barriers[j].name,
                            "time": s, "drop": float(drop[i, j]), "allowed": float(allowed[i, j]),
                        }  # fmt: skip
    mask = np.zeros(len(xs), dtype=bool)
    mask[list(found)] = True
    return mask, [found[i] for i in sorted(found)]
