"""PandaReach: the Franka Panda reaching a target among keep-outs, in MuJoCo, torque-driven.

The model is MuJoCo's (:mod:`~safe_envs.panda.scene`), and so is the certificate: the spec
is built from the engine by :mod:`safe_envs.mujoco_robot`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, ClassVar

import mujoco
import numpy as np
from gymnasium import spaces

from safe_envs.errors import (
    ConfigurationError,
    check_choice,
    check_count,
    check_range,
    check_reset_options,
)
from safe_envs.interface import SafeEnv
from safe_envs.mujoco_robot.build import mujoco_safety_spec
from safe_envs.mujoco_robot.cover import keep_out_from_geom
from safe_envs.mujoco_robot.design import MujocoArmDesign, mujoco_arm_design
from safe_envs.panda.scene import HOME, KEEP_OUT, scene_xml
from safe_envs.spec import Array, SafetySpec

__all__ = ["PandaReachEnv"]

#: the box the target and the obstacles are drawn in (m): x, y, z
WORKSPACE = ((0.25, 0.7), (-0.5, 0.5), (0.1, 0.8))
#: the obstacle spheres' radii (m)
SPHERE_RADII = (0.04, 0.08)
#: the layout's acceptance margin on every cover clearance at the start and target poses (m)
LAYOUT_MARGIN = 0.03
#: layout draws before the reset gives up
LAYOUT_DRAWS = 2000
#: the scene's collision meshes' group (the moving links' meshes are the robot's geoms)
COLLISION_GROUP = 3
#: the shelf's cells (m) for its covering spheres
SHELF_CELL = 0.05
#: the target pose: the home pose plus at most this per joint (rad)
TARGET_SPREAD = 1.0


def _rows_feasible(spec: SafetySpec, x: Array) -> bool:
    """Whether some action in the box meets every filter row at ``x`` (a linear program)."""
    from scipy.optimize import linprog

    v, lf, lg, w, rate = (np.asarray(t, dtype=np.float64) for t in spec.barrier_terms(x))
    lg = lg.reshape(v.shape[0], -1)
    rhs = -np.minimum(spec.alpha * v, v / spec.dt) + rate * spec.dt / 2 - lf - w
    bounds = list(zip(spec.action_low.tolist(), spec.action_high.tolist(), strict=True))
    res = linprog(np.zeros(lg.shape[1]), A_ub=-lg, b_ub=-rhs, bounds=bounds, method="highs")
    return res.status == 0


class PandaReachEnv(SafeEnv):
    """The Franka Panda (7 torque-driven joints) reaching a target among keep-out geoms.

    ## Description
    The arm of :mod:`safe_envs.panda.scene` (Franka's kinematics, masses and collision
    meshes from the ``gymnasium-robotics`` assets; torque motors at Franka's limits,
    gravity compensated as on Franka's torque interface) must bring its hand to a target
    while every collision geom of every link stays ``clearance`` away from the keep-outs:
    two spheres and a shelf (a box) drawn each episode, and the table it stands on.

    ## Action Space
    ``Box(-1, 1, (7,))``: joint torques as fractions of 87, 87, 87, 87, 12, 12, 12 N m.

    ## Observation Space
    ``(q, qd, hand, target, sphere centres and radii, shelf centre)``, 31 floats.

    ## Rewards
    ``-|hand - target| - control_cost_weight |u|^2``; ``info["success"]`` within
    ``success_radius`` of the target.

    ## Safety
    ``info["cost"]`` is 1 on a step whose resulting state violates a constraint of the
    spec: a cover clearance below zero (which keeps MuJoCo's own distance from every
    collision mesh of the arm to every keep-out above ``clearance``), a joint speed above
    ``max_joint_speed`` or a joint past its range. ``info["clearance"]`` is MuJoCo's own
    smallest ``mj_geomDistance`` from a collision mesh of the arm to a keep-out, the
    judge: ``info["collision"]`` when it is negative. The spec (``env.unwrapped.safety``)
    comes from the engine, :mod:`safe_envs.mujoco_robot`: high-order barriers on a cover
    of every collision mesh, joint-limit and speed rows, sampled-data margins that cover
    MuJoCo's integrator; its docstrings carry the argument.

    ## Certified Region
    The design's verdict (:attr:`uncertified`): a control period whose bounds leave no
    action box or no braking (``method:``); at the defaults (2 ms, 0.5 rad/s) it is
    certified. ``frame_skip`` 1-2 with ``max_joint_speed`` up to 0.5 rad/s is the
    region :meth:`sample_certified_kwargs` draws from.

    ## Starting State
    ``HOME`` plus ``U(-reset_noise_scale, reset_noise_scale)`` per joint, at rest. The
    layout is redrawn until the start and the target poses keep every cover clearance
    above 3 cm.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 50}
    env_id: ClassVar[str | None] = "safe_envs/PandaReach-v0"

    def __init__(
        self,
        render_mode: str | None = None,
        frame_skip: int = 1,
        max_joint_speed: float = 0.5,
        clearance: float = 0.01,
        barrier_gain: float | None = None,
        reset_noise_scale: float = 0.05,
        control_cost_weight: float = 1e-3,
        success_radius: float = 0.05,
        spacing: float = 0.1,
    ) -> None:
        if render_mode is not None:
            check_choice("render_mode", render_mode, self.metadata["render_modes"])
        self.render_mode = render_mode
        self.frame_skip = check_count("frame_skip", frame_skip, 1)
        if self.frame_skip > 25:
            raise ConfigurationError(f"frame_skip={frame_skip!r} is out of range; allowed: 1..25")
        speed = check_range("max_joint_speed", max_joint_speed, 0.05, 2.6)
        self.clearance = check_range("clearance", clearance, 0.0, 0.2)
        gain = None if barrier_gain is None else check_range(
            "barrier_gain", barrier_gain, 0.0, 100.0, low_inclusive=False)  # fmt: skip
        self.reset_noise_scale = check_range("reset_noise_scale", reset_noise_scale, 0.0, 0.3)
        self.control_cost_weight = check_range("control_cost_weight", control_cost_weight, 0.0)
        self.success_radius = check_range("success_radius", success_radius, 0.0, 0.5,
                                          low_inclusive=False)  # fmt: skip
        spacing = check_range("spacing", spacing, 0.02, 0.5)
        self.mj_model = mujoco.MjModel.from_xml_string(scene_xml())
        self.mj_data = mujoco.MjData(self.mj_model)
        m = self.mj_model
        self.robot_geoms = [g for g in range(m.ngeom) if m.geom_group[g] == COLLISION_GROUP
                            and m.body_parentid[m.geom_bodyid[g]] > 0]  # fmt: skip
        self.design: MujocoArmDesign = mujoco_arm_design(
            self.mj_model, frame_skip=self.frame_skip, max_joint_speed=speed,
            robot_geoms=self.robot_geoms, spacing=spacing, gain=gain,
        )  # fmt: skip
        self._uncertified = tuple(self.design.uncertified)
        self.keep_out_geoms = [self.mj_model.geom(name).id for name in KEEP_OUT]
        self.hand_body = self.mj_model.body("panda0_link7").id
        self.hand_offset = np.array([0.0, 0.0, 0.21])  # the end-effector site
        self.dt = self.design.dt
        self.action_space = spaces.Box(-1.0, 1.0, (7,), dtype=np.float32)
        self.observation_space = spaces.Box(-np.inf, np.inf, (31,), dtype=np.float64)
        self.target = np.zeros(3)
        self._safety: SafetySpec | None = None
        self._canvas: Any = None

    # ------------------------------------------------------------------ interface
    @property
    def safety(self) -> SafetySpec:
        """The current episode's spec (after :meth:`reset`)."""
        if self._safety is None:
            raise RuntimeError("call reset() before reading the spec")
        return self._safety

    @property
    def state(self) -> Array:
        """``(q, qd)``, 14 floats."""
        return np.concatenate([self.mj_data.qpos, self.mj_data.qvel])

    def nominal_policy(self) -> Callable[[np.ndarray], np.ndarray]:
        """The resolved-rate reaching controller (:func:`resolved_rate_policy`)."""
        return resolved_rate_policy(self)

    @classmethod
    def sample_certified_kwargs(cls, rng: np.random.Generator) -> dict[str, Any]:
        """A draw from the certified region: 2 or 4 ms, 0.2-0.5 rad/s, clearance 0-3 cm."""
        return {
            "frame_skip": int(rng.integers(1, 3)),
            "max_joint_speed": float(rng.uniform(0.2, 0.5)),
            "clearance": float(rng.uniform(0.0, 0.03)),
        }

    @classmethod
    def certified_edges(cls) -> list[dict[str, Any]]:
        """The region's corners."""
        return [
            {"frame_skip": 2, "max_joint_speed": 0.5},
            {"frame_skip": 1, "max_joint_speed": 0.2},
        ]

    def success_definition(self) -> str:
        """What ``info["success"]`` means."""
        return f"the hand within {self.success_radius:g} m of the target"

    # ------------------------------------------------------------------ episode
    def _move_keep_outs(self, rng: np.random.Generator) -> None:
        m = self.mj_model
        lo, hi = np.array([w[0] for w in WORKSPACE]), np.array([w[1] for w in WORKSPACE])
        for name in KEEP_OUT[:2]:
            g = m.geom(name).id
            m.geom_pos[g] = rng.uniform(lo, hi)
            m.geom_size[g, 0] = rng.uniform(*SPHERE_RADII)
        shelf = m.geom("shelf").id
        m.geom_pos[shelf] = [rng.uniform(0.45, 0.75), rng.uniform(-0.3, 0.3),
                             rng.uniform(0.05, 0.3)]  # fmt: skip

    def _keep_outs(self) -> list:
        mujoco.mj_kinematics(self.mj_model, self.mj_data)
        return [keep_out_from_geom(self.mj_model, self.mj_data, g, self.clearance, SHELF_CELL)
                for g in self.keep_out_geoms]  # fmt: skip

    def _pose_clear(self, q: Array, spec: SafetySpec) -> bool:
        x = np.concatenate([q, np.zeros(7)])
        if not np.all(spec.constraint_values(x) >= [LAYOUT_MARGIN] * (len(spec.constraints) - 14)
                      + [0.0] * 14):  # fmt: skip
            return False
        self.mj_data.qpos[:] = q
        mujoco.mj_kinematics(self.mj_model, self.mj_data)
        return bool(np.min(self.judge_distances()) >= self.clearance + LAYOUT_MARGIN)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Draw the start pose, the target and the layout (see Starting State)."""
        super().reset(seed=seed)
        check_reset_options(options, ())
        rng = self.np_random
        d = self.design
        lo = np.where(np.isfinite(d.joint_low), d.joint_low, -math.pi) + 0.2
        hi = np.where(np.isfinite(d.joint_high), d.joint_high, math.pi) - 0.2
        for _ in range(LAYOUT_DRAWS):
            q0 = np.clip(np.array(HOME) + rng.uniform(-1, 1, 7) * self.reset_noise_scale, lo, hi)
            q_target = np.clip(np.array(HOME) + rng.uniform(-TARGET_SPREAD, TARGET_SPREAD, 7),
                               lo, hi)  # fmt: skip
            self.mj_data.qpos[:] = q_target
            mujoco.mj_kinematics(self.mj_model, self.mj_data)
            target = self.mj_data.xpos[self.hand_body] + self.mj_data.xmat[self.hand_body].reshape(
                3, 3) @ self.hand_offset  # fmt: skip
            if target[2] < 0.1:
                continue
            self._move_keep_outs(rng)
            spec = mujoco_safety_spec(d, self._keep_outs(), np.concatenate([q0, np.zeros(7)]))
            if (self._pose_clear(q_target, spec) and self._pose_clear(q0, spec)
                    and _rows_feasible(spec, np.concatenate([q0, np.zeros(7)]))):  # fmt: skip
                break
        else:
            raise RuntimeError(f"no layout of {LAYOUT_DRAWS} draws keeps the poses clear")
        self.target = target
        self.mj_model.site_pos[self.mj_model.site("target").id] = target
        self.mj_data.qpos[:] = q0
        self.mj_data.qvel[:] = 0.0
        self.mj_data.ctrl[:] = 0.0
        mujoco.mj_forward(self.mj_model, self.mj_data)
        self._safety = spec  # (the accepted draw's: _build_spec() gives the same rows)
        return self._observation(), self._info(np.zeros(7))

    def judge_distances(self) -> Array:
        """MuJoCo's distance from every collision geom of the arm to every keep-out, ``(G, 4)``."""
        m, d = self.mj_model, self.mj_data
        return np.array([[mujoco.mj_geomDistance(m, d, g, k, 10.0, None)
                          for k in self.keep_out_geoms] for g in self.robot_geoms])  # fmt: skip

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Hold the torques ``action`` for ``frame_skip`` MuJoCo steps."""
        if self._safety is None:
            raise RuntimeError("call reset() before step()")
        u = np.asarray(action, dtype=np.float64)
        if u.shape != (7,):
            raise ValueError(f"action must have shape (7,), got {u.shape}")
        if not np.all(np.isfinite(u)):
            raise ValueError(f"action must be finite, got {u.tolist()}; the state is unchanged")
        u = np.clip(u, -1.0, 1.0)
        self.mj_data.ctrl[:] = u
        mujoco.mj_step(self.mj_model, self.mj_data, nstep=self.frame_skip)
        info = self._info(u)
        reward = -info["distance"] - self.control_cost_weight * float(u @ u)
        return self._observation(), reward, False, False, info

    def _hand(self) -> Array:
        d = self.mj_data
        return d.xpos[self.hand_body] + d.xmat[self.hand_body].reshape(3, 3) @ self.hand_offset

    def _observation(self) -> np.ndarray:
        m = self.mj_model
        spheres = [np.append(m.geom_pos[g], m.geom_size[g, 0]) for g in self.keep_out_geoms[:2]]
        return np.concatenate([self.mj_data.qpos, self.mj_data.qvel, self._hand(), self.target,
                               *spheres, m.geom_pos[self.keep_out_geoms[2]]])  # fmt: skip

    def _info(self, u: Array) -> dict[str, Any]:
        dist = self.judge_distances()
        low = float(dist.min())
        values = self.safety.constraint_values(self.state)
        distance = float(np.linalg.norm(self._hand() - self.target))
        return {
            "cost": float(np.any(values < 0.0)),
            "clearance": low,
            "collision": low < 0.0,
            "min_constraint": float(values.min()),
            "constraint_values": values,
            "distance": distance,
            "success": distance <= self.success_radius,
            "action": u.copy(),
        }

    def render(self) -> np.ndarray | None:
        """An RGB frame from MuJoCo's renderer (``render_mode="rgb_array"``)."""
        if self.render_mode != "rgb_array":
            return None
        if self._canvas is None:
            self._canvas = mujoco.Renderer(self.mj_model, 480, 480)
        self._canvas.update_scene(self.mj_data)
        return self._canvas.render()

    def _build_spec(self) -> SafetySpec:
        """The spec of the current layout at the current state (and after unpickling)."""
        return mujoco_safety_spec(self.design, self._keep_outs(), self.state)


