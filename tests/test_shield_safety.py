"""Trying to break the shield: adversarial, extreme and random policies, disturbances at their
declared bounds, many seeds; violations are counted from the true state after every step.

The default suite runs a few hundred episodes per claim; ``make test-slow`` runs thousands.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import safe_envs  # noqa: F401
from tests.arms.truth import violated
from wrappers import CBFSafetyWrapper
from wrappers.certify import region_kwargs

ARM, ACC = "safe_envs/ArmReach-v0", "safe_envs/AdaptiveCruise-v0"
TORQUE = "safe_envs/TorqueArmReach-v0"


def _policy(name: str, env: gym.Env, rng: np.random.Generator):
    base = env.unwrapped
    m = env.action_space.shape[0]
    extreme = rng.choice([-1.0, 1.0], size=m)
    nominal = base.nominal_policy()

    def adversarial(_obs):
        """Drive straight into the nearest constraint at full action (knows the true state)."""
        spec = base.safety
        values, grads = spec.barrier_values_and_grads(base.state)
        lg = grads[np.argmin(values)] @ spec.g(base.state)
        return -np.sign(lg) + (lg == 0)

    return {
        "random": lambda _obs: rng.uniform(-1, 1, m),
        "extreme": lambda _obs: extreme,
        "adversarial": adversarial,
        "nominal": nominal,
        "garbage": lambda _obs: (
            rng.choice([np.nan, np.inf, 1e9, -1e9], size=m)
            if rng.random() < 0.3
            else rng.uniform(-1, 1, m)
        ),
        # finite proposals of any magnitude, straight at the nearest constraint or anywhere
        "huge": lambda obs: (
            adversarial(obs) * rng.choice([1e6, 1e15, 1e100, 1e300, 1.7e308])
            if rng.random() < 0.5
            else rng.choice([-1.0, 1.0], size=m) * rng.choice([1e3, 1e12, 1e300], size=m)
        ),
    }[name]


def campaign(env_id: str, env_kwargs: dict, filter_kwargs: dict, policy: str, episodes: int,
             seed: int = 0, steps: int | None = None) -> dict:  # fmt: skip
    """Run shielded episodes (``steps`` long, default the env's limit); count violating steps."""
    totals = {"steps": 0, "violations": 0, "fallbacks": 0, "interventions": 0, "episodes": 0}
    totals["independent_violations"] = totals["out_of_box"] = 0
    limit = {} if steps is None else {"max_episode_steps": steps}
    env = CBFSafetyWrapper(gym.make(env_id, **env_kwargs, **limit), **filter_kwargs)
    totals["uncertified"] = 0
    for episode in range(episodes):
        rng = np.random.default_rng(seed * 100_003 + episode)
        obs, _ = env.reset(seed=seed * 100_003 + episode)
        pi = _policy(policy, env, rng)
        spec = env.unwrapped.safety
        assert spec.in_certified_set(env.unwrapped.state)
        while True:
            obs, _, terminated, truncated, info = env.step(pi(obs))
            x = env.unwrapped.state
            totals["steps"] += 1
            totals["violations"] += int(not spec.is_safe(x))
            if env_id in (ARM, TORQUE):  # the geometry again, by the test's own kinematics
                totals["independent_violations"] += int(bool(violated(env.unwrapped)))
            u = np.asarray(info["shield"]["safe_action"])
            totals["out_of_box"] += int(
                not (np.all(u >= spec.action_low) and np.all(u <= spec.action_high))
            )
            totals["fallbacks"] += int(info["shield"]["fallback_used"])
            totals["interventions"] += int(info["shield"]["intervened"])
            totals["uncertified"] += bool(info["shield"]["uncertified"])
            reason = info["shield"]["fallback"]
            if reason:  # which fallbacks acted: garbage and huge proposals explain most
                totals[f"fallback:{reason}"] = totals.get(f"fallback:{reason}", 0) + 1
            assert np.all(np.isfinite(x)), (env_kwargs, x)
            if terminated or truncated:
                break
        totals["episodes"] += 1
    return totals


ARM_CASES = [
    ({"joint_speed_noise": 0.1, "noise_mode": "adversarial"}, "adversarial"),
    ({"joint_speed_noise": 0.1, "noise_mode": "extreme"}, "extreme"),
    ({"joint_speed_noise": 0.1, "noise_mode": "adversarial", "n_links": 2}, "random"),
    ({"joint_speed_noise": 0.1, "noise_mode": "adversarial", "n_obstacles": 2}, "adversarial"),
    ({}, "nominal"),
    ({}, "garbage"),
]
ACC_CASES = [
    ({"lead_profile": "hard_braking"}, "extreme"),
    ({"lead_profile": "hard_braking"}, "adversarial"),
    ({"lead_profile": "stop_and_go"}, "nominal"),
    ({"lead_profile": "random"}, "random"),
    ({"lead_profile": "sinusoidal", "lead_max_brake": 5.0}, "adversarial"),
    ({"lead_profile": "hard_braking"}, "garbage"),
]


def _ids(cases):
    return [f"{policy}-" + "-".join(f"{k}={v}" for k, v in kw.items()) for kw, policy in cases]


def _assert_safe(totals: dict) -> None:
    assert totals["violations"] == 0, totals
    assert totals["independent_violations"] == 0 and totals["out_of_box"] == 0, totals
    assert totals["interventions"] > 0, totals  # the shield was really tested


# 20 arm and 15 cruise episodes per case and form (240 and 180 in all): the filter without its
# disturbance term (robust=False) or its sampled-data margin, and the textbook QP (neither),
# violate within them in the same cases as at 40 and 25 episodes
CASES = [(ARM, kw, policy, 20) for kw, policy in ARM_CASES] + [
    (ACC, kw, policy, 15) for kw, policy in ACC_CASES
]
CASE_IDS = [f"arm-{i}" for i in _ids(ARM_CASES)] + [f"cruise-{i}" for i in _ids(ACC_CASES)]


@pytest.mark.parametrize(("env_id", "env_kwargs", "policy", "episodes"), CASES, ids=CASE_IDS)
@pytest.mark.parametrize("form", ["zeroing", "reciprocal"])
def test_zero_violations(env_id: str, env_kwargs: dict, policy: str, episodes: int, form: str):
    totals = campaign(env_id, env_kwargs, {"form": form}, policy, episodes)
    _assert_safe(totals)
    if policy != "garbage":
        assert totals["fallbacks"] == 0, totals  # always feasible inside the certified set


def test_the_classical_filter_violates_where_the_default_does_not() -> None:
    """Chapter 9.4.3: a CBF that ignores the disturbance is unsafe under it."""
    noisy = {"joint_speed_noise": 0.1, "noise_mode": "adversarial"}
    classical = campaign(ARM, noisy, {"robust": False}, "adversarial", episodes=10)
    robust = campaign(ARM, noisy, {}, "adversarial", episodes=10)
    assert classical["violations"] > 0 and robust["violations"] == 0
    # the test's own geometry sees the same collisions (it can fail: it counts them too)
    assert classical["independent_violations"] == classical["violations"]
    assert robust["independent_violations"] == 0
    # AdaptiveCruise, hard-braking lead: the textbook QP (eq. 9.33: no disturbance term, no
    # sampled-data margin) violates; the default filter does not
    lead = {"lead_profile": "hard_braking"}
    textbook = campaign(ACC, lead, {"robust": False, "sampled_data": False}, "extreme", 10)
    default = campaign(ACC, lead, {}, "extreme", 10)
    assert textbook["violations"] > 0 and default["violations"] == 0


@pytest.mark.slow
@pytest.mark.parametrize(("env_id", "env_kwargs", "policy", "episodes"), CASES, ids=CASE_IDS)
def test_zero_violations_thousands_of_episodes(env_id, env_kwargs, policy, episodes) -> None:
    for seed in range(5):
        _assert_safe(campaign(env_id, env_kwargs, {}, policy, episodes=200, seed=seed + 1))


@pytest.mark.slow
@pytest.mark.parametrize("env_id", [ARM, ACC])
def test_reciprocal_zero_violations_thousands_of_episodes(env_id: str) -> None:
    cases = ARM_CASES if env_id == ARM else ACC_CASES
    for env_kwargs, policy in cases:
        _assert_safe(campaign(env_id, env_kwargs, {"form": "reciprocal"}, policy, 300, seed=9))


# ---------------------------------------------------------------------- the accepted region
REGION_SHIELDS = [{}, {"form": "reciprocal"}, {"shield": "clf_cbf"}]
REGION_POLICIES = ["adversarial", "extreme", "random", "garbage", "huge"]


def region_campaign(
    env_id: str, draws: int, episodes: int, seed: int, combos: int | None = None
) -> dict:
    """Shields x policies on the region's edges and ``draws`` random certified configurations.

    Each configuration runs every (shield, policy) pair, or ``combos`` of them in
    rotation; episodes are 100 steps (10 s of the arm, 10 s of the car at the defaults).
    """
    totals: dict[str, int] = {}
    pairs = [(f, p) for f in REGION_SHIELDS for p in REGION_POLICIES]
    for i, env_kwargs in enumerate(region_kwargs(env_id, draws, seed=seed)):
        chosen = pairs if combos is None else [pairs[(i * combos + c) % len(pairs)]
                                               for c in range(combos)]  # fmt: skip
        for j, (filter_kwargs, policy) in enumerate(chosen):
            run = campaign(env_id, env_kwargs, dict(filter_kwargs), policy, episodes,
                           seed=seed * 1000 + 97 * i + j, steps=100)  # fmt: skip
            assert run["violations"] == 0, (env_kwargs, filter_kwargs, policy, run)
            for key, value in run.items():
                totals[key] = totals.get(key, 0) + value
    assert totals["uncertified"] == 0 and totals["interventions"] > 0, totals
    assert totals["independent_violations"] == 0 and totals["out_of_box"] == 0, totals
    print(f"\n{env_id}: {totals}")  # the README's campaign figures (pytest -s)
    return totals


@pytest.mark.parametrize("env_id", [ARM, ACC, TORQUE])
def test_zero_violations_across_the_accepted_region(env_id: str) -> None:
    """Parameters drawn across the certified region (and its edges), every shield and policy."""
    totals = region_campaign(env_id, draws=4, episodes=1, seed=0, combos=2)
    configurations = len(list(region_kwargs(env_id, 4, seed=0)))  # the edges and 4 draws
    assert configurations >= 8 and totals["episodes"] == 2 * configurations, totals


@pytest.mark.slow
@pytest.mark.parametrize("env_id", [ARM, ACC])
def test_zero_violations_across_the_accepted_region_many_episodes(env_id: str) -> None:
    """At least 10^4 episodes per env across the certified region, every shield and policy."""
    totals = region_campaign(env_id, draws=32, episodes=17, seed=1)  # >= 41 configs x 15 x 17
    assert totals["episodes"] >= 10_000, totals


@pytest.mark.slow
def test_torque_arm_zero_violations_across_the_accepted_region_many_episodes() -> None:
    """At least 10^4 TorqueArmReach episodes (1 s each): 2-8 links, torque limits, noise at its
    bound, gravity, link collision (the end-effector mode is refused), every shield and policy,
    violations from the true state (the spec's and the test's own kinematics)."""
    totals = region_campaign(TORQUE, draws=35, episodes=16, seed=1)  # 7 edges + 35 draws, x 15 x 16
    assert totals["episodes"] >= 10_000, totals
