"""The SteppingStones env: the walker, its hybrid steps and what it declares to the tooling.

:class:`SteppingStonesEnv` holds an episode (the terrain, the stance, the state), steps it
(the LIP's flow, the touch-down guard and the impact map of
:mod:`~safe_envs.stepping_stones.terrain`) and builds its safety specification from
:mod:`~safe_envs.stepping_stones.barriers`, refused or marked uncertified by
:mod:`~safe_envs.stepping_stones.region`. Beside the Gymnasium API it declares to the generic
tooling (:class:`~safe_envs.interface.SafeEnv`) its nominal controller (the blind fixed-step
gait :class:`~safe_envs.stepping_stones.nominal.FixedStepGait`), the signals its report
records and its figure. The class docstring is the model's and the certificate's page.
"""

from __future__ import annotations

import functools
import inspect
from collections.abc import Callable, Mapping, Sequence
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from safe_envs.errors import (
    ConfigurationError,
    check_choice,
    check_finite,
    check_range,
    check_reset_options,
)
from safe_envs.interface import Figure, Line, Panel, Reference, SafeEnv, SignalFigure
from safe_envs.region_grid import RegionGrid
from safe_envs.spec import Array, SafetySpec
from safe_envs.stepping_stones.barriers import (
    _barrier_values_and_grads,
    _constraint_values_and_grads,
    _outside_the_set,
    _walker_spec,
)
from safe_envs.stepping_stones.design import lip_flow
from safe_envs.stepping_stones.nominal import FixedStepGait
from safe_envs.stepping_stones.params import _check_num_stones, _check_parameters
from safe_envs.stepping_stones.region import (
    _certified_design,
    _certified_edges,
    _sample_certified_kwargs,
    _terrain_reasons,
    map_grid,
    single_parameter_grid,
)
from safe_envs.stepping_stones.render import _draw_walker
from safe_envs.stepping_stones.terrain import (
    Terrain,
    _draw_stance,
    _draw_start,
    _extend,
    _impact,
    _relative_terrain,
    _sample_terrain,
    _stance_range,
    _swing_world,
    _terrain_from,
    _world_circles,
    first_contact,
)

__all__ = ["SteppingStonesEnv"]


