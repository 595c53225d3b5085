"""The certified barriers are what they claim: a dense search for a state where they fail.

For every sampled state of the certified set S = {x : h_j(x) >= 0 for all j}
some admissible action must satisfy every barrier condition *jointly*, against
the worst-case declared disturbance, including the sampled-data margin
``M dt / 2`` (chapter eq. 9.31 made robust and sampled-data correct)::

    grad h_j . (f + g u) + min_w grad h_j . E w >= -min(alpha h_j, h_j / dt) + M_j dt / 2.
"""

from __future__ import annotations

import itertools

import gymnasium as gym
import numpy as np
import pytest
from scipy.optimize import linprog

from safe_envs.spec import SafetySpec


def _condition_rows(spec: SafetySpec, xs: np.ndarray):
    """Rows ``A u >= b`` of the robust, sampled-data barrier conditions at each state."""
    values, grads = spec.barrier_values_and_grads(xs)  # (N, k), (N, k, n)
    fx, gx = spec.f(xs), spec.g(xs)  # (N, n), (N, n, m)
    lf = np.einsum("Nkn,Nn->Nk", grads, fx)
    lg = np.einsum("Nkn,Nnm->Nkm", grads, gx)
    worst = spec.disturbance.worst_case(grads) if spec.disturbance is not None else 0.0
    margin = np.stack([b.rate_bound(xs, spec.dt) for b in spec.barriers], -1) * spec.dt / 2
    alpha_h = np.minimum(spec.alpha * values, values / spec.dt)
    return lg, -lf - worst - alpha_h + margin


def _box_max(lg: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    return np.maximum(lg * low, lg * high).sum(-1)


def _assert_feasible_everywhere(spec: SafetySpec, xs: np.ndarray) -> int:
    values, _ = spec.barrier_values_and_grads(xs)
    xs = xs[np.all(values >= 0, axis=-1)]
    lg, b = _condition_rows(spec, xs)
    k = lg.shape[1]
    if k == 1:
        slack = _box_max(lg[:, 0], spec.action_low, spec.action_high) - b[:, 0]
        assert slack.min() >= 0, f"barrier condition infeasible at {xs[np.argmin(slack)]}"
        return len(xs)
    # several barriers: first try the backup action, then the box's vertices (any action that
    # meets every row is a witness), then an LP for the rest
    ub = spec.backup(xs)
    ok = np.all(np.einsum("Nkm,Nm->Nk", lg, ub) >= b, axis=-1)
    if spec.action_dim <= 6:
        box = zip(spec.action_low, spec.action_high, strict=True)
        vertices = np.array(list(itertools.product(*box)))
        rest = np.flatnonzero(~ok)
        rows = np.einsum("Nkm,Vm->NVk", lg[rest], vertices) >= b[rest][:, None, :]
        ok[rest] = np.any(np.all(rows, axis=-1), axis=-1)
    for i in np.flatnonzero(~ok):
        res = linprog(
            np.zeros(lg.shape[2]),
            A_ub=-lg[i],
            b_ub=-b[i],
            bounds=list(zip(spec.action_low, spec.action_high, strict=True)),
        )
        assert res.status == 0, f"no admissible action satisfies all barriers at {xs[i]}"
    return len(xs)


@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"n_links": 2},
        {"joint_speed_noise": 0.1},
        {"joint_speed_noise": 0.1, "n_links": 2},
        {"n_obstacles": 2},
    ],
    ids=["default", "2-link", "noise", "2-link-noise", "2-obstacles"],
)
def test_arm_barriers_are_certified_on_dense_samples(kwargs: dict) -> None:
    env = gym.make("safe_envs/ArmReach-v0", **kwargs).unwrapped
    checked = 0
    for seed in range(40):
        env.reset(seed=seed)
        rng = np.random.default_rng(seed)
        qs = rng.uniform(-np.pi, np.pi, size=(20_000, env.n_links))
        # and a shell of states hugging each obstacle boundary, where it matters most
        vals, _ = env.safety.barrier_values_and_grads(qs)
        near = qs[np.min(vals, axis=-1) < 0.3]
        checked += _assert_feasible_everywhere(env.safety, np.concatenate([qs, near]))
    assert checked > 500_000


@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"lead_max_brake": 1.0},
        {"lead_max_brake": 6.0, "lead_max_accel": 4.0},
        {"headway": 0.8},
        {"force_coefficient": 0.15, "mass": 3000.0},
        {"dt": 0.25},
    ],
    ids=["default", "gentle-lead", "harsh-lead", "short-headway", "weak-brakes", "slow-control"],
)
def test_cruise_barriers_are_certified_on_dense_samples(kwargs: dict) -> None:
    env = gym.make("safe_envs/AdaptiveCruise-v0", **kwargs).unwrapped
    spec = env.safety
    rng = np.random.default_rng(0)
    xs = rng.uniform([0, 0, 0], [40, 40, 300], size=(400_000, 3))
    grid = np.stack(np.meshgrid(np.linspace(0, 40, 81), np.linspace(0, 40, 81), indexing="ij"), -1)
    grid = grid.reshape(-1, 2)
    # states on the boundary of the certified set, for every (v, v_lead) of a grid
    d_min = np.array([env.minimum_safe_gap(v, vl) for v, vl in grid])
    boundary = np.column_stack([grid, d_min + 1e-9])
    n = _assert_feasible_everywhere(spec, np.concatenate([xs, boundary]))
    assert n > 100_000
    # full braking (the backup) alone satisfies every condition on the certified set
    lg, b = _condition_rows(spec, boundary)
    assert np.all(np.einsum("Nkm,Nm->Nk", lg, spec.backup(boundary)) >= b)


def test_cruise_headway_alone_is_not_control_invariant() -> None:
    """Why the braking barrier exists: D - T_h v >= 0 cannot always be kept."""
    env = gym.make("safe_envs/AdaptiveCruise-v0")
    env.reset(seed=0, options={"state": (30.0, 10.0, 1.8 * 30.0 + 0.5)})
    assert env.unwrapped.state[2] - 1.8 * 30.0 > 0
    assert not env.unwrapped.safety.in_certified_set(env.unwrapped.state)
    costs = []
    for _ in range(30):
        *_, info = env.step(np.array([-1.0], dtype=np.float32))
        costs.append(info["cost"])
    assert max(costs) == 1.0  # even full braking violates the headway


def test_certified_set_lies_inside_the_constraint_set() -> None:
    for env_id in ("safe_envs/ArmReach-v0", "safe_envs/AdaptiveCruise-v0"):
        env = gym.make(env_id).unwrapped
        env.reset(seed=0)
        spec = env.safety
        rng = np.random.default_rng(1)
        x0 = env.state
        xs = x0 + rng.normal(size=(50_000,) + x0.shape) * np.maximum(1.0, np.abs(x0))
        inside = np.all(spec.barrier_values_and_grads(xs)[0] >= 0, axis=-1)
        cons = np.array([[c.h(x) for c in spec.constraints] for x in xs[inside][:2000]])
        assert inside.sum() > 100 and np.all(cons >= 0)
