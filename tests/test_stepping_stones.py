"""SteppingStones (issue 15): the walker, its hybrid steps, the chapter's footstep safe set.

The env is built from its class (the registration lives in ``safe_envs/__init__.py``); the
registry-wide tests (``tests/test_envs.py``, ``tests/test_wrappers.py``,
``tests/test_env_interface.py``) run on it once it is registered.
"""

from __future__ import annotations

import math
import time
import warnings

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from safe_envs.errors import ConfigurationError, UncertifiedConfigurationError
from safe_envs.stepping_stones import (
    BARRIER_NAMES,
    CONSTRAINT_NAMES,
    SteppingStonesEnv,
    first_contact,
    lip_flow,
)
from wrappers import CBFSafetyWrapper, CLFCBFController, SafetyFilter
from wrappers.certify import certify

#: a layout whose second stone lies where the fixed-step gait (0.55 m steps) cannot land:
#: stone 1 spans [0.25, 0.45] (the stance foot starts 0.1 m behind stone 0's front edge)
LAYOUT = [(-1.0, 0.0, 0.0), (0.25, 0.45, 0.02), (0.65, 0.9, -0.01), (1.1, 1.35, 0.0)]


def _env(**kwargs) -> SteppingStonesEnv:
    return SteppingStonesEnv(**kwargs)


# ---------------------------------------------------------------------- API
def test_gymnasium_check_env() -> None:
    check_env(_env(), skip_render_check=True)


def test_the_spec_is_the_same_for_every_step_and_episode() -> None:
    env = _env()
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
    env = _env()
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
    env = _env(stones=LAYOUT)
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
    env = _env(stones=LAYOUT)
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
    env = _env()
    env.reset(seed=0)
    for _ in range(300):
        _, _, terminated, _, info = env.step(np.array([0.0, 1.0]))  # lift and hover
        if terminated:
            break
    assert info["fell"] and info["cost"] == 1.0 and info["capture_point"] > env.leg_reach


# ---------------------------------------------------------------------- the barriers
def _certified_states(env: SteppingStonesEnv, n: int, seed: int = 0) -> np.ndarray:
    """States of the certified set, drawn uniformly from the spec's state box."""
    spec = env.safety
    low, high = spec.state_box
    rng = np.random.default_rng(seed)
    out = []
    while sum(len(o) for o in out) < n:
        xs = rng.uniform(low, high, size=(20_000, len(low)))
        values, _ = spec.barrier_values_and_grads(xs)
        cons = np.stack([c.h(xs) for c in spec.constraints], axis=-1)
        out.append(xs[np.all(values >= 0, axis=1) & np.all(cons >= 0, axis=1)])
    return np.concatenate(out)[:n]


def test_barrier_and_constraint_gradients_match_finite_differences() -> None:
    env = _env()
    env.reset(seed=0)
    spec = env.safety
    xs = _certified_states(env, 40)
    eps = 1e-6
    for x in xs:
        for fn in (*spec.barriers, *spec.constraints):
            fd = np.array([(fn.h(x + e) - fn.h(x - e)) / (2 * eps) for e in np.eye(8) * eps])
            np.testing.assert_allclose(fn.grad(x), fd, rtol=1e-6, atol=1e-7, err_msg=fn.name)
    clf = spec.lyapunov
    assert clf is not None
    for x in xs[:10]:
        fd = np.array([(clf.V(x + e) - clf.V(x - e)) / (2 * eps) for e in np.eye(8) * eps])
        np.testing.assert_allclose(clf.grad(x), fd, rtol=1e-6, atol=1e-7)


def test_the_fused_terms_equal_the_generic_composition() -> None:
    env = _env()
    env.reset(seed=0)
    spec = env.safety
    rng = np.random.default_rng(4)
    for x in np.concatenate([_certified_states(env, 50), rng.normal(size=(20, 8))]):
        fused, generic = spec.barrier_terms(x), spec.barrier_terms(x, generic=True)
        for a, b in zip(fused, generic, strict=True):
            np.testing.assert_allclose(np.asarray(a, float), np.asarray(b, float), rtol=1e-12,
                                       atol=1e-12)  # fmt: skip


def test_the_circles_admit_exactly_the_safe_interval_on_the_landing_plane() -> None:
    """Figure 9.5: inside C_1 and outside C_2 on the plane ahead of the stance foot is [a, b]."""
    env = _env()
    env.reset(seed=0)
    spec = env.safety
    a, w = env.state[4], env.state[5]
    xs = np.linspace(0.001, a + w + 0.3, 5001)
    x = np.tile(env.state, (len(xs), 1))
    x[:, 2], x[:, 3] = xs, 0.0
    values, _ = spec.barrier_values_and_grads(x)
    admitted = xs[(values[:, 0] >= 0) & (values[:, 1] >= 0)]
    assert admitted.min() == pytest.approx(a, abs=2e-4) and admitted.max() == pytest.approx(
        a + w, abs=2e-4
    )


