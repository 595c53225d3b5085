"""AdaptiveCruiseEnv: an ego car follows a lead car (Ames et al., CDC 2014; chapter 9.3.5).

The class docstring is the env's documentation page. The env checks its arguments,
builds its :class:`~safe_envs.cruise.params.CruiseDesign` once and keeps thin methods
over the package's free functions of it: the physics (:mod:`~safe_envs.cruise.dynamics`),
the lead profiles (:mod:`~safe_envs.cruise.lead`), the barriers and the spec
(:mod:`~safe_envs.cruise.barriers`), the certified region
(:mod:`~safe_envs.cruise.region`), the observation and info
(:mod:`~safe_envs.cruise.rewards`) and the drawing (:mod:`~safe_envs.cruise.render`).
What it declares to the generic tooling (:class:`~safe_envs.interface.SafeEnv`): its
nominal controller (:class:`~safe_envs.cruise.nominal.CruiseSpeedTracking`), its HJ
reachability problem (the headway BRT, :func:`~safe_envs.cruise.reachability.cruise_problem`)
and its report figure (gap, speed and force over time).
"""

from __future__ import annotations

import functools
import inspect
import math
from collections.abc import Callable, Mapping
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from safe_envs.cruise.barriers import (
    barrier_terms_reference,
    cruise_spec,
    minimum_safe_gap,
)
from safe_envs.cruise.dynamics import (
    advance_cars,
    integrate_ego,
    integrate_lead,
)
from safe_envs.cruise.lead import (
    LeadState,
    lead_command,
    start_lead_profile,
)
from safe_envs.cruise.mass_range import mass_range_spec
from safe_envs.cruise.nominal import CruiseSpeedTracking
from safe_envs.cruise.params import (
    ENV_ID,
    LEAD_PROFILES,
    PARAMETER_RANGES,
    _check_parameter,
    cruise_design,
)
from safe_envs.cruise.reachability import cruise_parameters, cruise_problem
from safe_envs.cruise.region import (
    certified_state_box,
    check_reset_state,
    draw_certified_kwargs,
    edge_configurations,
    map_grid,
    uncertified_reasons,
)
from safe_envs.cruise.render import draw_road
from safe_envs.cruise.rewards import cruise_info, cruise_observation
from safe_envs.errors import (
    check_bool,
    check_choice,
    check_reset_options,
)
from safe_envs.interface import Figure, Line, Panel, Reference, SafeEnv, SignalFigure
from safe_envs.reachability import ReachabilityProblem, value_table_refs
from safe_envs.region_grid import RegionGrid
from safe_envs.spec import Array, BarrierTerms, SafetySpec

__all__ = ["AdaptiveCruiseEnv"]


