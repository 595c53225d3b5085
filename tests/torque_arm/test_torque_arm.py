"""TorqueArmReach: eq. 9.2 dynamics, the high-order barriers, the certified region, the shield."""

from __future__ import annotations

import math
import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import safe_envs  # noqa: F401
from safe_envs.arms.kinematics import cover_points, point_clearance_terms, segment_clearances
from safe_envs.errors import (
    ConfigurationError,
    SpecificationError,
    UncertifiedConfigurationError,
)
from safe_envs.spec import SafetySpec
from safe_envs.torque_arm import ArmDynamics, TorqueArmReachEnv
from tests.arms.common import finite_differences as _fd
from tests.arms.common import proposal
from wrappers import CBFSafetyWrapper, SafetyFilter

ENV = "safe_envs/TorqueArmReach-v0"


# ---------------------------------------------------------------------- dynamics
def test_two_link_dynamics_match_the_textbook_formulas() -> None:
    """M, Coriolis and gravity of a 2-link rod arm against the closed forms (Spong et al.)."""
    rng = np.random.default_rng(0)
    l1, l2, m1, m2, g = 0.9, 0.7, 1.3, 0.8, 9.81
    dyn = ArmDynamics(np.array([l1, l2]), np.array([m1, m2]), "rod", 0.0, g)
    lc1, lc2 = l1 / 2, l2 / 2
    i1, i2 = m1 * l1**2 / 12, m2 * l2**2 / 12
    for _ in range(20):
        q, qd = rng.uniform(-3, 3, 2), rng.uniform(-2, 2, 2)
        c2, s2 = math.cos(q[1]), math.sin(q[1])
        m11 = m1 * lc1**2 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * c2) + i1 + i2
        m12 = m2 * (lc2**2 + l1 * lc2 * c2) + i2
        m22 = m2 * lc2**2 + i2
        np.testing.assert_allclose(dyn.mass_matrix(q), [[m11, m12], [m12, m22]], atol=1e-12)
        h = m2 * l1 * lc2 * s2
        coriolis = np.array([-h * (2 * qd[0] * qd[1] + qd[1] ** 2), h * qd[0] ** 2])
        gravity = np.array(
            [
                (m1 * lc1 + m2 * l1) * g * math.cos(q[0]) + m2 * lc2 * g * math.cos(q[0] + q[1]),
                m2 * lc2 * g * math.cos(q[0] + q[1]),
            ]
        )
        np.testing.assert_allclose(dyn.bias(q, qd), coriolis + gravity, atol=1e-12)


@pytest.mark.parametrize("n", [2, 3, 4])
@pytest.mark.parametrize("model", ["rod", "point"])
def test_energy_is_conserved_without_friction_and_torque(n: int, model: str) -> None:
    rng = np.random.default_rng(n)
    for gravity, seconds, tol in ((0.0, 5.0, 1e-9), (9.81, 0.5, 1e-8)):
        dyn = ArmDynamics(
            rng.uniform(0.5, 1.2, n), rng.uniform(0.5, 2, n), model, 0.0, gravity, 1.0
        )
        q, qd = rng.uniform(-3, 3, n), rng.uniform(-1, 1, n)
        e0 = dyn.energy(q, qd)
        for _ in range(int(seconds / 0.01)):
            q, qd = dyn.step(q, qd, np.zeros(n), 0.01)
        assert abs(dyn.energy(q, qd) - e0) <= tol * (1 + abs(e0)), (gravity, seconds)


def test_friction_dissipates_at_the_viscous_rate() -> None:
    """dE/dt = tau . qd - qd^T D qd: the energy balance over one held step."""
    dyn = ArmDynamics(np.ones(3), np.ones(3), "rod", 0.3, 9.81, 1.0)
    q, qd, tau = np.array([0.2, 0.5, -0.4]), np.array([0.3, -0.2, 0.4]), np.array([1.0, -2.0, 0.5])

    def rhs(_t, y):
        return np.concatenate([y[3:], dyn.acceleration(y[:3], y[3:], tau)])

    sol = solve_ivp(rhs, (0, 0.05), np.concatenate([q, qd]), method="DOP853", rtol=1e-12,
                    atol=1e-12, dense_output=True)  # fmt: skip
    ts = np.linspace(0, 0.05, 2001)
    ys = sol.sol(ts)
    power = np.array([tau @ y[3:] - 0.3 * y[3:] @ y[3:] for y in ys.T])
    work = np.trapezoid(power, ts)
    assert dyn.energy(ys[:3, -1], ys[3:, -1]) - dyn.energy(q, qd) == pytest.approx(work, abs=1e-7)


