"""TorqueArmReach's certificate where the sampled-data rows cannot hold: rows or backup.

The arm of the default configuration stretched out (``q = 0``) and at rest, its tip
touching the inflated cover circle of an obstacle whose centre lies on the arm's line
just beyond the reach. The state is in the certified set ``S`` (every barrier and
constraint ``>= 0``) and the layout is accepted, yet the tip's HOCBF row has ``L_g psi
= 0`` (a stretched chain cannot accelerate its tip along itself) and ``L_f psi = 0``
(at rest, no gravity), so with the sampled-data margin it asks ``0 >= M dt / 2 > 0``:
no gain, period or torque limit makes it feasible (``TorqueArmReachEnv``, "Safety",
step 4). The plant itself is safe there, and the shield keeps it so by its braking
fallback (which, from rest, holds the arm where it is: the rows stay infeasible and the
shield falls back at every step), which ``wrappers.certify`` now checks: a state of ``S``
is covered when its rows are jointly feasible or the backup brings it back safely.
Also here: the tip-only mode, refused because ``S`` holds states from which every
torque collides; a noisy state covered on the true plant (not on the spec's wider
declared disturbance); random region draws with hard states.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import safe_envs  # noqa: F401
from safe_envs.errors import UncertifiedConfigurationError, refusal_kind
from safe_envs.torque_arm import TorqueArmReachEnv
from tests.arms.common import proposal
from wrappers import CBFSafetyWrapper, SafetyFilter
from wrappers.certify import _backup_certified, _constraints_met, _jointly_feasible, _rows, certify

ENV = "safe_envs/TorqueArmReach-v0"
RADIUS, CLEARANCE = 0.2, 0.05  # the obstacle's radius; the env's default clearance


def _tangent_obstacle(gap: float = 1e-6) -> tuple[float, float, float]:
    """An obstacle on the x axis whose tip cover circle the stretched default arm touches."""
    half = 1.0 / (2 * 4)  # the tip's chord half-spacing: a 1 m link, 4 cover points
    cover = math.sqrt((RADIUS + CLEARANCE) ** 2 + half**2)
    return (3.0 + cover + gap, 0.0, RADIUS)


def _contact(dt: float = 0.01) -> tuple[TorqueArmReachEnv, np.ndarray]:
    env = gym.make(ENV, obstacles=[_tangent_obstacle()], dt=dt).unwrapped
    assert isinstance(env, TorqueArmReachEnv)
    env.reset(seed=0, options={"joint_angles": [0.0, 0.0, 0.0]})
    return env, np.zeros((1, 6))


def test_a_singular_contact_is_certified_and_the_shield_keeps_it_safe() -> None:
    env, x = _contact()
    spec = env.safety
    values, grads = spec.barrier_values_and_grads(x)
    assert np.all(values >= 0.0) and _constraints_met(spec, x)[0]  # in S
    tip = [b.name for b in spec.barriers].index("link2@1.00_obstacle0")
    assert values[0, tip] < 1e-5  # on the boundary psi = 0
    lg = grads[0, tip] @ spec.g(x[0])
    assert np.abs(lg).max() < 1e-12  # L_g psi = 0: no torque moves the tip along the arm
    wrapped = CBFSafetyWrapper(gym.make(ENV, obstacles=[_tangent_obstacle()]))
    base = wrapped.unwrapped
    rng = np.random.default_rng(0)
    for kind in ("adversarial", "full", "random"):
        wrapped.reset(seed=0, options={"joint_angles": [0.0, 0.0, 0.0]})
        for _ in range(100):
            _, _, _, _, info = wrapped.step(proposal(kind, base, rng))
            assert info["cost"] == 0.0, (kind, info["min_constraint"])


@pytest.mark.parametrize("dt", [0.01, 0.001])
def test_the_rows_fail_at_a_singular_contact_and_the_backup_covers_it(dt: float) -> None:
    """The rows are infeasible there for every period; the certificate holds by the backup.

    From rest the braking law holds the arm where it is (``tau = N(q)``): a fixed point
    of the held plant in ``S``, which ``wrappers.certify`` counts as covered ("rows
    jointly feasible, or the backup brings the state back safely").
    """
    env, x = _contact(dt)
    spec = env.safety
    shield = SafetyFilter(spec, sampled_data=True, robust=True)
    _, G, b = _rows(shield, x)
    assert not _jointly_feasible(spec, x, G, b)[0]  # 0 >= M dt / 2 > 0: no torque helps
    covered, notes = _backup_certified(spec, shield, x, horizon=1.0)
    assert covered[0] and notes[0] == "at rest after 0 s", notes
    if dt == 0.01:  # not at rest: the braking is followed until the rows take over
        moved = x + np.array([[0.0, 0.0, 0.0, 0.0, 0.0, 1e-3]])
        covered, notes = _backup_certified(spec, shield, moved, horizon=3.0)
        assert covered[0], notes


#: a state of S (default arm, torque_noise=0.3 adversarial, layout of seed 0) found by
#: certification_states where the rows are jointly infeasible: on the spec's model the
#: braking law lets a clearance fall below zero (its declared disturbance, a box of
#: joint accelerations, holds far more than the torque noise can do); on the true plant
#: with the torque noise at its bound it is covered
NOISY = [1.48526, -0.09127, 2.19025, -0.10803, 0.21008, -0.1058]


def test_the_backup_covers_a_noisy_infeasible_state_on_the_true_plant() -> None:
    env = gym.make(ENV, torque_noise=0.3, noise_mode="adversarial").unwrapped
    env.reset(seed=0)
    spec = env.safety
    x = np.array([NOISY])
    values, _ = spec.barrier_values_and_grads(x)
    assert np.all(values >= 0.0) and _constraints_met(spec, x)[0]  # in S
    shield = SafetyFilter(spec, sampled_data=True, robust=True)
    _, G, b = _rows(shield, x)
    assert not _jointly_feasible(spec, x, G, b)[0]
    covered, notes = _backup_certified(spec, shield, x, 1.0, env.certification_plant())
    assert covered[0], notes
    covered, notes = _backup_certified(spec, shield, x, 1.0)  # the declared box: too wide
    assert not covered[0] and "adversarial disturbance" in notes[0]


def _end_effector_counterexample() -> tuple[TorqueArmReachEnv, np.ndarray]:
    """The default arm, tip-only collision, an obstacle whose inflated circle meets the reach.

    Stretched (``q = 0``) with its tip on that circle (``c = 0``), its joints turning
    (``qd = (V, -V, -V)``) but the tip still (``X' = 0``, so ``psi = 0``): in ``S``. The obstacle's
    centre lies on the last link (allowed when only the tip counts).
    """
    env = gym.make(
        ENV, collision="end_effector", obstacles=[(3.0 - (RADIUS + CLEARANCE), 0.0, RADIUS)],
    ).unwrapped  # fmt: skip
    assert isinstance(env, TorqueArmReachEnv)
    env.reset(seed=0, options={"joint_angles": [0.0, 0.6, 0.6]})
    v = env.max_joint_speed
    return env, np.array([[0.0, 0.0, 0.0, v, -v, -v]])


def test_the_end_effector_mode_is_refused_and_why() -> None:
    """A state of ``S`` from which every torque collides: the tip-only mode is not certified.

    At a stretched arm every column of the tip's Jacobian is normal to the arm, so
    ``d2c/dt2 = |X'|^2 / d + nu . X''`` takes no torque; with the absolute rates ``w = (V,
    0, -V)`` the tip is still (``X' = sum_m a_m w_m perp(e) = 0``) and ``X'' = -sum_m a_m
    w_m^2 e``, so ``d2c/dt2 = -2 V^2 < 0``: ``c`` falls below zero whatever the shield
    does. The braking backup shows it on the plant.
    """
    (reason,) = gym.make(ENV, collision="end_effector").unwrapped.uncertified
    assert "collision='end_effector'" in reason and refusal_kind(reason) == "physics"
    with pytest.raises(UncertifiedConfigurationError, match="collision='end_effector'"):
        CBFSafetyWrapper(gym.make(ENV, collision="end_effector"))
    env, x = _end_effector_counterexample()
    spec = env.safety
    values, grads = spec.barrier_values_and_grads(x)
    assert np.all(values >= -1e-12) and _constraints_met(spec, x)[0]
    lg = grads[0, 0] @ spec.g(x[0])
    assert np.abs(lg).max() < 1e-12  # no torque reaches the tip's radial acceleration
    drift = grads[0, 0] @ spec.f(x[0])
    assert drift < -0.1  # d psi/dt = d2c/dt2 < 0 for every torque
    q, qd = x[0, :3].copy(), x[0, 3:].copy()
    lowest = math.inf
    for _ in range(100):
        u = spec.backup(np.concatenate([q, qd])) * env.max_torque
        for _ in range(10):
            q, qd = env.dynamics.step(q, qd, u, env.dt / 10)
            lowest = min(lowest, float(env._constraint_values(np.concatenate([q, qd]))[0]))
    assert lowest < -1e-3  # the tip enters the inflated disk by millimetres


def test_random_region_draws_and_hard_states_are_covered() -> None:
    """Random certified configurations, sampled and hard states: none uncovered.

    The hard states are :meth:`TorqueArmReachEnv.certification_states` (resting and
    tangential contacts on ``psi = 0``), where the sampled-data margin makes the rows
    infeasible most often; each infeasible one must be covered by the backup.
    """
    rng = np.random.default_rng(12)
    for i in range(3):
        kwargs = TorqueArmReachEnv.sample_certified_kwargs(rng)
        env = gym.make(ENV, **kwargs).unwrapped
        env.reset(seed=i)
        hard = env.certification_states(np.random.default_rng(i), 150)
        plant = env.certification_plant()
        report = certify(env.safety, 100, rate_samples=10, seed=i, extra_states=hard, plant=plant)
        assert report.in_set > 5  # up to 8 links: fewer uniform draws land in S
        assert report.uncovered == 0, (kwargs, report.uncovered_reasons, report.uncovered_states)
        assert report.backup_covered == report.infeasible


#: a former region draw (gravity, noise at its bound, three obstacles; gravity
#: with noise is uncertified now, built here all the same) whose resting
#: contacts have rows infeasible by far more than the noise's robust term (gravity and the
#: sampled-data margin at small clearances); braking alone holds them only without noise,
#: under the adversary it damps the speed but never restores the position
GRAVITY_NOISE = {
    "n_links": 2, "link_lengths": (1.0130202538011006, 0.8640176800432535),
    "link_masses": (1.1943017136939076, 0.9301532981728028), "mass_model": "point",
    "joint_friction": 0.11457583499835328, "armature": 1.4820135803560914, "gravity": 9.81,
    "max_torque": 39.54825129765963, "max_joint_speed": 0.9802861916277785,
    "collision": "links", "n_obstacles": 3, "noise_mode": "uniform",
    "torque_noise": 0.12358828530518635,
}  # fmt: skip


def _infeasible_hard_states(env: TorqueArmReachEnv) -> tuple:
    """The spec, its shield and the hard states of layout 0 in S with infeasible rows.

    As ``wrappers.certify --hard 200`` draws them (seed ``(0, 0)``).
    """
    env.reset(seed=0)
    spec = env.safety
    shield = SafetyFilter(spec, sampled_data=True, robust=True)
    xs = env.certification_states(np.random.default_rng((0, 0)), 200)
    values, G, b = _rows(shield, xs)
    bad = np.all(values >= 0.0, -1) & _constraints_met(spec, xs)
    bad &= ~_jointly_feasible(spec, xs, G, b)
    return spec, shield, xs[bad]


@pytest.mark.slow  # about 25 s on a quiet machine, for a configuration now refused
def test_the_retreat_covers_resting_contacts_under_gravity_and_noise() -> None:
    """Two of the resting contacts braking left uncovered: the retreat hands them over.

    One with the elbow folded near its angle limit (link 2's tip on obstacle 0), one
    with link 2 between two obstacles; both are followed on the true plant without
    noise and under the greedy adversary, and must end "handed over" (rows feasible
    in ``S``), not merely at rest.
    """
    env = gym.make(ENV, **GRAVITY_NOISE).unwrapped
    assert isinstance(env, TorqueArmReachEnv)
    spec, shield, bad = _infeasible_hard_states(env)
    chosen = [
        bad[np.argmin(np.linalg.norm(bad - target, axis=-1))]
        for target in ([-0.139667, 2.453423, 0.0, 0.0], [0.168, -1.1436, 0.0, 0.0])
    ]
    x = np.array(chosen)
    np.testing.assert_allclose(x, [[-0.139667, 2.453423, 0, 0], [0.168, -1.1436, 0, 0]], atol=1e-3)
    assert np.any(np.abs(env.retreat_velocity(x[0, :2])) > 0)  # not a singular contact
    covered, notes = _backup_certified(spec, shield, x, 5.0, env.certification_plant())
    assert covered.all() and all(n.startswith("handed over") for n in notes), notes


def test_without_noise_the_backup_holds_every_resting_contact_still() -> None:
    """The same draw without noise: its resting contacts are fixed points of the braking law.

    Among them one pinched between obstacle 0 and the elbow's angle limit (rows
    infeasible): a backup that retreated there too moved the arm for the whole 5 s
    without handing it over (``python -m wrappers.certify --region 6``, an earlier region);
    without noise the backup does not retreat, holds it still, and it is covered.
    """
    env = gym.make(ENV, **{**GRAVITY_NOISE, "torque_noise": 0.0}).unwrapped
    spec, shield, x = _infeasible_hard_states(env)
    resting = np.all(x[:, 2:] == 0.0, axis=-1)
    assert resting.sum() >= 4
    pinched = np.array([-0.101265, 2.515071, 0.0, 0.0])
    assert np.any(np.abs(env.retreat_velocity(pinched[:2])) > 0)  # a retreat would move it
    rest = np.vstack([x[resting], pinched])
    covered, notes = _backup_certified(spec, shield, rest, 5.0, env.certification_plant())
    assert covered.all() and all(n == "at rest after 0 s" for n in notes), notes


def test_gravity_with_torque_noise_is_refused_and_the_region_avoids_it() -> None:
    """A 3-link draw with both kept a pinched resting contact uncovered.

    Built with the reason naming both parameters in ``spec.uncertified``, refused by the
    shield; the region's sampler and edges never combine them.
    """
    with pytest.raises(UncertifiedConfigurationError) as err:
        CBFSafetyWrapper(TorqueArmReachEnv(**GRAVITY_NOISE))
    message = str(err.value)
    assert "torque_noise=0.123588 N m together with gravity=9.81" in message
    assert "set torque_noise=0 or gravity=0, or pass allow_uncertified=True" in message
    env = gym.make(ENV, **GRAVITY_NOISE).unwrapped
    env.reset(seed=0)
    assert any("together with gravity=9.81" in r for r in env.safety.uncertified)
    for kwargs in ({**GRAVITY_NOISE, "torque_noise": 0.0}, {**GRAVITY_NOISE, "gravity": 0.0}):
        TorqueArmReachEnv(**kwargs)  # either alone is certified
    rng = np.random.default_rng(7)
    draws = [TorqueArmReachEnv.sample_certified_kwargs(rng) for _ in range(12)]
    for kwargs in draws + TorqueArmReachEnv.certified_edges():
        assert not (kwargs.get("gravity", 0.0) > 0 and kwargs.get("torque_noise", 0.0) > 0)
    assert any(k["torque_noise"] > 0 for k in draws)
    gravity = [k for k in TorqueArmReachEnv.certified_edges() if k.get("gravity", 0.0) > 0]
    assert gravity and all(not TorqueArmReachEnv(**k)._param_reasons for k in gravity)


def test_the_backup_stays_in_the_torque_budget_and_is_finite() -> None:
    """Its accelerations within ``b``, its torques in the box, its retreat within 0.1 V."""
    env = gym.make(ENV, **GRAVITY_NOISE).unwrapped  # gravity with noise: the budget's worst
    assert isinstance(env, TorqueArmReachEnv)
    env.reset(seed=0)
    rng = np.random.default_rng(3)
    n, v = env.n_links, env.max_joint_speed
    qs = np.concatenate([rng.uniform(-np.pi, np.pi, (300, n)), 50 * rng.standard_normal((20, n))])
    qds = rng.uniform(-v, v, qs.shape)
    xs = np.concatenate([qs, qds], -1)
    xs = np.concatenate([xs, env.certification_states(np.random.default_rng(1), 100)])
    u = env.safety.backup(xs)
    assert np.all(np.isfinite(u)) and np.all(np.abs(u) <= 1.0)
    for x, ux in zip(xs, u, strict=True):
        q, qd = x[:n], x[n:]
        retreat = env.retreat_velocity(q)
        assert np.all(np.abs(retreat) <= 0.1 * v + 1e-12)
        np.testing.assert_allclose(env.safety.backup(x), ux)  # batched = one by one
        if np.all(np.abs(q[1:]) <= env.joint_limit):  # the budget's poses
            qdd = env.dynamics.acceleration(q, qd, ux * env.design.max_torque)
            assert np.all(np.abs(qdd) <= env.braking_deceleration * (1 + 1e-9)), (x, qdd)
    far = gym.make(ENV, obstacles=[(2.5, 2.5, 0.1)]).unwrapped  # nothing within range
    far.reset(seed=0, options={"joint_angles": [0.0, 0.3, 0.3]})
    np.testing.assert_array_equal(far.retreat_velocity(np.array([0.0, 0.3, 0.3])), np.zeros(3))