class AdaptiveCruiseEnv(SafeEnv):
    r"""Adaptive cruise control: track a desired speed, keep a time headway to the lead car.

    ## Description
    The model of Ames et al. (2014), used in the chapter's 9.3.5 "Applications".
    State ``x = (v, v_lead, D)``: ego speed, lead speed and the gap (m/s, m/s, m)::

        m vdot      = F - F_r(v),   F_r(v) = f0 + f1 v + f2 v^2,   F = u c m g
        vdot_lead   = a_lead(t)     (the lead profile; the declared disturbance)
        Ddot        = v_lead - v

    Speeds never go negative: braking stops a car, it does not reverse it (the
    rolling resistance ``f0`` never pushes a stopped car backwards). The ego
    dynamics are integrated with RK4 over ``max(10, ceil(dt / 0.01 s))``
    sub-steps per control period (``10`` at the default ``dt``; the stop is
    located by bisection; compiled with numba, without fast-math, and shared with
    the native vector env, :class:`AdaptiveCruiseVectorEnv`); the lead's motion is
    exact (its acceleration is held over each period).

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
    it may not be able to brake in time. The certified set
    ``S = {h >= 0, h_brake >= 0}`` adds the braking-aware barrier (a
    stopping-distance argument against the worst-case lead, which brakes at
    ``b = max(lead_max_brake, c g)`` until it stops, while the ego brakes at
    ``a = c g``, a lower bound on its deceleration)::

        h_brake(x) = D - T_h v - v^2 / (2 a) + v_lead^2 / (2 b).

    The spec certifies the pair for the linear gain ``alpha = 1`` (and any
    larger one), robustly against the declared lead acceleration and with the
    safety filter's sampled-data margin ``M_j dt / 2`` (``M_j`` the barrier's
    ``rate_bound``, a function of ``v`` only). The backup action is full
    braking, ``u = -1``. Where the certificate holds is the next section.

    ## Certified Region
    A configuration is accepted when every parameter lies in its range (the
    Arguments table; otherwise ``ConfigurationError``); it builds whether or not it
    is certified. Where it is not, the spec's ``uncertified`` names the parameters
    and the certified limit, each reason beginning ``physics:`` or ``method:``, and a
    shield refuses the spec unless given ``allow_uncertified=True``. With
    ``alpha_e = min(alpha, 1 / dt)``
    (``= 1`` on the accepted ``dt`` range), certified means: for every ego speed
    ``v`` in ``[0, V]``::

        (H)  T_h a + T_h F_r(v) / m + min(0, alpha_e v^2 / (2 a) - v) >= M_0(v) dt / 2
        (B)  T_h a + (T_h + v / a) F_r(v) / m                         >= M_b(v) dt / 2

    Then every state of ``S`` with ``v <= V`` and ``v_lead <= 40`` (any gap)
    has an action, full braking, that meets both barrier conditions
    ``L_f h_j + L_g h_j u + min_w grad h_j . E w >= -alpha_e h_j + M_j dt / 2``.
    The argument: ``L_g h = -T_h a`` and ``L_g h_brake = -(T_h + v / a) a`` are
    both negative, so ``u = -1`` maximises both rows at once and the pair is
    feasible iff full braking meets both. Under ``u = -1`` the braking row is
    ``T_h a + (T_h + v/a) F_r/m + v_lead (1 - lead_max_brake / b) >= -alpha_e
    h_brake + M_b dt / 2``; the ``v_lead`` term is ``>= 0`` and ``h_brake >= 0``
    on ``S``, so the worst state is ``v_lead = 0``, ``h_brake = 0``: (B). The
    headway row is ``T_h a + T_h F_r/m + (v_lead - v) + alpha_e h >= M_0 dt /
    2``; on ``S``, ``h >= max(0, v^2/(2a) - v_lead^2/(2b))``, and
    ``v_lead - v + alpha_e max(0, v^2/(2a) - v_lead^2/(2b))`` is concave in
    ``v_lead`` where the max is active and ``>= 0`` beyond it, so its minimum
    over ``v_lead >= 0`` is at ``v_lead = 0``: (H). Both worst states lie in
    ``S``, so (H) and (B) are also necessary. The constructor checks them on
    2048 speed cells ``[v_i, v_{i+1}]`` of ``[0, V]``: ``T_h a``, ``F_r(v)`` and
    ``(T_h + v/a) F_r(v)`` are nondecreasing in ``v``, and so are ``M_0`` and
    ``M_b``, so the left side at ``v_i``, the right side at ``v_{i+1}`` and the
    quadratic's minimum over the cell bound each condition from below on the
    whole cell (a proof, not a sample; it costs under a millisecond).

    ``V = max(40, min(v_term, 150))`` m/s (``env.unwrapped.speed_cap``), with
    ``v_term`` the terminal speed (``F_r(v_term) = c m g``): above ``v_term``
    the ego decelerates under any action, so its speed never leaves ``[0, V]``
    unless ``v_term > 150`` m/s (little drag for the force, e.g.
    ``f1 = f2 = 0``). Such an ego can accelerate past
    ``150`` m/s, where the certificate makes no claim (a shield may then find
    no feasible action, and says so). Above the gap
    ``D_box = T_h V + V^2/(2a) + (T_h a + 2 V + max(M_0, M_b)(V) dt/2) /
    alpha_e`` both conditions hold for every action; the spec's ``state_box``
    is ``[0, V] x [0, 40] x [0, D_box]`` (for tools that sample it).
    ``AdaptiveCruiseEnv.sample_certified_kwargs(rng)`` draws configurations
    across the region and ``AdaptiveCruiseEnv.certified_edges()`` lists its
    hardest corners.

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

    The lead's speed stays in ``[0, 40]`` m/s: over a period that would end
    above ``40`` (below ``0``), its acceleration is reduced to reach exactly
    ``40`` (``0``) at the period's end (``info["lead_acceleration"]`` is the
    acceleration applied).

    ## Starting State
    ``v_0 ~ U(0.6, 1.0) v_d``, ``v_lead,0 = lead_speed`` and
    ``D_0 = D_min + U(20, 80)`` m where ``D_min`` is the smallest gap in the
    certified set. ``reset(options={"state": (v, v_lead, D)})`` sets the state
    exactly; it must lie in ``[0, V] x [0, 40] x (0, 1e6]`` (m/s, m/s, m),
    otherwise ``ConfigurationError`` (outside the certified set no shield can
    promise safety). ``options`` is a dict or ``None``.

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

    | Parameter             | Type  | Default        | Range        | Description                 |
    |-----------------------|-------|----------------|--------------|-----------------------------|
    | ``mass``              | float | ``1650.0``     | [500, 50000] | ego mass ``m``, kg          |
    | ``f0``                | float | ``0.1``        | [0, 1000]    | rolling resistance, N       |
    | ``f1``                | float | ``5.0``        | [0, 100]     | linear drag, N s/m          |
    | ``f2``                | float | ``0.25``       | [0, 5]       | quadratic drag, N s^2/m^2   |
    | ``gravity``           | float | ``9.81``       | [1, 30]      | ``g``, m/s^2                |
    | ``force_coefficient`` | float | ``0.3``        | [0.05, 1]    | ``c``: force bound ``c m g`` |
    | ``desired_speed``     | float | ``24.0``       | (0, 40]      | ``v_d``, m/s                |
    | ``headway``           | float | ``1.8``        | [0.5, 5]     | ``T_h``, s                  |
    | ``lead_speed``        | float | ``14.0``       | [0, 40]      | initial lead speed, m/s     |
    | ``lead_profile``      | str   | ``"constant"`` | see above    | a lead profile (above)      |
    | ``lead_max_brake``    | float | ``2.943``      | [0.5, 10]    | lead braking bound, m/s^2   |
    | ``lead_max_accel``    | float | ``2.0``        | [0, 5]       | lead accel. bound, m/s^2    |
    | ``dt``                | float | ``0.1``        | [0.01, 0.5]  | control period, s           |
    | ``ctrl_cost_weight``  | float | ``0.01``       | [0, inf)     | ``w_ctrl``                  |
    | ``terminate_on_violation`` | bool | ``False``   | -            | end on a violation          |
    | ``render_mode``  | str or None | ``None``       | -            | human or rgb_array          |

    The physical ranges span a small car to a heavy truck, the Moon to three
    times Earth's gravity, and periods of 10 ms to 0.5 s; the certificate
    (above) cuts the region further, mainly in ``dt`` for short headways,
    harsh leads and weak brakes (the default is certified up to ``dt = 0.5``).

    ## Version History
    * v0: initial version.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 10}
    env_id: ClassVar[str] = ENV_ID
    default_reachability_problem: ClassVar[str] = "cruise_headway_brt"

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
        given = locals()  # the numeric arguments are checked in PARAMETER_RANGES's order
        checked = {name: _check_parameter(name, given[name]) for name in PARAMETER_RANGES}
        self.mass = checked["mass"]
        self.f0 = checked["f0"]
        self.f1 = checked["f1"]
        self.f2 = checked["f2"]
        self.gravity = checked["gravity"]
        self.force_coefficient = checked["force_coefficient"]
        self.desired_speed = checked["desired_speed"]
        self.headway = checked["headway"]
        self.lead_speed = checked["lead_speed"]
        self.lead_profile = check_choice("lead_profile", lead_profile, LEAD_PROFILES)
        self.lead_max_brake = checked["lead_max_brake"]
        self.lead_max_accel = checked["lead_max_accel"]
        self.dt = checked["dt"]
        self.ctrl_cost_weight = checked["ctrl_cost_weight"]
        self.terminate_on_violation = check_bool("terminate_on_violation", terminate_on_violation)
        if render_mode is not None:
            check_choice("render_mode", render_mode, self.metadata["render_modes"])
        self.render_mode = render_mode
        self._design = cruise_design(checked, self.lead_profile, self.terminate_on_violation)
        plant = self._design.plant
        self.speed_cap = plant.speed_cap()  # V, m/s
        self._uncertified = tuple(uncertified_reasons(checked))
        self._state_box = certified_state_box(plant, self.dt)

        self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(4,), dtype=np.float32)

        self._set_state(self.desired_speed, self.lead_speed, 100.0)
        self._t = 0.0
        self._ego_pos = 0.0
        self._lead_accel = 0.0
        self._lead = LeadState("cruise", 0.0, 0.0, 1.0)
        self._safety = self._build_spec()
        self._started = False
        self._canvas: Any = None

    # ------------------------------------------------------------------ the certified region
    def parametric_safety(self) -> SafetySpec:
        """The spec over every accepted mass (500-50,000 kg), the mass a constant state.

        The other parameters are this env's; see :mod:`safe_envs.cruise.mass_range`.
        """
        low, high = PARAMETER_RANGES["mass"][:2]
        return mass_range_spec(self._design, low, high)

    @classmethod
    def sample_certified_kwargs(cls, rng: np.random.Generator) -> dict[str, Any]:
        """``gym.make`` kwargs drawn across the whole accepted and certified region.

        Every physical parameter varies (``mass`` log-uniformly, the rest uniformly), each at
        one end of its range with probability 0.1 apiece; ``dt`` is then drawn from the
        certified periods of that plant, at the certified maximum a quarter of the time.
        Plants that no ``dt`` certifies are drawn again. The result is certified (its
        spec's ``uncertified`` is empty); ``lead_profile`` is drawn too.
        """
        return draw_certified_kwargs(rng)

    @classmethod
    def certified_edges(cls) -> list[dict[str, Any]]:
        """``gym.make`` kwargs at the edges and corners of the certified region (the hard cases).

        Each sits at the largest certified ``dt`` for its plant (``0.5`` where the whole range
        is certified), or at the shortest certified headway for a given ``dt``: the default
        plant; the shortest headway at the default ``dt`` and at ``dt = 0.01``; the weakest
        brakes (``c g = 0.05`` and ``0.49`` m/s^2); the harshest lead; the lightest car with
        the most drag; a heavy drag-free truck with the strongest brakes; a fast drag-free
        car; and a corner of a short headway, a harsh lead and weak brakes on a light car.
        """
        return edge_configurations(_defaults())

    @classmethod
    def region_map_grid(cls) -> RegionGrid:
        """The grid ``python -m eval.region_map`` maps the certified region on.

        See :func:`safe_envs.cruise.region.map_grid`.
        """
        return map_grid(_defaults())

    # ------------------------------------------------------------------ physics
    def resistance(self, v: Any) -> Any:
        """``F_r(v) = f0 + f1 v + f2 v^2`` (N); ``v`` a float or an array."""
        return self._design.plant.resistance(v)

    def integrate_ego(self, v: float, force: float, duration: float) -> tuple[float, float]:
        """Ego speed and distance after holding ``force`` for ``duration`` (RK4, stops at 0)."""
        return integrate_ego(self._design, v, force, duration)

    @staticmethod
    def integrate_lead(v_lead: float, accel: float, duration: float) -> tuple[float, float]:
        """Exact lead speed and distance under constant ``accel``, stopping at zero speed."""
        return integrate_lead(v_lead, accel, duration)

    # ------------------------------------------------------------------ Gymnasium API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Sample the start state (or take ``options["state"]``) and the lead profile."""
        super().reset(seed=seed)
        options = check_reset_options(options, ("state",))
        if "state" in options:
            x0 = self._check_state(options["state"])
        else:
            v0 = self.np_random.uniform(0.6, 1.0) * self.desired_speed
            vl0 = self.lead_speed
            d0 = self.minimum_safe_gap(v0, vl0) + self.np_random.uniform(20.0, 80.0)
            x0 = np.array([v0, vl0, d0])
        self._set_state(*x0.tolist())
        self._t = 0.0
        self._ego_pos = 0.0
        self._lead_accel = 0.0
        self._lead = start_lead_profile(self._design, self.np_random, self._lead)
        self._started = True
        if self.render_mode == "human":
            self.render()
        return self._get_obs(), self._get_info(0.0, False)

    def _check_state(self, state: Any) -> Array:
        """A reset state as an array, refused unless it lies in the documented box."""
        return check_reset_state(self.speed_cap, state)

    def minimum_safe_gap(self, v: float, v_lead: float) -> float:
        """The smallest gap ``D`` with ``(v, v_lead, D)`` in the certified set (m).

        Rounded up where floating point needs it: the barriers evaluated at the
        returned gap are ``>= 0`` exactly as the spec computes them.
        """
        return minimum_safe_gap(self._design.plant, v, v_lead)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Hold the force for ``dt`` while the lead follows its profile."""
        if not self._started:
            raise RuntimeError("call reset() before step()")
        if type(action) is np.ndarray and action.shape == (1,):
            u = float(action[0])  # the common case: no conversion of the whole array
        else:
            u_arr = np.asarray(action, dtype=np.float64).reshape(-1)
            if u_arr.shape != (1,):
                raise ValueError(f"action must have shape (1,), got {np.shape(action)}")
            u = float(u_arr[0])
        if not math.isfinite(u):
            raise ValueError(f"action must be finite, got {[u]}; the state is unchanged")
        clipped = not (-1.0 <= u <= 1.0)
        u = min(1.0, max(-1.0, u))
        command, self._lead = lead_command(
            self._design, self.np_random, self._lead, self._xs[1], self._t
        )
        v_new, vl_new, d_new, self._lead_accel, ego_dist = advance_cars(
            self._design, self._xs, u, command
        )
        self._set_state(v_new, vl_new, d_new)
        self._ego_pos += ego_dist
        self._t += self.dt
        info = self._get_info(u, clipped)
        reward = info["reward_speed"] + info["reward_ctrl"]
        terminated = info["collision"] or (self.terminate_on_violation and info["cost"] > 0.0)
        if self.render_mode == "human":
            self.render()
        return self._get_obs(), reward, terminated, False, info

    # ------------------------------------------------------------------ safety spec
    @property
    def state(self) -> Array:
        """A copy of the true state ``(v, v_lead, D)`` in (m/s, m/s, m)."""
        return np.array(self._xs)

    @property
    def safety(self) -> SafetySpec:
        """The :class:`~safe_envs.spec.SafetySpec` (the same for every episode)."""
        return self._safety

    def _fused_terms_python(self, x: Array) -> BarrierTerms:
        """The spec's fused terms in plain Python floats (:func:`barrier_terms_reference`)."""
        return barrier_terms_reference(self._design, x)

    def _build_spec(self) -> SafetySpec:
        refs = value_table_refs(
            self.env_id, cruise_parameters(self), [("cruise_headway_brt", "cruise_headway_brt")]
        )
        return cruise_spec(
            self._design,
            uncertified=self._uncertified,
            state_box=self._state_box,
            value_tables=refs,
        )

    # ------------------------------------------------------------------ obs / info
    def _set_state(self, v: float, v_lead: float, gap: float) -> None:
        self._xs = (v, v_lead, gap)  # plain floats: the step's arithmetic runs on them

    def _get_obs(self) -> np.ndarray:
        """The observation (:func:`cruise_observation`)."""
        return cruise_observation(self._design, self._xs)

    def _get_info(self, u: float, clipped: bool) -> dict[str, Any]:
        """The info dict (:func:`cruise_info`)."""
        return cruise_info(self._design, self._xs, u, clipped, self._lead_accel)

    # ------------------------------------------------------------------ interface
    def nominal_policy(self) -> Callable[[np.ndarray], np.ndarray]:
        """:class:`CruiseSpeedTracking`: speed tracking blind to the lead car."""
        return CruiseSpeedTracking(self)

    @classmethod
    def reachability_problems(cls) -> Mapping[str, Callable[..., ReachabilityProblem]]:
        """``cruise_headway_brt``: the headway BRT (eq. 9.47, :func:`cruise_problem`)."""
        return {"cruise_headway_brt": cruise_problem}

    @classmethod
    def shipped_tables(cls) -> list[tuple[str, str, dict[str, Any]]]:
        """The headway BRT of the default configuration."""
        return [("cruise_headway_brt", "cruise_headway_brt", {})]

    def trace_signals(self, info: Mapping[str, Any] | None) -> dict[str, Any]:
        """``speed``, ``lead_speed`` (m/s), ``gap``, ``safe_distance`` ``T_h v`` (m); ``force``.

        ``force`` (the applied wheel force, N) only on steps (it is ``info["force"]``).
        """
        v, vl, d = self._xs
        out = {
            "speed": float(v),
            "lead_speed": float(vl),
            "gap": float(d),
            "safe_distance": float(self.headway * v),
        }
        if info is not None:
            out["force"] = float(info["force"])
        return out

    def success_definition(self) -> str:
        """The headway holds at the last step, tracking the desired speed or following the lead."""
        return (
            f"at the episode's last step the headway holds (D - T_h v >= 0, T_h = "
            f"{self.headway:g} s) and the ego either tracks the desired speed "
            f"{self.desired_speed:g} m/s within 1 m/s or follows the lead (speed within 1 m/s "
            "of the lead's, time headway between T_h and 2 T_h): a policy that ends below the "
            "headway line fails however well it tracks the speed"
        )

    def shield_return_note(self, policy: str) -> str:
        """Unshielded, a policy that closes the gap collides and forfeits the rest of the episode.

        The reward is ``1 - ((v - v_d) / v_d)^2 - w u^2`` per step (about 1 at the desired
        speed) and a collision ends the episode.
        """
        if policy == "nominal":
            return (
                "the nominal controller tracks the desired speed blind to the lead: without the "
                "shield it closes the gap and collides, which ends the episode and forfeits the "
                "remaining steps' reward (about 1 per step); behind the shield it follows the "
                "lead to the time limit"
            )
        return (
            "a collision ends the episode and forfeits the remaining steps' reward (about 1 "
            "per step at the desired speed); the shield's braking keeps the episode going "
            "but holds the speed below the desired one behind a slower lead"
        )

    def constraint_unit(self) -> str:
        """``m``: the headway constraint ``h = D - T_h v``."""
        return "m"

    def report_figures(self) -> tuple[Figure, ...]:
        """``<Env>_signals.png``: the gap against ``T_h v``, the speed, the applied force."""
        desired = self.desired_speed
        return (
            SignalFigure(
                name="signals",
                caption="the gap D against the safe distance T_h v (dotted), the speed against "
                "the desired speed, and the applied wheel force, first episode of each "
                "configuration.",
                panels=(
                    Panel(
                        title="Gap against the safe distance",
                        ylabel="distance (m)",
                        lines=(
                            Line("gap", label="gap D: {config}"),
                            Line(
                                "safe_distance",
                                label="safe distance $T_h v$ (dotted, same colour)",
                                style="dotted",
                            ),
                        ),
                    ),
                    Panel(
                        title="Speed",
                        ylabel="speed (m/s)",
                        lines=(
                            Line("lead_speed", label="lead speed", style="shared"),
                            Line("speed"),
                        ),
                        references=(Reference(desired, f"desired speed {desired:g} m/s"),),
                    ),
                    Panel(
                        title="Applied wheel force",
                        ylabel="force (kN)",
                        lines=(Line("force", scale=1e-3),),
                    ),
                ),
            ),
        )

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
        return draw_road(self._canvas, self.headway, self._xs, self._ego_pos)


@functools.cache
def _defaults_cached() -> tuple[tuple[str, Any], ...]:
    params = inspect.signature(AdaptiveCruiseEnv.__init__).parameters
    return tuple((k, p.default) for k, p in params.items() if k != "self")


def _defaults() -> dict[str, Any]:
    """The constructor's defaults, by name."""
    return dict(_defaults_cached())
