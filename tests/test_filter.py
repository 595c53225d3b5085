"""The safety filter: the QP it builds, its answers, its fallbacks and its configuration."""

from __future__ import annotations

import ast
import pathlib
import re
import subprocess
import sys
import warnings

import cvxpy as cp
import gymnasium as gym
import numpy as np
import pytest

import safe_envs  # noqa: F401
from safe_envs.spec import Barrier
from tests.rollouts import rollout_records
from tests.toy import toy_spec
from wrappers import SafetyFilter
from wrappers.qp import QPResult

ARM, ACC = "safe_envs/ArmReach-v0", "safe_envs/AdaptiveCruise-v0"


def _states(env_id: str, count: int, seed: int, **kwargs):
    """(spec, state) pairs: true states of random shielded and unshielded rollouts."""

    def choose(env, shield, x, _obs, rng, _episode):
        a = rng.uniform(-1, 1, env.action_space.shape)
        if rng.random() < 0.7:
            a = shield.filter(x, a).action
        return (shield.spec, x), a

    return rollout_records(env_id, count, seed, 60, choose, **kwargs)


def _reference_rows(spec, x, alpha, *, robust=True, sampled=True):
    """The zeroing condition written out from the spec's generic callables (eq. 9.31)."""
    values, grads = spec.barrier_values_and_grads(x)
    lf, lg = grads @ spec.f(x), grads @ spec.g(x)
    rhs = lf + np.where(values >= 0, np.minimum(alpha, 1 / spec.dt), alpha) * values
    if robust and spec.disturbance is not None:
        rhs = rhs + spec.disturbance.worst_case(grads)
    if sampled:
        rhs = rhs - 0.5 * spec.dt * np.array([b.rate_bound(x, spec.dt) for b in spec.barriers])
    return -lg, rhs


