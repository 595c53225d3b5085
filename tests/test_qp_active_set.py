"""The plain-float active-set method and the active-set warm start against their references.

The numpy Goldfarb-Idnani solver (the reference, itself checked against Clarabel and an
independent cvxpy model in ``test_qp.py``) on the same hard instances: random,
degenerate, tight and infeasible ones.
"""

from __future__ import annotations

import numpy as np

from tests.test_qp import _instances
from wrappers.qp import (
    QPProblem,
    _solve_goldfarb_idnani,
    _solve_goldfarb_idnani_small,
    solve_exact,
    solve_on_active_set,
)


def _lists(inst):
    return tuple(np.asarray(v, dtype=float).tolist() for v in inst)


def test_the_plain_float_active_set_method_equals_the_numpy_one() -> None:
    seen = 0
    for kind, (p, q, G, h, lo, hi) in _instances(6_000, seed=11):
        if G.shape[0] < 2:
            continue  # one row or none: other exact methods
        ref = _solve_goldfarb_idnani(p, q, G, h, lo, hi)
        got = _solve_goldfarb_idnani_small(*_lists((p, q, G, h, lo, hi)))
        assert got.status == ref.status, (kind, got, ref)
        if ref.status == "optimal":
            np.testing.assert_allclose(got.x, ref.x, rtol=1e-9, atol=1e-9, err_msg=kind)
        seen += 1
    assert seen > 3_000


def _active(x, G, h, lo, hi):
    rows = [j for j in range(len(h)) if G[j] @ x >= h[j] - 1e-9 * (1 + abs(h[j]))]
    fixed = [(i, float(b)) for i, (v, a, b) in enumerate(zip(x, lo, hi, strict=True)) if v == b]
    fixed += [(i, float(a)) for i, (v, a) in enumerate(zip(x, lo, strict=True)) if v == a]
    return rows, fixed


def test_the_warm_start_returns_the_optimum_or_nothing() -> None:
    """The optimal active set gives the optimum; any other guess the optimum or ``None``."""
    rng = np.random.default_rng(12)
    hits = rejected = 0
    for kind, inst in _instances(4_000, seed=13):
        p, q, G, h, lo, hi = inst
        n, k = G.shape[1], G.shape[0]
        res = solve_exact(*inst)
        if res.status != "optimal" or n < 2:
            continue
        problem = QPProblem(*_lists(inst))
        rows, fixed = _active(res.x, G, h, lo, hi)
        if len(rows) + len(fixed) <= n:
            x = solve_on_active_set(problem, rows, fixed)
            if x is not None:  # (a degenerate optimal set may be refused: then solve it cold)
                np.testing.assert_allclose(x, res.x, rtol=1e-9, atol=1e-9, err_msg=kind)
                hits += 1
        for _ in range(3):  # random guesses: never a point that is not the optimum
            guess = sorted(rng.choice(k, size=min(k, int(rng.integers(0, n + 1))), replace=False))
            x = solve_on_active_set(problem, [int(j) for j in guess], [])
            if x is None:
                rejected += 1
            else:
                np.testing.assert_allclose(x, res.x, rtol=1e-9, atol=1e-9, err_msg=kind)
    assert hits > 1_000 and rejected > 1_000
