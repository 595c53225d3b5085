"""SteppingStones: the Gymnasium API, the LIP, the touch-down guard and the impact map."""

from __future__ import annotations

import math

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from safe_envs.stepping_stones import (
    BARRIER_NAMES,
    CONSTRAINT_NAMES,
    first_contact,
    lip_flow,
)
from tests.stepping_stones.common import LAYOUT, make_env


# ---------------------------------------------------------------------- API
def test_gymnasium_check_env() -> None:
    check_env(make_env(), skip_render_check=True)


def test_the_spec_is_the_same_for_every_step_and_episode() -> None:
    env = make_env()
    env.reset(seed=0)
    spec = env.safety
    policy = env.nominal_policy()
    obs, _ = env.reset(seed=1)
    for _ in range(100):
        obs, *_ = env.step(policy(obs))
    assert env.safety is spec and spec.certified
    assert [b.name for b in spec.barriers] == list(BARRIER_NAMES)
    assert [c.name for c in spec.constraints] == list(CONSTRAINT_NAMES)


# ---------------------------------------------------------------------- dynamics
def test_lip_flow_matches_an_ode_solver_and_the_capture_point_grows_exponentially() -> None:
    from scipy.integrate import solve_ivp

    omega = math.sqrt(9.81 / 1.0)
    for y0, v0, t in ((-0.2, 0.8, 0.3), (0.1, -0.3, 0.05), (0.0, 1.5, 0.5)):
        sol = solve_ivp(
            lambda _, s: [s[1], omega**2 * s[0]], (0, t), [y0, v0], rtol=1e-12, atol=1e-12
        )
        y, v = lip_flow(y0, v0, omega, t)
        np.testing.assert_allclose([y, v], sol.y[:, -1], rtol=1e-9, atol=1e-11)
        # xi = y + v / omega obeys xidot = omega xi: xi(t) = xi(0) e^{omega t}
        assert y + v / omega == pytest.approx((y0 + v0 / omega) * math.exp(omega * t), rel=1e-12)


def test_a_step_without_contact_is_the_closed_form() -> None:
    env = make_env()
    env.reset(seed=0)
    x0 = env.state
    u = np.array([0.4, 0.7])
    env.step(u)
    x1 = env.state
    y, v = lip_flow(x0[0], x0[1], env.omega, env.dt)
    np.testing.assert_allclose(x1[:2], [y, v], rtol=1e-12)
    np.testing.assert_allclose(x1[2:4], x0[2:4] + env.dt * np.array([6.0 * 0.4, 4.0 * 0.7]))
    np.testing.assert_array_equal(x1[4:], x0[4:])


def test_first_contact_through_the_top_the_side_or_not_at_all() -> None:
    assert first_contact(0.3, 0.05, 1.0, -5.0, 0.02) == pytest.approx(0.01)  # top, ahead
    assert first_contact(-0.01, -0.02, 2.0, 0.0, 0.02) == pytest.approx(0.005)  # side: x = 0
    assert first_contact(-0.3, 0.01, 2.0, -5.0, 0.02) is None  # descends behind the stance foot
    assert first_contact(0.3, 0.05, 1.0, 1.0, 0.02) is None  # rising
    assert first_contact(0.3, 0.05, 0.0, -1.0, 0.02) is None  # too slow to reach the plane
    assert first_contact(0.01, 0.001, -2.0, -0.1, 0.02) is None  # back behind x = 0 first


def test_the_impact_map_against_the_closed_form() -> None:
    env = make_env(stones=LAYOUT)
    p0 = -0.1
    # the swing foot 2 mm above stone 1's safe interval, descending at 0.5 V_z: it lands at
    # t* = 0.002 / 2 = 0.001 s, at sx = 0.45 + 0.001 * 6 * 0.1
    state = (0.1, 1.6, 0.45, 0.002)  # xi = 0.61: in [xi_lo + sx, E(sx)] = [0.5, 0.75]
    env.reset(seed=0, options={"stance": p0, "state": state})
    x0 = env.state
    _, _, terminated, _, info = env.step(np.array([0.1, -0.5]))
    t_hit = 0.002 / (0.5 * 4.0)
    x_land = 0.45 + 6.0 * 0.1 * t_hit
    y_hit, v_hit = lip_flow(x0[0], x0[1], env.omega, t_hit)
    y1, v1 = lip_flow(y_hit - x_land, v_hit, env.omega, env.dt - t_hit)
    p1 = p0 + x_land
    m = env.foot_margin
    expected = [
        y1,
        v1,
        -x_land,  # the trailing foot stays where the old stance foot was, for the period
        LAYOUT[0][2] - LAYOUT[2][2],  # stone 0's top over stone 2's (the new landing plane)
        LAYOUT[2][0] + m - p1,
        (LAYOUT[2][1] - LAYOUT[2][0]) - 2 * m,
        LAYOUT[1][0] - p1,
        LAYOUT[1][1] - p1,
    ]
    np.testing.assert_allclose(env.state, expected, rtol=1e-12, atol=1e-15)
    assert info["landed"] and not info["missed_stone"] and info["cost"] == 0.0
    assert info["stance_stone"] == 1 and info["stance_x"] == pytest.approx(p1)
    assert not terminated


def test_a_stumble_and_a_touch_down_in_a_gap_are_misses() -> None:
    env = make_env(stones=LAYOUT)
    # stone 1 is 2 cm higher than stone 0: the trailing foot starts below the landing plane,
    # and driven forward and down it hits the plane's side under the stance foot
    env.reset(seed=0, options={"stance": -0.1})
    for _ in range(200):
        obs, _, terminated, _, info = env.step(np.array([1.0, -1.0]))
        if terminated:
            break
    assert info["landed"] and info["missed_stone"] and info["stumbled"] and info["cost"] == 1.0
    assert obs[7] > 0.0  # the new stance foot is behind its stone's near end
    # a foot put down 0.2 m ahead, in the gap before stone 1 ([0.25, 0.45] from -0.1: 0.35)
    env.reset(seed=0, options={"stance": -0.1, "state": (0.0, 0.5, -0.3, 0.1)})
    for _ in range(200):
        sx, sz = env.state[2:4]
        action = np.array([1.0, 0.5]) if sx < 0.2 else np.array([0.0, -1.0])
        _, _, terminated, _, info = env.step(action)
        if terminated:
            break
    assert info["landed"] and info["missed_stone"] and not info["stumbled"]
    assert info["stance_x"] == pytest.approx(-0.1 + 0.2, abs=0.13) and info["cost"] == 1.0


def test_an_unshielded_foot_that_never_lands_lets_the_walker_fall() -> None:
    env = make_env()
    env.reset(seed=0)
    for _ in range(300):
        _, _, terminated, _, info = env.step(np.array([0.0, 1.0]))  # lift and hover
        if terminated:
            break
    assert info["fell"] and info["cost"] == 1.0 and info["capture_point"] > env.leg_reach
