"""SteppingStones: the variations the certificate covers beyond the defaults, tried to break.

Each configuration of :func:`~safe_envs.stepping_stones.region.single_parameter_grid` the env
certifies (past the defaults' own ranges: a narrower or wider gap, a stone 0 as short as
0.3 m, low and high gravity, fast and slow feet, high stones, a short leg, ...) walks behind
the shield under random proposals and adversaries. What happened is counted
by this file's own geometry from the true state and the layout, not by the env's flags or
its barriers: at every step the capture point ``xi = y + v / sqrt(g / z0)`` must lie in
``[0.05, leg_reach]`` (a fall otherwise); at every touch-down (the state's target and stance
stone move) the new stance foot, the old one plus the landing distance, must lie on the next
stone of the layout; every applied action must lie in the action box and in the spec's
bounds. Half the episodes walk a layout whose every gap, width and height is at an end of
its range. The quick test runs a few of them; ``make test-slow`` runs every certified
variation with ten seeds and four proposals.
"""

from __future__ import annotations

import math
import time
import warnings

import numpy as np
import pytest

from safe_envs.stepping_stones.region import single_parameter_grid
from tests.stepping_stones.common import make_env
from wrappers import CBFSafetyWrapper

#: the box's vertices (and the centre): what the adversaries propose
VERTICES = np.array([[1, 1], [1, -1], [-1, 1], [-1, -1], [0, 0], [1, 0], [0, -1]], float)
PROPOSALS = ("random", "greedy", "push", "lazy")
#: parameters that change what the certificate is built for
CERTIFIED_PARAMETERS = (
    "gravity", "com_height", "swing_speed", "lift_speed", "stone_width", "gap",
    "stone_height", "foot_margin", "first_stone_width", "leg_reach", "dt",
)  # fmt: skip
DEFAULTS = {"gap": (0.15, 0.3), "stone_width": (0.2, 0.3), "leg_reach": 1.2}


def certified_variations() -> list[dict]:
    """The grid's variations of the certificate's parameters that the env certifies."""
    out = []
    for kwargs in single_parameter_grid():
        ((name, _),) = kwargs.items()
        if name not in CERTIFIED_PARAMETERS:
            continue
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            env = make_env(**kwargs)
        if env.safety.certified:
            out.append(kwargs)
    return out


def _greedy(env, spec):
    """The box vertex that drives the smallest barrier lowest over one period."""

    def act() -> np.ndarray:
        x = env.state
        values, grads = spec.barrier_values_and_grads(x)
        xdot = spec.f(x)[None, :] + VERTICES @ spec.g(x).T
        return VERTICES[np.argmin((values[None, :] + spec.dt * xdot @ grads.T).min(axis=1))]

    return act


def extreme_layout(plain, rng: np.random.Generator, n: int) -> list[tuple[float, float, float]]:
    """``n`` stones whose gaps, widths and tops each lie at an end of their declared range."""
    (g_lo, g_hi), (w_lo, w_hi), h = plain.gap, plain.stone_width, plain.stone_height
    rows, end = [(-plain.first_stone_width, 0.0, 0.0)], 0.0
    for _ in range(n - 1):
        start = end + max(rng.choice([g_lo, g_hi]), 1e-6)  # (a layout's gaps are positive)
        end = start + rng.choice([w_lo, w_hi])
        rows.append((start, end, float(rng.choice([-h, h]))))
    return rows


