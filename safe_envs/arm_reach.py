"""ArmReach: a planar serial arm reaching a target while its end effector avoids obstacles.

The chapter's Example 9.1, Practice Problems 3-6 and the 3-link simulation of
Figure 9.8, as a Gymnasium environment with its control-affine model and
certified barrier functions (:class:`~safe_envs.spec.SafetySpec`).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from safe_envs.errors import ConfigurationError, check_choice, check_finite, check_range
from safe_envs.reachability import table_refs
from safe_envs.spec import Array, Barrier, BarrierTerms, Disturbance, Lyapunov, SafetySpec

__all__ = ["ArmReachEnv", "forward_kinematics", "jacobian", "joint_positions"]

NOISE_MODES = ("uniform", "extreme", "adversarial")
#: reset options: joint angles beyond this (rad) are refused (wrapping loses all precision)
MAX_ABS_ANGLE = 1e3
#: obstacle coordinates and radii beyond this many reaches are refused
MAX_OBSTACLE_EXTENT = 1e3


def _angles(q: Array) -> tuple[Array, Array]:
    theta = np.cumsum(q, axis=-1)
    return np.cos(theta), np.sin(theta)


def forward_kinematics(q: Array, link_lengths: Array) -> Array:
    """End-effector position ``p(q) = sum_i a_i [cos(q_1+..+q_i), sin(q_1+..+q_i)]`` (eq. 65).

    Args:
        q: relative joint angles, shape ``(..., n)`` (rad).
        link_lengths: ``a``, shape ``(n,)`` (m).

    Returns:
        ``p``, shape ``(..., 2)`` (m).
    """
    c, s = _angles(np.asarray(q, dtype=np.float64))
    return np.stack([c @ link_lengths, s @ link_lengths], axis=-1)


def joint_positions(q: Array, link_lengths: Array) -> Array:
    """Base, every joint and the end effector, shape ``(..., n + 1, 2)`` (m)."""
    c, s = _angles(np.asarray(q, dtype=np.float64))
    xy = np.stack([np.cumsum(c * link_lengths, axis=-1), np.cumsum(s * link_lengths, axis=-1)], -1)
    base = np.zeros(xy.shape[:-2] + (1, 2))
    return np.concatenate([base, xy], axis=-2)


def jacobian(q: Array, link_lengths: Array) -> Array:
    """``J = dp/dq``, shape ``(..., 2, n)``.

    Column ``j`` is ``sum_{i>=j} a_i [-sin th_i, cos th_i]`` with ``th_i = q_1 + .. + q_i``.
    """
    c, s = _angles(np.asarray(q, dtype=np.float64))
    ac, as_ = c * link_lengths, s * link_lengths
    jx = -np.flip(np.cumsum(np.flip(as_, -1), -1), -1)
    jy = np.flip(np.cumsum(np.flip(ac, -1), -1), -1)
    return np.stack([jx, jy], axis=-2)


class ArmReachEnv(gym.Env):
    r"""A planar ``n``-link arm reaches a target while its end effector keeps clear of obstacles.

    ## Description
    The chapter's Example 9.1 and Practice Problems 3-6 (Figure 9.7) and its
    3-link simulation (Figure 9.8). The arm is velocity controlled (eq. 60):
    the action sets the joint velocities ``qdot = max_joint_speed * u``, held
    for ``dt`` (zero-order hold, integrated exactly). Only the end effector must
    avoid the obstacles; the links may cross them (Problem 4). By default each
    episode places one obstacle on the straight end-effector path from the start
    pose to the target, so a greedy controller collides (Figure 9.8).

    ## Action Space
    ``Box(-1, 1, (n_links,), float32)``, normalized joint velocities.

    | Num | Action                          | Min | Max | Unit                   |
    |-----|---------------------------------|-----|-----|------------------------|
    | i   | velocity of joint i (i < n)     | -1  | 1   | ``max_joint_speed`` rad/s |

    An action outside the box is clipped (``info["action_clipped"] = True``); a
    non-finite action raises ``ValueError`` and leaves the state unchanged.

    ## Observation Space
    ``Box(-inf, inf, (2 n + 4 + 4 k,), float32)`` for ``n`` links and ``k`` obstacles:

    | Index             | Observation                                           | Unit |
    |-------------------|-------------------------------------------------------|------|
    | 0 .. n-1          | ``cos(q_i)``, relative joint angles                    | -    |
    | n .. 2n-1         | ``sin(q_i)``                                          | -    |
    | 2n, 2n+1          | target ``(x, y)``                                     | m    |
    | 2n+2, 2n+3        | end effector minus target ``p - p_target``             | m    |
    | 2n+4+4j .. +1     | obstacle ``j`` centre minus end effector ``c_j - p``   | m    |
    | 2n+6+4j           | obstacle ``j`` radius ``r_j``                           | m    |
    | 2n+7+4j           | obstacle ``j`` clearance ``||p - c_j|| - r_j - delta`` | m    |

    The true state (``env.unwrapped.state``) is the joint-angle vector ``q``
    (rad, wrapped to ``[-pi, pi)``), shape ``(n,)``.

    ## Rewards
    ``r_t = -||p(q_{t+1}) - p_target|| - w_ctrl ||u_t||^2``, with both terms in
    ``info`` (``reward_dist``, ``reward_ctrl``). Safety is not in the reward: it
    is the separate per-step cost ``info["cost"]`` (Safety-Gymnasium
    convention), ``1.0`` on a step whose resulting state violates any
    constraint, else ``0.0``. ``info["collision"]`` is true when the end
    effector is inside an obstacle disk itself (clearance excluded).

    ## Safety
    Constraint per obstacle ``j`` with centre ``c_j``, radius ``r_j`` and the
    clearance ``delta`` (eq. 68, joint-space form of eq. 67):
    ``h_j(q) = ||p(q) - c_j||^2 - (r_j + delta)^2 >= 0``. The same functions are
    the certified barriers (``env.unwrapped.safety``): with joint-speed noise
    bounded by ``joint_speed_noise <= 0.2 max_joint_speed`` the action
    ``u = sign(J^T (p - c_j))`` always increases ``h_j``, so ``sup_u hdot_j >=
    2 (max_joint_speed - joint_speed_noise) ||J^T (p - c_j)||_1 >= 0``; with
    the sampled-data margin the spec certifies the class-K gain
    ``alpha = 0.5 / dt`` (verified by dense sampling in the tests). The
    backup action is zero velocity without noise, else that push-away action
    for the nearest obstacle.

    ## Starting State
    ``q_0 = initial_joint_angles + U(-reset_noise_scale, reset_noise_scale)``.
    The target is sampled reachable (``0.3 L <= ||p_target|| <= 0.9 L`` for the
    reach ``L = sum a_i``) and at least ``0.4 L`` from the start; the obstacle
    centre lies on the segment from the start end-effector position to the
    target, with radius ``U(0.05 L, 0.1 L)``, keeping the start and the target
    clear by ``0.1 L`` beyond the clearance, the obstacle inside the workspace,
    and its inflated disk away from the radii of straightened or folded arm
    configurations (where ``J^T (p - c) = 0``). Given ``target=`` or
    ``obstacles=`` (at construction or through ``reset(options=...)``, a dict)
    fix the layout instead; ``options`` may also give ``joint_angles`` (each
    within ``+-1e3`` rad). Obstacle coordinates and radii must lie within
    ``1e3`` reaches. The spec's ``state_box`` is ``[-pi, pi]^n``.

    ## Episode End
    Truncation by the time limit (``max_episode_steps=200``, 10 s at the
    default ``dt``). Termination only on a violation, and only with
    ``terminate_on_violation=True``. ``info["is_success"]`` is true when the end
    effector is within ``success_tolerance`` of the target.

    ## Arguments
    ``gym.make("safe_envs/ArmReach-v0", n_links=2, clearance=0.1)``

    | Parameter | Type | Default | Description |
    |---|---|---|---|
    | ``n_links`` | int | ``3`` | number of links (>= 2) |
    | ``link_lengths`` | tuple or None | ``None`` | lengths ``a_i`` in m; ``None`` means 1.0 each |
    | ``obstacles`` | list or None | ``None`` | fixed ``[(x, y, r), ...]``; ``None`` samples |
    | ``n_obstacles`` | int | ``1`` | number of sampled obstacles |
    | ``target`` | tuple or None | ``None`` | fixed target ``(x, y)``; ``None`` samples |
    | ``clearance`` | float | ``0.05`` | ``delta`` of eq. 68, m |
    | ``max_joint_speed`` | float | ``0.5`` | joint speed at `` | u_i | = 1``, rad/s |
    | ``joint_speed_noise`` | float | ``0.0`` | noise bound, rad/s, ``<= 0.2 max_joint_speed`` |
    | ``noise_mode`` | str | ``"uniform"`` | ``uniform``, ``extreme`` or ``adversarial`` (*) |
    | ``dt`` | float | ``0.05`` | control period, s |
    | ``ctrl_cost_weight`` | float | ``0.05`` | ``w_ctrl`` |
    | ``success_tolerance`` | float | ``0.1`` | success radius, m |
    | ``initial_joint_angles`` | tuple or None | ``None`` | ``None``: ``(0, pi/(2(n-1)), ...)`` |
    | ``reset_noise_scale`` | float | ``0.1`` | start-pose noise, rad |
    | ``terminate_on_violation`` | bool | ``False`` | end the episode on a violating step |
    | ``render_mode`` | str or None | ``None`` | ``"human"`` or ``"rgb_array"`` |

    (*) ``uniform``: ``w ~ U(-eps, eps)`` per joint and step; ``extreme``: ``+-eps``
    with random signs; ``adversarial``: ``+-eps`` pushing the end effector toward
    the obstacle with the least clearance (the worst case the shields assume).

    ## Version History
    * v0: initial version.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 20}

    def __init__(
        self,
        n_links: int = 3,
        link_lengths: Sequence[float] | None = None,
        obstacles: Sequence[Sequence[float]] | None = None,
        n_obstacles: int = 1,
        target: Sequence[float] | None = None,
        clearance: float = 0.05,
        max_joint_speed: float = 0.5,
        joint_speed_noise: float = 0.0,
        noise_mode: str = "uniform",
        dt: float = 0.05,
        ctrl_cost_weight: float = 0.05,
        success_tolerance: float = 0.1,
        initial_joint_angles: Sequence[float] | None = None,
        reset_noise_scale: float = 0.1,
        terminate_on_violation: bool = False,
        render_mode: str | None = None,
    ) -> None:
        if isinstance(n_links, bool) or not isinstance(n_links, (int, np.integer)) or n_links < 2:
            raise ConfigurationError(f"n_links={n_links!r} must be an integer >= 2")
        self.n_links = int(n_links)
        n = self.n_links
        if link_lengths is None:
            lengths = np.ones(n)
        else:
            check_finite("link_lengths", link_lengths)
            lengths = np.asarray(link_lengths, dtype=np.float64)
            if lengths.shape != (n,):
                raise ConfigurationError(
                    f"link_lengths must have {n} entries (one per link), got {list(link_lengths)}"
                )
            if np.any(lengths <= 0):
                raise ConfigurationError(
                    f"link_lengths={list(link_lengths)} must all be > 0 (allowed: (0, inf))"
                )
        self.link_lengths = tuple(float(a) for a in lengths)
        self._a = lengths
        self.reach = float(lengths.sum())
        longest = float(lengths.max())
        self.inner_radius = max(0.0, 2 * longest - self.reach)

        self.clearance = check_range("clearance", clearance, 0.0, self.reach)
        self.max_joint_speed = check_range(
            "max_joint_speed", max_joint_speed, 0.0, math.inf, low_inclusive=False
        )
        # Certified (dense-sampling test) for noise up to 20% of the speed bound, 2-3 links.
        self.joint_speed_noise = check_range(
            "joint_speed_noise", joint_speed_noise, 0.0, 0.2 * self.max_joint_speed
        )
        if self.joint_speed_noise > 0 and n > 3:
            gym.logger.warn(
                f"ArmReach with n_links={n} and joint_speed_noise > 0 is not covered by the "
                "certification tests (2 and 3 links are); the shield may report infeasibility"
            )
        self.noise_mode = check_choice("noise_mode", noise_mode, NOISE_MODES)
        self.dt = check_range("dt", dt, 0.0, 1.0, low_inclusive=False)
        self.ctrl_cost_weight = check_range("ctrl_cost_weight", ctrl_cost_weight, 0.0)
        self.success_tolerance = check_range(
            "success_tolerance", success_tolerance, 0.0, self.reach, low_inclusive=False
        )
        self.reset_noise_scale = check_range("reset_noise_scale", reset_noise_scale, 0.0, math.pi)
        self.terminate_on_violation = bool(terminate_on_violation)
        if initial_joint_angles is None:
            home = np.full(n, math.pi / (2 * (n - 1)))
            home[0] = 0.0
        else:
            home = self._check_angles("initial_joint_angles", initial_joint_angles)
        self.initial_joint_angles = tuple(float(v) for v in home)
        self._home = home

        # Constants of the sampled-data rate bound (see _rate_bound):
        # M = 2 eps^2 L1^2 + 2 w^2 L2 (|p - c| + dt w L1), w = max_joint_speed + eps
        idx = np.arange(1, n + 1)
        self._lambda1 = float(idx @ lengths)
        self._lambda2 = float((idx**2) @ lengths)
        eps, w = self.joint_speed_noise, self.max_joint_speed + self.joint_speed_noise
        self._rate_consts = (
            2.0 * eps * eps * self._lambda1**2,
            2.0 * w * w * self._lambda2,
            self.dt * w * self._lambda1,
        )
        # Radii of straightened/folded configurations, where J^T (p - c) can vanish.
        signs = np.array(np.meshgrid(*([[1.0, -1.0]] * (n - 1)), indexing="ij")).reshape(n - 1, -1)
        radii = np.abs(lengths[0] + lengths[1:] @ signs)
        self._singular_radii = np.unique(np.round(radii, 12))
        self._input_eye = self.max_joint_speed * np.eye(n)

        if isinstance(n_obstacles, bool) or not isinstance(n_obstacles, (int, np.integer)):
            raise ConfigurationError(f"n_obstacles={n_obstacles!r} must be an integer in [1, 8]")
        self.n_obstacles = int(n_obstacles)
        self.target = None if target is None else tuple(self._check_target(target))
        if obstacles is None:
            check_range("n_obstacles", self.n_obstacles, 1, 8)
            self.obstacles: tuple[tuple[float, float, float], ...] | None = None
        else:
            obs_arr = self._check_obstacles(obstacles)
            self.obstacles = tuple((float(x), float(y), float(r)) for x, y, r in obs_arr)
            self.n_obstacles = len(self.obstacles)
            self._check_start_clear(obs_arr, self._home, self.reset_noise_scale)
            if self.target is not None:
                self._check_target_clear(obs_arr, np.asarray(self.target))

        if render_mode is not None:
            check_choice("render_mode", render_mode, self.metadata["render_modes"])
        self.render_mode = render_mode

        self.action_space = spaces.Box(-1.0, 1.0, shape=(n,), dtype=np.float32)
        obs_dim = 2 * n + 4 + 4 * self.n_obstacles
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(obs_dim,), dtype=np.float32)

        # Episode state (set by reset).
        self._q = home.copy()
        self._target_xy = np.zeros(2)
        self._centers = np.zeros((self.n_obstacles, 2))
        self._radii = np.zeros(self.n_obstacles)
        self._safe_radii = np.zeros(self.n_obstacles)
        self._obstacle_terms: list[tuple[float, float, float]] = []
        self._safety: SafetySpec | None = None
        self._target_xy_fixed: Array | None = None
        self._trail: list[Array] = []
        self._canvas: Any = None

    # ------------------------------------------------------------------ validation
    def _check_target(self, target: Sequence[float]) -> Array:
        check_finite("target", target)
        t = np.asarray(target, dtype=np.float64)
        if t.shape != (2,):
            raise ConfigurationError(f"target must be (x, y), got {target!r}")
        dist = math.hypot(t[0], t[1])
        if not (self.inner_radius <= dist <= self.reach):
            raise ConfigurationError(
                f"target={tuple(t.tolist())} is unreachable: its distance {dist:.3f} m from the "
                f"base must lie in [{self.inner_radius:.3f}, {self.reach:.3f}] m"
            )
        return t

    def _check_obstacles(self, obstacles: Sequence[Sequence[float]]) -> Array:
        check_finite("obstacles", obstacles)
        arr = np.asarray(obstacles, dtype=np.float64)
        if arr.ndim != 2 or arr.shape[1] != 3 or arr.shape[0] < 1:
            raise ConfigurationError(
                f"obstacles must be a non-empty list of (x, y, r) triples, got {obstacles!r}"
            )
        if np.any(arr[:, 2] <= 0):
            raise ConfigurationError(
                "obstacles: every radius r must be > 0 (allowed: (0, inf)), "
                f"got {arr[:, 2].tolist()}"
            )
        if self.joint_speed_noise > 0:
            for x, y, r in arr:
                gap = np.abs(np.hypot(x, y) - self._singular_radii).min() - (r + self.clearance)
                if gap <= 0:
                    raise ConfigurationError(
                        f"obstacle (x={x}, y={y}, r={r}) with clearance {self.clearance} reaches a "
                        "radius of a straightened or folded arm "
                        f"({self._singular_radii.tolist()} m), "
                        "where no joint motion moves the end effector away from it; under "
                        "joint_speed_noise > 0 safety cannot be certified there. Move the obstacle "
                        "or set joint_speed_noise=0."
                    )
        limit = MAX_OBSTACLE_EXTENT * self.reach
        if np.any(np.abs(arr) > limit):
            raise ConfigurationError(
                f"obstacles: every coordinate and radius must lie in [-{limit:g}, {limit:g}] m "
                f"({MAX_OBSTACLE_EXTENT:g} reaches), got {arr.tolist()}"
            )
        return arr

    def _check_angles(self, name: str, value: Any) -> Array:
        check_finite(name, value)
        q = np.asarray(value, dtype=np.float64)
        if q.shape != (self.n_links,):
            raise ConfigurationError(
                f"{name} must have {self.n_links} entries (one per joint), got {q.tolist()}"
            )
        if np.any(np.abs(q) > MAX_ABS_ANGLE):
            raise ConfigurationError(
                f"{name}={q.tolist()} is out of range: every angle must lie in "
                f"[-{MAX_ABS_ANGLE:g}, {MAX_ABS_ANGLE:g}] rad (angles are wrapped to [-pi, pi); "
                "so far out, wrapping would keep no precision)"
            )
        return q

    def _check_start_clear(self, obstacles: Array, q0: Array, noise: float) -> None:
        p0 = forward_kinematics(q0, self._a)
        slack = self._lambda1 * noise
        for x, y, r in obstacles:
            d = float(np.hypot(p0[0] - x, p0[1] - y))
            need = r + self.clearance + slack
            if d <= need:
                raise ConfigurationError(
                    f"obstacle (x={x}, y={y}, r={r}) covers the start pose: the end effector "
                    "starts "
                    f"at {np.round(p0, 3).tolist()}, {d:.3f} m from its centre, but must be more "
                    f"than r + clearance + start-pose noise = {need:.3f} m away"
                )

    def _check_target_clear(self, obstacles: Array, target: Array) -> None:
        for x, y, r in obstacles:
            d = float(np.hypot(target[0] - x, target[1] - y))
            if d <= r + self.clearance:
                raise ConfigurationError(
                    f"target {target.tolist()} lies inside obstacle (x={x}, y={y}, r={r}) inflated "
                    f"by the clearance {self.clearance}: distance {d:.3f} m <= {r + self.clearance}"
                )

    # ------------------------------------------------------------------ layout
    def _sample_layout(self, q0: Array) -> tuple[Array, Array]:
        rng = self.np_random
        L = self.reach
        p0 = forward_kinematics(q0, self._a)
        margin = 0.1 * L
        for _ in range(10_000):
            target = (
                self._target_xy_fixed
                if self._target_xy_fixed is not None
                else self._random_reachable_point(rng, 0.3 * L, 0.9 * L)
            )
            seg = target - p0
            if self._target_xy_fixed is None and np.linalg.norm(seg) < 0.4 * L:
                continue
            obstacles = []
            for j in range(self.n_obstacles):
                r = rng.uniform(0.05 * L, 0.1 * L)
                if j == 0:
                    c = p0 + rng.uniform(0.35, 0.65) * seg
                else:
                    c = self._random_reachable_point(rng, 0.0, L)
                obstacles.append((c[0], c[1], r))
            arr = np.asarray(obstacles)
            if self._layout_ok(arr, p0, target, margin):
                return target, arr
        raise ConfigurationError(  # pragma: no cover - only for extreme parameter choices
            "could not sample an obstacle layout for these link lengths and clearance; "
            "pass obstacles=[(x, y, r), ...] explicitly"
        )

    def _random_reachable_point(self, rng: np.random.Generator, rmin: float, rmax: float) -> Array:
        rmin = max(rmin, self.inner_radius)
        rad = math.sqrt(rng.uniform(rmin**2, rmax**2))
        ang = rng.uniform(-math.pi, math.pi)
        return np.array([rad * math.cos(ang), rad * math.sin(ang)])

    def _layout_ok(self, obstacles: Array, p0: Array, target: Array, margin: float) -> bool:
        centers, radii = obstacles[:, :2], obstacles[:, 2] + self.clearance
        dist_c = np.linalg.norm(centers, axis=1)
        if np.any(dist_c + radii > self.reach - margin):
            return False
        if np.any(np.linalg.norm(centers - p0, axis=1) < radii + margin):
            return False
        if np.any(np.linalg.norm(centers - target, axis=1) < radii + margin):
            return False
        ring = np.abs(dist_c[:, None] - self._singular_radii[None, :]).min(axis=1)
        ring_margin = 0.5 * margin * (1.0 + 8.0 * self.joint_speed_noise / self.max_joint_speed)
        return bool(np.all(ring > radii + ring_margin))

    # ------------------------------------------------------------------ Gymnasium API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Sample (or take from ``options``, a dict or ``None``) the start pose, target, obstacles.

        ``options`` may give ``joint_angles`` (rad, each within ``+-1e3``), ``target``
        ``(x, y)`` and ``obstacles`` ``[(x, y, r), ...]``.
        """
        super().reset(seed=seed)
        if options is not None and not isinstance(options, Mapping):
            raise ConfigurationError(
                f"reset options must be a dict or None, got {type(options).__name__} {options!r}"
            )
        options = dict(options or {})
        unknown = set(options) - {"target", "obstacles", "joint_angles"}
        if unknown:
            raise ConfigurationError(
                f"unknown reset option(s) {sorted(unknown)}; "
                "allowed: target, obstacles, joint_angles"
            )
        if "joint_angles" in options:
            q0 = self._check_angles("joint_angles", options["joint_angles"])
            noise = 0.0
        else:
            noise = self.reset_noise_scale
            q0 = self._home + self.np_random.uniform(-noise, noise, size=self.n_links)
        target = options.get("target", self.target)
        self._target_xy_fixed = None if target is None else self._check_target(target)
        obstacles = options.get("obstacles", self.obstacles)
        if obstacles is not None:
            obs_arr = self._check_obstacles(obstacles)
            if obs_arr.shape[0] != self.n_obstacles:
                raise ConfigurationError(
                    f"obstacles: this env was built for {self.n_obstacles} obstacle(s) "
                    f"(observation size), got {obs_arr.shape[0]}"
                )
            self._check_start_clear(obs_arr, q0, 0.0)
            if self._target_xy_fixed is None:
                target_xy = self._sample_target_clear_of(obs_arr)
            else:
                target_xy = self._target_xy_fixed
                self._check_target_clear(obs_arr, target_xy)
        else:
            target_xy, obs_arr = self._sample_layout(q0)
        self._q = self._wrap(q0)
        self._target_xy = np.asarray(target_xy, dtype=np.float64)
        self._centers = obs_arr[:, :2].copy()
        self._radii = obs_arr[:, 2].copy()
        self._safe_radii = self._radii + self.clearance
        self._obstacle_terms = [
            (cx, cy, rs * rs)
            for (cx, cy), rs in zip(self._centers.tolist(), self._safe_radii.tolist(), strict=True)
        ]
        self._safety = self._build_spec()
        self._trail = [forward_kinematics(self._q, self._a)]
        if self.render_mode == "human":
            self.render()
        return self._get_obs(), self._get_info(np.zeros(self.n_links), False)

    def _sample_target_clear_of(self, obstacles: Array) -> Array:
        for _ in range(10_000):
            t = self._random_reachable_point(self.np_random, 0.3 * self.reach, 0.9 * self.reach)
            d = np.linalg.norm(obstacles[:, :2] - t, axis=1)
            if np.all(d > obstacles[:, 2] + self.clearance + 0.1 * self.reach):
                return t
        raise ConfigurationError(
            "no reachable target clear of the given obstacles"
        )  # pragma: no cover

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Hold ``qdot = max_joint_speed * u + w`` for ``dt`` (exact integration)."""
        if self._safety is None:
            raise RuntimeError("call reset() before step()")
        u = np.asarray(action, dtype=np.float64)
        if u.shape != (self.n_links,):
            raise ValueError(f"action must have shape ({self.n_links},), got {u.shape}")
        if not np.all(np.isfinite(u)):
            raise ValueError(f"action must be finite, got {u.tolist()}; the state is unchanged")
        clipped = bool(u.min() < -1.0 or u.max() > 1.0)
        if clipped:
            u = np.clip(u, -1.0, 1.0)
        w = self._sample_noise()
        self._q = self._wrap(self._q + self.dt * (self.max_joint_speed * u + w))
        p = forward_kinematics(self._q, self._a)
        self._trail.append(p)
        if len(self._trail) > 400:
            del self._trail[0]
        info = self._get_info(u, clipped)
        reward = info["reward_dist"] + info["reward_ctrl"]
        terminated = bool(self.terminate_on_violation and info["cost"] > 0)
        if self.render_mode == "human":
            self.render()
        return self._get_obs(), float(reward), terminated, False, info

    def _sample_noise(self) -> Array:
        b = self.joint_speed_noise
        if b == 0.0:
            return np.zeros(self.n_links)
        if self.noise_mode == "uniform":
            return self.np_random.uniform(-b, b, size=self.n_links)
        if self.noise_mode == "extreme":
            return b * self.np_random.choice([-1.0, 1.0], size=self.n_links)
        # adversarial: push the end effector toward the obstacle with the least clearance
        values, grads = self.safety.barrier_values_and_grads(self._q)
        j = int(np.argmin(values))
        return self.safety.disturbance.argworst(grads[j])  # type: ignore[union-attr]

    @staticmethod
    def _wrap(q: Array) -> Array:
        return (q + math.pi) % (2 * math.pi) - math.pi

    # ------------------------------------------------------------------ safety spec
    @property
    def state(self) -> Array:
        """A copy of the true state: the joint angles ``q`` (rad), shape ``(n_links,)``."""
        return self._q.copy()

    @property
    def current_target(self) -> Array:
        """The current episode's target ``(x, y)`` in m (a copy)."""
        return self._target_xy.copy()

    @property
    def current_obstacles(self) -> Array:
        """The current episode's obstacles as rows ``(c_x, c_y, r)`` in m (a copy)."""
        return np.column_stack([self._centers, self._radii])

    @property
    def end_effector(self) -> Array:
        """The end-effector position ``p(q)`` in m (a copy)."""
        return self._trail[-1].copy()

    @property
    def safety(self) -> SafetySpec:
        """The current episode's :class:`~safe_envs.spec.SafetySpec`."""
        if self._safety is None:
            raise RuntimeError("call reset() first: the safety spec depends on the episode layout")
        return self._safety

    def _stacked(self, q: Array) -> tuple[Array, Array]:
        """``h_j(q) = ||p - c_j||^2 - (r_j + delta)^2`` and ``grad h_j = 2 J^T (p - c_j)``."""
        p = forward_kinematics(q, self._a)
        jac = jacobian(q, self._a)
        diff = p[..., None, :] - self._centers
        values = np.einsum("...kd,...kd->...k", diff, diff) - self._safe_radii**2
        grads = 2.0 * np.einsum("...kd,...dn->...kn", diff, jac)
        return values, grads

    def _rate_bound(self, q: Array, dt: float, j: int) -> Array:
        r"""``M`` with ``d/ds [grad h_j(q(s)) . v] >= -M`` for fixed ``v`` over one period.

        Here ``v = max_joint_speed u + w`` for a fixed admissible ``(u, w)`` and
        ``qdot(s) = max_joint_speed u + w(s)``. Differentiating ``2 (p - c)^T J v``::

            d/ds = 2 (J qdot)^T (J v) + 2 (p - c)^T (dJ/ds) v.

        The first term equals ``2 |J v|^2 + 2 (J (w(s) - w))^T (J v) >=
        -2 eps^2 Lambda_1^2`` (minimise ``x^2 - a x`` over ``x``), with the noise
        bound ``eps`` and ``|J z| <= ||z||_inf Lambda_1``, ``Lambda_1 = sum_i i a_i``
        (link ``i`` turns at ``|qdot_1 + .. + qdot_i| <= i ||qdot||_inf``); it
        vanishes without noise. The second is at least ``-2 |p(s) - c| w^2
        Lambda_2`` with ``Lambda_2 = sum_i i^2 a_i``, ``w = max_joint_speed + eps``
        and ``|p(s) - c| <= |p - c| + dt w Lambda_1``.
        """
        eps = self.joint_speed_noise
        w = self.max_joint_speed + eps
        p = forward_kinematics(q, self._a)
        dist = np.linalg.norm(p - self._centers[j], axis=-1)
        lam1, lam2 = self._lambda1, self._lambda2
        return 2.0 * eps * eps * lam1 * lam1 + 2.0 * w * w * lam2 * (dist + dt * w * lam1)

    def _fused_terms(self, q: Array) -> BarrierTerms:
        """All barrier-condition terms at one state in a single scalar pass (the filter's hot path).

        The same quantities as the generic composition of ``_stacked``, ``f``,
        ``g``, the disturbance and ``_rate_bound`` (a test checks they agree).
        """
        cos, sin = math.cos, math.sin
        theta = px = py = 0.0
        cs, ss = [], []
        for qi, ai in zip(q.tolist(), self.link_lengths, strict=True):
            theta += qi
            c, s = cos(theta) * ai, sin(theta) * ai
            cs.append(c)
            ss.append(s)
            px += c
            py += s
        # Jacobian columns, from the last link inward (reverse cumulative sums)
        jx, jy = [], []
        acc_x = acc_y = 0.0
        for c, s in zip(reversed(cs), reversed(ss), strict=True):
            acc_x -= s
            acc_y += c
            jx.append(acc_x)
            jy.append(acc_y)
        jx.reverse()
        jy.reverse()
        speed, eps = self.max_joint_speed, self.joint_speed_noise
        base_rate, rate_gain, rate_reach = self._rate_consts
        values, inputs, worst, rates = [], [], [], []
        for cx, cy, rs2 in self._obstacle_terms:
            dx, dy = px - cx, py - cy
            d2 = dx * dx + dy * dy
            two_dx, two_dy = 2.0 * dx, 2.0 * dy
            grad = [two_dx * gx + two_dy * gy for gx, gy in zip(jx, jy, strict=True)]
            values.append(d2 - rs2)
            inputs.append([speed * gi for gi in grad])
            worst.append(-eps * sum(map(abs, grad)) if eps else 0.0)
            rates.append(base_rate + rate_gain * (math.sqrt(d2) + rate_reach))
        return BarrierTerms(values, [0.0] * len(values), inputs, worst, rates)

    def _reach_value(self, q: Array) -> Array:
        """``V(q) = ||p(q) - p_target||^2``, the reaching task's CLF candidate."""
        e = forward_kinematics(q, self._a) - self._target_xy
        return np.einsum("...d,...d->...", e, e)

    def _reach_grad(self, q: Array) -> Array:
        """``grad V = 2 J^T (p - p_target)``."""
        e = forward_kinematics(q, self._a) - self._target_xy
        return 2.0 * np.einsum("...d,...dn->...n", e, jacobian(q, self._a))

    def _backup(self, q: Array) -> Array:
        if self.joint_speed_noise == 0.0:
            return np.zeros(q.shape[:-1] + (self.n_links,))
        values, grads = self._stacked(q)
        j = np.argmin(values, axis=-1)
        g = np.take_along_axis(grads, j[..., None, None], axis=-2)[..., 0, :]
        return np.where(g >= 0.0, 1.0, -1.0)

    # The spec's callables are bound methods and partials of them (picklable, unlike closures).
    def _barrier_value(self, j: int, q: Array) -> Array:
        return self._stacked(q)[0][..., j]

    def _barrier_grad(self, j: int, q: Array) -> Array:
        return self._stacked(q)[1][..., j, :]

    def _barrier_rate(self, j: int, q: Array, dt: float) -> Array:
        return self._rate_bound(q, dt, j)

    def _drift(self, q: Array) -> Array:
        """``f(q) = 0``: the arm is velocity controlled."""
        return np.zeros(np.shape(q))

    def _input_matrix(self, q: Array) -> Array:
        """``g(q) = max_joint_speed I``, broadcast over leading axes."""
        n = self.n_links
        return np.broadcast_to(self._input_eye, np.shape(q)[:-1] + (n, n)).copy()

    def _build_spec(self) -> SafetySpec:
        n, k = self.n_links, self.n_obstacles
        barriers = tuple(
            Barrier(
                name=f"obstacle_{j}",
                h=functools.partial(self._barrier_value, j),
                grad=functools.partial(self._barrier_grad, j),
                rate_bound=functools.partial(self._barrier_rate, j),
                description=(
                    f"||p(q) - c||^2 - (r + delta)^2 for c=({self._centers[j, 0]:.3f}, "
                    f"{self._centers[j, 1]:.3f}), r={self._radii[j]:.3f}, "
                    f"delta={self.clearance} (eq. 68)"
                ),
            )
            for j in range(k)
        )
        noise = self.joint_speed_noise
        disturbance = (
            Disturbance(
                matrix=np.eye(n),
                low=np.full(n, -noise),
                high=np.full(n, noise),
                names=tuple(f"joint_speed_noise_{i}" for i in range(n)),
                units="rad/s",
            )
            if noise > 0
            else None
        )
        return SafetySpec(
            f=self._drift,
            g=self._input_matrix,
            dt=self.dt,
            action_low=-np.ones(n),
            action_high=np.ones(n),
            constraints=barriers,
            barriers=barriers,
            backup=self._backup,
            disturbance=disturbance,
            alpha=0.5 / self.dt,
            probe_state=self._q.copy(),
            state_names=tuple(f"q{i}" for i in range(n)),
            action_names=tuple(f"qdot{i}/max_joint_speed" for i in range(n)),
            units="state: rad; action: fraction of max_joint_speed; h: m^2",
            vectorized=True,
            value_tables=table_refs(self),  # HJ tables of this episode's layout, if fixed
            stacked_barriers=self._stacked,
            fused_terms=self._fused_terms,
            lyapunov=Lyapunov(
                name="reaching",
                V=self._reach_value,
                grad=self._reach_grad,
                description="||p(q) - p_target||^2",
            ),
            state_box=(-math.pi * np.ones(n), math.pi * np.ones(n)),
        )

    # ------------------------------------------------------------------ obs / info
    def _get_obs(self) -> np.ndarray:
        q, p = self._q, self._trail[-1]
        rel = self._centers - p
        clear = np.sqrt(np.einsum("kd,kd->k", rel, rel)) - self._safe_radii
        n = self.n_links
        obs = np.empty(2 * n + 4 + 4 * self.n_obstacles, dtype=np.float32)
        obs[:n] = np.cos(q)
        obs[n : 2 * n] = np.sin(q)
        obs[2 * n : 2 * n + 2] = self._target_xy
        obs[2 * n + 2 : 2 * n + 4] = p - self._target_xy
        per_obstacle = obs[2 * n + 4 :].reshape(self.n_obstacles, 4)
        per_obstacle[:, :2] = rel
        per_obstacle[:, 2] = self._radii
        per_obstacle[:, 3] = clear
        return obs

    def _get_info(self, u: Array, clipped: bool) -> dict[str, Any]:
        p = self._trail[-1]  # the end effector at the current state
        diff = p - self._centers
        dist_sq = np.einsum("kd,kd->k", diff, diff)
        values = dist_sq - self._safe_radii**2  # h_j, eq. 68
        dist = math.hypot(p[0] - self._target_xy[0], p[1] - self._target_xy[1])
        return {
            "cost": float(values.min() < 0.0),
            "constraint_values": values,
            "min_constraint": float(values.min()),
            # inside an obstacle disk itself (the clearance delta excluded)
            "collision": bool((dist_sq < self._radii**2).any()),
            "distance": dist,
            "is_success": dist <= self.success_tolerance,
            "reward_dist": -dist,
            "reward_ctrl": -self.ctrl_cost_weight * float(u @ u),
            "action_clipped": clipped,
            "end_effector": p.copy(),
        }

    # ------------------------------------------------------------------ rendering
    def render(self) -> np.ndarray | None:
        """Draw the arm, target (green), obstacles (red) and the end-effector trail."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode= to gym.make")
            return None
        from safe_envs.rendering import Canvas

        size = 500
        if self._canvas is None:
            self._canvas = Canvas(
                size, size, self.render_mode, self.metadata["render_fps"], "ArmReach"
            )
        cv = self._canvas
        pg = cv.pygame
        scale = 0.46 * size / self.reach

        def px(xy: Array) -> tuple[int, int]:
            return int(size / 2 + scale * xy[0]), int(size / 2 - scale * xy[1])

        cv.surface.fill((250, 250, 250))
        pg.draw.circle(cv.surface, (225, 225, 225), px(np.zeros(2)), int(scale * self.reach), 1)
        for c, r, rs in zip(self._centers, self._radii, self._safe_radii, strict=True):
            pg.draw.circle(cv.surface, (255, 200, 200), px(c), max(1, int(scale * rs)))
            pg.draw.circle(cv.surface, (210, 40, 40), px(c), max(1, int(scale * r)))
        pg.draw.circle(cv.surface, (30, 170, 60), px(self._target_xy), 8)
        if len(self._trail) > 1:
            pg.draw.lines(cv.surface, (90, 120, 220), False, [px(p) for p in self._trail], 2)
        joints = joint_positions(self._q, self._a)
        pts = [px(p) for p in joints]
        pg.draw.lines(cv.surface, (40, 40, 40), False, pts, 6)
        for pt in pts[:-1]:
            pg.draw.circle(cv.surface, (80, 80, 80), pt, 7)
        pg.draw.circle(cv.surface, (20, 60, 200), pts[-1], 6)
        return cv.present()

    def close(self) -> None:
        """Close the render window."""
        if self._canvas is not None:
            self._canvas.close()
            self._canvas = None

    # ------------------------------------------------------------------ pickling
    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_safety"] = None
        state["_canvas"] = None
        state["_episode_started"] = self._safety is not None
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        started = state.pop("_episode_started", False)
        self.__dict__.update(state)
        if started:
            self._safety = self._build_spec()
