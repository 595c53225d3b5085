"""The exact QP solvers against clarabel and an independent cvxpy model, on hard instances.

Instances mix random problems with degenerate ones (duplicated, zero and
parallel rows, a reference on a vertex, equal bounds), tight ones (a tiny
feasible region, every row active at one point) and infeasible ones.
"""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import pytest

from wrappers.qp import ClarabelQP, QpsolversQP, make_qp_solver, solve_exact

SHAPES = [
    (1, 0),
    (1, 1),
    (1, 3),
    (2, 1),
    (2, 2),
    (3, 1),
    (3, 2),
    (3, 4),
    (4, 3),
    (6, 5),
    (3, 18),
    (4, 40),
]


def _instance(rng: np.random.Generator, n: int, k: int, kind: str):
    p = rng.uniform(0.5, 2.0, n) if rng.random() < 0.5 else np.ones(n)
    q = rng.normal(size=n) * 2.0
    lo = -rng.uniform(0.2, 2.0, n)
    hi = rng.uniform(0.2, 2.0, n)
    G = rng.normal(size=(k, n))
    h = rng.normal(size=k)
    if kind == "degenerate" and k:
        choice = rng.integers(4)
        if choice == 0 and k >= 2:
            G[1], h[1] = G[0], h[0]  # a duplicated row
        elif choice == 1:
            G[0], h[0] = 0.0, abs(h[0])  # a zero row, satisfied
        elif choice == 2:
            G[0] = 0.0
            G[0, 0] = rng.uniform(0.5, 2.0)  # a row parallel to a box face
            h[0] = G[0, 0] * rng.uniform(lo[0], hi[0])
        else:
            q = -p * np.where(rng.random(n) < 0.5, lo, hi)  # the reference on a box vertex
    elif kind == "tight" and k:
        x0 = rng.uniform(lo, hi)
        h = G @ x0 + rng.uniform(0.0, 1e-3, k)  # every row nearly active at x0
        if rng.random() < 0.3:
            lo[0] = hi[0] = x0[0]  # a fixed coordinate
    elif kind == "infeasible":
        if k >= 2:
            G[1], h[0], h[1] = -G[0], -1.0 - rng.random(), -1.0 - rng.random()
        elif k == 1:
            G[0] = np.sign(rng.normal(size=n)) + 0.0
            h[0] = -np.abs(G[0]) @ np.maximum(np.abs(lo), np.abs(hi)) - 0.5  # beyond the box
        else:
            lo[0], hi[0] = 1.0, 0.5  # an empty box, caught before any solver runs
    if kind != "tight" and rng.random() < 0.15:
        lo[0] = -np.inf
    return p, q, G, h, lo, hi


