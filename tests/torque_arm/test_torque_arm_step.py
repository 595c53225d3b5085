"""TorqueArmReach's compiled step against the straightforward forms of the same arithmetic.

The env's step is one compiled call (``observe._step_kernel``: the held dynamics of
``dynamics._hold_into`` and the observation, clearances and margins); each piece is
compared, bit for bit, with the numpy functions :meth:`TorqueArmReachEnv.reset` uses and
with an RK4 written as numpy expressions around the allocating acceleration kernel.
"""

from __future__ import annotations

import numpy as np
import pytest

from safe_envs.arms.kinematics import forward_kinematics
from safe_envs.torque_arm import ArmDynamics, TorqueArmReachEnv
from safe_envs.torque_arm.dynamics import (
    _acceleration_kernel,
    _hold_kernel,
    _mass_and_bias_kernel,
    _wrap,
)
from safe_envs.torque_arm.observe import (
    _constraint_margins,
    _link_clearances,
    _observation,
    _step_kernel,
)

CONFIGS = {
    "default": {},
    "two_links_gravity": {"n_links": 2, "gravity": 9.81},
    "four_point_masses": {"n_links": 4, "mass_model": "point", "n_obstacles": 3},
    "tip_only": {"collision": "end_effector", "n_obstacles": 2},
    "noise": {"torque_noise": 1.0, "noise_mode": "extreme", "dt": 0.023},
}


def _env(kwargs: dict) -> TorqueArmReachEnv:
    env = TorqueArmReachEnv(**kwargs)  # built whether certified or not
    env.reset(seed=0)
    return env


def _rk4_reference(dyn: ArmDynamics, q, qd, tau, dt: float, steps: int):
    """RK4 as numpy expressions around the allocating ``_acceleration_kernel``."""
    args = dyn._kernel_model
    h = dt / steps
    for _ in range(steps):
        k1q, k1v = qd, _acceleration_kernel(q, qd, tau, *args)
        k2q = qd + 0.5 * h * k1v
        k2v = _acceleration_kernel(q + 0.5 * h * k1q, k2q, tau, *args)
        k3q = qd + 0.5 * h * k2v
        k3v = _acceleration_kernel(q + 0.5 * h * k2q, k3q, tau, *args)
        k4q = qd + h * k3v
        k4v = _acceleration_kernel(q + h * k3q, k4q, tau, *args)
        q = q + (h / 6) * (k1q + 2 * k2q + 2 * k3q + k4q)
        qd = qd + (h / 6) * (k1v + 2 * k2v + 2 * k3v + k4v)
    return q, qd


def test_the_in_place_hold_is_rk4_of_the_acceleration_kernel() -> None:
    """The scratch-space hold to the bit; the kernels' model against numpy's to 1e-12."""
    rng = np.random.default_rng(4)
    for n in (2, 3, 4, 6):
        for mass_model in ("rod", "point"):
            dyn = ArmDynamics(rng.uniform(0.3, 1.5, n), rng.uniform(0.3, 2, n), mass_model,
                              rng.uniform(0, 0.5), float(rng.choice([0.0, 9.81])),
                              rng.uniform(0, 2, n))  # fmt: skip
            consts = dyn._kernel_model
            for _ in range(25):
                q, qd, tau = rng.uniform(-4, 4, n), rng.uniform(-3, 3, n), rng.uniform(-50, 50, n)
                dt = float(rng.choice([0.001, 0.01, 0.05]))
                steps = max(1, int(np.ceil(dt / 0.005 - 1e-9)))
                got = _hold_kernel(q, qd, tau, dt, steps, *consts)
                want = _rk4_reference(dyn, q, qd, tau, dt, steps)
                assert got[0].tolist() == want[0].tolist()
                assert got[1].tolist() == want[1].tolist()
                mass, bias = _mass_and_bias_kernel(q, qd, *consts)
                np.testing.assert_allclose(mass, dyn.mass_matrix(q), rtol=1e-12, atol=1e-12)
                np.testing.assert_allclose(bias, dyn.bias(q, qd), rtol=1e-12, atol=1e-12)
                qdd = _acceleration_kernel(q, qd, tau, *consts)
                want_qdd = dyn.acceleration(q, qd, tau)
                np.testing.assert_allclose(qdd, want_qdd, rtol=1e-10, atol=1e-10)


def _reference_step(env: TorqueArmReachEnv, u, noise, q, qd):
    """The step's numbers from the numpy functions (what reset and the vector env use)."""
    d, o = env.design, env._obstacles
    uc = np.clip(u, -1.0, 1.0)
    q1, qd1 = env.dynamics.step(q, qd, d.max_torque * uc + noise, env.dt)
    q1 = _wrap(q1)
    tip = forward_kinematics(q1, d.lengths)
    rows, dist = _link_clearances(d, o, q1, tip)
    obs = _observation(d, o, q1, qd1, env._target_xy, tip, rows)
    values = _constraint_margins(d, rows, q1, qd1)
    collision = bool((dist < o.radii[None, :]).any())
    return (q1, qd1, d.max_torque * uc, tip, rows, dist, values, obs,
            float(values.min()), float(uc @ uc), collision)  # fmt: skip


@pytest.mark.parametrize("name", list(CONFIGS))
def test_the_compiled_step_equals_the_numpy_functions(name: str) -> None:
    env = _env(CONFIGS[name])
    d, o, n = env.design, env._obstacles, env.n_links
    steps = max(1, int(np.ceil(env.dt / 0.005 - 1e-9)))
    rng = np.random.default_rng(7)
    for _ in range(200):
        q, qd = rng.uniform(-4, 4, n), rng.uniform(-1, 1, n)
        u, noise = rng.uniform(-1.5, 1.5, n), rng.uniform(-1, 1, n) * env.torque_noise
        q0, qd0 = q.tolist(), qd.tolist()
        got = _step_kernel(u, noise, q, qd, env.dt, steps, *env.dynamics._kernel_model,
                           d.lengths, d.max_torque, d.speed, d.joint_limit, d.links,
                           o.centers, o.radii, o.safe, env._target_xy)  # fmt: skip
        assert q.tolist() == q0 and qd.tolist() == qd0  # the kernel writes no argument
        want = _reference_step(env, u, noise, q, qd)
        for a, b in zip(got, want, strict=True):
            a, b = np.asarray(a), np.asarray(b)
            assert a.dtype == b.dtype and a.shape == b.shape
            assert a.tobytes() == b.tobytes()


@pytest.mark.parametrize("name", list(CONFIGS))
def test_a_step_shows_what_the_numpy_path_shows_at_its_state(name: str) -> None:
    """The observation and info of ``step`` are ``_get_obs`` / ``_get_info`` at the new state."""
    env = _env(CONFIGS[name])
    rng = np.random.default_rng(3)
    for _ in range(60):
        u = rng.uniform(-1.5, 1.5, env.n_links).astype(np.float32)
        obs, reward, _, _, info = env.step(u)
        env._clearance_cache = None
        uc = np.clip(np.asarray(u, dtype=np.float64), -1.0, 1.0)
        want = env._get_info(uc, bool(np.abs(u).max() > 1.0))
        assert obs.tobytes() == env._get_obs().tobytes()
        assert set(info) == set(want)
        for key, value in want.items():
            assert np.asarray(info[key]).tobytes() == np.asarray(value).tobytes(), key
            assert type(info[key]) is type(value), key
        assert reward == want["reward_dist"] + want["reward_ctrl"]
