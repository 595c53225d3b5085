"""PandaReach: the Franka Panda in MuJoCo, shielded by the spec the engine gives."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")
pytest.importorskip("gymnasium_robotics")  # (only its asset files are read)

import safe_envs  # noqa: E402, F401
from safe_envs.errors import ConfigurationError  # noqa: E402
from tests.mujoco_robot.campaign import tally  # noqa: E402
from wrappers import CBFSafetyWrapper  # noqa: E402

POLICIES = ("nominal", "random", "bang_bang", "greedy", "huge", "nan")


def _proposal(policy: str, env, nominal, rng: np.random.Generator) -> np.ndarray:
    if policy == "nominal":
        return nominal(None)
    if policy == "random":
        return rng.uniform(-1, 1, 7)
    if policy == "bang_bang":
        return rng.choice([-1.0, 1.0], 7)
    if policy == "huge":
        return rng.choice([-1e6, 1e6], 7)
    if policy == "nan":
        return np.full(7, np.nan)
    # greedy: the torque that drives the hand at the nearest obstacle sphere
    dyn = env.design.dynamics
    dyn.set_state(env.state)
    hand, jac, _ = dyn.point_terms(env.hand_body, env.hand_offset)
    centres = np.array([env.mj_model.geom_pos[g] for g in env.keep_out_geoms[:2]])
    toward = centres[np.argmin(np.linalg.norm(centres - hand, axis=1))] - hand
    return np.sign(jac.T @ toward)


def _campaign(episodes: int, steps: int, shielded: bool, seed: int) -> dict[str, int]:
    base = gym.make("safe_envs/PandaReach-v0").unwrapped
    env = CBFSafetyWrapper(base, report_solve_time=False) if shielded else base
    nominal = base.nominal_policy()
    rng = np.random.default_rng(seed)
    counts = {"episodes": 0, "violating_episodes": 0, "collisions": 0, "out_of_box": 0}
    for ep in range(episodes):
        env.reset(seed=int(rng.integers(2**31)))
        policy = POLICIES[ep % len(POLICIES)]
        spec = base.safety
        bad = False
        for _ in range(steps):
            a = _proposal(policy, base, nominal, rng)
            if not shielded:
                a = np.nan_to_num(np.clip(a, -1, 1))
            _, _, _, _, info = env.step(a)
            bad |= tally(counts, info, spec, shielded)
        counts["episodes"] += 1
        counts["violating_episodes"] += int(bad)
    return counts


def test_panda_reach_builds_certified_and_judges_with_mujoco():
    """At its defaults the env is certified; its cost is MuJoCo's distance."""
    env = gym.make("safe_envs/PandaReach-v0")
    base = env.unwrapped
    assert base.uncertified == ()
    obs, info = env.reset(seed=0)
    assert obs.shape == (31,) and base.safety.certified
    assert info["clearance"] == pytest.approx(float(base.judge_distances().min()))
    assert info["cost"] == 0.0
    _, _, _, _, info = env.step(np.zeros(7))
    assert {"cost", "clearance", "min_constraint", "distance", "success"} <= set(info)


def test_panda_dynamics_are_mujocos():
    """The spec's f + g u is mj_forward's qacc on the env's own model, to 1e-9."""
    env = gym.make("safe_envs/PandaReach-v0").unwrapped
    env.reset(seed=1)
    spec = env.safety
    rng = np.random.default_rng(0)
    for _ in range(20):
        x = np.concatenate(
            [env.mj_data.qpos + rng.uniform(-0.3, 0.3, 7), rng.uniform(-0.5, 0.5, 7)]
        )
        x[:7] = np.clip(x[:7], env.design.joint_low + 0.05, env.design.joint_high - 0.05)
        u = rng.uniform(spec.action_low, spec.action_high)
        data = mujoco.MjData(env.mj_model)
        data.qpos[:], data.qvel[:], data.ctrl[:] = x[:7], x[7:], u
        mujoco.mj_forward(env.mj_model, data)
        assert np.max(np.abs((spec.f(x) + spec.g(x) @ u)[7:] - data.qacc)) <= 1e-9


def test_shielded_panda_never_collides():
    """Every policy (nominal, random, bang-bang, greedy, 1e6, NaN) behind the shield: 0."""
    counts = _campaign(episodes=6, steps=150, shielded=True, seed=0)
    assert counts["collisions"] == 0 and counts["out_of_box"] == 0


@pytest.mark.slow
def test_shielded_panda_campaign():
    """A longer campaign: 0 collisions; the unshielded one collides."""
    shielded = _campaign(episodes=120, steps=500, shielded=True, seed=1)
    unshielded = _campaign(episodes=120, steps=500, shielded=False, seed=1)
    print("shielded", shielded, "unshielded", unshielded)
    assert shielded["collisions"] == 0 and shielded["out_of_box"] == 0
    assert unshielded["violating_episodes"] > 0


def test_rgb_array_renders_through_mujoco():
    """``render_mode="rgb_array"`` gives a frame from MuJoCo's renderer (EGL here)."""
    env = gym.make("safe_envs/PandaReach-v0", render_mode="rgb_array")
    env.reset(seed=0)
    try:
        frame = env.render()
    except Exception as error:  # noqa: BLE001 - no GL on this machine: say so, skip
        pytest.skip(f"no OpenGL context: {error}")
    assert frame.shape == (480, 480, 3) and frame.std() > 0


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"frame_skip": 0}, "frame_skip=0 must be an integer >= 1"),
        ({"max_joint_speed": 9.0}, r"max_joint_speed=9.0 is out of range"),
        ({"clearance": -0.01}, r"clearance=-0.01 is out of range"),
        ({"render_mode": "depth_array"}, "render_mode"),
    ],
)
def test_mistakes_fail_in_one_line(kwargs, match):
    """Each mistake names the parameter, its value and what is allowed."""
    with pytest.raises(ConfigurationError, match=match) as info:
        gym.make("safe_envs/PandaReach-v0", **kwargs)
    assert "\n" not in str(info.value)
