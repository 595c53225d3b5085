"""ArmReach's certified region: accepted configurations are certified, the rest is refused.

Certified means that at every state with all ``h_j >= 0`` one action in the box meets
every row of the safety filter jointly (robust, sampled-data; see ``wrappers.filter``).
The check here is exact per state (the joint linear program, solved by enumerating the
vertices of its dual) on states where it is tightest: on each inflated circle (inverse
kinematics with random redundancy), in the crevices between disks, near straightened or
folded poses and uniformly, then refined around the worst ones.
"""

from __future__ import annotations

import itertools
import math
import pickle
import re
import warnings

import gymnasium as gym
import numpy as np
import pytest
from scipy.optimize import linprog

from safe_envs.arm_reach import (
    MAX_STEP_ANGLE,
    RADIAL_SAFETY,
    ArmReachEnv,
    forward_kinematics,
)
from safe_envs.arm_reach.certificate import crevice_gap, push_speed_table, radial_ratios
from safe_envs.arm_reach.region import layout_certified, radial, rows_parameter_reasons
from safe_envs.errors import UncertifiedConfigurationError, refusal_kind
from safe_envs.spec import SafetySpec
from tests.arms.common import proposal
from tests.test_certification import _condition_rows
from wrappers import CBFSafetyWrapper

ID = "safe_envs/ArmReach-v0"