@pytest.mark.parametrize("env_id", [ARM, ACC])
@pytest.mark.parametrize("robust", [True, False])
@pytest.mark.parametrize("sampled", [True, False])
def test_rows_are_the_robust_sampled_data_zeroing_condition(env_id, robust, sampled) -> None:
    kwargs = {"joint_speed_noise": 0.1} if env_id == ARM else {}
    for spec, x in _states(env_id, 200, seed=0, **kwargs):
        f = SafetyFilter(spec, robust=robust, sampled_data=sampled)
        res = f.filter(x, np.zeros(spec.action_dim))
        G, b = _reference_rows(spec, x, spec.alpha, robust=robust, sampled=sampled)
        np.testing.assert_allclose(res.G, G, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(res.b, b, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(res.barrier_values, spec.barrier_values_and_grads(x)[0])


@pytest.mark.parametrize("which", ["inverse", "log"])
def test_reciprocal_rows_are_the_rcbf_condition(which: str) -> None:
    """``L_f B + L_g B u <= alpha(h)`` (eq. 9.29) for B = 1/h or -log(h/(1+h)), u random."""
    rng = np.random.default_rng(0)
    for spec, x in _states(ARM, 200, seed=1):
        values, grads = spec.barrier_values_and_grads(x)
        if np.any(values <= 0):
            continue
        f = SafetyFilter(spec, form="reciprocal", reciprocal_barrier=which, robust=False,
                         sampled_data=False, alpha=12.0)  # fmt: skip
        res = f.filter(x, np.zeros(spec.action_dim))
        dB = -1 / values**2 if which == "inverse" else -1 / (values * (1 + values))
        for _ in range(20):
            u = rng.uniform(-1, 1, spec.action_dim)
            lhs = dB * (grads @ (spec.f(x) + spec.g(x) @ u))
            rcbf_ok = lhs <= 12.0 * values + 1e-12 * (1 + np.abs(lhs))
            rows_ok = res.G @ u <= res.b + 1e-12 * (1 + np.abs(res.b))
            np.testing.assert_array_equal(rcbf_ok, rows_ok)


@pytest.mark.parametrize("env_id", [ARM, ACC])
def test_a_safe_reference_comes_back_bit_exact(env_id: str) -> None:
    rng = np.random.default_rng(0)
    unchanged = 0
    for spec, x in _states(env_id, 300, seed=2):
        f = SafetyFilter(spec)
        u = rng.uniform(-1, 1, spec.action_dim).astype(np.float32)
        res = f.filter(x, u)
        if np.all(res.G @ u.astype(np.float64) <= res.b):
            assert not res.intervened and res.correction_norm == 0.0
            assert res.action.tobytes() == u.astype(np.float64).tobytes()
            unchanged += 1
        else:
            assert res.intervened
    assert unchanged > 50


_PROJECTIONS: dict[tuple[int, int], tuple] = {}


def _cvxpy_projection(res, u_ref):
    """The projection as a cvxpy model, built once per shape (its data are parameters)."""
    shape = res.G.shape
    if shape not in _PROJECTIONS:
        k, m = shape
        u, ref = cp.Variable(m), cp.Parameter(m)
        lo, hi, G, b = cp.Parameter(m), cp.Parameter(m), cp.Parameter((k, m)), cp.Parameter(k)
        cons = [u >= lo, u <= hi, G @ u <= b]
        prob = cp.Problem(cp.Minimize(0.5 * cp.sum_squares(u - ref)), cons)
        _PROJECTIONS[shape] = prob, u, (ref, lo, hi, G, b)
    prob, u, params = _PROJECTIONS[shape]
    values = (u_ref, res.action_low, res.action_high, res.G, res.b)
    for par, val in zip(params, values, strict=True):
        par.value = np.asarray(val, dtype=np.float64)
    prob.solve(solver=cp.CLARABEL, tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12)
    return prob.status, u.value


@pytest.mark.parametrize(
    ("env_id", "kwargs"),
    [(ARM, {}), (ARM, {"n_obstacles": 3}), (ACC, {})],
    ids=["arm", "arm-3-obstacles", "cruise"],
)
def test_intervention_is_the_euclidean_projection(env_id: str, kwargs: dict) -> None:
    rng = np.random.default_rng(3)
    corrected = 0
    for spec, x in _states(env_id, 300, seed=3, **kwargs):
        u_ref = rng.uniform(-1.5, 1.5, spec.action_dim)
        exact = SafetyFilter(spec).filter(x, u_ref)
        library = SafetyFilter(spec, solver="clarabel").filter(x, u_ref)
        assert exact.satisfied() and library.satisfied(tol=1e-7)
        status, u_cvx = _cvxpy_projection(exact, u_ref)
        if exact.feasible:
            assert status == "optimal"
            np.testing.assert_allclose(exact.action, u_cvx, atol=1e-6)
            np.testing.assert_allclose(exact.action, library.action, atol=1e-6)
            corrected += exact.intervened
    assert corrected > 30


def test_non_finite_reference_gives_the_backup_and_flags_it() -> None:
    for spec, x in _states(ACC, 20, seed=4):
        for bad in (np.nan, np.inf, -np.inf):
            res = SafetyFilter(spec).filter(x, np.array([bad]))
            assert res.fallback == "non_finite_reference" and res.intervened
            np.testing.assert_array_equal(res.action, spec.backup(x))
            assert np.all(np.isfinite(res.action))


def test_non_finite_state_gives_a_finite_action() -> None:
    spec = gym.make(ACC).unwrapped.safety
    res = SafetyFilter(spec).filter(np.array([np.nan, 10.0, 50.0]), np.array([0.5]))
    assert res.fallback == "non_finite_state" and np.all(np.isfinite(res.action))


def test_wrong_shapes_raise_with_the_expected_shape() -> None:
    spec = gym.make(ACC).unwrapped.safety
    f = SafetyFilter(spec)
    with pytest.raises(ValueError, match=r"u_ref must have shape \(1,\)"):
        f.filter(np.array([20.0, 14.0, 80.0]), np.zeros(2))
    with pytest.raises(ValueError, match=r"x must be a state vector"):
        f.filter(np.zeros((2, 3)), np.zeros(1))
    with pytest.raises(ValueError, match=r"U_ref of shape \(N, 1\)"):
        f.filter_batch(np.zeros((4, 3)), np.zeros((3, 1)))


@pytest.mark.parametrize("mode", ["raises", "no_solution", "garbage"])
def test_a_broken_backend_gives_the_flagged_fallback(mode: str) -> None:
    spec = gym.make(ACC).unwrapped.safety
    x, u = np.array([20.0, 14.0, 80.0]), np.array([1.0])

    class Broken:
        name = "broken"

        def __call__(self, *args):
            if mode == "raises":
                raise RuntimeError("backend exploded")
            if mode == "no_solution":
                return QPResult(None, "failed", "broken", "no solution")
            return QPResult(np.array([1.0]), "optimal", "broken", "")  # violates the rows

    for solver in ("exact", "clarabel"):
        f = SafetyFilter(spec, solver=solver)
        f._backends = (Broken(),)  # every backend of the boundary broken the same way
        f._scalar_exact = False
        res = f.filter(x, u)
        assert res.fallback == "solver_failure" and res.backend == "backup"
        np.testing.assert_array_equal(res.action, [-1.0])
        assert res.message


def test_a_pulled_back_reference_that_fails_is_retried_from_the_clipped_proposal() -> None:
    """A huge proposal's pulled-back reference makes an ill-conditioned QP (the torque
    arm's region campaign met two, 1e15 proposals at infeasible rows, which the far reference
    reported as solver failures): the filter then solves from the clipped proposal, which
    answers (a checked, flagged projection) or proves infeasibility (the backup, with the
    true reason)."""
    from wrappers import CBFSafetyWrapper
    from wrappers.qp import ExactQP

    class FailsFarOut:
        name = "exact"

        def __call__(self, p, q, G, h, lo, hi):
            if max(abs(v) for v in q) > 1e3:
                return QPResult(None, "failed", "far", "ill-conditioned far out")
            return ExactQP()(p, q, G, h, lo, hi)

    env = CBFSafetyWrapper(gym.make("safe_envs/TorqueArmReach-v0", n_obstacles=2))
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    answered, sign = 0, np.ones(3)
    for t in range(150):  # huge proposals in random directions press the arm on its rows
        if t % 25 == 0:
            sign = rng.choice([-1.0, 1.0], 3)
        x, spec = env.unwrapped.state, env.unwrapped.safety
        env.step(1e300 * sign)
        if env.last_result.fallback != "rescaled_reference":
            continue  # the box's projection met the rows, or no QP was needed
        f = SafetyFilter(spec)
        f._backends = f._screened_backends = (FailsFarOut(),)
        res = f.filter(x, 1e300 * sign)
        assert "ill-conditioned far out" in res.message and "the clipped one" in res.message
        if res.fallback == "rescaled_reference":
            answered += 1
            assert res.satisfied()
        else:
            assert res.fallback == "infeasible" and res.backend == "backup"
    assert answered > 0


def _infeasible_acc_state():
    spec = gym.make(ACC).unwrapped.safety
    return spec, np.array([30.0, 0.0, 60.0])  # far too fast for the gap: outside the certified set


def test_infeasibility_with_the_backup_policy() -> None:
    spec, x = _infeasible_acc_state()
    res = SafetyFilter(spec).filter(x, np.array([0.3]))
    assert not res.feasible and res.fallback == "infeasible"
    np.testing.assert_array_equal(res.action, [-1.0])


def test_infeasibility_with_the_slack_policy_is_the_relaxed_optimum() -> None:
    spec, x = _infeasible_acc_state()
    rho = 1e4
    res = SafetyFilter(spec, relax="slack", slack_penalty=rho).filter(x, np.array([0.3]))
    assert not res.feasible and res.fallback == "infeasible" and max(res.slack) > 0
    assert -1.0 <= res.action[0] <= 1.0
    u, s = cp.Variable(1), cp.Variable(len(res.b))
    prob = cp.Problem(
        cp.Minimize(0.5 * cp.sum_squares(u - 0.3) + 0.5 * rho * cp.sum_squares(s)),
        [res.G @ u - s <= res.b, s >= 0, u >= -1, u <= 1],
    )
    prob.solve(solver=cp.CLARABEL)
    np.testing.assert_allclose(res.action, u.value, atol=1e-6)
    np.testing.assert_allclose(res.slack, s.value, atol=1e-5)


def test_reciprocal_form_outside_the_interior_falls_back() -> None:
    spec = gym.make(ACC).unwrapped.safety
    res = SafetyFilter(spec, form="reciprocal").filter(np.array([20.0, 20.0, 30.0]), np.ones(1))
    assert res.fallback == "outside_interior" and not res.feasible


def test_filter_batch_matches_the_single_state_filter() -> None:
    for env_id, kwargs in [(ACC, {}), (ARM, {}), (ARM, {"n_obstacles": 2})]:
        pairs = _states(env_id, 400, seed=5, **kwargs)
        spec = pairs[0][0]
        pairs = [p for p in pairs if p[0] is spec]
        X = np.stack([x for _, x in pairs])
        rng = np.random.default_rng(0)
        U = rng.uniform(-1.5, 1.5, (len(X), spec.action_dim))
        U[::17] = np.nan
        f = SafetyFilter(spec)
        batch = f.filter_batch(X, U)
        for i, (x, u) in enumerate(zip(X, U, strict=True)):
            single = f.filter(x, u)
            np.testing.assert_allclose(batch.actions[i], single.action, atol=1e-12)
            assert batch.intervened[i] == single.intervened
            assert batch.fallback[i] == (single.fallback is not None)
            assert batch.feasible[i] == (single.feasible and single.fallback is None)


@pytest.mark.parametrize(
    ("alpha", "match"),
    [
        (lambda h: h + 1.0, r"alpha\(0\) = 0"),
        (lambda h: -h, r"strictly increasing"),
        (lambda h: np.cos(h) - 1.0, r"strictly increasing"),
        (lambda h: float(h[0]), r"same shape"),
        (-1.0, r"alpha=-1.0 is out of range"),
    ],
)
def test_bad_alpha_is_rejected(alpha, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        SafetyFilter(toy_spec(), alpha=alpha)


def test_a_callable_alpha_is_used() -> None:
    spec = toy_spec(noise=0.0)
    f = SafetyFilter(spec, alpha=lambda h: h**3 + 0.5 * h, sampled_data=False)
    res = f.filter(np.array([0.5]), np.array([1.0]))
    assert res.b[0] == pytest.approx(0.5**3 + 0.25)


def test_alpha_below_the_certified_gain_warns() -> None:
    with pytest.warns(UserWarning, match="below the gain the spec certifies"):
        SafetyFilter(toy_spec(), alpha=0.1)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        SafetyFilter(toy_spec(), alpha=5.0)


def test_sampled_data_needs_rate_bounds() -> None:
    spec = toy_spec()
    bare = Barrier("bare", h=spec.barriers[0].h, grad=spec.barriers[0].grad)
    with pytest.raises(ValueError, match=r"rate_bound.*sampled_data=False"):
        SafetyFilter(spec, barriers=[bare])
    SafetyFilter(spec, barriers=[bare], sampled_data=False)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"form": "zeroin"}, r"Did you mean 'zeroing'"),
        ({"relax": "slak"}, r"Did you mean 'slack'"),
        ({"solver": "clarabl"}, r"Did you mean 'clarabel'"),
        ({"barriers": ["walll"]}, r"Did you mean 'wall'"),
        ({"reciprocal_barrier": "lg"}, r"Did you mean 'log'"),
        ({"slack_penalty": 0.0}, r"slack_penalty"),
    ],
)
def test_bad_configuration_fails_at_construction(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        SafetyFilter(toy_spec(), **kwargs)


def _module_level_imports(tree: ast.Module) -> list[str]:
    """The modules a file imports outside function bodies (at import time)."""
    names: list[str] = []
    todo: list[ast.AST] = list(tree.body)
    while todo:
        node = todo.pop()
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
            continue  # a function body runs on call: a lazy import is allowed there
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            names.append(node.module or "")
        todo.extend(ast.iter_child_nodes(node))
    return names


def test_no_environment_is_named_in_wrappers() -> None:
    """wrappers/ names no env, and imports neither SB3 nor torch at import time (design.md)."""
    root = pathlib.Path(__file__).resolve().parents[1] / "wrappers"
    pattern = re.compile(r"arm_?reach|cruise|ArmReach|AdaptiveCruise|safe_envs\.(arm|cruise)")
    for path in root.rglob("*.py"):
        text = path.read_text()
        code = re.sub(r'"""[\s\S]*?"""', "", text)  # docstrings may show examples
        assert not pattern.search(code), f"{path.name} names an environment"
        eager = [
            m
            for m in _module_level_imports(ast.parse(text))
            if m.split(".")[0] in ("stable_baselines3", "torch")
        ]
        assert not eager, f"{path.name} imports {eager} at import time"


def test_importing_wrappers_imports_neither_sb3_nor_torch() -> None:
    code = "import sys, wrappers; print(sorted({'stable_baselines3', 'torch'} & set(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout


def test_empty_batches_and_wrong_length_states() -> None:
    """N = 0 is a batch like any other; a state of the wrong length says which length it wants."""
    spec = gym.make(ACC).unwrapped.safety
    f = SafetyFilter(spec)
    out = f.filter_batch(np.zeros((0, 3)), np.zeros((0, 1)))
    assert out.actions.shape == (0, 1) and out.barrier_values.shape == (0, 2)
    assert out.fallback.shape == out.feasible.shape == out.intervened.shape == (0,)
    with pytest.raises(ValueError, match=r"shape \(3,\), got shape \(2,\)"):
        f.filter(np.zeros(2), np.zeros(1))
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        f.filter_batch(np.zeros((4, 2)), np.zeros((4, 1)))
