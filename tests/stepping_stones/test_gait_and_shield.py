"""SteppingStones: the nominal gait alone misses stones; behind the shield every step lands.

The shield campaigns count from the true state; the slow one (``make test-slow``) covers the
certified region's edges and draws across it.
"""

from __future__ import annotations

import math
import time
import warnings

import numpy as np
import pytest

from safe_envs.stepping_stones import SteppingStonesEnv, first_contact, lip_flow
from tests.stepping_stones.common import make_env
from wrappers import CBFSafetyWrapper, CLFCBFController, SafetyFilter


# ---------------------------------------------------------------------- the nominal gait
def test_the_nominal_gait_alone_misses_stones_in_most_episodes() -> None:
    env = make_env()
    policy = env.nominal_policy()
    missed, steps = 0, 0
    for seed in range(20):
        obs, _ = env.reset(seed=seed)
        for _ in range(600):
            obs, _, terminated, truncated, info = env.step(policy(obs))
            if terminated or truncated:
                break
        assert not info["fell"]  # it keeps its balance: it walks into the gaps
        missed += info["missed_stone"]
        steps += info["steps_taken"]
    assert missed >= 15 and steps >= 20


def test_the_nominal_gait_walks_on_a_regular_layout() -> None:
    """On stones spaced at its step length it never misses: its gait itself is sound."""
    stones = [(-1.0, 0.0, 0.0)] + [(0.55 * k - 0.25, 0.55 * k + 0.0, 0.0) for k in range(1, 12)]
    env = make_env(stones=stones)
    policy = env.nominal_policy()
    obs, _ = env.reset(seed=0, options={"stance": -0.1})
    for _ in range(600):
        obs, _, terminated, truncated, info = env.step(policy(obs))
        if terminated or truncated:
            break
    assert info["is_success"] and info["steps_taken"] == 11


# ---------------------------------------------------------------------- the shield
VERTICES = np.array([[1, 1], [1, -1], [-1, 1], [-1, -1], [0, 0], [1, 0], [0, -1]], float)
POLICIES = ("nominal", "random", "greedy", "push", "huge", "nonfinite", "clf_cbf")


def _greedy(env: SteppingStonesEnv):
    """An adversary: the box vertex that drives the smallest barrier lowest over one period."""
    spec = env.safety

    def act(_obs: np.ndarray) -> np.ndarray:
        x = env.state
        values, grads = spec.barrier_values_and_grads(x)
        xdot = spec.f(x)[None, :] + VERTICES @ spec.g(x).T
        return VERTICES[np.argmin((values[None, :] + spec.dt * xdot @ grads.T).min(axis=1))]

    return act


def _proposal(name, obs, t, rng, nominal, greedy, push) -> np.ndarray:
    """The proposal of policy ``name`` (the shield's input)."""
    if name == "nominal":
        return nominal(obs)
    if name == "random":
        return rng.uniform(-1, 1, 2)
    if name == "greedy":
        return greedy(obs)
    if name == "push":  # one extreme corner of the box, reversed now and then
        return push * (1.0 if t % 40 < 30 else -1.0)
    if name == "huge":
        return rng.choice([-1e300, 1e300, 0.5], 2)
    assert name == "nonfinite"
    return np.array([rng.choice([np.nan, np.inf, -np.inf, 0.3]), rng.choice([np.nan, 1.0])])