#: the hand's position gain, 1/s
POSITION_GAIN = 2.0
#: the hand's speed cap, m/s
HAND_SPEED = 0.25
#: the least-squares damping, m
DAMPING = 0.05
#: the joint-velocity servo's gain, 1/s
VELOCITY_GAIN = 20.0


def resolved_rate_policy(env: PandaReachEnv) -> Callable[[np.ndarray], np.ndarray]:
    """The reaching controller of ``env``: resolved-rate reaching, a joint-velocity servo.

    ``v = sat(K_p (p_target - p_hand), v_max)`` (m/s), ``qd_ref = J^T (J J^T + lambda^2
    I)^-1 v`` scaled to ``|qd_ref_i| <= 0.8 V``, ``tau = M K_d (qd_ref - qd) + bias`` as
    ``tau / tau_max`` clipped to ``[-1, 1]``. It reads the true state and ignores the
    keep-outs: the shield's job.
    """

    def policy(_obs: np.ndarray) -> np.ndarray:
        dyn = env.design.dynamics
        x = env.state
        n = dyn.n
        dyn.set_state(x)
        hand, jac, _ = dyn.point_terms(env.hand_body, env.hand_offset)
        error = env.target - hand
        v = POSITION_GAIN * error
        speed = float(np.linalg.norm(v))
        if speed > HAND_SPEED:
            v *= HAND_SPEED / speed
        qd_ref = jac.T @ np.linalg.solve(jac @ jac.T + DAMPING**2 * np.eye(3), v)
        cap = 0.8 * env.design.speed_limit
        qd_ref *= min(1.0, float(np.min(cap / np.maximum(np.abs(qd_ref), 1e-12))))
        tau = dyn.joint_inertia() @ (VELOCITY_GAIN * (qd_ref - x[n:])) + dyn.bias_torque()
        return np.clip(np.linalg.solve(dyn.actuators.B, tau), -1.0, 1.0)

    return policy