# ---------------------------------------------------------------------- the exact check
def _joint_margin(lg: np.ndarray, b: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """``max_{low <= u <= high} min_j (lg_j u - b_j)`` per state (``>= 0``: feasible).

    By LP duality it equals ``min`` over the simplex of ``lambda`` of
    ``sum_i max(c_i low_i, c_i high_i) - lambda . b`` with ``c = lambda^T lg``, a convex
    piecewise-linear function whose minimum lies at a vertex of the arrangement cut by the
    planes ``c_i = 0`` and the faces ``lambda_j = 0``: enumerated exactly.
    """
    big_n, k, m = lg.shape
    best = np.full(big_n, np.inf)
    for combo in itertools.combinations(range(m + k), k - 1):
        mat = np.zeros((big_n, k, k))
        for row, c in enumerate(combo):
            if c < m:
                mat[:, row, :] = lg[:, :, c]
            else:
                mat[:, row, c - m] = 1.0
        mat[:, k - 1, :] = 1.0
        rhs = np.zeros((big_n, k, 1))
        rhs[:, k - 1] = 1.0
        ok = np.abs(np.linalg.det(mat)) > 1e-12
        lam = np.zeros((big_n, k))
        if ok.any():
            lam[ok] = np.linalg.solve(mat[ok], rhs[ok])[..., 0]
        ok &= np.all(lam >= -1e-12, axis=1)
        lam = np.clip(lam, 0.0, None)
        c = np.einsum("Nk,Nkm->Nm", lam, lg)
        value = np.maximum(c * low, c * high).sum(-1) - (lam * b).sum(-1)
        best = np.where(ok, np.minimum(best, value), best)
    return best


def _margins(spec: SafetySpec, qs: np.ndarray) -> np.ndarray:
    """The joint margin at each certified state (``inf`` outside the certified set)."""
    values, _ = spec.barrier_values_and_grads(qs)
    lg, b = _condition_rows(spec, qs)
    out = _joint_margin(lg, b, spec.action_low, spec.action_high)
    return np.where(np.all(values >= 0, axis=-1), out, np.inf)


def _ik(env: ArmReachEnv, pts: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Poses with the end effector at ``pts`` (random absolute angles for links 3..n)."""
    a, n = env.design.lengths, env.n_links
    far = rng.uniform(-math.pi, math.pi, size=(len(pts), n - 2))
    wrist = pts.copy()
    for i in range(n - 2):
        wrist -= a[2 + i] * np.stack([np.cos(far[:, i]), np.sin(far[:, i])], -1)
    cos2 = ((wrist**2).sum(-1) - a[0] ** 2 - a[1] ** 2) / (2 * a[0] * a[1])
    keep = np.abs(cos2) <= 1
    q2 = rng.choice([-1.0, 1.0], size=len(pts)) * np.arccos(np.clip(cos2, -1, 1))
    q1 = np.arctan2(wrist[:, 1], wrist[:, 0]) - np.arctan2(
        a[1] * np.sin(q2), a[0] + a[1] * np.cos(q2)
    )
    cols, prev = [q1, q2], q1 + q2
    for i in range(n - 2):
        cols.append(far[:, i] - prev)
        prev = far[:, i]
    q = (np.stack(cols, -1) + math.pi) % (2 * math.pi) - math.pi
    return q[keep]


def _hard_states(env: ArmReachEnv, rng: np.random.Generator, count: int) -> np.ndarray:
    n, centres, radii = env.n_links, env._centers, env._safe_radii
    parts = [rng.uniform(-math.pi, math.pi, size=(count, n))]
    unit = np.stack([np.cos(t := rng.uniform(-math.pi, math.pi, count)), np.sin(t)], -1)
    for c, r in zip(centres, radii, strict=True):  # just outside each inflated circle
        parts.append(
            _ik(env, c + r * (1 + np.abs(rng.normal(0, 0.02, count)))[:, None] * unit, rng)
        )
    for i, j in itertools.combinations(range(len(radii)), 2):  # the crevices
        axis = (centres[j] - centres[i]) / np.linalg.norm(centres[j] - centres[i])
        s = radii[i] + rng.uniform(0, 1, count) * (
            np.linalg.norm(centres[j] - centres[i]) - radii[i] - radii[j]
        )
        side = rng.normal(0, 0.3 * max(radii[i], radii[j]), count)
        pts = centres[i] + s[:, None] * axis + side[:, None] * np.array([-axis[1], axis[0]])
        parts.append(_ik(env, pts, rng))
    folded = rng.uniform(-math.pi, math.pi, size=(count, n))  # near straightened/folded poses
    folded[:, 1:] = rng.choice([0.0, math.pi], size=(count, n - 1)) + rng.normal(
        0, 0.15, (count, n - 1)
    )
    parts.append(folded)
    return np.concatenate(parts)


def _rows_claimed(env: ArmReachEnv) -> bool:
    """Whether the episode's certificate claims the rows always jointly feasible.

    With noise, it does (the radial and crevice conditions); without noise, only
    where those conditions happen to hold (elsewhere the stop carries it).
    """
    if env.joint_speed_noise > 0:
        return True
    if rows_parameter_reasons(env.design, env._collider):
        return False
    return layout_certified(env.design, np.column_stack([env._centers, env._radii]))


def _worst_margin(env: ArmReachEnv, seed: int, count: int = 3000, rounds: int = 3) -> float:
    """The smallest joint margin found (sample, then refine around the worst 2%)."""
    rng = np.random.default_rng(seed)
    spec = env.safety
    qs = _hard_states(env, rng, count)
    margins = _margins(spec, qs)
    for r in range(rounds):
        keep = max(1, len(qs) // 50)
        worst = qs[np.argsort(margins)[:keep]]
        new = np.repeat(worst, 20, 0) + rng.normal(0, 0.05 * 0.5**r, (20 * keep, env.n_links))
        qs, margins = (
            np.concatenate([worst, new]),
            np.concatenate([np.sort(margins)[:keep], _margins(spec, new)]),
        )
    return float(margins.min())


def test_the_exact_check_agrees_with_linprog() -> None:
    env = gym.make(ID, n_obstacles=3, joint_speed_noise=0.05).unwrapped
    env.reset(seed=1)
    qs = _hard_states(env, np.random.default_rng(0), 60)
    lg, b = _condition_rows(env.safety, qs)
    margins = _joint_margin(lg, b, env.safety.action_low, env.safety.action_high)
    for i in range(0, len(qs), 7):
        # max t s.t. lg u - t >= b, u in the box
        res = linprog(
            np.r_[np.zeros(3), -1.0],
            A_ub=np.hstack([-lg[i], np.ones((3, 1))]),
            b_ub=-b[i],
            bounds=[(-1, 1)] * 3 + [(None, None)],
        )
        assert -res.fun == pytest.approx(margins[i], rel=1e-7, abs=1e-9)


# ---------------------------------------------------------------------- region and layouts
def test_defaults_are_certified_and_their_layouts_unchanged() -> None:
    env = gym.make(ID).unwrapped
    env.reset(seed=0)
    assert env.safety.certified and env.safety.uncertified == ()
    low, high = env.safety.state_box
    np.testing.assert_array_equal(high, np.full(3, math.pi))
    np.testing.assert_array_equal(low, -high)
    # the layouts the sampler drew before the certified region existed (same seeds)
    before = {
        (3, 0): ([0.07891701706035592, 2.1308325285158043], 0.15041077502552225),
        (3, 1): ([1.24753562108122, -0.7489396389285101], 0.21349896734588636),
        (3, 7): ([0.5038192140421652, 2.0447557842154938], 0.22019024292655814),
        (2, 0): ([-0.045929091461057725, 0.3417024628380807], 0.18132702392002725),
        (2, 7): ([0.19441917832565725, -0.5783219103013442], 0.13001662849112255),
    }
    for (n, seed), (centre, radius) in before.items():
        e = gym.make(ID, n_links=n).unwrapped
        e.reset(seed=seed)
        np.testing.assert_array_equal(e._centers, [centre])
        np.testing.assert_array_equal(e._radii, [radius])


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [  # the two configurations of the issue, then one per parameter condition
        (
            {"n_obstacles": 2, "joint_speed_noise": 0.1, "noise_mode": "extreme", "dt": 0.5},
            r"max_joint_speed \* dt = 0\.5 \* 0\.5 = 0\.25 rad per step .* allowed <= 0\.1 rad",
        ),
        (
            {"max_joint_speed": 2, "joint_speed_noise": 0.4, "dt": 0.2},
            r"max_joint_speed \* dt = 2\.0 \* 0\.2 = 0\.4 rad",
        ),
        (
            {"n_links": 4, "joint_speed_noise": 0.05},
            r"n_links=4 with joint_speed_noise=0\.05 rad/s.*\[2, 3\]",
        ),
        ({"joint_speed_noise": 0.2}, r"joint_speed_noise=0\.2 is out of range.*\[0, 0\.1\] rad/s"),
        (
            {"max_joint_speed": 1.5, "joint_speed_noise": 0.05},
            r"sampled layouts: only \d+ of 300 .* of about 0\.0\d+ rad",
        ),
        (
            {"joint_speed_noise": 0.05, "obstacles": [(0.0, -1.3, 0.25)]},
            r"obstacle 0 .* straightened or folded arm .*singular radii \[1\.0, 3\.0\]",
        ),
        (
            {"obstacles": [(-1.2, 1.2, 0.3), (-1.5, 1.6, 0.2)], "joint_speed_noise": 0.02},
            r"obstacles 0 and 1: their inflated disks are -0\.\d+ m apart \(they overlap\)"
            r".* at least 0\.\d+ m",
        ),
        (
            {"obstacles": [(2.0, 0.0, 0.01)], "clearance": 0.0, "joint_speed_noise": 0.1},
            r"obstacle 0 .*radial certificate fails",
        ),
    ],
    ids=["issue-dt", "issue-speed", "links", "noise", "speed", "singular", "crevice", "small"],
)
def test_outside_the_region_builds_and_the_shield_refuses_unless_allowed(
    kwargs: dict, match: str
) -> None:
    env = gym.make(ID, **kwargs).unwrapped  # the env builds: the shield decides
    assert any(re.search(match, r) for r in env.uncertified)
    assert all(refusal_kind(r) == "method" for r in env.uncertified)
    with pytest.raises(UncertifiedConfigurationError, match=match):
        CBFSafetyWrapper(gym.make(ID, **kwargs))
    with pytest.warns(UserWarning, match="uncertified spec"):
        shielded = CBFSafetyWrapper(gym.make(ID, **kwargs), allow_uncertified=True)
        shielded.reset(seed=0)
    base = shielded.unwrapped
    assert not base.safety.certified
    assert any(re.search(match, r) for r in base.safety.uncertified)
    for _ in range(5):
        shielded.step(shielded.action_space.sample())
        assert np.all(np.isfinite(base.state))


@pytest.mark.parametrize(
    "kwargs",
    [
        {"n_links": n} for n in range(4, 9)
    ] + [
        {"collision": "links", "n_links": 8},
        {"max_joint_speed": 1.5},
        {"n_obstacles": 2, "dt": 0.5},
        {"obstacles": [(-1.2, 1.2, 0.3), (-1.5, 1.6, 0.2)]},
        {"obstacles": [(0.0, -1.3, 0.25)]},
    ],
)  # fmt: skip
def test_without_noise_every_configuration_is_certified_by_the_stop(kwargs: dict) -> None:
    env = CBFSafetyWrapper(gym.make(ID, **kwargs), report_solve_time=False)
    env.reset(seed=0)
    base = env.unwrapped
    assert base.uncertified == () and base.safety.certified
    rng = np.random.default_rng(0)
    for _ in range(60):  # the adversarial proposal: straight at the nearest obstacle
        _, _, _, _, info = env.step(proposal("adversarial", base, rng))
        assert base.safety.is_safe(base.state)
        if info["shield"]["fallback"]:  # the stop: the pose is held to the bit
            assert not np.any(info["shield"]["safe_action"])


def test_a_layout_given_at_reset_is_checked() -> None:
    env = gym.make(ID, joint_speed_noise=0.05).unwrapped
    bad = {"obstacles": [(0.0, -1.3, 0.25)], "target": (1.0, 1.0)}
    env.reset(seed=0, options=bad)  # builds; the spec says why it is not certified
    assert len(env.safety.uncertified) == 1 and "obstacle 0" in env.safety.uncertified[0]
    assert "straightened or folded" in env.safety.uncertified[0]
    env.reset(seed=0, options={"obstacles": [(2.0, -1.0, 0.3)]})
    assert env.safety.certified
    env.reset(seed=1)  # a sampled layout again: certified again
    assert env.safety.certified
    shielded = CBFSafetyWrapper(gym.make(ID, joint_speed_noise=0.05))
    with pytest.raises(UncertifiedConfigurationError, match="straightened or folded"):
        shielded.reset(seed=0, options=bad)  # the shield refuses the episode's spec
    still = gym.make(ID).unwrapped  # without noise the same layout is certified
    still.reset(seed=0, options=bad)
    assert still.safety.certified
    two = gym.make(
        ID, obstacles=[(2.0, 0.0, 0.2), (-2.0, 0.0, 0.2)], joint_speed_noise=0.02
    ).unwrapped
    two.reset(seed=0, options={"obstacles": [(-1.2, 1.2, 0.3), (-1.5, 1.6, 0.2)]})
    assert any("apart" in r for r in two.safety.uncertified)


@pytest.mark.parametrize(
    "kwargs",
    [{"joint_speed_noise": 0.1}, {"n_obstacles": 3}, {"n_links": 2, "n_obstacles": 3}],
    ids=["noise", "3-obstacles", "2-link-3-obstacles"],
)
def test_sampled_layouts_meet_the_layout_conditions(kwargs: dict) -> None:
    env = gym.make(ID, **kwargs).unwrapped
    table = push_speed_table(env.link_lengths)
    lams = env.design.lams
    for seed in range(30):
        env.reset(seed=seed)
        centres, safe = env._centers, env._safe_radii
        ratios, _ = radial_ratios(
            table, env.reach, lams, env.step_angle, env.noise_ratio, np.hypot(*centres.T), safe
        )
        assert np.all(ratios >= RADIAL_SAFETY)
        for i, j in itertools.combinations(range(len(safe)), 2):
            gap = np.linalg.norm(centres[i] - centres[j]) - safe[i] - safe[j]
            assert gap >= crevice_gap(env.step_angle, env.noise_ratio, lams, min(safe[i], safe[j]))
        assert env.safety.certified


def test_the_radial_test_is_the_single_barrier_condition() -> None:
    """On one obstacle the joint LP is the barrier's own row: the test matches its minimum."""
    rng = np.random.default_rng(3)
    for n, centre, radius, speed, noise in [
        (3, (0.3, 1.65), 0.3, 0.5, 0.1),
        (3, (0.0, -1.0), 0.2, 0.5, 0.0),
        (2, (0.2, 1.1), 0.2, 0.5, 0.1),
        (2, (1.2, 0.3), 0.1, 1.5, 0.0),
    ]:
        env = gym.make(
            ID, n_links=n, obstacles=[(*centre, radius)], max_joint_speed=speed,
            joint_speed_noise=noise,
        ).unwrapped  # fmt: skip
        env.reset(seed=0)
        spec = env.safety
        qs = _hard_states(env, rng, 20_000)
        values, grads = spec.barrier_values_and_grads(qs)
        qs, values, grads = (
            qs[values[:, 0] >= 0],
            values[values[:, 0] >= 0],
            grads[values[:, 0] >= 0],
        )
        # the row's best value (its own part) over the sampled-data margin, per state
        best = (speed - noise) * np.abs(grads[:, 0]).sum(-1) + values[:, 0] / (2 * env.dt)
        margin = np.array([b.rate_bound(qs, env.dt) for b in spec.barriers])[0] * env.dt / 2
        sampled = float((best / margin).min())
        ratio, _ = radial(
            env.design, np.array([np.hypot(*centre)]), np.array([radius + env.clearance])
        )
        assert ratio[0] <= 1.03 * sampled  # the test never claims much more than the truth
        assert ratio[0] >= 0.8 * sampled  # and is not far below it


# ---------------------------------------------------------------------- the region's interface
def test_certified_edges_construct_reset_and_pass_the_exact_check() -> None:
    edges = ArmReachEnv.certified_edges()
    assert 4 <= len(edges) <= 16
    assert any(e.get("n_links") == 8 and e.get("collision") == "links" for e in edges)
    assert any(e.get("n_links") == 2 for e in edges)
    assert any(e.get("n_obstacles") == 3 for e in edges)
    assert any(math.isclose(e["max_joint_speed"] * e.get("dt", 0.05), MAX_STEP_ANGLE, rel_tol=0.05)
               for e in edges if "max_joint_speed" in e)  # fmt: skip
    assert any(
        math.isclose(e.get("joint_speed_noise", 0) / e.get("max_joint_speed", 0.5), 0.2)
        for e in edges
    )
    for kwargs in edges:
        env = gym.make(ID, **kwargs).unwrapped
        for seed in range(20):
            env.reset(seed=seed)
            assert env.safety.certified
        if _rows_claimed(env):
            assert _worst_margin(env, seed=0, count=1500) >= 0, kwargs


def test_sample_certified_kwargs_draws_certified_configurations() -> None:
    rng = np.random.default_rng(2024)
    for _ in range(3):
        kwargs = ArmReachEnv.sample_certified_kwargs(rng)
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            env = gym.make(ID, **kwargs).unwrapped
        assert 2 <= env.n_links <= 8 and 1 <= env.n_obstacles <= 4
        assert env.joint_speed_noise <= 0.2 * env.max_joint_speed
        for seed in range(20):
            env.reset(seed=seed)
            assert env.safety.certified
        env.reset(seed=0)
        if _rows_claimed(env):
            assert _worst_margin(env, seed=0, count=1500) >= 0, kwargs


@pytest.mark.slow
def test_the_region_is_certified_on_a_large_sweep() -> None:
    """Many draws and every edge, several layouts each, denser sampling (minutes)."""
    rng = np.random.default_rng(7)
    configs = ArmReachEnv.certified_edges() + [
        ArmReachEnv.sample_certified_kwargs(rng) for _ in range(40)
    ]
    assert len({c.get("n_links", 3) for c in configs}) >= 2
    worst = math.inf
    for kwargs in configs:
        env = gym.make(ID, **kwargs).unwrapped
        for seed in range(5):
            env.reset(seed=seed)
            if not _rows_claimed(env):
                continue
            worst = min(worst, _worst_margin(env, seed=seed, count=4000, rounds=5))
            assert worst >= 0, (kwargs, seed)


def test_an_uncertified_spec_pickles_with_its_reasons() -> None:
    env = gym.make(ID, n_links=4, joint_speed_noise=0.05).unwrapped
    env.reset(seed=0)
    clone = pickle.loads(pickle.dumps(env.safety))
    assert clone.uncertified == env.safety.uncertified != ()
    assert forward_kinematics(np.zeros(4), env.design.lengths)[0] == pytest.approx(4.0)
