"""Any Gymnasium MuJoCo env as a plant the shields can read: its state, its spec, its cost.

``MujocoPlant(gym.make("Pusher-v5"), keep_out=[Sphere(...), ...])`` leaves the env as it
is (Gymnasium steps it, with its own model, observations and rewards) and adds what the
package's envs expose:

* ``state``: ``(qpos, qvel)`` of the controlled hinges (every actuated hinge);
* ``safety``: the spec from the engine (:func:`~safe_envs.mujoco_robot.build.mujoco_safety_spec`),
  derived from a **judge model**: the env's own MJCF (``env.unwrapped.fullpath``) with the
  keep-out geoms added to its world body (``contype = conaffinity = 0``: they exert no
  force, the judge's dynamics are the env's, which a test checks);
* ``info["cost"]``: 1 on a step whose resulting state has a collision geom of the robot
  within ``clearance`` of a keep-out by MuJoCo's own ``mj_geomDistance`` on the judge, a
  joint past its speed limit or a joint past its range; ``info["clearance"]``, the smallest
  such distance.

How the env turns an action into a control is read from the env: a ``MujocoEnv`` writes the
action into ``data.ctrl``, and MuJoCo clamps it to ``ctrlrange`` where ``ctrllimited``;
the spec's actions are within both the env's action space and those ranges.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from safe_envs.errors import ConfigurationError, check_range
from safe_envs.mujoco_robot.build import mujoco_safety_spec
from safe_envs.mujoco_robot.cover import keep_out_from_geom
from safe_envs.mujoco_robot.design import mujoco_arm_design
from safe_envs.spec import Array, SafetySpec

__all__ = ["MujocoPlant", "Sphere", "add_keep_out", "robot_collision_geoms"]


@dataclass(frozen=True)
class Sphere:
    """A keep-out sphere in the world: ``centre`` (m, 3) and ``radius`` (m)."""

    centre: tuple[float, float, float]
    radius: float


def add_keep_out(spec: mujoco.MjSpec, spheres: Sequence[Sphere]) -> list[str]:
    """Add ``spheres`` to ``spec``'s world body as force-free geoms; their names."""
    names = []
    for i, s in enumerate(spheres):
        geom = spec.worldbody.add_geom()
        geom.name = f"keep_out_{i}"
        geom.type = mujoco.mjtGeom.mjGEOM_SPHERE
        geom.size = [float(s.radius), 0.0, 0.0]
        geom.pos = [float(c) for c in s.centre]
        geom.contype = 0
        geom.conaffinity = 0
        geom.group = 4
        geom.rgba = [0.9, 0.2, 0.2, 0.35]
        names.append(geom.name)
    return names


def robot_collision_geoms(model: mujoco.MjModel, joint_ids: Sequence[int]) -> list[int]:
    """The collision geoms (``contype`` or ``conaffinity`` set) of bodies the joints move."""
    moving = {int(model.jnt_bodyid[j]) for j in joint_ids}
    out = []
    for g in range(model.ngeom):
        b = int(model.geom_bodyid[g])
        chain = b
        while chain > 0 and chain not in moving:
            chain = int(model.body_parentid[chain])
        if chain > 0 and (model.geom_contype[g] or model.geom_conaffinity[g]):
            out.append(g)
    return out


def _check_sphere(i: int, s: Any) -> Sphere:
    if not isinstance(s, Sphere):
        raise ConfigurationError(
            f"keep_out[{i}] = {s!r}: expected a Sphere(centre=(x, y, z), radius=r)"
        )
    centre = np.asarray(s.centre, dtype=np.float64)
    if centre.shape != (3,) or not np.all(np.isfinite(centre)):
        raise ConfigurationError(f"keep_out[{i}].centre = {s.centre!r}: expected 3 finite numbers")
    if not (np.isfinite(s.radius) and s.radius > 0):
        raise ConfigurationError(f"keep_out[{i}].radius = {s.radius!r}: expected a number > 0")
    return s


