"""Gymnasium's own MuJoCo envs, unchanged, shielded: MuJoCo's distances count the violations."""

from __future__ import annotations

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

import gymnasium as gym  # noqa: E402

from safe_envs.errors import ConfigurationError, refusal_kind  # noqa: E402
from safe_envs.mujoco_robot.plant import MujocoPlant, Sphere  # noqa: E402
from tests.mujoco_robot.campaign import tally  # noqa: E402
from wrappers import CBFSafetyWrapper  # noqa: E402

POLICIES = ("random", "bang_bang", "greedy", "huge", "nan")


def _keep_out(rng: np.random.Generator) -> list[Sphere]:
    """Two spheres across Reacher's workspace (radius 0.21 m about the base), off its start."""
    out = []
    while len(out) < 2:
        r, a = rng.uniform(0.08, 0.2), rng.uniform(-np.pi, np.pi)
        centre = (r * np.cos(a), r * np.sin(a), 0.01)
        if np.hypot(centre[0] - 0.21, centre[1]) > 0.09:  # the stretched start pose's tip
            out.append(Sphere(centre, float(rng.uniform(0.015, 0.035))))
    return out


def _proposal(policy: str, env: MujocoPlant, rng: np.random.Generator) -> np.ndarray:
    high = env.action_space.high
    if policy == "random":
        return rng.uniform(-high, high)
    if policy == "bang_bang":
        return rng.choice([-1.0, 1.0], high.shape) * high
    if policy == "huge":
        return rng.choice([-1e6, 1e6], high.shape)
    if policy == "nan":
        return np.full(high.shape, np.nan)
    # greedy: the torque that drives the tip at the nearest keep-out fastest
    d = env.env.unwrapped.data
    tip = d.body("fingertip").xpos
    centres = np.array([env.judge.geom_pos[g] for g in env.keep_out_geoms])
    toward = centres[np.argmin(np.linalg.norm(centres - tip, axis=1))] - tip
    jac = np.zeros((3, env.env.unwrapped.model.nv))
    mujoco.mj_jacBody(
        env.env.unwrapped.model, d, jac, None, env.env.unwrapped.model.body("fingertip").id
    )
    return np.sign(jac[:, :2].T @ toward) * high


def _episode(rng: np.random.Generator, shielded: bool) -> tuple[MujocoPlant, gym.Env]:
    """A plant whose reset state lies in the certified set (keep-outs redrawn until it does)."""
    while True:
        plant = MujocoPlant(gym.make("Reacher-v5"), keep_out=_keep_out(rng))
        env = CBFSafetyWrapper(plant, report_solve_time=False) if shielded else plant
        env.reset(seed=int(rng.integers(2**31)))
        spec = plant.safety
        if spec.in_certified_set(plant.state) and spec.is_safe(plant.state):
            return plant, env


def _campaign(episodes: int, steps: int, shielded: bool, seed: int) -> dict[str, int]:
    rng = np.random.default_rng(seed)
    counts = {"episodes": 0, "violating_episodes": 0, "collisions": 0, "out_of_box": 0}
    for ep in range(episodes):
        plant, env = _episode(rng, shielded)
        policy = POLICIES[ep % len(POLICIES)]
        spec = plant.safety
        bad = False
        for _ in range(steps):
            a = _proposal(policy, plant, rng)
            if not shielded and policy in ("huge", "nan"):
                a = np.nan_to_num(np.clip(a, -1, 1))
            _, _, _, _, info = env.step(a)
            bad |= tally(counts, info, spec, shielded)
        counts["episodes"] += 1
        counts["violating_episodes"] += int(bad)
    return counts


def test_reacher_spec_is_certified_and_the_judge_is_the_envs_dynamics():
    """Reacher's spec is certified; the judge (keep-outs added) has the env's own dynamics."""
    plant = MujocoPlant(gym.make("Reacher-v5"), keep_out=[Sphere((0.1, 0.1, 0.01), 0.03)])
    assert plant.safety.certified
    plant.reset(seed=0)
    base = plant.env.unwrapped
    x = plant.state
    dyn = plant.design.dynamics
    u = np.array([0.05, -0.1])
    base.data.ctrl[:] = u
    mujoco.mj_forward(base.model, base.data)
    want = base.data.qacc[dyn.dof_adr]
    got = (plant.safety.f(x) + plant.safety.g(x) @ u)[2:]
    assert np.max(np.abs(got - want)) <= 1e-9


def test_shielded_reacher_never_collides():
    """Shielded: 0 collisions by MuJoCo's distance, every action in the box (every policy)."""
    counts = _campaign(episodes=20, steps=50, shielded=True, seed=0)
    assert counts["collisions"] == 0
    assert counts["out_of_box"] == 0


def test_unshielded_reacher_does_collide():
    """The same campaign without the shield: the keep-outs are entered (the test can fail)."""
    counts = _campaign(episodes=10, steps=50, shielded=False, seed=0)
    assert counts["violating_episodes"] > 0


@pytest.mark.slow
def test_shielded_reacher_campaign_2000_episodes():
    """2,000 episodes of 50 steps over random keep-outs and all five policies: 0 collisions."""
    counts = _campaign(episodes=2000, steps=50, shielded=True, seed=1)
    print(counts)
    assert counts["collisions"] == 0 and counts["out_of_box"] == 0


def test_pusher_is_refused_by_the_method():
    """Pusher-v5 at its own damping and period: uncertified, every reason method:."""
    plant = MujocoPlant(gym.make("Pusher-v5"), keep_out=[Sphere((0.6, -0.3, -0.2), 0.08)],
                        max_joint_speed=1.0)  # fmt: skip
    reasons = plant.safety.uncertified
    assert reasons and all(refusal_kind(r) == "method" for r in reasons)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"keep_out": [(0.1, 0.1, 0.0)]}, r"keep_out\[0\] = \(0.1, 0.1, 0.0\): expected a Sphere"),
        ({"keep_out": [Sphere((0.1, 0.1), 0.02)]}, r"keep_out\[0\].centre"),
        ({"keep_out": [Sphere((0.1, 0.1, 0.0), -1.0)]}, r"keep_out\[0\].radius = -1.0"),
        ({"keep_out": [], "clearance": -0.1}, r"clearance = -0.1"),
        ({"keep_out": [], "max_joint_speed": -1.0}, r"max_joint_speed=-1.0 is out of range"),
        ({"keep_out": [], "spacing": float("nan")}, r"spacing must be finite, got nan"),
        ({"keep_out": [], "gain": 0.0}, r"gain=0.0 is out of range"),
    ],
)
def test_mistakes_fail_in_one_line(kwargs, match):
    """Every mistake names the parameter, the value and what is allowed."""
    with pytest.raises(ConfigurationError, match=match) as info:
        MujocoPlant(gym.make("Reacher-v5"), **kwargs)
    assert "\n" not in str(info.value)


def test_a_non_mujoco_env_is_refused():
    """CartPole has no MuJoCo model: one line."""
    with pytest.raises(ConfigurationError, match="expected a Gymnasium MujocoEnv"):
        MujocoPlant(gym.make("CartPole-v1"), keep_out=[])
