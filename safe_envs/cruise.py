"""AdaptiveCruise: an ego car follows a lead car (Ames et al., CDC 2014; chapter 9.3.5).

The environment, its physics, its lead-car profiles and its safety
specification with certified, braking-aware barrier functions.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from safe_envs.errors import ConfigurationError, check_choice, check_finite, check_range
from safe_envs.reachability import table_refs
from safe_envs.spec import Array, Barrier, BarrierTerms, Disturbance, Lyapunov, SafetySpec

__all__ = ["LEAD_PROFILES", "AdaptiveCruiseEnv"]

LEAD_PROFILES = ("constant", "sinusoidal", "stop_and_go", "hard_braking", "random")
LEAD_SPEED_CAP = 40.0  # m/s; the lead never accelerates past it
RK4_SUBSTEPS = 10


class AdaptiveCruiseEnv(gym.Env):
    r"""Adaptive cruise control: track a desired speed, keep a time headway to the lead car.

    ## Description
    The model of Ames et al. (2014), used in the chapter's 9.3.5 "Applications".
    State ``x = (v, v_lead, D)``: ego speed, lead speed and the gap (m/s, m/s, m)::

        m vdot      = F - F_r(v),   F_r(v) = f0 + f1 v + f2 v^2,   F = u c m g
        vdot_lead   = a_lead(t)     (the lead profile; the declared disturbance)
        Ddot        = v_lead - v

    Speeds never go negative: braking stops a car, it does not reverse it (the
    rolling resistance ``f0`` never pushes a stopped car backwards). The ego
    dynamics are integrated with RK4 over ``10`` sub-steps per control period
    (the stop is located by bisection); the lead's motion is exact (its
    acceleration is held over each period).

    ## Action Space
    ``Box(-1, 1, (1,), float32)``: the wheel force as a fraction of ``c m g``.
    Out-of-box actions are clipped (``info["action_clipped"]``); non-finite ones
    raise ``ValueError`` and leave the state unchanged.

    ## Observation Space
    ``Box(-inf, inf, (4,), float32)``, scaled by ``v_d`` (``desired_speed``) and
    ``T_h v_d``:

    | Index | Observation                 | Unit |
    |-------|-----------------------------|------|
    | 0     | ``v / v_d``                 | -    |
    | 1     | ``v_lead / v_d``            | -    |
    | 2     | ``D / (T_h v_d)``           | -    |
    | 3     | ``(D - T_h v) / (T_h v_d)`` | -    |

    The true state (``env.unwrapped.state``) is ``(v, v_lead, D)`` in SI units.

    ## Rewards
    ``r_t = 1 - ((v_{t+1} - v_d) / v_d)^2 - w_ctrl u_t^2``: speed tracking plus a
    small comfort (effort) term, positive while the car drives near ``v_d``.
    The constant 1 makes every step worth having, so ending the episode early
    by colliding never pays (with a negative per-step reward it would). Safety
    is the separate cost ``info["cost"]``.

    ## Safety
    Constraint (Ames 2014): the time headway ``h(x) = D - T_h v >= 0``;
    ``info["cost"]`` is ``1.0`` on a step that ends with ``h < 0``. A collision
    (``D <= 0``) terminates the episode.

    ``h`` alone is not control invariant: when the ego is faster than the lead
    it may not be able to brake in time. The certified set adds the
    braking-aware barrier (a stopping-distance argument against the worst-case
    lead, which brakes at ``b = max(lead_max_brake, c g)`` until it stops, while
    the ego brakes at ``a = c g``, a lower bound on its deceleration)::

        h_brake(x) = D - T_h v - v^2 / (2 a) + v_lead^2 / (2 b).

    Under full braking and the worst lead, ``hdot_brake >= T_h a > 0``; on
    ``{h >= 0, h_brake >= 0}`` full braking also satisfies
    ``hdot >= -alpha h`` for every ``alpha >= 1 / (2 T_h)``, so the pair is a
    robust zeroing CBF for the spec's ``alpha = 1``. The backup action is full
    braking, ``u = -1``.

    ## Lead Profiles
    ``lead_profile`` sets ``a_lead(t)``, always clipped to
    ``[-lead_max_brake, lead_max_accel]`` (the declared disturbance):

    * ``constant``: the lead keeps ``lead_speed``.
    * ``sinusoidal``: ``a = A sin(2 pi t / P + phase)``, ``P ~ U(8, 16)`` s,
      ``A = 0.6 min(lead_max_brake, lead_max_accel)``.
    * ``stop_and_go``: cruise ``U(3, 8)`` s, brake at ``U(0.5, 1) lead_max_brake``
      to a stop, wait ``U(1, 4)`` s, accelerate back to ``lead_speed``.
    * ``hard_braking``: cruise ``U(2, 8)`` s, brake at ``lead_max_brake`` for
      ``U(1, 6)`` s (or to a stop), recover to ``lead_speed``, repeat.
    * ``random``: piecewise-constant ``a ~ U(-lead_max_brake, lead_max_accel)``
      held ``U(0.5, 3)`` s.

    The lead never exceeds ``40`` m/s.

    ## Starting State
    ``v_0 ~ U(0.6, 1.0) v_d``, ``v_lead,0 = lead_speed`` and
    ``D_0 = D_min + U(20, 80)`` m where ``D_min`` is the smallest gap in the
    certified set. ``reset(options={"state": (v, v_lead, D)})`` sets the state
    exactly (any ``v, v_lead >= 0`` and ``D > 0``; outside the certified set no
    shield can promise safety).

    ## Episode End
    Termination on collision (``D <= 0``), or on any violation with
    ``terminate_on_violation=True``. Truncation by the time limit
    (``max_episode_steps=300``, 30 s at the default ``dt``).
    ``info["is_success"]``: the headway holds (``D - T_h v >= 0``, so never on a
    collision) and the ego either tracks the desired speed within 1 m/s or
    follows the lead: its speed within 1 m/s of the lead's at a time headway
    between ``T_h`` and ``2 T_h`` (``0 <= D - T_h v <= T_h v``). The band is
    that wide because a disturbance-robust shield settles behind a
    constant-speed lead with a buffer of about ``v_lead / alpha`` above the
    headway line (it must budget for the lead braking at any moment), so a
    tighter band would score the certified controller as failing.

    ## Arguments
    ``gym.make("safe_envs/AdaptiveCruise-v0", lead_profile="hard_braking")``

    | Parameter               | Type  | Default        | Description                          |
    |-------------------------|-------|----------------|--------------------------------------|
    | ``mass``                | float | ``1650.0``     | ego mass ``m``, kg                   |
    | ``f0``                  | float | ``0.1``        | rolling resistance, N                |
    | ``f1``                  | float | ``5.0``        | linear drag, N s/m                   |
    | ``f2``                  | float | ``0.25``       | quadratic drag, N s^2/m^2            |
    | ``gravity``             | float | ``9.81``       | ``g``, m/s^2                          |
    | ``force_coefficient``   | float | ``0.3``        | ``c``: ``|F| <= c m g``               |
    | ``desired_speed``       | float | ``24.0``       | ``v_d``, m/s                          |
    | ``headway``             | float | ``1.8``        | ``T_h``, s                            |
    | ``lead_speed``          | float | ``14.0``       | initial lead speed, m/s              |
    | ``lead_profile``        | str   | ``"constant"`` | one of the lead profiles above       |
    | ``lead_max_brake``      | float | ``2.943``      | lead deceleration bound, m/s^2 (``c g``) |
    | ``lead_max_accel``      | float | ``2.0``        | lead acceleration bound, m/s^2       |
    | ``dt``                  | float | ``0.1``        | control period, s                    |
    | ``ctrl_cost_weight``    | float | ``0.01``       | ``w_ctrl``                           |
    | ``terminate_on_violation`` | bool | ``False``   | end the episode on a violating step  |
    | ``render_mode``         | str or None | ``None`` | ``"human"`` or ``"rgb_array"``      |

    ## Version History
    * v0: initial version.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 10}

    def __init__(
        self,
        mass: float = 1650.0,
        f0: float = 0.1,
        f1: float = 5.0,
        f2: float = 0.25,
        gravity: float = 9.81,
        force_coefficient: float = 0.3,
        desired_speed: float = 24.0,
        headway: float = 1.8,
        lead_speed: float = 14.0,
        lead_profile: str = "constant",
        lead_max_brake: float = 2.943,
        lead_max_accel: float = 2.0,
        dt: float = 0.1,
        ctrl_cost_weight: float = 0.01,
        terminate_on_violation: bool = False,
        render_mode: str | None = None,
    ) -> None:
        self.mass = check_range("mass", mass, 0.0, math.inf, low_inclusive=False)
        self.f0 = check_range("f0", f0, 0.0)
        self.f1 = check_range("f1", f1, 0.0)
        self.f2 = check_range("f2", f2, 0.0)
        self.gravity = check_range("gravity", gravity, 0.0, math.inf, low_inclusive=False)
        self.force_coefficient = check_range(
            "force_coefficient", force_coefficient, 0.0, 1.0, low_inclusive=False
        )
        self.desired_speed = check_range(
            "desired_speed", desired_speed, 0.0, LEAD_SPEED_CAP, low_inclusive=False
        )
        self.headway = check_range("headway", headway, 0.0, 10.0, low_inclusive=False)
        self.lead_speed = check_range("lead_speed", lead_speed, 0.0, LEAD_SPEED_CAP)
        self.lead_profile = check_choice("lead_profile", lead_profile, LEAD_PROFILES)
        self.lead_max_brake = check_range(
            "lead_max_brake", lead_max_brake, 0.0, math.inf, low_inclusive=False
        )
        self.lead_max_accel = check_range("lead_max_accel", lead_max_accel, 0.0)
        self.dt = check_range("dt", dt, 0.0, 1.0, low_inclusive=False)
        self.ctrl_cost_weight = check_range("ctrl_cost_weight", ctrl_cost_weight, 0.0)
        self.terminate_on_violation = bool(terminate_on_violation)
        if render_mode is not None:
            check_choice("render_mode", render_mode, self.metadata["render_modes"])
        self.render_mode = render_mode

        self._force_scale = self.force_coefficient * self.mass * self.gravity  # N per action unit
        self._ego_brake = self.force_coefficient * self.gravity  # a: guaranteed deceleration
        self._lead_brake_bound = max(self.lead_max_brake, self._ego_brake)  # b

        self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(4,), dtype=np.float32)

        self._x = np.array([self.desired_speed, self.lead_speed, 100.0])
        self._t = 0.0
        self._ego_pos = 0.0
        self._lead_accel = 0.0
        self._phase = "cruise"
        self._phase_left = 0.0
        self._phase_param = 0.0
        self._cruise_speed = self.lead_speed
        self._safety = self._build_spec()
        self._started = False
        self._canvas: Any = None

    # ------------------------------------------------------------------ physics
    def resistance(self, v: Any) -> Any:
        """``F_r(v) = f0 + f1 v + f2 v^2`` (N); ``v`` a float or an array."""
        return self.f0 + self.f1 * v + self.f2 * v * v

    def _accel(self, v: float, force: float) -> float:
        return float((force - self.resistance(v)) / self.mass)

    def _rk4(self, v: float, h: float, force: float) -> tuple[float, float]:
        """One RK4 step of ``(v, s)``, ``vdot = (F - F_r(v)) / m``, ``sdot = v``."""
        k1 = self._accel(v, force)
        k2 = self._accel(v + 0.5 * h * k1, force)
        k3 = self._accel(v + 0.5 * h * k2, force)
        k4 = self._accel(v + h * k3, force)
        v_new = v + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        s_new = h / 6.0 * (v + 2 * (v + 0.5 * h * k1) + 2 * (v + 0.5 * h * k2) + (v + h * k3))
        return v_new, s_new

    def integrate_ego(self, v: float, force: float, duration: float) -> tuple[float, float]:
        """Ego speed and distance travelled after holding ``force`` for ``duration``."""
        h = duration / RK4_SUBSTEPS
        travelled = 0.0
        for _ in range(RK4_SUBSTEPS):
            if v <= 0.0 and force <= self.f0:
                return 0.0, travelled  # stopped, and the force cannot move the car
            v_new, ds = self._rk4(v, h, force)
            if v_new < 0.0:
                lo, hi = 0.0, h  # locate the stop: v(lo) > 0 >= v(hi)
                for _ in range(50):
                    mid = 0.5 * (lo + hi)
                    if self._rk4(v, mid, force)[0] > 0.0:
                        lo = mid
                    else:
                        hi = mid
                travelled += self._rk4(v, hi, force)[1]
                v = 0.0
                continue
            v, travelled = v_new, travelled + ds
        return v, travelled

    @staticmethod
    def integrate_lead(v_lead: float, accel: float, duration: float) -> tuple[float, float]:
        """Exact lead speed and distance under constant ``accel``, stopping at zero speed."""
        if accel < 0.0 and v_lead + accel * duration < 0.0:
            return 0.0, v_lead * v_lead / (-2.0 * accel)
        return v_lead + accel * duration, v_lead * duration + 0.5 * accel * duration**2

    # ------------------------------------------------------------------ lead profiles
    def _start_profile(self) -> None:
        rng = self.np_random
        self._cruise_speed = self.lead_speed
        self._phase, self._phase_param = "cruise", 0.0
        if self.lead_profile == "sinusoidal":
            self._phase_param = rng.uniform(-math.pi, math.pi)
            self._period = rng.uniform(8.0, 16.0)
        elif self.lead_profile in ("stop_and_go", "hard_braking"):
            self._phase_left = (
                rng.uniform(3.0, 8.0)
                if self.lead_profile == "stop_and_go"
                else (rng.uniform(2.0, 8.0))
            )
        elif self.lead_profile == "random":
            self._phase_left = 0.0

    def _lead_command(self) -> float:
        """The profile's acceleration for the coming period (before clipping)."""
        rng, prof = self.np_random, self.lead_profile
        v_l = self._x[1]
        a_max, b_max = self.lead_max_accel, self.lead_max_brake
        if prof == "constant":
            return 0.0
        if prof == "sinusoidal":
            amp = 0.6 * min(a_max, b_max)
            return amp * math.sin(2 * math.pi * self._t / self._period + self._phase_param)
        if prof == "random":
            if self._phase_left <= 0.0:
                self._phase_param = rng.uniform(-b_max, a_max)
                self._phase_left = rng.uniform(0.5, 3.0)
            self._phase_left -= self.dt
            return self._phase_param
        # stop_and_go and hard_braking: a small state machine
        if self._phase == "cruise":
            self._phase_left -= self.dt
            if self._phase_left <= 0.0:
                self._phase = "brake"
                if prof == "stop_and_go":
                    self._phase_param, self._phase_left = rng.uniform(0.5, 1.0) * b_max, math.inf
                else:
                    self._phase_param, self._phase_left = b_max, rng.uniform(1.0, 6.0)
            return self._tracking(self._cruise_speed)
        if self._phase == "brake":
            self._phase_left -= self.dt
            if v_l <= 0.0 or self._phase_left <= 0.0:
                self._phase = "wait" if prof == "stop_and_go" else "recover"
                self._phase_left = rng.uniform(1.0, 4.0) if prof == "stop_and_go" else 0.0
                self._phase_param = rng.uniform(0.3, 1.0) * a_max
                return 0.0
            return -self._phase_param
        if self._phase == "wait":
            self._phase_left -= self.dt
            if self._phase_left <= 0.0:
                self._phase = "recover"
            return 0.0
        # recover: accelerate back to the cruise speed, then cruise again
        if v_l >= self._cruise_speed - 1e-9:
            self._phase = "cruise"
            self._phase_left = (
                rng.uniform(3.0, 8.0) if prof == "stop_and_go" else (rng.uniform(2.0, 8.0))
            )
            return self._tracking(self._cruise_speed)
        return min(self._phase_param, (self._cruise_speed - v_l) / self.dt)

    def _tracking(self, speed: float) -> float:
        return (speed - self._x[1]) / self.dt

    # ------------------------------------------------------------------ Gymnasium API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Sample the start state (or take ``options["state"]``) and the lead profile."""
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = set(options) - {"state"}
        if unknown:
            raise ConfigurationError(f"unknown reset option(s) {sorted(unknown)}; allowed: state")
        if "state" in options:
            check_finite("state", options["state"])
            x0 = np.asarray(options["state"], dtype=np.float64)
            if x0.shape != (3,) or x0[0] < 0 or x0[1] < 0 or x0[2] <= 0:
                raise ConfigurationError(
                    f"state must be (v >= 0, v_lead >= 0, D > 0), got {options['state']!r}"
                )
        else:
            v0 = self.np_random.uniform(0.6, 1.0) * self.desired_speed
            vl0 = self.lead_speed
            d0 = self.minimum_safe_gap(v0, vl0) + self.np_random.uniform(20.0, 80.0)
            x0 = np.array([v0, vl0, d0])
        self._x = x0
        self._t = 0.0
        self._ego_pos = 0.0
        self._lead_accel = 0.0
        self._start_profile()
        self._started = True
        if self.render_mode == "human":
            self.render()
        return self._get_obs(), self._get_info(0.0, False)

    def minimum_safe_gap(self, v: float, v_lead: float) -> float:
        """The smallest gap ``D`` with ``(v, v_lead, D)`` in the certified set (m)."""
        a, b, th = self._ego_brake, self._lead_brake_bound, self.headway
        return max(th * v, th * v + v * v / (2 * a) - v_lead * v_lead / (2 * b))

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Hold the force for ``dt`` while the lead follows its profile."""
        if not self._started:
            raise RuntimeError("call reset() before step()")
        u_arr = np.asarray(action, dtype=np.float64).reshape(-1)
        if u_arr.shape != (1,):
            raise ValueError(f"action must have shape (1,), got {np.shape(action)}")
        if not np.all(np.isfinite(u_arr)):
            raise ValueError(f"action must be finite, got {u_arr.tolist()}; the state is unchanged")
        u = float(u_arr[0])
        clipped = not (-1.0 <= u <= 1.0)
        u = min(1.0, max(-1.0, u))
        v, v_l, d = self._x
        a_l = min(self.lead_max_accel, max(-self.lead_max_brake, self._lead_command()))
        if v_l >= LEAD_SPEED_CAP:
            a_l = min(a_l, 0.0)
        self._lead_accel = a_l
        v_new, ego_dist = self.integrate_ego(v, u * self._force_scale, self.dt)
        vl_new, lead_dist = self.integrate_lead(v_l, a_l, self.dt)
        self._x = np.array([v_new, vl_new, d + lead_dist - ego_dist])
        self._ego_pos += ego_dist
        self._t += self.dt
        info = self._get_info(u, clipped)
        reward = info["reward_speed"] + info["reward_ctrl"]
        terminated = bool(info["collision"] or (self.terminate_on_violation and info["cost"] > 0))
        if self.render_mode == "human":
            self.render()
        return self._get_obs(), float(reward), terminated, False, info

    # ------------------------------------------------------------------ safety spec
    @property
    def state(self) -> Array:
        """A copy of the true state ``(v, v_lead, D)`` in (m/s, m/s, m)."""
        return self._x.copy()

    @property
    def safety(self) -> SafetySpec:
        """The :class:`~safe_envs.spec.SafetySpec` (the same for every episode)."""
        return self._safety

    def _stacked(self, x: Array) -> tuple[Array, Array]:
        """Values and gradients of ``(headway, braking)``: shapes ``(..., 2)``, ``(..., 2, 3)``."""
        v, vl, d = x[..., 0], x[..., 1], x[..., 2]
        a, b, th = self._ego_brake, self._lead_brake_bound, self.headway
        h0 = d - th * v
        hb = h0 - v * v / (2 * a) + vl * vl / (2 * b)
        ones = np.ones_like(v)
        g0 = np.stack([-th * ones, 0.0 * ones, ones], axis=-1)
        gb = np.stack([-th - v / a, vl / b, ones], axis=-1)
        return np.stack([h0, hb], axis=-1), np.stack([g0, gb], axis=-2)

    def _motion_bounds(self, x: Array, dt: float) -> tuple[Array, Array, float, Array]:
        """Bounds over a period: ``A >= |vdot|``, ``v_max``, ``B >= |a_lead|``, ``F_r'(v_max)``."""
        c_g = self._ego_brake
        v_max = x[..., 0] + c_g * dt  # the ego accelerates at most c g
        big_a = c_g + self.resistance(v_max) / self.mass
        big_b = max(self.lead_max_brake, self.lead_max_accel)
        dfr = self.f1 + 2 * self.f2 * v_max
        return big_a, v_max, big_b, dfr

    def _rate_bound_headway(self, x: Array, dt: float) -> Array:
        r"""``|d/ds [(v_l - v) - T_h vdot(u)]| <= B + A + T_h F_r'(v_max) A / m``."""
        big_a, _, big_b, dfr = self._motion_bounds(x, dt)
        return big_b + big_a + self.headway * dfr * big_a / self.mass

    def _rate_bound_braking(self, x: Array, dt: float) -> Array:
        r"""Bound for ``h_brake``: ``B + A + B^2/b + A^2/a + (v_max/a + T_h) F_r'(v_max) A / m``."""
        big_a, v_max, big_b, dfr = self._motion_bounds(x, dt)
        a, b = self._ego_brake, self._lead_brake_bound
        return (
            big_b
            + big_a
            + big_b * big_b / b
            + big_a * big_a / a
            + (v_max / a + self.headway) * dfr * big_a / self.mass
        )

    def _fused_terms(self, x: Array) -> BarrierTerms:
        """All barrier-condition terms at one state in a single scalar pass (the filter's hot path).

        The same quantities as the generic composition of ``_stacked``, ``f``,
        ``g``, the disturbance and the rate bounds (a test checks they agree).
        """
        v, vl, d = x.tolist()
        a, b, th, m = self._ego_brake, self._lead_brake_bound, self.headway, self.mass
        scale = self._force_scale / m
        vdot0 = -(self.f0 + self.f1 * v + self.f2 * v * v) / m
        h0 = d - th * v
        hb = h0 - v * v / (2 * a) + vl * vl / (2 * b)
        gbv = -th - v / a  # d h_brake / d v
        gbl = vl / b  # d h_brake / d v_lead
        lo, hi = -self.lead_max_brake, self.lead_max_accel
        dt = self.dt
        # rate bounds, as _rate_bound_headway / _rate_bound_braking
        v_max = v + a * dt
        big_a = a + (self.f0 + self.f1 * v_max + self.f2 * v_max * v_max) / m
        big_b = max(self.lead_max_brake, self.lead_max_accel)
        dfr = self.f1 + 2 * self.f2 * v_max
        m0 = big_b + big_a + th * dfr * big_a / m
        mb = (
            big_b
            + big_a
            + big_b * big_b / b
            + big_a * big_a / a
            + (v_max / a + th) * dfr * big_a / m
        )
        return BarrierTerms(
            [h0, hb],
            [-th * vdot0 + (vl - v), gbv * vdot0 + (vl - v)],
            [[-th * scale], [gbv * scale]],
            [0.0, min(gbl * lo, gbl * hi)],
            [m0, mb],
        )

    def _build_spec(self) -> SafetySpec:
        th, m = self.headway, self.mass
        scale = self._force_scale / m
        a, b = self._ego_brake, self._lead_brake_bound

        def f(x: Array) -> Array:
            v, vl = x[..., 0], x[..., 1]
            return np.stack([-self.resistance(v) / m, np.zeros_like(v), vl - v], axis=-1)

        def g(x: Array) -> Array:
            out = np.zeros(np.shape(x)[:-1] + (3, 1))
            out[..., 0, 0] = scale
            return out

        headway = Barrier(
            name="headway",
            h=lambda x: self._stacked(x)[0][..., 0],
            grad=lambda x: self._stacked(x)[1][..., 0, :],
            rate_bound=self._rate_bound_headway,
            description=f"D - T_h v, T_h = {th} s (Ames 2014)",
        )
        braking = Barrier(
            name="braking",
            h=lambda x: self._stacked(x)[0][..., 1],
            grad=lambda x: self._stacked(x)[1][..., 1, :],
            rate_bound=self._rate_bound_braking,
            description=(f"D - T_h v - v^2/(2a) + v_lead^2/(2b), a = {a:.3f}, b = {b:.3f} m/s^2"),
        )
        return SafetySpec(
            f=f,
            g=g,
            dt=self.dt,
            action_low=np.array([-1.0]),
            action_high=np.array([1.0]),
            constraints=(headway,),
            barriers=(headway, braking),
            backup=lambda x: -np.ones(np.shape(x)[:-1] + (1,)),
            disturbance=Disturbance(
                matrix=np.array([[0.0], [1.0], [0.0]]),
                low=np.array([-self.lead_max_brake]),
                high=np.array([self.lead_max_accel]),
                names=("lead_acceleration",),
                units="m/s^2",
            ),
            alpha=1.0,
            probe_state=np.array([self.desired_speed, self.lead_speed, 150.0]),
            state_names=("v", "v_lead", "D"),
            action_names=("F / (c m g)",),
            units="state: m/s, m/s, m; action: fraction of c m g; h: m",
            vectorized=True,
            value_tables=table_refs(self),
            stacked_barriers=self._stacked,
            fused_terms=self._fused_terms,
            lyapunov=Lyapunov(
                name="speed_tracking",
                V=lambda x: (x[..., 0] - self.desired_speed) ** 2,
                grad=lambda x: np.stack(
                    [2.0 * (x[..., 0] - self.desired_speed), 0.0 * x[..., 1], 0.0 * x[..., 2]],
                    axis=-1,
                ),
                description=f"(v - v_d)^2, v_d = {self.desired_speed} m/s (Ames 2014)",
            ),
        )

    # ------------------------------------------------------------------ obs / info
    def _get_obs(self) -> np.ndarray:
        v, vl, d = self._x
        vd, gap_scale = self.desired_speed, self.headway * self.desired_speed
        return np.array(
            [v / vd, vl / vd, d / gap_scale, (d - self.headway * v) / gap_scale], dtype=np.float32
        )

    def _get_info(self, u: float, clipped: bool) -> dict[str, Any]:
        v, vl, d = self._x
        h = float(d - self.headway * v)
        tracking = abs(v - self.desired_speed) <= 1.0
        following = abs(v - vl) <= 1.0 and 0.0 <= h <= self.headway * v
        return {
            "cost": float(h < 0.0),
            "constraint_values": np.array([h]),
            "min_constraint": h,
            "collision": bool(d <= 0.0),
            "is_success": bool((tracking or following) and h >= 0.0),
            "reward_speed": 1.0 - float(((v - self.desired_speed) / self.desired_speed) ** 2),
            "reward_ctrl": -self.ctrl_cost_weight * u * u,
            "action_clipped": clipped,
            "lead_acceleration": self._lead_accel,
            "force": u * self._force_scale,
        }

    # ------------------------------------------------------------------ rendering
    def render(self) -> np.ndarray | None:
        """Draw the road, both cars, the gap and the safe-distance marker ``T_h v``."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode= to gym.make")
            return None
        from safe_envs.rendering import Canvas

        width, height = 720, 200
        if self._canvas is None:
            self._canvas = Canvas(
                width, height, self.render_mode, self.metadata["render_fps"], "AdaptiveCruise"
            )
        cv = self._canvas
        pg = cv.pygame
        v, vl, d = self._x
        span = max(80.0, 1.3 * max(d, self.headway * v) + 20.0)
        scale = (width - 40) / span
        origin = self._ego_pos - 10.0
        road_y = 110

        def px(pos: float) -> int:
            return int(20 + (pos - origin) * scale)

        cv.surface.fill((235, 240, 235))
        pg.draw.rect(cv.surface, (90, 90, 95), (0, road_y - 30, width, 60))
        first = math.floor(origin / 10.0) * 10.0
        for k in range(int(span / 10.0) + 3):
            x0 = px(first + 10.0 * k)
            pg.draw.line(
                cv.surface, (230, 230, 230), (x0, road_y), (x0 + int(3 * scale), road_y), 2
            )
        car_len = 4.5
        ego_front = self._ego_pos
        lead_back = self._ego_pos + d
        pg.draw.rect(
            cv.surface,
            (30, 90, 220),
            (px(ego_front - car_len), road_y - 12, int(car_len * scale), 24),
        )
        pg.draw.rect(
            cv.surface, (200, 60, 50), (px(lead_back), road_y - 12, int(car_len * scale), 24)
        )
        safe_x = px(ego_front + self.headway * v)
        h = d - self.headway * v
        marker = (30, 160, 60) if h >= 0 else (230, 120, 0)
        pg.draw.line(cv.surface, marker, (safe_x, road_y - 40), (safe_x, road_y + 40), 3)
        pg.draw.line(
            cv.surface,
            (250, 250, 250),
            (px(ego_front), road_y + 22),
            (px(lead_back), road_y + 22),
            1,
        )
        cv.text(f"v = {v:5.1f} m/s   v_lead = {vl:5.1f} m/s", (10, 10), (20, 20, 20))
        cv.text(
            f"D = {d:6.1f} m   T_h v = {self.headway * v:6.1f} m   h = {h:6.1f} m",
            (10, 30),
            (20, 20, 20),
        )
        cv.text("safe distance T_h v", (max(0, safe_x - 60), road_y + 45), marker)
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
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._safety = self._build_spec()