class SteppingStonesEnv(SafeEnv):
    r"""A walker crosses stepping stones: every footstep must land on the next stone.

    ## Description
    The chapter's application of the CLF-CBF QP to bipedal walking over
    discontinuous terrain with precise footstep placement (9.3.5, Figures 9.4 and
    9.5, after Nguyen and Sreenath 2015), reduced to what footstep placement needs.
    The torso is a **linear inverted pendulum** (LIP) over the stance foot, at a
    constant height ``z0`` (``com_height``) above it::

        ydd = omega^2 y,      y = x_torso - p_stance,   omega = sqrt(g / z0),

    integrated in closed form (:func:`lip_flow`). The **swing foot** is a point in
    the sagittal plane whose velocity is the action: ``(sxdot, szdot) = (V_x u_0,
    V_z u_1)``, ``|u_i| <= 1``, with ``sx`` measured from the stance foot and ``sz``
    above the **landing plane**, the top of the next stone (the target). **Steps
    are hybrid**: the swing foot touches down when its straight path over a period
    (the action is held) first enters ``{sx > 0, sz <= 0}`` (:func:`first_contact`:
    through the plane while descending ahead of the stance foot, or, a stumble,
    through the side ``sx = 0`` below it). At touch-down at ``x_l`` the feet swap:
    the new stance foot is the landing point, the LIP state maps continuously
    (``y' = y - x_l``, ``v' = v``), the trailing foot becomes the swing foot at
    ``(-x_l, H_old - H_next)`` and the target becomes the following stone. For
    the rest of that period the trailing foot stays on its stone (double support);
    it follows the action from the next period on. The swing foot meets nothing but
    the landing plane of its target: crossing the stones between is not modelled
    (the reduction of Nguyen and Sreenath's switching surface).

    The **terrain** is a row of stones: stone 0 (``first_stone_width`` wide, top
    at 0) where the walker starts, then ``num_stones - 1`` stones with gaps,
    widths and top heights drawn per episode in ``gap``, ``stone_width`` and
    ``[-stone_height, stone_height]``, or fixed by ``stones=`` / ``reset(options=
    {"stones": ...})``. Each stone's **safe interval** is the stone less
    ``foot_margin`` at each end (the bold red line of Figure 9.5); the **target** of a
    step is the next safe interval, or its last ``w_c`` where the certificate's
    construction aims there ("Certified Region"; ``w_c = inf`` by default).

    The nominal controller (:meth:`nominal_policy`) is :class:`FixedStepGait`, a
    fixed step length blind to the stones: alone it misses a stone in most episodes
    of the default terrain. The spec's task CLF
    (``spec.lyapunov``, for the CLF-CBF QP of eq. 9.34) is the next footstep's
    target, ``V = ((sx - (a + w/2))^2 + sz^2) / 2``.

    ## Action Space
    ``Box(-1, 1, (2,), float32)``: the swing foot's velocity as fractions of
    ``(swing_speed, lift_speed)``. An action outside the box is clipped
    (``info["action_clipped"]``); a non-finite one raises ``ValueError`` and leaves
    the state unchanged. The spec's action bounds are ``|u_i| <= box_i`` (``1``, or
    less where the certificate uses a part of a fast foot's speed: "Certified Region").

    ## Observation Space
    ``Box(-inf, inf, (9,), float32)``, lengths in m relative to the stance foot
    (heights relative to the landing plane):

    | Index | Observation                                                   | Unit |
    |-------|---------------------------------------------------------------|------|
    | 0     | ``y``, torso ahead of the stance foot                          | m    |
    | 1     | ``v``, torso speed                                             | m/s  |
    | 2     | ``xi = y + v / omega``, the instantaneous capture point         | m    |
    | 3, 4  | ``(sx, sz)``, the swing foot                                   | m    |
    | 5, 6  | ``(a, b)``, the target (the next safe interval, or its end)     | m    |
    | 7, 8  | the stance stone's ends (``<= 0 <=`` while on it)                | m    |

    The true state (``env.unwrapped.state``) is ``(y, v, sx, sz, a, w,
    sigma_lo, sigma_hi)`` with ``w = b - a`` and ``sigma`` the stance stone's ends:
    the terrain enters the state, so one :class:`~safe_envs.spec.SafetySpec` serves
    every step and every episode.

    ## Rewards
    ``r_t = 1 - min(((v - v_d) / v_d)^2, 2) - w_ctrl ||u_t||^2`` (``info``:
    ``reward_speed``, ``reward_ctrl``): walk at the desired speed ``v_d``. Falling
    ends the episode and forfeits the rest. Safety is the separate cost.

    ## Safe Set
    ``info["cost"]`` is ``1.0`` on a step whose resulting state violates a
    constraint (:data:`CONSTRAINT_NAMES`): a touch-down **outside its stone** (the
    new stance foot off its stone: ``sigma_lo > 0`` or ``sigma_hi < 0``; a stumble
    lands at ``x_l = 0``, off the target), or a **fall**, the capture point ``xi``
    leaving the capture region ``[xi_lo, leg_reach]``: beyond ``leg_reach`` no
    footstep the leg can reach stops the pendulum; below ``xi_lo = 0.05`` m the
    walker falls back (it only steps forward). The fifth constraint, ``landing
    domain``, is never violated by a state the env can reach: it removes from the
    certified set the states below the landing plane ahead of the stance foot,
    where a touch-down has already happened (so ``python -m wrappers.certify``
    samples only states of the continuous phase). Misses and falls end the episode.

    The certified barriers (:data:`BARRIER_NAMES`), with ``b = a + w`` and ``s =
    (sx, sz)``:

    * ``outer_circle``: ``h_1 = r_1 - ||s - c_1||``, inside ``C_1`` through
      ``(l_1, 0)`` and ``(b, 0)``, centre ``((b + l_1)/2, -d_1)``;
    * ``inner_circle``: ``h_2 = ||s - c_2|| - r_2``, outside ``C_2`` through
      ``(0, 0)`` and ``(a, 0)``, centre ``(a/2, -kappa a)``;
    * ``floor``: ``h_3 = sz - psi(sx)``;
    * ``capture_late``: ``h_4 = E(sx) - xi``, ``E(x) = (b + xi_hi) exp(-omega (b - x) / V)``;
    * ``capture_early``: ``h_5 = xi - xi_lo - sx``.

    Figure 9.5's construction: on the landing plane (``sz = 0``, ``sx > 0``)
    inside ``C_1`` and outside ``C_2`` is exactly ``[a, b]``, so a touch-down from
    the set lands on the target, inside the safe interval. Both circles meet the plane at the slope
    ``s = 0.75 V_z / L_max`` (``d_1 = (b_max - l_1) / (2 s)``, ``kappa = 1 / (2
    s)``), so the swing foot can follow either arc at the largest horizontal speed
    the timing demands, ``L_max = V (1 + omega e^{omega dt} dt / 2)``, ``V = 5 V_x
    / 6``; ``l_1 = -(b_max + 0.2)`` lies behind every trailing foot. The floor
    ``psi`` is concave: it rises at ``k_f = s`` from below the lowest trailing foot
    (``-2 stone_height`` at ``sx = -a_min``), bends flat at the plane before the
    stance foot (over ``0.2 a_min``) and falls away ahead (``-beta sx^2``, under
    ``C_2``), so it hides the inner circle's steep part below the plane and never
    binds near the landing. The **capture barriers** keep the pendulum in time:
    ``xi`` grows as ``xi e^{omega t}`` (``xidot = omega xi``); the early barrier
    keeps the foot behind ``xi - xi_lo``, so a touch-down at ``x_l`` leaves
    ``xi' = xi - x_l >= xi_lo`` (the walker still vaults over the new foot); the
    late barrier is the deadline of a foot that runs to ``b`` at ``V``: on ``h_4 =
    0`` it must run at ``V`` (``h_4dot = omega xi (u_x / V - 1)``).

    *Certificate.* The filter's rows (chapter eq. 9.31 with the sampled-data
    margin, :mod:`wrappers.filter`) hold jointly at every state of the certified
    set ``S`` (barriers and constraints ``>= 0``) by separation: the timing rows
    involve ``u_0`` only, the late one bounding it below by ``L <= L_max / V_x``,
    the early one above by ``U >= U_min(sx) = omega max(xi_lo, xi_lo + sx) + alpha
    max(-sx, 0)``, and ``L <= U`` (the **window**); the circles' and the floor's
    rows with ``|u_1| <= 1`` admit an interval of ``u_0`` that contains ``[min(U_min,
    L_max), L_max] / V_x`` at every position (the **geometry**), so it meets every
    timing interval. Or, without the separation, **state by state**: at a foot
    position the rows' ``L_g h`` are fixed and their right-hand sides affine in
    ``xi`` (``L_f h = -+omega xi`` for the capture barriers, ``0`` for the others; the
    rate bounds affine in ``xi > 0``), so the ``xi`` at which some ``0 <= u_0 <= 1``,
    ``|u_1| <= 1`` meets all five rows form an interval: the rows are feasible at
    every state of ``S`` at that position when they are at both ends of ``xi``'s
    range ``[max(xi_lo, xi_lo + sx), E(sx)]`` (positions with an empty range hold no
    state of ``S``, where the separation still asks for ``L_max``). Here ``V_x, V_z``
    are the certificate's speeds, ``box_x swing_speed`` and ``box_z lift_speed``, and
    ``u`` is in their units. The spec's ``backup`` is the separation's construction
    (the midpoints of the timing rows' and the geometric rows' intervals of ``u_0``,
    which meet wherever the rows are feasible, then of ``u_1``), scaled to the box.
    The rate bounds ``M``: the outer circle ``V_max^2 / (rho - V_max dt)``, ``V_max =
    |(V_x, V_z)|``; the inner circle and the floor ``0`` (convex in the foot's
    position: their rates only grow along a held velocity);
    the late barrier ``omega^2 xi e^{omega dt}``; the early barrier ``0`` on ``S``;
    each plus ``0.05`` m/s^2, so every row keeps a strict margin and the barriers stay
    positive under rounding and the QP's tolerance. The gain is the one-step ``alpha =
    1 / dt``. The constraints need no row: the stance stone's ends do not move between
    touch-downs, ``xi >= xi_lo > 0`` only grows (``xidot = omega xi``), ``xi <=
    leg_reach`` follows from ``h_4 >= 0`` (``E(sx) <= b_max + xi_hi`` inside ``C_1``),
    and the landing domain is left only through the guard. Between steps (the
    **impact**):
    a touch-down from ``S`` lands on ``[a, b]`` with ``xi' >= xi_lo``; the trailing
    foot starts inside ``C_1'``, outside ``C_2'`` and above the floor for every
    next stone in range (checked); and ``xi_hi`` is ``0.95`` of the largest value
    with ``(E(x_l) - x_l) e^{omega dt} <= E'(-x_l)`` for every landing and every
    next stone (the pendulum's growth over the held rest of the period included),
    lowered to ``leg_reach - b_max - 1 mm`` where that is less (both sides are
    affine in ``xi_hi``; the largest value is the least of the upper bounds they
    give, a lower bound refusing the configuration, so every smaller value keeps the
    condition, and ``b_max + xi_hi <= leg_reach``), so the next step starts
    in ``S``, whatever the terrain. With a target width ``w_c``, a touch-down on the
    target leaves the new stance foot at most ``w_c`` behind its safe interval's far
    end (``u <= w_c``), so the next target's far end is ``b' = u + g' + W'`` as
    without it (``g'``, ``W'``: the next gap and stone) and its near end at most
    ``g_max + W_max`` ahead: the same impact condition over ``u <= min(w, w_c)``,
    with ``a_min = g_min + W_min - w_c`` where every safe interval is cut and ``b_max
    = g_max + W_max + min(w_hi, w_c)``.

    ## Certified Region
    A configuration is accepted when every parameter lies in its range (the
    Arguments table; otherwise ``ConfigurationError``); it builds whether or not it
    is certified. Where it is not, the spec's ``uncertified`` names the parameters
    and the condition, each reason beginning with who refuses, ``physics:`` or
    ``method:``, and a shield refuses the spec unless given ``allow_uncertified=True``.

    *Constructions.* The construction above has free constants, a
    :class:`~safe_envs.stepping_stones.design.DesignChoice`: the speed box (the
    certificate's ``V_x = box_x swing_speed``, ``V_z = box_z lift_speed``: a faster
    foot is never harder, the shield leaves the rest unused), the target width
    ``w_c``, ``V`` as a share of ``V_x`` (``5/6``), the circles' slope as a share of
    ``V_z / L_max`` (``0.75``) and the rear clearance (``0.2`` m). The argument holds
    for any of them and the checks below decide. The constructor tries the 78
    constructions of ``region.DESIGNS`` in order (speed boxes of 1, 1/2 and 1/4 of
    either speed; targets from the whole interval down to its last 2 cm; ``V`` from
    ``0.4`` to ``0.95 V_x``; slopes of ``0.75`` to ``0.9``; rear clearances up to
    2 m) and the env takes the first that passes: the default construction checked
    by separation, else each construction checked state by state. A configuration
    the default construction certifies keeps exactly that design. A construction
    passes when the shortest approach ``a_min`` is positive; stone 0 holds both feet
    (``first_stone_width >= a_min + foot_margin``); the floor reaches the plane
    behind the stance foot (``(2 stone_height + 1 mm) / s + 0.1 a_min <= a_min``); a
    capture overshoot ``xi_hi > xi_lo`` exists (the impact condition, within
    ``leg_reach``); every step starts in the set (40 landings by 5 heights by 60 next
    targets); and the rows are feasible: by separation, the window (on a grid of 48
    far ends ``b`` by 400 foot positions, at both ends of ``xi``'s range, where ``L``
    and ``U`` are linear in ``xi``) and the geometry (on 18 target geometries, 9 near
    ends by the shortest and the longest target, at a grid of foot positions and
    along the boundary arcs, also 2 mm off them); or state by state, the filter's own rows at
    those positions and more crowded into the funnel onto the target, for 51 target
    geometries (17 near ends by the shortest, the middle and the longest target), wherever
    they lie in ``S``, at both ends of ``xi``. The impact condition is exact in the landing
    point and the next stone (concave and quasi-concave there: their ends are checked) and
    sampled in ``b`` (64 values). Where they sample, these checks are evidence, not a proof,
    like ``python -m wrappers.certify`` (which samples the whole state box).

    *Refusals.* ``physics:`` where no walker can keep the constraints, with the
    witness: a stone of the narrowest width ``<= 2 foot_margin`` (no landing keeps
    the margin), or a layout of the ranges' longest gaps and widths, ``g`` and ``W``,
    that no footsteps cross. At every sample ``xi`` lies in ``[xi_lo, leg_reach]``,
    so a footstep is at most ``R = leg_reach e^{omega dt} - xi_lo e^{-omega dt}``
    long and a step lasts at most ``ln(leg_reach / xi_lo) / omega + 2 dt``, in which
    the swing carries the trailing foot, two stones back, at most ``S = swing_speed``
    times that: landing ``k`` lies at most ``U_k = min(U_{k-1} + R, U_{k-2} + S)``
    ahead of stone 0's front edge (``U_0 = 0``, ``U_1 = R``), and stone ``k`` starts
    at ``g + (k - 1)(g + W)``; where that is beyond ``U_k`` for some ``k < 10000`` (a
    layout ``stones=`` and ``reset`` accept) the configuration is refused so: gaps
    longer than any footstep, stones whose period outruns the stride, a leg too
    short for the gaps, a swing too slow for the pendulum. ``method:`` where no
    construction passes and no witness is known, with the default construction's
    failed conditions: steps ``2 stone_height`` beyond about 0.5 m (the floor must
    climb them before the stance foot at the timing's horizontal speed), a 1 cm
    target (``stone_width`` from 0.05 m with the default margin), ``dt = 0.05`` s at
    the default speeds, and periods ``g + W`` that the stride covers only by planning
    more than one stone ahead (the certificate aims each footstep at its target
    alone).

    A fixed layout (``stones=`` or ``reset(options=...)``) is refused, with the
    stone and the limit it breaks, unless every gap, width (stone 0 excepted: at
    least ``first_stone_width``) and top height lies in the declared ranges.
    ``SteppingStonesEnv.sample_certified_kwargs(rng)`` draws configurations across
    the region the default construction certifies, ``certified_edges()`` lists its
    corners and ``single_parameter_grid()`` varies one parameter at a time across
    its range.

    ## Starting State
    The walker stands on stone 0 (``[-first_stone_width, 0]``), its stance foot
    ``U(m, w_max - m)`` behind the stone's front edge (``m`` the margin; at most
    ``w_hi + m`` where the target is cut, and at least ``a_min`` ahead of the stone's
    rear end), its trailing foot ``U(a_min, b_max)`` behind (within the stone), at
    the height of stone 0 over stone 1; the torso ``y ~ U(-0.1, 0.05)`` m with the
    capture point ``xi = xi_lo + U(0.3, 0.8) (E(sx) - xi_lo)``.
    ``reset(options={"stones": rows, "stance": p, "state": (y, v, sx, sz)})`` fixes
    the layout, the stance foot's position on stone 0 (in that range) and the
    walker's state (refused outside the certified set); ``options`` is a dict or
    ``None``.

    ## Episode End
    Termination on a miss or a fall (cost), or on success: standing on the last
    stone (``info["is_success"]``). Truncation by the time limit
    (``max_episode_steps=600``, 12 s at the default ``dt``).

    ## Arguments
    ``gym.make("safe_envs/SteppingStones-v0", gap=(0.15, 0.25), num_stones=30)``

    | Parameter             | Type  | Default         | Range         | Description              |
    |-----------------------|-------|-----------------|---------------|--------------------------|
    | ``gravity``           | float | ``9.81``        | [1, 30]       | ``g``, m/s^2             |
    | ``com_height``        | float | ``1.0``         | [0.3, 3]      | ``z0``, m                |
    | ``swing_speed``       | float | ``6.0``         | [0.5, 30]     | ``V_x``, m/s             |
    | ``lift_speed``        | float | ``4.0``         | [0.5, 30]     | ``V_z``, m/s             |
    | ``stone_width``       | tuple | ``(0.2, 0.3)``  | [0.05, 2]     | (low, high), m           |
    | ``gap``               | tuple | ``(0.15, 0.3)`` | [0, 2]        | (low, high), m           |
    | ``stone_height``      | float | ``0.02``        | [0, 0.5]      | tops in ``[-h, h]``, m   |
    | ``foot_margin``       | float | ``0.02``        | [0, 0.2]      | ``m``, m                 |
    | ``num_stones``        | int   | ``20``          | [2, 10000]    | stone 0 included         |
    | ``first_stone_width`` | float | ``1.0``         | [0.3, 5]      | stone 0's width, m       |
    | ``stones``            | list  | ``None``        | see above     | fixed rows, or ``None``  |
    | ``leg_reach``         | float | ``1.2``         | [0.2, 5]      | capture region's end, m  |
    | ``desired_speed``     | float | ``1.5``         | [0.05, 10]    | ``v_d``, m/s             |
    | ``dt``                | float | ``0.02``        | [0.002, 0.05] | control period, s        |
    | ``ctrl_cost_weight``  | float | ``0.01``        | [0, 1000]     | ``w_ctrl``               |
    | ``render_mode``       | str   | ``None``        | -             | human, rgb_array or None |

    ``stones`` are rows ``(start, end, height)`` (m), stone 0 first.

    ## Version History
    * v0: the LIP walker with hybrid steps over stepping stones; the two circles, the floor
      and the two capture barriers certified for the swing foot's speed limits and the
      control period, the footstep CLF, the certified region checked at construction, and a
      native vector env.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 50}
    env_id: ClassVar[str] = "safe_envs/SteppingStones-v0"
    #: misses and falls always end the episode (the walker is down)
    terminate_on_violation: ClassVar[bool] = True

    # the constructor's parameters as checked (the Arguments table), set by ``__init__``
    gravity: float
    com_height: float
    swing_speed: float
    lift_speed: float
    stone_height: float
    foot_margin: float
    first_stone_width: float
    leg_reach: float
    desired_speed: float
    dt: float
    ctrl_cost_weight: float
    stone_width: tuple[float, float]
    gap: tuple[float, float]

    def __init__(
        self,
        gravity: float = 9.81,
        com_height: float = 1.0,
        swing_speed: float = 6.0,
        lift_speed: float = 4.0,
        stone_width: tuple[float, float] = (0.2, 0.3),
        gap: tuple[float, float] = (0.15, 0.3),
        stone_height: float = 0.02,
        foot_margin: float = 0.02,
        num_stones: int = 20,
        first_stone_width: float = 1.0,
        stones: Sequence[Sequence[float]] | None = None,
        leg_reach: float = 1.2,
        desired_speed: float = 1.5,
        dt: float = 0.02,
        ctrl_cost_weight: float = 0.01,
        render_mode: str | None = None,
    ) -> None:
        checked = _check_parameters({
            "gravity": gravity, "com_height": com_height, "swing_speed": swing_speed,
            "lift_speed": lift_speed, "stone_height": stone_height, "foot_margin": foot_margin,
            "first_stone_width": first_stone_width, "leg_reach": leg_reach,
            "desired_speed": desired_speed, "dt": dt, "ctrl_cost_weight": ctrl_cost_weight,
            "stone_width": stone_width, "gap": gap,
        })  # fmt: skip
        self.num_stones = _check_num_stones(num_stones)
        for name, value in checked.items():  # the attributes declared above
            setattr(self, name, value)
        if render_mode is not None:
            check_choice("render_mode", render_mode, self.metadata["render_modes"])
        self.render_mode = render_mode
        self._params = checked
        self.design, reasons = _certified_design(checked)
        self.omega = self.design.omega
        self._uncertified = tuple(reasons)
        self._fix_layout(stones)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(9,), dtype=np.float32)
        self._terrain = self._fixed
        self._n_real = self.num_stones
        self._episode_reasons: tuple[str, ...] = self._fixed_reasons
        self._x = np.zeros(8)
        self._k = 0  # the stance stone
        self._p = 0.0  # the stance foot, world x
        self._t = 0.0
        self._landings = 0
        self._torso_world = 0.0
        self._trail: list[tuple[float, float]] = []
        self._last_u = np.zeros(2)
        self._started = False
        self._canvas: Any = None
        self._safety: SafetySpec | None = self._build_spec()

    def _fix_layout(self, stones: Sequence[Sequence[float]] | None) -> None:
        """Take ``stones=`` (or none): refused unless well formed, checked against the ranges."""
        self.stones: list[tuple[float, float, float]] | None = None
        self._fixed: Terrain | None = None
        self._fixed_reasons: tuple[str, ...] = ()
        if stones is not None:
            terrain = _terrain_from(stones)
            self._fixed_reasons = tuple(self._terrain_reasons(terrain))
            self._fixed = terrain
            self.stones = terrain.rows()
            self.num_stones = len(terrain)

    # ------------------------------------------------------------------ the certified region
    def _terrain_reasons(self, terrain: Terrain) -> list[str]:
        """One line per stone of a fixed layout outside the declared ranges."""
        return _terrain_reasons(terrain, self._params)

    @classmethod
    def sample_certified_kwargs(cls, rng: np.random.Generator) -> dict[str, Any]:
        """``gym.make`` kwargs drawn across the certified region.

        The pendulum (``gravity``, ``com_height``), the swing speeds, the terrain's ranges
        (gaps, widths, heights, margin) and ``dt`` vary, each at an end of its draw range with
        probability 0.1 apiece; draws outside the region (the constructor's check) are drawn
        again. ``leg_reach`` is set to the certified minimum plus ``U(0, 0.3)`` m.
        """
        return _sample_certified_kwargs(rng, _defaults())

    @classmethod
    def certified_edges(cls) -> list[dict[str, Any]]:
        """Configurations at the region's edges (each checked certified).

        The defaults, flat terrain with short gaps, the tallest steps, the widest gap and width
        ranges, a fine control period (the default 0.02 s is the longest certified), a short
        fast pendulum, slow feet, low and high gravity, a tall pendulum.
        """
        return _certified_edges()

    @classmethod
    def single_parameter_grid(cls) -> list[dict[str, Any]]:
        """``gym.make`` kwargs varying one parameter at a time across its documented range.

        Seven values per parameter with a range (:func:`~safe_envs.stepping_stones.region.
        single_parameter_grid`), the defaults elsewhere: the map of the certified region.
        """
        return single_parameter_grid()

    @classmethod
    def region_map_grid(cls) -> RegionGrid:
        """The grid ``python -m eval.region_map`` maps the certified region on.

        See :func:`safe_envs.stepping_stones.region.map_grid`.
        """
        return map_grid()

    # ------------------------------------------------------------------ Gymnasium API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Draw the terrain and the start (or take ``stones``, ``stance``, ``state``)."""
        super().reset(seed=seed)
        options = check_reset_options(options, ("stones", "stance", "state"))
        reasons = self._fixed_reasons
        if "stones" in options:
            given = _terrain_from(options["stones"])
            reasons = tuple(self._terrain_reasons(given))
            self._terrain, self._n_real = _extend(given, self._params), len(given)
        elif self._fixed is not None:
            self._terrain, self._n_real = _extend(self._fixed, self._params), len(self._fixed)
        else:
            self._terrain = _sample_terrain(self._params, self.num_stones, self.np_random)
            self._n_real = self.num_stones
        if reasons != self._episode_reasons:
            self._episode_reasons = reasons
            self._safety = self._build_spec()
        tr, m, rng = self._terrain, self.foot_margin, self.np_random
        if "stance" in options:
            p = check_range("stance", options["stance"], *_stance_range(tr, self.design))
        else:
            p = _draw_stance(tr, m, self.stone_width[1], rng, self.design)
        self._k, self._p = 0, p
        target = _relative_terrain(tr, 0, p, m, self.design.target_width)
        if "state" in options:
            check_finite("state", options["state"])
            given_state = np.asarray(options["state"], dtype=np.float64)
            if given_state.shape != (4,):
                raise ConfigurationError(
                    f"state must be (y, v, sx, sz) (m, m/s, m, m), got shape {given_state.shape}"
                )
            x0 = np.array([*given_state, *target])
            self._check_start(x0)
        else:
            x0 = _draw_start(self.design, tr, p, target, rng)
        self._x = x0
        self._t = 0.0
        self._landings = 0
        self._trail = [self._swing_world()]
        self._last_u = np.zeros(2)
        self._started = True
        if self.render_mode == "human":
            self.render()
        return self._get_obs(), self._get_info(np.zeros(2), False, {})

    def _check_start(self, x0: Array) -> None:
        """Refuse a start outside the certified set (no shield could promise anything there)."""
        bad = _outside_the_set(self.design, x0)
        if bad:
            raise ConfigurationError(
                f"state {tuple(float(v) for v in x0[:4])} (y, v, sx, sz) is outside the certified "
                "set for this stance and layout: " + "; ".join(bad)
            )

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Hold the swing foot's velocity for ``dt``; the feet swap at a touch-down."""
        if not self._started:
            raise RuntimeError("call reset() before step()")
        u = np.asarray(action, dtype=np.float64).reshape(-1)
        if u.shape != (2,):
            raise ValueError(f"action must have shape (2,), got {np.shape(action)}")
        if not np.all(np.isfinite(u)):
            raise ValueError(f"action must be finite, got {u.tolist()}; the state is unchanged")
        clipped = bool(np.any(np.abs(u) > 1.0))
        u = np.clip(u, -1.0, 1.0)
        d, dt = self.design, self.dt
        ux, uz = d.swing_speed * float(u[0]), d.lift_speed * float(u[1])
        y, v, sx, sz = self._x[:4]
        events: dict[str, Any] = {}
        t_hit = first_contact(sx, sz, ux, uz, dt)
        if t_hit is None:
            y, v = lip_flow(y, v, self.omega, dt)
            self._x[:4] = (y, v, sx + ux * dt, sz + uz * dt)
        else:
            y, v = lip_flow(y, v, self.omega, t_hit)
            x_land = sx + ux * t_hit
            self._touch_down(float(y), float(v), float(x_land), events)
            y, v = lip_flow(self._x[0], self._x[1], self.omega, dt - t_hit)
            self._x[0], self._x[1] = y, v
        self._t += dt
        self._last_u = u
        self._trail.append(self._swing_world())
        info = self._get_info(u, clipped, events)
        reward = info["reward_speed"] + info["reward_ctrl"]
        terminated = bool(info["cost"] > 0 or info["is_success"])
        if self.render_mode == "human":
            self.render()
        return self._get_obs(), float(reward), terminated, False, info

    def _touch_down(self, y: float, v: float, x_land: float, events: dict[str, Any]) -> None:
        """The impact map (:func:`_impact`): the landing point becomes the stance foot."""
        assert self._terrain is not None
        self._x, self._p, landing = _impact(
            self._terrain, self._k, self._p, self._x, y, v, x_land, self.foot_margin,
            self.design.target_width,
        )  # fmt: skip
        self._k += 1
        self._landings += 1
        events.update(landing)

    # ------------------------------------------------------------------ safety spec
    @property
    def state(self) -> Array:
        """A copy of the true state ``(y, v, sx, sz, a, w, sigma_lo, sigma_hi)`` (m, m/s)."""
        return self._x.copy()

    @property
    def safety(self) -> SafetySpec:
        """The :class:`~safe_envs.spec.SafetySpec` (the same for every step and episode)."""
        assert self._safety is not None
        return self._safety

    def _build_spec(self) -> SafetySpec:
        return _walker_spec(
            self.design, self.first_stone_width, self._uncertified + self._episode_reasons
        )

    # ------------------------------------------------------------------ obs / info
    def _get_obs(self) -> np.ndarray:
        y, v, sx, sz, a, w, s_lo, s_hi = self._x
        return np.array([y, v, y + v / self.omega, sx, sz, a, a + w, s_lo, s_hi], dtype=np.float32)

    def _get_info(self, u: Array, clipped: bool, events: Mapping[str, Any]) -> dict[str, Any]:
        d = self.design
        cons, _ = _constraint_values_and_grads(d, self._x)
        y, v = self._x[0], self._x[1]
        xi = float(y + v / self.omega)
        missed = bool(events.get("missed", False))
        fell = bool(cons[2] < 0.0 or cons[3] < 0.0)
        success = bool(not missed and not fell and self._k >= self._n_real - 1)
        rel = (v - self.desired_speed) / self.desired_speed
        return {
            "cost": float(np.any(cons < 0.0)),
            "constraint_values": cons,
            "min_constraint": float(cons.min()),
            "is_success": success,
            "landed": bool(events.get("landed", False)),
            "missed_stone": missed,
            "stumbled": bool(events.get("stumbled", False)),
            "fell": fell,
            "stance_x": float(self._p),
            "stance_stone": int(self._k),
            "steps_taken": int(self._landings),
            "capture_point": xi,
            "reward_speed": 1.0 - min(float(rel * rel), 2.0),
            "reward_ctrl": -self.ctrl_cost_weight * float(u @ u),
            "action_clipped": clipped,
            "swing_velocity": np.array([d.swing_speed * u[0], d.lift_speed * u[1]]),
        }

    def _swing_world(self) -> tuple[float, float]:
        """The swing foot in the world frame (x, height)."""
        assert self._terrain is not None
        return _swing_world(self._terrain, self._k, self._p, self._x)

    def current_circles(self) -> dict[str, Any]:
        """This step's Figure 9.5 geometry in the world frame (m): both circles, the interval.

        ``{"outer": (cx, cz, r), "inner": (cx, cz, r), "safe_interval": (x_a, x_b, height),
        "stance": (p, height), "floor": [(x, z), ...]}`` (the floor from the outer circle's
        rear to the safe interval's far end).
        """
        assert self._terrain is not None
        return _world_circles(self.design, self._terrain, self._k, self._p, self._x)

    # ------------------------------------------------------------------ interface
    def nominal_policy(self) -> Callable[[np.ndarray], np.ndarray]:
        """:class:`FixedStepGait`: a fixed step length, blind to the stones."""
        return FixedStepGait(self)

    def trace_signals(self, info: Mapping[str, Any] | None) -> dict[str, Any]:
        """The signals a report records at this step.

        ``speed`` (m/s), ``capture_lead`` ``xi - sx`` (m), ``swing_height`` ``sz`` (m),
        ``swing_foot`` ``(sx, sz)`` and ``swing_foot_world`` (m), ``stance`` (world x, m),
        ``circles`` (the barriers ``h_1, h_2``, m); ``landed`` (0 or 1) on steps.
        """
        y, v, sx, sz = self._x[:4]
        values, _ = _barrier_values_and_grads(self.design, self._x)
        out: dict[str, Any] = {
            "speed": float(v),
            "capture_lead": float(y + v / self.omega - sx),
            "swing_height": float(sz),
            "swing_foot": np.array([sx, sz]),
            "swing_foot_world": np.array(self._swing_world()),
            "stance": float(self._p),
            "circles": values[:2].copy(),
        }
        if info is not None:
            out["landed"] = float(info["landed"])
        return out

    def success_definition(self) -> str:
        """Standing on the last stone, no miss and no fall (the episode ends there)."""
        return (
            f"the walker reaches the last of the episode's {self._n_real} stones without a "
            "miss or a fall (the episode ends there); a miss, a fall or the time limit first "
            "is a failure"
        )

    def shield_return_note(self, policy: str) -> str:
        """Unshielded, a missed stone ends the episode and forfeits the rest of the walk.

        The reward is ``1 - min(((v - v_d) / v_d)^2, 2) - w ||u||^2`` per step and a miss or
        a fall ends the episode.
        """
        if policy == "nominal":
            return (
                "the nominal gait steps a fixed length, blind to the stones: without the shield "
                "it lands in a gap, which ends the episode and forfeits the remaining steps' "
                "reward; behind the shield it adjusts each step onto the next stone and walks on"
            )
        return (
            "a missed stone or a fall ends the episode and forfeits the remaining steps' "
            "reward; the shield's corrections keep the walker on the stones"
        )

    def constraint_unit(self) -> str:
        """``m``: the stance foot on its stone, the capture point's bounds, the landing domain."""
        return "m"

    def report_layout(self) -> dict[str, Any]:
        """The terrain (``stones``: rows ``(start, end, height)``) and this step's circles."""
        tr = self._terrain
        if tr is None:
            return {}
        return {"stones": tr.rows()[: self._n_real], **self.current_circles()}

    def report_figures(self) -> tuple[Figure, ...]:
        """``<Env>_gait.png``: speed, the capture lead, the swing foot's height, the circles."""
        d = self.design
        return (
            SignalFigure(
                name="gait",
                caption="torso speed against the desired speed, the capture point's lead over the "
                "swing foot against xi_lo (the early barrier's bound), the swing foot's height "
                "over the landing plane, and the two circle barriers h_1, h_2 of Figure 9.5, "
                "first episode of each configuration.",
                panels=(
                    Panel(
                        title="Torso speed",
                        ylabel="speed (m/s)",
                        lines=(Line("speed"),),
                        references=(
                            Reference(self.desired_speed, f"desired {self.desired_speed:g} m/s"),
                        ),
                    ),
                    Panel(
                        title="Capture point ahead of the swing foot",
                        ylabel="xi - sx (m)",
                        lines=(Line("capture_lead"),),
                        references=(Reference(d.xi_lo, f"xi_lo = {d.xi_lo:g} m"),),
                    ),
                    Panel(
                        title="Swing foot over the landing plane",
                        ylabel="height (m)",
                        lines=(Line("swing_height"),),
                        references=(Reference(0.0, "landing plane"),),
                    ),
                    Panel(
                        title="Circle barriers (below 0: outside Figure 9.5's region)",
                        ylabel="h (m)",
                        lines=(
                            Line("circles", "{config}: outer h_1", index=0),
                            Line(
                                "circles",
                                "inner h_2 (dotted, same colour)",
                                index=1,
                                style="dotted",
                            ),
                        ),
                        references=(Reference(0.0, "h = 0"),),
                    ),
                ),
            ),
        )

    # ------------------------------------------------------------------ rendering
    def render(self) -> np.ndarray | None:
        """Draw the stones, the walker, this step's circles and safe interval, the foot's trail."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode= to gym.make")
            return None
        from safe_envs.rendering import Canvas

        if self._canvas is None:
            self._canvas = Canvas(
                800, 360, self.render_mode, self.metadata["render_fps"], "SteppingStones"
            )
        assert self._terrain is not None
        return _draw_walker(
            self._canvas, self.design, self._terrain, self._n_real, self._k, self._p, self._x,
            self._trail, self._landings, self.com_height,
        )  # fmt: skip


@functools.cache
def _defaults_cached() -> tuple[tuple[str, Any], ...]:
    params = inspect.signature(SteppingStonesEnv.__init__).parameters
    return tuple((k, p.default) for k, p in params.items() if k != "self")


def _defaults() -> dict[str, Any]:
    """The constructor's defaults, by name."""
    return dict(_defaults_cached())