def _campaign(configs: list[dict], episodes: int, seed: int = 0) -> dict[str, int]:
    """Every policy behind the shield (and the CLF-CBF QP of eq. 9.34) on each configuration.

    Counted from the true state: at every touch-down the new stance foot must lie on its
    stone of the layout (read from ``report_layout``, not from the env's own flag) and the
    capture point in the capture region; at every step the state must stay in the certified
    set (every barrier and constraint ``>= 0``). Each episode may last as long as the late
    barrier allows a walk over its stones: a step ends before ``xi`` grows from ``xi_lo`` to
    ``b_max + xi_hi``, in at most ``T = ln((b_max + xi_hi) / xi_lo) / omega + dt``, so an
    episode that has not reached its last stone after ``(num_stones - 1) T`` counts as failed.
    """
    rng = np.random.default_rng(seed)
    out = dict.fromkeys(
        ("episodes", "landings", "missed", "fell", "outside", "success", "fallbacks"), 0
    )
    for ci, kwargs in enumerate(configs):
        plain = make_env(**kwargs)
        env = CBFSafetyWrapper(plain, report_solve_time=False)
        for ep in range(episodes):
            name = POLICIES[(ci * episodes + ep) % len(POLICIES)]
            obs, _ = env.reset(seed=int(rng.integers(2**31)))
            spec = plain.safety
            stones = np.array(plain.report_layout()["stones"])
            nominal, greedy, push = plain.nominal_policy(), _greedy(plain), rng.choice([-1, 1], 2)
            controller = CLFCBFController(spec, clf_rate=5.0) if name == "clf_cbf" else None
            d = plain.design
            step_time = math.log((d.b_max + d.xi_hi) / d.xi_lo) / d.omega + d.dt
            for t in range(math.ceil((len(stones) - 1) * step_time / d.dt)):
                if controller is not None:
                    result = controller.filter(plain.state, np.zeros(2))
                    obs, _, terminated, truncated, info = plain.step(result.action)
                else:
                    action = _proposal(name, obs, t, rng, nominal, greedy, push)
                    obs, _, terminated, truncated, info = env.step(action)
                    out["fallbacks"] += info["shield"]["fallback"] in (
                        "infeasible",
                        "solver_failure",
                    )
                x = plain.state
                values, _ = spec.barrier_values_and_grads(x)
                out["outside"] += bool(values.min() < 0.0 or spec.constraint_values(x).min() < 0.0)
                if info["landed"]:
                    out["landings"] += 1
                    k, p = info["stance_stone"], info["stance_x"]
                    out["missed"] += not (stones[k, 0] <= p <= stones[k, 1])
                    xi = x[0] + x[1] / plain.omega
                    out["fell"] += not (plain.design.xi_lo <= xi <= plain.leg_reach)
                out["fell"] += info["fell"]
                if terminated or truncated:
                    break
            out["episodes"] += 1
            out["success"] += info["is_success"]
    return out


def test_the_shield_keeps_every_footstep_on_its_stone() -> None:
    rng = np.random.default_rng(11)
    configs = [{}, SteppingStonesEnv.sample_certified_kwargs(rng)]
    result = _campaign(configs, episodes=len(POLICIES))
    assert result["episodes"] == 2 * len(POLICIES) and result["landings"] > 100
    assert result["missed"] == 0 and result["fell"] == 0 and result["outside"] == 0
    assert result["fallbacks"] == 0 and result["success"] == result["episodes"]


def test_the_barriers_hold_between_the_samples() -> None:
    """Each period is replayed in 20 sub-steps (to the touch-down): every barrier stays >= 0."""
    env = make_env()
    shield = SafetyFilter(env.safety)
    rng = np.random.default_rng(2)
    checked = 0
    for seed in range(3):
        env.reset(seed=seed)
        spec = env.safety
        for _ in range(300):
            x = env.state
            u = shield.filter(x, rng.uniform(-1, 1, 2)).action
            ux, uz = 6.0 * u[0], 4.0 * u[1]
            t_hit = first_contact(x[2], x[3], ux, uz, env.dt)
            for s in np.linspace(0.0, env.dt if t_hit is None else t_hit, 21)[1:]:
                xs = x.copy()
                xs[0], xs[1] = lip_flow(x[0], x[1], env.omega, s)
                xs[2], xs[3] = x[2] + ux * s, x[3] + uz * s
                values, _ = spec.barrier_values_and_grads(xs)
                assert values.min() >= 0.0, (s, values)
                checked += 1
            _, _, terminated, _, _ = env.step(u)
            if terminated:
                break
    assert checked > 10_000


@pytest.mark.slow
def test_region_campaign_of_5000_episodes() -> None:
    """``make test-slow``: >= 5,000 episodes over configurations drawn across the region."""
    rng = np.random.default_rng(2024)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # every draw is certified: no uncertified warning
        edges = SteppingStonesEnv.certified_edges()
        configs = edges + [SteppingStonesEnv.sample_certified_kwargs(rng) for _ in range(239)]
    start = time.perf_counter()
    result = _campaign(configs, episodes=20, seed=7)
    elapsed = time.perf_counter() - start
    print(f"SteppingStones region campaign: {result} in {elapsed:.0f} s")
    assert result["episodes"] >= 5000
    assert result["missed"] == 0 and result["fell"] == 0 and result["outside"] == 0
    assert result["fallbacks"] == 0 and result["success"] == result["episodes"]


def test_the_figure_9_5_example_shows_the_gait_missing_and_the_shield_landing(tmp_path) -> None:
    pytest.importorskip("matplotlib")
    from eval import examples

    result = examples.stepping_stones(tmp_path, quick=True)
    assert (tmp_path / "stepping_stones_figure_9_5.png").stat().st_size > 20_000
    for case in ("near", "far"):
        r = result[case]
        low, high = r["safe_interval"]
        assert not r["unshielded_on_stone"] and r["shielded_on_stone"]
        assert low <= r["shielded_landing"] <= high
    assert result["near"]["unshielded_landing"] > result["near"]["safe_interval"][1]  # overshoot
    assert result["far"]["unshielded_landing"] < result["far"]["safe_interval"][0]  # short