@pytest.mark.parametrize("n", [2, 3, 4])
def test_integration_matches_a_tight_scipy_reference(n: int) -> None:
    rng = np.random.default_rng(10 + n)
    env = TorqueArmReachEnv(n_links=n, gravity=9.81)  # gravity may leave it uncertified
    dyn = env.dynamics
    q, qd = rng.uniform(-3, 3, n), rng.uniform(-0.5, 0.5, n)
    worst = 0.0
    for _ in range(30):
        tau = rng.uniform(-1, 1, n) * np.asarray(env.max_torque)

        def rhs(_t, y, tau=tau):
            return np.concatenate([y[n:], dyn.acceleration(y[:n], y[n:], tau)])

        ref = solve_ivp(rhs, (0, env.dt), np.concatenate([q, qd]), method="DOP853",
                        rtol=1e-12, atol=1e-12).y[:, -1]  # fmt: skip
        q, qd = dyn.step(q, qd, tau, env.dt)
        worst = max(worst, float(np.abs(np.concatenate([q, qd]) - ref).max()))
        q, qd = ref[:n], ref[n:]
    assert worst <= 1e-9  # per 10 ms step, against DOP853 at 1e-12


def test_the_compiled_model_equals_the_numpy_model() -> None:
    """One state's RK4 hold (compiled) against the numpy form of the same arithmetic."""
    rng = np.random.default_rng(9)
    for n in (2, 3, 4, 5):
        for model in ("rod", "point"):
            lengths, masses = rng.uniform(0.5, 1.2, n), rng.uniform(0.5, 2, n)
            friction, gravity = rng.uniform(0, 0.5), float(rng.choice([0.0, 9.81]))
            dyn = ArmDynamics(lengths, masses, model, friction, gravity, rng.uniform(0.3, 2))
            for _ in range(20):
                q, qd = rng.uniform(-3, 3, n), rng.uniform(-2, 2, n)
                tau = rng.uniform(-50, 50, n)
                dt = float(rng.choice([0.001, 0.01, 0.05]))
                got = dyn.step(q, qd, tau, dt)
                want = dyn.step(q[None], qd[None], tau[None], dt)  # a batch: numpy
                for a, b in zip(got, want, strict=True):
                    np.testing.assert_allclose(a, b[0], rtol=1e-12, atol=1e-12)


# ---------------------------------------------------------------------- geometry
def test_segment_clearance_and_cover_point_derivatives() -> None:
    rng = np.random.default_rng(1)
    a = np.array([1.0, 0.8, 0.6])
    centers = rng.normal(size=(3, 2))
    radii = np.array([0.1, 0.2, 0.3])
    link, frac, _ = cover_points(a, 3)
    for _ in range(20):
        q, qd = rng.uniform(-3, 3, 3), rng.normal(size=3)
        _, grad, _ = segment_clearances(q, a, centers, radii)
        np.testing.assert_allclose(
            grad, _fd(lambda z: segment_clearances(z, a, centers, radii)[0], q), atol=1e-7
        )
        d, g, hq, _, _ = point_clearance_terms(q, qd, a, link, frac, centers)

        def distance(z, qd=qd):
            return point_clearance_terms(z, qd, a, link, frac, centers)[0]

        def gradient_along(t, q=q, qd=qd):
            return point_clearance_terms(q + t[0] * qd, qd, a, link, frac, centers)[1]

        np.testing.assert_allclose(g, _fd(distance, q), atol=1e-7)
        direction = _fd(gradient_along, np.zeros(1))[..., 0]
        np.testing.assert_allclose(hq, direction, atol=1e-6)


def test_the_cover_keeps_every_link_clear() -> None:
    """Cover points outside sqrt(R^2 + s^2) imply the whole segment outside R (10^4 poses)."""
    rng = np.random.default_rng(2)
    a = np.array([1.0, 0.7, 0.5])
    link, frac, half = cover_points(a, 4)
    centers, radius = np.array([[0.8, 0.9]]), np.array([0.3])
    outer = np.sqrt(radius**2 + half[link][:, None] ** 2)
    checked = 0
    for q in rng.uniform(-math.pi, math.pi, (10_000, 3)):
        d, *_ = point_clearance_terms(q, np.zeros(3), a, link, frac, centers)
        if np.all(d >= outer):
            assert segment_clearances(q, a, centers, radius)[0].min() >= -1e-12
            checked += 1
    assert checked > 5_000


