"""The spec's terms and the filter's rows at batches of states, and their joint feasibility.

Point evaluations (no intervals) shared by the sampling certifier
(:mod:`wrappers.certify`) and the prover's counterexamples
(:mod:`wrappers.prove.counterexample`): a spec's callable over a batch of states,
the barriers' values and gradients, whether the constraints are met, the filter's rows
``G u <= b`` at each state and whether some action of the box meets them all.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from safe_envs.spec import SafetySpec
from wrappers.filter import SafetyFilter

Array = NDArray[np.float64]

__all__ = ["batch", "constraints_met", "filter_rows", "jointly_feasible", "values_and_grads"]


def batch(fn: Any, spec: SafetySpec, xs: Array) -> Array:
    """``fn`` of the spec at every state of ``xs`` ``(N, n)`` (one call where vectorized)."""
    if spec.vectorized:
        return np.asarray(fn(xs), dtype=np.float64)
    return np.stack([np.asarray(fn(x), dtype=np.float64) for x in xs])


def values_and_grads(spec: SafetySpec, xs: Array) -> tuple[Array, Array]:
    """Barrier values ``(N, k)`` and gradients ``(N, k, n)`` at states ``(N, n)``."""
    if spec.vectorized:
        values, grads = spec.barrier_values_and_grads(xs)
        return np.asarray(values, dtype=np.float64), np.asarray(grads, dtype=np.float64)
    pairs = [spec.barrier_values_and_grads(x) for x in xs]
    return np.stack([p[0] for p in pairs]), np.stack([p[1] for p in pairs])


def constraints_met(spec: SafetySpec, xs: Array) -> NDArray[np.bool_]:
    """Whether each state meets every constraint (the certified set lies inside them)."""
    ok = np.ones(len(xs), dtype=bool)
    for c in spec.constraints:
        ok &= batch(c.h, spec, xs).reshape(len(xs)) >= 0.0
    return ok


def filter_rows(shield: SafetyFilter, xs: Array) -> tuple[Array, Array, Array]:
    """Values ``(N, k)``, rows ``G`` ``(N, k, m)`` and ``b`` ``(N, k)`` of the filter at ``xs``."""
    if shield.spec.vectorized and shield.spec.fused_terms is None:
        return shield._terms_batch(xs)
    out = [shield._rows(x) for x in xs]
    return (
        np.array([o[0] for o in out], dtype=np.float64),
        np.array([o[1] for o in out], dtype=np.float64).reshape(len(xs), shield.k, shield.m),
        np.array([o[2] for o in out], dtype=np.float64),
    )


def jointly_feasible(spec: SafetySpec, xs: Array, G: Array, b: Array) -> NDArray[np.bool_]:
    """Per state, whether some action in the box meets every row.

    Candidates first (the backup action, and for each row the box vertex that
    serves it best), then a linear program for the states none of them serves.
    """
    from scipy.optimize import linprog

    lo, hi = spec.action_low, spec.action_high
    candidates = [np.where(-G[:, j, :] > 0.0, hi, lo) for j in range(G.shape[1])]
    try:
        candidates.append(np.clip(batch(spec.backup, spec, xs).reshape(len(xs), -1), lo, hi))
    except Exception:  # noqa: BLE001 - a broken backup is one candidate fewer
        pass
    ok = np.zeros(len(xs), dtype=bool)
    for u in candidates:
        ok |= np.all(np.einsum("Nkm,Nm->Nk", G, u) <= b, axis=-1)
    bounds = list(zip(lo.tolist(), hi.tolist(), strict=True))
    for i in np.flatnonzero(~ok):
        res = linprog(np.zeros(G.shape[2]), A_ub=G[i], b_ub=b[i], bounds=bounds, method="highs")
        ok[i] = res.status == 0
    return ok