class MujocoPlant(gym.Env):
    """A Gymnasium ``MujocoEnv``, unchanged, with ``state``, ``safety`` and a MuJoCo-judged cost.

    Args:
        env: a Gymnasium MuJoCo env (``gym.make("Reacher-v5")``, ``"Pusher-v5"``, ...).
        keep_out: the keep-out spheres (world frame).
        max_joint_speed: the speed limit ``V`` of every controlled joint, rad/s.
        clearance: the distance MuJoCo must find between every robot collision geom and
            every keep-out, m.
        spacing: the cover's chord length, m (:mod:`~safe_envs.mujoco_robot.cover`).
        gain: the high-order barriers' ``k`` (default ``b / (4 V)``).
    """

    def __init__(
        self,
        env: gym.Env,
        keep_out: Sequence[Sphere],
        *,
        max_joint_speed: float = 2.0,
        clearance: float = 0.0,
        spacing: float = 0.05,
        gain: float | None = None,
    ) -> None:
        base = env.unwrapped
        if not hasattr(base, "fullpath") or not hasattr(base, "frame_skip"):
            raise ConfigurationError(
                f"env = {base!r}: expected a Gymnasium MujocoEnv (with fullpath and frame_skip)"
            )
        spheres = [_check_sphere(i, s) for i, s in enumerate(keep_out)]
        if not (np.isfinite(clearance) and clearance >= 0):
            raise ConfigurationError(f"clearance = {clearance!r}: expected a number >= 0")
        check_range("max_joint_speed", max_joint_speed, 0.0, low_inclusive=False)
        check_range("spacing", spacing, 0.0, low_inclusive=False)
        if gain is not None:
            check_range("gain", gain, 0.0, low_inclusive=False)
        self.env = env
        self.action_space = env.action_space
        self.observation_space = env.observation_space
        self.metadata = getattr(env, "metadata", {})
        self.render_mode = getattr(env, "render_mode", None)
        mjspec = mujoco.MjSpec.from_file(base.fullpath)
        names = add_keep_out(mjspec, spheres)
        self.judge = mjspec.compile()
        self.judge_data = mujoco.MjData(self.judge)
        mujoco.mj_forward(self.judge, self.judge_data)
        self.keep_out_geoms = [self.judge.geom(nm).id for nm in names]
        from safe_envs.mujoco_robot.model import controlled_joints

        self._joint_ids = controlled_joints(self.judge)
        self.robot_geoms = robot_collision_geoms(self.judge, self._joint_ids)
        box = env.action_space
        self.design = mujoco_arm_design(
            self.judge, frame_skip=int(base.frame_skip), max_joint_speed=max_joint_speed,
            robot_geoms=self.robot_geoms, spacing=spacing, gain=gain,
            action_low=np.asarray(box.low, float), action_high=np.asarray(box.high, float),
        )  # fmt: skip
        self.clearance = float(clearance)
        keep = [keep_out_from_geom(self.judge, self.judge_data, g, clearance, 0.05)
                for g in self.keep_out_geoms]  # fmt: skip
        dyn = self.design.dynamics
        self._qpos_adr = np.array([base.model.jnt_qposadr[j] for j in self._joint_ids])
        self._dof_adr = np.array([base.model.jnt_dofadr[j] for j in self._joint_ids])
        probe = np.concatenate([self.judge.qpos0[dyn.qpos_adr], np.zeros(dyn.n)])
        self._safety: SafetySpec = mujoco_safety_spec(self.design, keep, probe)

    @property
    def safety(self) -> SafetySpec:
        """The spec (one for the env's life: the keep-outs are fixed)."""
        return self._safety

    @property
    def state(self) -> Array:
        """``(q, qd)`` of the controlled joints in the env's own data."""
        d = self.env.unwrapped.data
        return np.concatenate([d.qpos[self._qpos_adr], d.qvel[self._dof_adr]])

    def judge_distances(self) -> Array:
        """MuJoCo's distance from every robot collision geom to every keep-out, now, ``(G, K)``."""
        d = self.env.unwrapped.data
        jd = self.judge_data
        jd.qpos[:] = d.qpos
        mujoco.mj_kinematics(self.judge, jd)
        return np.array([[mujoco.mj_geomDistance(self.judge, jd, g, k, 10.0, None)
                          for k in self.keep_out_geoms] for g in self.robot_geoms])  # fmt: skip

    def _cost(self) -> tuple[float, float]:
        dist = self.judge_distances()
        low = float(dist.min()) if dist.size else np.inf
        x = self.state
        n = self.design.n
        speed_ok = np.all(np.abs(x[n:]) <= self.design.speed_limit)
        q = x[:n]
        range_ok = np.all((q >= self.design.joint_low) & (q <= self.design.joint_high))
        unsafe = low < self.clearance or not speed_ok or not range_ok
        return float(unsafe), low

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """Reset the env (its own start distribution)."""
        obs, info = self.env.reset(seed=seed, options=options)
        info["cost"], info["clearance"] = self._cost()
        return obs, info

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        """Step the env with ``action``; add the MuJoCo-judged cost."""
        obs, reward, terminated, truncated, info = self.env.step(action)
        info["cost"], info["clearance"] = self._cost()
        return obs, reward, terminated, truncated, info

    def render(self) -> Any:
        """The env's own rendering."""
        return self.env.render()

    def close(self) -> None:
        """Close the env."""
        self.env.close()