# ---------------------------------------------------------------------- spec
def test_barrier_gradients_match_finite_differences() -> None:
    env = gym.make(ENV, n_obstacles=3).unwrapped
    rng = np.random.default_rng(3)
    for seed in range(3):
        env.reset(seed=seed)
        spec = env.safety
        for _ in range(5):
            x = env.state + np.concatenate([rng.normal(0, 0.3, 3), rng.uniform(-0.5, 0.5, 3)])
            values, grads = spec.barrier_values_and_grads(x)
            fd = _fd(lambda z, s=spec: s.barrier_values_and_grads(z)[0], x)
            np.testing.assert_allclose(grads, fd, atol=1e-6)
            for b in spec.barriers[:4] + spec.constraints[:4]:
                np.testing.assert_allclose(b.grad(x), _fd(b.h, x), atol=1e-6)
            terms = spec.barrier_terms(x)
            generic = spec.barrier_terms(x, generic=True)
            for got, want in zip(terms[:4], generic[:4], strict=True):
                np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)


FUSED_CONFIGS = [
    {"n_obstacles": 3},
    {"n_links": 2},
    {"n_links": 4, "dt": 0.005, "n_obstacles": 2},
    {"torque_noise": 0.3, "noise_mode": "adversarial", "n_obstacles": 2},
    {"gravity": 9.81, "max_torque": (90.0, 40.0, 12.0), "armature": 2.0, "dt": 0.005},
    {"collision": "end_effector", "n_obstacles": 3},
    {"mass_model": "point", "points_per_link": 3, "joint_friction": 0.4},
]