def _instances(count: int, seed: int):
    rng = np.random.default_rng(seed)
    kinds = ["random", "degenerate", "tight", "infeasible"]
    for i in range(count):
        n, k = SHAPES[i % len(SHAPES)]
        kind = kinds[(i // len(SHAPES)) % len(kinds)]
        if kind == "infeasible" and n == 1 and k == 0:
            kind = "random"
        inst = _instance(rng, n, k, kind)
        if np.any(inst[4] > inst[5]):
            continue  # empty boxes are rejected upstream (the filter's spec guarantees lo <= hi)
        yield kind, inst


def _close(x, y, tol=1e-6) -> bool:
    return bool(np.max(np.abs(x - y) / (1.0 + np.abs(y))) <= tol)


def _agrees_with_clarabel(count: int) -> None:
    clarabel = ClarabelQP()
    counts: dict[str, int] = {}
    for kind, inst in _instances(count, seed=0):
        a, b = solve_exact(*inst), clarabel(*inst)
        assert a.status == b.status, (kind, inst, a, b)
        if a.status == "optimal":
            assert _close(a.x, b.x), (kind, inst, a.x, b.x)
        counts[kind] = counts.get(kind, 0) + 1
    assert sum(counts.values()) >= count - count // 48  # at most one skip per 48 (shape, kind)
    assert len(counts) == 4 and all(c > count // 5 for c in counts.values())


def test_exact_agrees_with_clarabel_on_2400_instances() -> None:
    """Every (shape, kind) 50 times; the first 2,400 instances of the slow test's 10,400."""
    _agrees_with_clarabel(2_400)


@pytest.mark.slow
def test_exact_agrees_with_clarabel_on_10000_instances() -> None:
    _agrees_with_clarabel(10_400)


def test_clarabel_answers_do_not_depend_on_the_workspace_history() -> None:
    """A reused Clarabel workspace answers each instance as a fresh one does, to the bit:
    one workspace forward through 400 instances of one shape (so every solve after the
    first is a data update: the random, degenerate and tight kinds, scaled over six
    decades), another backwards, and a new workspace for each agree exactly. (With
    Clarabel's equilibration on, the first instance's scaling stays in the workspace and
    nearly every answer differed in its last bits.)"""
    rng = np.random.default_rng(3)
    instances = []
    for i in range(400):
        p, q, G, h, lo, hi = _instance(rng, 4, 3, ("random", "degenerate", "tight")[i % 3])
        instances.append((np.ones(4), q * 10.0 ** rng.uniform(-3, 3), G, h,
                          -np.abs(lo) - 0.1, hi))  # fmt: skip

    def answers(solver_for, order):
        out = {}
        for i in order:
            res = solver_for(i)(*instances[i])
            out[i] = (res.status, None if res.x is None else res.x.tobytes())
        return out

    forward, backward = ClarabelQP(), ClarabelQP()
    a = answers(lambda i: forward, range(len(instances)))
    b = answers(lambda i: backward, reversed(range(len(instances))))
    c = answers(lambda i: ClarabelQP(), range(len(instances)))
    assert a == b == c
    assert sum(status == "optimal" for status, _ in a.values()) > 300


def _cvxpy_model(n: int, k: int):
    x = cp.Variable(n)
    p, q = cp.Parameter(n, nonneg=True), cp.Parameter(n)
    lo, hi = cp.Parameter(n), cp.Parameter(n)
    cons = [x >= lo, x <= hi]
    G = h = None
    if k:
        G, h = cp.Parameter((k, n)), cp.Parameter(k)
        cons.append(G @ x <= h)
    prob = cp.Problem(cp.Minimize(0.5 * cp.sum(cp.multiply(p, cp.square(x))) + q @ x), cons)
    return prob, x, (p, q, G, h, lo, hi)


def _solve_reference(prob: cp.Problem) -> bool:
    """Solve tightly with Clarabel; where it stalls, polish with OSQP (returns True then)."""
    try:
        prob.solve(
            solver=cp.CLARABEL,
            tol_gap_abs=1e-12,
            tol_gap_rel=1e-12,
            tol_feas=1e-12,
            tol_ktratio=1e-7,
        )
        if prob.status != "optimal_inaccurate":
            return False
    except cp.error.SolverError:
        pass
    prob.solve(solver=cp.OSQP, eps_abs=1e-11, eps_rel=1e-11, polishing=True, max_iter=200_000)
    return True


def _agrees_with_cvxpy(count: int) -> None:
    models = {shape: _cvxpy_model(*shape) for shape in SHAPES}
    seen = retried = 0
    for kind, (p, q, G, h, lo, hi) in _instances(count, seed=1):
        n, k = G.shape[1], G.shape[0]
        prob, x, params = models[(n, k)]
        big = 1e6  # cvxpy parameters must be finite: a far bound stands in for -inf
        values = (p, q, G, h, np.where(np.isfinite(lo), lo, -big), hi)
        for par, val in zip(params, values, strict=True):
            if par is not None:
                par.value = val
        retried += _solve_reference(prob)
        ours = solve_exact(p, q, G, h, lo, hi)
        if prob.status in ("infeasible", "infeasible_inaccurate"):
            assert ours.status == "infeasible", (kind, p, q, G, h, lo, hi)
        else:
            assert prob.status == "optimal", prob.status
            assert ours.status == "optimal", (kind, p, q, G, h, lo, hi)
            assert _close(ours.x, x.value), (kind, ours.x, x.value)
        seen += 1
    assert seen >= count - count // 48
    assert retried < 0.01 * seen


def test_exact_agrees_with_an_independent_cvxpy_model_on_2400_instances() -> None:
    """Every (shape, kind) 50 times; the first 2,400 instances of the slow test's 10,400."""
    _agrees_with_cvxpy(2_400)


@pytest.mark.slow
def test_exact_agrees_with_an_independent_cvxpy_model_on_10000_instances() -> None:
    _agrees_with_cvxpy(10_400)


def test_exact_solution_satisfies_kkt() -> None:
    """Optimality certificate computed independently: stationarity with signed multipliers."""
    from scipy.optimize import nnls

    rng = np.random.default_rng(5)
    for _ in range(300):
        p, q, G, h, lo, hi = _instance(rng, 3, 3, "random")
        res = solve_exact(p, q, G, h, lo, hi)
        if res.status != "optimal":
            continue
        x = res.x
        tol = 1e-9
        assert np.all(G @ x <= h + tol) and np.all(x >= lo - tol) and np.all(x <= hi + tol)
        # active constraints' normals must express -grad f with nonnegative multipliers
        grad = p * x + q
        normals = [G[i] for i in range(3) if G[i] @ x >= h[i] - 1e-8]
        normals += [np.eye(3)[i] for i in range(3) if x[i] >= hi[i] - 1e-12]
        normals += [-np.eye(3)[i] for i in range(3) if x[i] <= lo[i] + 1e-12]
        if not normals:
            np.testing.assert_allclose(grad, 0.0, atol=1e-9)
            continue
        _, resid = nnls(np.array(normals).T, -grad)
        assert resid <= 1e-7


@pytest.mark.filterwarnings("ignore:(OSQP exited|SCS returned):UserWarning")
@pytest.mark.parametrize("backend", ["osqp", "highs", "scs"])
def test_other_qpsolvers_backends_by_name(backend: str) -> None:
    """Any qpsolvers backend runs by name; none finds a better objective than the exact path."""
    solver = make_qp_solver(backend)
    assert isinstance(solver, QpsolversQP)
    compared = 0
    for kind, (p, q, G, h, lo, hi) in _instances(300, seed=3):
        if G.shape[0] > 6:
            continue  # at default tolerances OSQP calls some infeasible many-row instances solved
        ours, theirs = solve_exact(p, q, G, h, lo, hi), solver(p, q, G, h, lo, hi)
        if theirs.status == "failed":
            continue  # never a silent wrong answer: a failure is reported as such
        if theirs.status == "optimal" and ours.status == "infeasible":
            # a first-order backend may stop on a point of a barely infeasible problem: it must
            # violate something, or the exact verdict would be wrong
            x = theirs.x
            violation = max((G @ x - h).max(initial=0.0), (lo - x).max(), (x - hi).max())
            assert violation > 1e-6, (kind, theirs)
            compared += 1
            continue
        assert theirs.status == ours.status, (kind, theirs)
        if ours.status == "optimal":
            x = theirs.x
            tol = 1e-2  # first-order backends (OSQP, SCS) stop at loose default tolerances
            assert np.all(G @ x <= h + tol) and np.all(x >= lo - tol) and np.all(x <= hi + tol)
            f_ours = 0.5 * ours.x @ (p * ours.x) + q @ ours.x
            f_theirs = 0.5 * x @ (p * x) + q @ x
            # the theirs point may be slightly infeasible, hence slightly better; never by much
            assert f_theirs >= f_ours - 1e-2 * (1 + abs(f_ours))
            assert f_theirs <= f_ours + 1e-2 * (1 + abs(f_ours))
        compared += 1
    assert compared >= 200


def test_unknown_backend_suggests_a_name() -> None:
    with pytest.raises(ValueError, match="Did you mean 'clarabel'"):
        make_qp_solver("clarabl")


def test_clarabel_failure_is_reported_not_raised() -> None:
    solver = ClarabelQP()
    p, q, G, h, lo, hi = _instance(np.random.default_rng(0), 2, 1, "random")
    assert solver(p, q, G, h, lo, hi).status in ("optimal", "infeasible")

    def boom(*args, **kwargs):
        raise RuntimeError("solver crashed")

    solver._solver = type("Broken", (), {"update": boom, "solve": boom})()
    res = solver(p, q, G, h, lo, hi)
    assert res.status == "failed" and res.x is None and "crashed" in res.message


def test_the_inlined_one_input_path_of_solve_agrees_with_the_general_one() -> None:
    """solve() inlines the interval solver and its check; the general loop must agree."""
    from wrappers.qp import IntervalQP, QPProblem, solve

    class Plain:  # the same backend, but not recognised by the fast path
        name = "exact"

        def __call__(self, *args):
            return IntervalQP()(*args)

    rng = np.random.default_rng(7)
    for _ in range(3000):
        k = int(rng.integers(0, 4))
        G = [[float(g)] for g in rng.normal(size=k) * rng.choice([0.0, 1.0, 1e6], size=k)]
        h = (rng.normal(size=k) * rng.choice([1e-9, 1.0, 1e9])).tolist()
        q = [float(rng.choice([1.0, 1e15, 1.7e308])) * float(rng.uniform(-1.0, 1.0))]
        problem = QPProblem([1.0], q, G, h, [-1.0], [1.0])
        fast, general = solve(problem, (IntervalQP(),)), solve(problem, (Plain(),))
        assert fast.status == general.status, (problem, fast, general)
        if fast.status == "optimal":
            assert fast.x.tolist() == general.x.tolist()