def walk(
    kwargs: dict, proposal: str, seed: int, extreme: bool = False, max_steps: int = 3000
) -> dict[str, int]:
    """One shielded episode of ``kwargs`` under ``proposal``, counted from the true state.

    ``extreme``: on an :func:`extreme_layout` of 10 stones (else 8 drawn ones).
    """
    rng = np.random.default_rng(seed)
    plain = make_env(**kwargs, num_stones=8)
    env = CBFSafetyWrapper(plain, report_solve_time=False)
    options = {"stones": extreme_layout(plain, rng, 10)} if extreme else None
    env.reset(seed=seed, options=options)
    spec = plain.safety
    stones = np.array(plain.report_layout()["stones"])  # rows (start, end, top)
    omega = math.sqrt(plain.gravity / plain.com_height)
    reach = plain.leg_reach
    stance = plain.report_layout()["stance"][0]  # the world x of the stance foot at the start
    k = 0  # the stance stone, counted here
    greedy, push = _greedy(plain, spec), rng.choice([-1.0, 1.0], 2)
    out = dict.fromkeys(("steps", "landings", "missed", "fell", "box", "fallbacks"), 0)
    out["success"] = 0
    for t in range(max_steps):
        if proposal == "random":
            action = rng.uniform(-1.0, 1.0, 2)
        elif proposal == "greedy":
            action = greedy()
        elif proposal == "push":  # a corner of the box, reversed now and then
            action = push * (1.0 if t % 50 < 35 else -1.0)
        else:  # "lazy": hover and wait, a foot that will not step
            action = np.array([0.0, 1.0]) if t % 3 else rng.uniform(-1.0, 1.0, 2)
        before = plain.state
        _, _, terminated, truncated, info = env.step(action)
        after = plain.state
        out["steps"] += 1
        applied = np.asarray(info["shield"]["safe_action"])
        # inside the action box, and inside the spec's box (the speeds the certificate uses)
        out["box"] += bool(np.any(np.abs(applied) > np.minimum(1.0, spec.action_high) + 1e-9))
        out["fallbacks"] += info["shield"]["fallback"] in ("infeasible", "solver_failure")
        xi = after[0] + after[1] / omega
        out["fell"] += not (0.05 <= xi <= reach)
        # a touch-down: the target and the stance stone's ends moved (they stand still between
        # touch-downs), and the swing foot is the old stance foot, held at minus the landing
        # distance for the rest of the period
        if np.any(after[4:] != before[4:]):
            landing = -after[2]
            stance, k = stance + landing, k + 1
            out["landings"] += 1
            out["missed"] += not (stones[k, 0] <= stance <= stones[k, 1])
            if k == len(stones) - 1:
                out["success"] += 1
                break
        if terminated or truncated:
            break
    return out


def campaign(configs: list[dict], proposals=PROPOSALS, seeds=(0,)) -> dict[str, int]:
    """:func:`walk` over every configuration, proposal and seed: the summed counts.

    Odd seeds walk an extreme layout, even ones a drawn layout.
    """
    total: dict[str, int] = {}
    for i, kwargs in enumerate(configs):
        for proposal in proposals:
            for seed in seeds:
                result = walk(kwargs, proposal, 1000 * i + seed, extreme=seed % 2 == 1)
                for key, value in result.items():
                    total[key] = total.get(key, 0) + value
                total["episodes"] = total.get("episodes", 0) + 1
    return total


def _assert_unbroken(result: dict[str, int]) -> None:
    assert result["missed"] == 0 and result["fell"] == 0, result
    assert result["box"] == 0 and result["fallbacks"] == 0, result
    assert result["success"] == result["episodes"], result


#: a few variations the default construction did not cover: the capture overshoot cut to the
#: leg (low gravity), the walker aiming at the stones' last 0.2 m (high gravity), a quarter of
#: the swing speed's box, a slow lift with a 5 cm target, high stones with a 2 cm target, a
#: short stone 0
QUICK = (
    {"gravity": 1.0},
    {"gravity": 30.0},
    {"swing_speed": 30.0},
    {"lift_speed": 0.5},
    {"stone_height": 1 / 6},
    {"first_stone_width": 0.3},
)


def test_a_few_newly_certified_variations_keep_every_footstep_on_its_stone() -> None:
    result = campaign(list(QUICK), proposals=("random", "greedy"), seeds=(0, 1))
    assert result["episodes"] == 4 * len(QUICK) and result["landings"] >= 7 * result["episodes"]
    _assert_unbroken(result)


@pytest.mark.slow
def test_every_certified_variation_keeps_every_footstep_on_its_stone() -> None:
    """``make test-slow``: every certified variation, four proposals, ten seeds each."""
    configs = certified_variations()
    start = time.perf_counter()
    result = campaign(configs, seeds=tuple(range(10)))
    print(f"{len(configs)} certified variations: {result} in {time.perf_counter() - start:.0f} s")
    assert len(configs) >= 40
    _assert_unbroken(result)