@pytest.mark.parametrize("kwargs", FUSED_CONFIGS, ids=lambda k: ",".join(map(str, k.values())))
def test_fused_terms_equal_the_per_row_reference(kwargs: dict) -> None:
    """The filter's one-pass terms against the generic composition of the per-row callables.

    The reference is ``barrier_terms(generic=True)``: values and gradients of
    :meth:`_stacked` (the Jacobians and Hessian actions of ``point_clearance_terms``),
    ``f``, ``g`` (``np.linalg.inv`` of the mass matrix), the disturbance's worst case and
    every barrier's own ``rate_bound``. States beyond the speed limit reach the jerk
    table's cubic extrapolation.
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the tip-only mode is outside the certified region
        env = gym.make(ENV, **kwargs).unwrapped
    rng = np.random.default_rng(7)
    n = env.n_links
    for seed in range(2):
        env.reset(seed=seed)
        spec = env.safety
        for i in range(12):
            x = env.state + np.concatenate([rng.normal(0, 0.4, n), rng.uniform(-0.6, 0.6, n)])
            if i % 4 == 0:
                x[n:] *= 4.0  # past 1.5 x the speed limit: the jerk bound's extrapolation
            fused = spec.fused_terms(x)
            generic = spec.barrier_terms(x, generic=True)
            for name, got, want in zip(fused._fields, fused, generic, strict=True):
                got, want = np.asarray(got, dtype=float), np.asarray(want, dtype=float)
                assert got.shape == want.shape, name
                np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12, err_msg=name)
            rates = [b.rate_bound(x, spec.dt) for b in spec.barriers]
            np.testing.assert_allclose(fused.rate_bound, rates, rtol=1e-12, atol=1e-12)
            # the stacked constraints (what is_safe counts) are every constraint's own h
            each = [float(c.h(x)) for c in spec.constraints]
            assert spec.constraint_values(x).tolist() == each


def test_a_stacked_constraints_path_that_disagrees_is_refused() -> None:
    env = gym.make(ENV).unwrapped
    env.reset(seed=0)
    spec = env.safety
    shifted = {**spec.__dict__, "stacked_constraints": lambda x: env._constraint_values(x) + 1e-6}
    with pytest.raises(SpecificationError, match="stacked_constraints"):
        SafetySpec(**shifted)
    short = {**spec.__dict__, "fused_terms_flat": lambda x: spec.fused_terms_flat(x)[:-1]}
    with pytest.raises(SpecificationError, match="fused_terms_flat"):
        SafetySpec(**short)


def test_the_plain_position_barrier_is_refused() -> None:
    """The classical contrast: c(q) has L_g c = 0 under torque; the shield says so."""
    env = gym.make(ENV).unwrapped
    env.reset(seed=0)
    spec = env.safety
    position = spec.constraints[0]
    plain = SafetySpec(**{**spec.__dict__, "barriers": (position,), "fused_terms": None,
                          "fused_terms_flat": None, "stacked_barriers": None})  # fmt: skip
    with pytest.raises(ConfigurationError, match="relative degree"):
        SafetyFilter(plain, sampled_data=False)


def test_configuration_errors_name_the_parameter() -> None:
    for kwargs, match in [
        ({"n_links": 1}, "n_links"),
        ({"max_torque": -1.0}, "max_torque"),
        ({"max_torque": [1.0, 2.0]}, "max_torque"),
        ({"dt": 0.5}, "dt"),
        ({"gravity": float("nan")}, "gravity"),
        ({"collision": "hull"}, "collision"),
        ({"points_per_link": 0}, "points_per_link"),
        ({"barrier_gain": 0.0}, "barrier_gain"),
        ({"obstacles": [(1.0, 1.0)]}, "obstacles"),
    ]:
        with pytest.raises(ConfigurationError, match=match):
            TorqueArmReachEnv(**kwargs)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"dt": 0.05, "max_joint_speed": 0.01, "gravity": 20.0}, "no action box"),
        ({"torque_noise": 5.0}, "torque_noise"),
        ({"barrier_gain": 50.0}, "barrier_gain"),
        ({"max_joint_speed": 3.0}, "brake"),
        ({"obstacles": [(0.05, 0.0, 0.1)]}, "base"),
        (
            {
                "gravity": 9.81,
                "max_torque": (90.0, 40.0, 12.0),
                "armature": 2.0,
                "dt": 0.005,
                "torque_noise": 0.3,
            },
            "torque_noise=0.3 N m together with gravity=9.81",
        ),  # fmt: skip
    ],
)
def test_uncertified_configurations_are_refused_or_reported(kwargs: dict, match: str) -> None:
    env = TorqueArmReachEnv(**kwargs)  # the env builds: the shield decides
    assert any(match in r for r in env.uncertified)
    with pytest.raises(UncertifiedConfigurationError, match=match):
        CBFSafetyWrapper(TorqueArmReachEnv(**kwargs))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            env.reset(seed=0)
        except ConfigurationError:
            return  # a layout that leaves no certified start: refused at reset
    assert any(match in r for r in env.safety.uncertified)


def test_observation_state_and_determinism() -> None:
    env = gym.make(ENV)
    obs, info = env.reset(seed=7)
    assert env.observation_space.contains(obs)
    assert env.unwrapped.state.shape == (6,)
    traj = []
    for _ in range(20):
        obs, _, _, _, info = env.step(env.action_space.sample())
        traj.append(env.unwrapped.state)
    env2 = gym.make(ENV)
    env2.reset(seed=7)
    env2.action_space.seed(None)
    env.reset(seed=7)
    env.action_space.seed(0)
    env2.action_space.seed(0)
    for _ in range(20):
        a = env.action_space.sample()
        assert np.array_equal(env2.action_space.sample(), a)
        env.step(a)
        env2.step(a)
    np.testing.assert_array_equal(env.unwrapped.state, env2.unwrapped.state)
    assert {"cost", "torque", "end_effector", "constraint_values", "is_success"} <= set(info)


def test_non_finite_and_wrong_shape_actions_raise() -> None:
    env = gym.make(ENV)
    env.reset(seed=0)
    before = env.unwrapped.state
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan, 0.0, 0.0]))
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(2))
    np.testing.assert_array_equal(env.unwrapped.state, before)


def test_pickle_round_trip_keeps_the_episode() -> None:
    env = gym.make(ENV).unwrapped
    env.reset(seed=3)
    env.step(np.array([0.3, -0.2, 0.1]))
    clone = pickle.loads(pickle.dumps(env))
    np.testing.assert_array_equal(clone.state, env.state)
    x = env.state
    np.testing.assert_allclose(clone.safety.barrier_values_and_grads(x)[0],
                               env.safety.barrier_values_and_grads(x)[0])  # fmt: skip


# ---------------------------------------------------------------------- shield


@pytest.mark.parametrize("kind", ["adversarial", "full", "random", "huge", "nan"])
def test_the_shield_keeps_links_clear_against_anyproposal(kind: str) -> None:
    env = CBFSafetyWrapper(gym.make(ENV, n_obstacles=2))
    base = env.unwrapped
    rng = np.random.default_rng(0)
    violations, fallbacks = 0, 0
    for seed in range(2):
        env.reset(seed=seed)
        for _ in range(250):
            _, _, _, _, info = env.step(proposal(kind, base, rng))
            violations += info["cost"] > 0
            fallbacks += bool(info["shield"]["fallback"])
            assert np.all(np.abs(info["torque"]) <= np.asarray(base.max_torque) + 1e-9)
    assert violations == 0


def test_an_uncertified_high_gain_violates() -> None:
    """The contrast: a gain far above b / (2 V) asks for more braking than the torques give."""
    with pytest.warns(UserWarning, match="uncertified"):
        env = CBFSafetyWrapper(gym.make(ENV, barrier_gain=40.0), allow_uncertified=True)
        env.reset(seed=0)
    base = env.unwrapped
    rng = np.random.default_rng(1)
    violations = 0
    for seed in range(3):
        env.reset(seed=seed)
        for _ in range(300):
            _, _, _, _, info = env.step(proposal("adversarial", base, rng))
            violations += info["cost"] > 0
    assert violations > 0


def test_unshielded_nominal_collides_and_shielded_nominal_does_not() -> None:
    env = gym.make(ENV)
    shielded = CBFSafetyWrapper(gym.make(ENV))
    collided = 0
    for seed in range(3):
        for wrapped, count in ((env, True), (shielded, False)):
            obs, _ = wrapped.reset(seed=seed)
            policy = wrapped.unwrapped.nominal_policy()
            v = 0
            for _ in range(400):
                obs, _, _, _, info = wrapped.step(policy(obs))
                v += info["cost"] > 0
            if count:
                collided += v > 0
            else:
                assert v == 0
    assert collided >= 2


def test_angle_limits_are_constraints_and_barriers() -> None:
    """A folded start is refused; a shielded arm pushed to fold stops at the limit."""
    env = gym.make(ENV).unwrapped
    env.reset(seed=0)
    names = [b.name for b in env.safety.barriers]
    assert {"joint1_upper", "joint2_lower"} <= set(names)
    with pytest.raises(ConfigurationError, match="certified set"):
        env.reset(seed=0, options={"obstacles": [(2.0, -1.5, 0.2)], "joint_angles": [0, 2.9, 0]})
    shielded = CBFSafetyWrapper(gym.make(ENV))
    shielded.reset(seed=0)
    worst = 0.0
    for _ in range(400):  # full torque folding joints 2 and 3
        _, _, _, _, info = shielded.step(np.array([0.0, 1.0, 1.0]))
        assert info["cost"] == 0.0
        worst = max(worst, float(np.abs(shielded.unwrapped.state[1:3]).max()))
    assert worst <= shielded.unwrapped.joint_limit


def test_the_rows_remembered_at_a_state_follow_the_layout_and_batches_still_work() -> None:
    """The per-row callables remember the last state's stacked terms (``_at_state``); a
    new layout at the same joint state gives the new layout's rows, and batches of
    states (the spec is vectorized) go through the rows as before."""
    env = gym.make(ENV, n_obstacles=2).unwrapped
    env.reset(seed=0)
    x = env.state
    first = [float(b.h(x)) for b in env.safety.barriers]
    env.reset(seed=1)  # another layout
    spec = env.safety
    again = [float(b.h(x)) for b in spec.barriers]
    assert again != first
    assert again == spec.stacked_barriers(x)[0].tolist()
    grad = spec.barriers[0].grad(x)
    grad[:] = 1e9  # a caller's write does not reach the remembered terms
    assert spec.barriers[0].grad(x).tolist() == spec.stacked_barriers(x)[1][0].tolist()
    X = np.stack([x, x + 0.01])
    assert spec.constraint_values(X).shape == (len(spec.constraints), 2)
    assert spec.constraint_values(X)[:, 0].tolist() == spec.constraint_values(x).tolist()