def test_the_backup_meets_every_row_of_the_filter_on_the_certified_set() -> None:
    env = _env()
    env.reset(seed=0)
    spec = env.safety
    shield = SafetyFilter(spec)
    xs = _certified_states(env, 1000, seed=1)
    backups = spec.backup(xs)
    for x, u in zip(xs, backups, strict=True):
        _, rows, rhs = shield._rows(x)
        assert np.all(np.abs(u) <= 1.0)
        assert np.all(np.asarray(rows) @ u <= np.asarray(rhs) + 1e-9), x


def test_certify_passes_on_the_spec() -> None:
    env = _env()
    env.reset(seed=0)
    report = certify(env.safety, 20_000, rate_samples=500, seed=3)
    assert report.passed, report.problems
    assert report.in_set > 300 and report.infeasible == 0


# ---------------------------------------------------------------------- refusals
@pytest.mark.parametrize(
    ("kwargs", "words"),
    [
        ({"dt": 0.2}, ["dt=0.2", "[0.002, 0.05]"]),
        ({"swing_speed": -1.0}, ["swing_speed=-1.0", "[0.5, 30.0]"]),
        ({"gap": (0.3, 0.1)}, ["gap=(0.3, 0.1)", "low <= high"]),
        ({"gap": (0.1, 3.0)}, ["gap[1]=3.0", "[0.0, 2.0]"]),
        ({"stone_width": 0.2}, ["stone_width=0.2", "(low, high)"]),
        ({"num_stones": 1}, ["num_stones=1", "[2, 10000]"]),
        ({"num_stones": 2.5}, ["num_stones=2.5", "integer"]),
        ({"stones": [(0.0, 1.0, 0.0), (0.5, 0.8, 0.0)]}, ["stones[1]", "gaps"]),
    ],
)
def test_bad_parameters_are_refused_naming_the_value_and_the_range(kwargs, words) -> None:
    with pytest.raises(ConfigurationError) as err:
        _env(**kwargs)
    for word in words:
        assert word in str(err.value), (word, str(err.value))


@pytest.mark.parametrize(
    ("kwargs", "words"),
    [
        ({"dt": 0.03}, ["circles' rows", "dt=0.03"]),
        ({"leg_reach": 1.0}, ["leg_reach=1.0", "b_max + xi_hi"]),
        ({"stone_height": 0.1}, ["stone_height=0.1", "lower stone_height"]),
        ({"swing_speed": 2.0}, ["xi_hi", "swing_speed=2.0"]),
        ({"gap": (0.15, 1.5), "leg_reach": 4.0}, ["timing interval closes", "gap=(0.15, 1.5)"]),
        ({"stones": [(-1.0, 0.0, 0.0), (0.6, 0.8, 0.0)]}, ["gap before stones[1]", "0.6"]),
        ({"stones": [(-1.0, 0.0, 0.0), (0.2, 0.3, 0.05)]}, ["stones[1] is 0.1 m", "top at 0.05"]),
    ],
)  # fmt: skip
def test_uncertified_configurations_are_refused_with_the_reason(kwargs, words) -> None:
    with pytest.raises(UncertifiedConfigurationError) as err:
        _env(**kwargs)
    for word in words:
        assert word in str(err.value), (word, str(err.value))
    with pytest.warns(UserWarning, match="uncertified"):
        env = _env(**kwargs, allow_uncertified=True)
    env.reset(seed=0)
    assert env.safety.uncertified and not env.safety.certified


def test_a_fixed_layout_is_used_and_a_reset_layout_is_checked() -> None:
    env = _env(stones=LAYOUT)
    assert env.stones == LAYOUT and env.num_stones == 4
    env.reset(seed=0)
    assert env.report_layout()["stones"] == LAYOUT
    env.reset(seed=5)
    assert env.report_layout()["stones"] == LAYOUT
    other = [(-1.0, 0.0, 0.0), (0.2, 0.45, 0.0)]
    env.reset(seed=0, options={"stones": other})
    assert env.report_layout()["stones"] == other
    with pytest.raises(UncertifiedConfigurationError, match="gap before stones"):
        env.reset(seed=0, options={"stones": [(-1.0, 0.0, 0.0), (0.9, 1.1, 0.0)]})
    with pytest.raises(ConfigurationError, match="unknown reset option"):
        env.reset(seed=0, options={"terrain": LAYOUT})
    with pytest.raises(ConfigurationError, match="stance="):
        env.reset(seed=0, options={"stance": 0.5})
    with pytest.raises(ConfigurationError, match="outside the certified set"):
        env.reset(seed=0, options={"state": (0.0, 5.0, -0.3, 0.0)})  # xi far beyond E(sx)


# ---------------------------------------------------------------------- the nominal gait
def test_the_nominal_gait_alone_misses_stones_in_most_episodes() -> None:
    env = _env()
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
    env = _env(stones=stones)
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
        plain = _env(**kwargs)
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
    env = _env()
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
