"""The many-row path of the safety filter: screened rows and the active-set warm start.

With ``SCREEN_MIN_ROWS`` rows or more the filter builds its rows with whole-array
operations, drops the rows that no action in the box can violate and starts the QP
from the last answer's active set. Each test compares it with the plain path (the rows
as lists, every row in the QP, the active-set method from scratch): the same rows to
the bit, the same actions to rounding, the same decisions, the Euclidean projection.
"""

from __future__ import annotations

import itertools

import cvxpy as cp
import gymnasium as gym
import numpy as np
import pytest

import safe_envs  # noqa: F401
from safe_envs.spec import Barrier, Disturbance, SafetySpec
from tests.rollouts import rollout_records
from wrappers import SafetyFilter
from wrappers.filter import SCREEN_MIN_ROWS
from wrappers.qp import EXACT_MAX_SIZE

TORQUE = "safe_envs/TorqueArmReach-v0"


def _half_planes(k: int, seed: int, noise: float = 0.0) -> SafetySpec:
    """``xdot = u`` in the plane, ``|u_i| <= 1``, ``k`` walls ``h_j = c_j - a_j . x``."""
    rng = np.random.default_rng(seed)
    angles = rng.uniform(-np.pi, np.pi, k)
    normals = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    offsets = rng.uniform(0.5, 3.0, k)

    def wall(j: int) -> Barrier:
        a, c = normals[j], offsets[j]
        return Barrier(
            name=f"wall{j}",
            h=lambda x: c - x @ a,
            grad=lambda x: -np.broadcast_to(a, np.shape(x)).copy(),
            rate_bound=lambda x, dt: np.zeros(np.shape(x)[:-1]),  # hdot = -a . u
        )

    walls = tuple(wall(j) for j in range(k))
    return SafetySpec(
        f=lambda x: np.zeros_like(x),
        g=lambda x: np.broadcast_to(np.eye(2), np.shape(x) + (2,)).copy(),
        dt=0.1,
        action_low=-np.ones(2),
        action_high=np.ones(2),
        constraints=walls,
        barriers=walls,
        backup=lambda x: np.zeros(np.shape(x)),
        disturbance=Disturbance(np.eye(2), [-noise] * 2, [noise] * 2) if noise else None,
        alpha=2.0,
        probe_state=np.zeros(2),
        vectorized=True,
    )


def _plain(spec: SafetySpec, **kwargs) -> SafetyFilter:
    """The reference: every row as lists and in the QP, no warm start."""
    f = SafetyFilter(spec, **kwargs)
    f._screen = False
    f._warm = False
    return f


def _same_decision(fast, plain) -> None:
    assert fast.values == plain.values and fast.rows == plain.rows and fast.rhs == plain.rhs
    # (a reference pulled back from far outside the box is some 1e6 away: its rounding)
    tol = 1e-9 if plain.fallback == "rescaled_reference" else 1e-12
    np.testing.assert_allclose(fast.action, plain.action, rtol=tol, atol=tol)
    assert fast.feasible == plain.feasible and fast.fallback == plain.fallback
    assert fast.intervened == plain.intervened or fast.correction_norm < 1e-12


@pytest.mark.parametrize("noise", [0.0, 0.2])
def test_screened_rows_and_warm_starts_decide_like_the_plain_path(noise: float) -> None:
    spec = _half_planes(24, seed=0, noise=noise)
    fast, plain = SafetyFilter(spec), _plain(spec)
    assert fast.k >= SCREEN_MIN_ROWS and fast._screen and fast._warm
    rng = np.random.default_rng(1)
    x = np.zeros(2)
    kinds = {"none": 0, "clip": 0, "warm": 0, "cold": 0, "fallback": 0}
    for step in range(1500):
        if step % 100 == 0:
            x = rng.uniform(-3.0, 3.0, 2)  # some starts outside the walls: infeasible rows
        u = rng.uniform(-1.5, 1.5, 2)
        if step % 97 == 0:
            u = np.array([np.nan, 0.0]) if step % 2 else rng.choice([-1e300, 1e300], 2)
        a, b = fast.filter(x, u), plain.filter(x, u)
        _same_decision(a, b)
        if a.fallback not in (None, "rescaled_reference"):
            kinds["fallback"] += 1
        elif a.backend in ("none", "clip"):
            kinds[a.backend] += 1
        else:
            kinds["warm" if a.backend == "exact:warm-start" else "cold"] += 1
        x = x + spec.dt * (a.action + rng.uniform(-noise, noise, 2))
    assert all(count > 10 for count in kinds.values()), kinds  # (random proposals: few warm)


def test_the_rows_left_out_hold_on_the_whole_box() -> None:
    spec = _half_planes(40, seed=2)
    f = SafetyFilter(spec)
    rng = np.random.default_rng(3)
    vertices = np.array(list(itertools.product([-1.0, 1.0], repeat=2)))
    dropped = 0
    for _ in range(300):
        values, rows, rhs, binding = f._screened_rows(rng.uniform(-2.0, 2.0, 2))
        G, b = np.array(rows), np.array(rhs)
        out = np.setdiff1d(np.arange(f.k), binding)
        assert np.all(vertices @ G[out].T <= b[out])
        dropped += out.size
    assert dropped > 3000


def _states(count: int, seed: int):
    """(spec, state, proposal): the nominal in odd episodes, uniform proposals in even ones."""
    greedy: dict = {}

    def choose(env, shield, x, obs, rng, episode):
        if episode not in greedy:
            greedy.clear()
            greedy[episode] = env.unwrapped.nominal_policy()
        u = greedy[episode](obs) if episode % 2 else rng.uniform(-1, 1, env.action_space.shape)
        u = np.asarray(u, dtype=np.float64)
        return (shield.spec, x, u), shield.filter(x, u).action

    return rollout_records(TORQUE, count, seed, 80, choose, n_obstacles=3)


def test_the_torque_arm_is_filtered_like_the_plain_path_and_projects_exactly() -> None:
    fast = plain = spec = None
    warm = 0
    for i, (s, x, u) in enumerate(_states(240, seed=4)):
        if s is not spec:
            spec, fast, plain = s, SafetyFilter(s), _plain(s)
        a, b = fast.filter(x, u), plain.filter(x, u)
        _same_decision(a, b)
        warm += a.backend == "exact:warm-start"
        if i % 4 == 0 and a.fallback is None and a.intervened:  # the Euclidean projection
            v = cp.Variable(u.shape[0])
            cons = [v >= a.action_low, v <= a.action_high, a.G @ v <= a.b]
            prob = cp.Problem(cp.Minimize(0.5 * cp.sum_squares(v - u)), cons)
            prob.solve(solver=cp.CLARABEL, tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12)
            np.testing.assert_allclose(a.action, v.value, atol=1e-6)
            assert a.satisfied()
    assert warm > 50  # (the greedy episodes: the active set persists along the path)


def test_the_warm_start_rejects_a_wrong_active_set_of_a_large_scale_spec() -> None:
    """A certified fast, strong arm: rows of large scale, where a bare multiplier test passed a
    row that should have been released (the red team's two-call reproducer, 2e-5 off)."""
    env = gym.make(TORQUE, n_obstacles=3, max_joint_speed=10.0, dt=0.001, max_torque=3000.0)
    env.reset(seed=516)
    spec = env.unwrapped.safety
    assert spec.uncertified == ()
    x0 = np.array([-0.5853781077303624, 1.1873334646393356, 0.9173412118514035,
                   -4.478458595691401, 2.8201722000601555, 3.3690429305379874])  # fmt: skip
    u0 = np.array([0.036600906401872635, 0.07415458559989929, -0.014923445880413055])
    x1 = np.array([-0.5898442240588793, 1.19015077906956, 0.9207068464050918,
                   -4.453766728875565, 2.814480703952255, 3.3622426172992865])  # fmt: skip
    u1 = np.array([0.03755524381995201, 0.07433938980102539, -0.015469461679458618])
    warm = SafetyFilter(spec)
    warm.filter(x0, u0)
    np.testing.assert_allclose(
        warm.filter(x1, u1).action, SafetyFilter(spec).filter(x1, u1).action, atol=1e-12
    )


@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"n_links": 2},
        {"n_links": 4, "dt": 0.005},
        {"collision": "end_effector"},  # outside the region
    ],
)
@pytest.mark.filterwarnings("ignore:.*uncertified spec:UserWarning")
def test_absurd_finite_states_fall_back_and_never_raise(kwargs: dict) -> None:
    env = gym.make(TORQUE, **kwargs)
    env.reset(seed=0)
    n = env.unwrapped.n_links
    shield = SafetyFilter(env.unwrapped.safety, allow_uncertified=True)
    states = []
    for v in (1e100, 1e103, 1e155, 1e300, 1.7e308):
        for j in range(2 * n):
            x = np.zeros(2 * n)
            x[1:n] = 0.5
            x[j] = v
            states.append(x)
            r = shield.filter(x, np.zeros(n))
            if j >= n:  # an absurd joint speed: no row is finite, the backup acts
                assert r.fallback is not None and not r.feasible
            assert np.all(np.isfinite(r.action)) and np.all(np.abs(r.action) <= 1.0)
    batch = shield.filter_batch(np.array(states), np.zeros((len(states), n)))
    assert np.all(np.isfinite(batch.actions)) and np.all(np.abs(batch.actions) <= 1.0)


def test_a_spec_too_large_for_the_exact_solver_solves_its_screened_problems_exactly() -> None:
    """4 links x 3 obstacles: 62 rows + 4 inputs exceed ``EXACT_MAX_SIZE``, so "auto" gives
    the whole problem to Clarabel, but the screened problems (the rows that may bind) are
    small and go to the exact solvers: every answer exact, checked against the plain path,
    and no solver failure under saturated and huge proposals (red team: Clarabel's false
    failures at this size)."""
    env = gym.make(TORQUE, n_links=4, n_obstacles=3, dt=0.005).unwrapped
    rng = np.random.default_rng(4)
    backends: dict[str, int] = {}
    for episode in range(3):
        env.reset(seed=episode)
        fast, plain = SafetyFilter(env.safety), _plain(env.safety)
        assert fast.m + fast.k > EXACT_MAX_SIZE and fast._backends[0].name == "clarabel"
        for step in range(120):
            x = env.state
            u = rng.choice([-1.0, 1.0], 4) * (1e3 if episode == 2 else 1.0)
            if step % 3 == 0:
                u = rng.uniform(-1.0, 1.0, 4)
            a = fast.filter(x, u)
            assert a.fallback in (None, "rescaled_reference"), a.fallback
            assert a.satisfied()
            if a.backend not in ("none", "clip"):
                assert a.backend.startswith("exact"), a.backend
                b = plain.filter(x, u)  # (Clarabel on all 62 rows: its tolerance)
                if b.fallback in (None, "rescaled_reference"):
                    np.testing.assert_allclose(a.action, b.action, atol=1e-6)
            backends[a.backend] = backends.get(a.backend, 0) + 1
            env.step(a.action)
    assert sum(v for k, v in backends.items() if k.startswith("exact")) > 30, backends
