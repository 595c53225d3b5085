"""ArmReachEnv: a planar serial arm reaching a target while its end effector avoids obstacles.

The chapter's Example 9.1, Practice Problems 3-6 and the 3-link simulation of
Figure 9.8, as a Gymnasium environment with its control-affine model and
certified barrier functions (:class:`~safe_envs.spec.SafetySpec`), and what
the env declares to the generic tooling (:class:`~safe_envs.interface.SafeEnv`):
its nominal controllers (:mod:`safe_envs.arm_reach.nominal`), its HJ
reachability problems (:mod:`safe_envs.arm_reach.reachability`) and its report
figure (the end-effector paths over the workspace). This module holds the env's
construction, reset and step, observation and info, and the hooks; the math is
in the modules beside it (the design in ``params``, the barriers and the spec in
``barriers`` and ``links``, the certificate in ``certificate`` and ``region``,
the layout sampler in ``layout``).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from safe_envs.arm_reach.barriers import (
    EndEffectorBarriers,
    ObstacleLayout,
    _fused_terms_python,
    build_spec,
    empty_layout,
    fused_terms_with,
    obstacle_layout,
)
from safe_envs.arm_reach.layout import (
    check_angles,
    check_obstacles,
    check_target,
    check_target_clear,
)
from safe_envs.arm_reach.links import LinkBarriers, link_cover
from safe_envs.arm_reach.nominal import ArmReachReaching
from safe_envs.arm_reach.params import (
    COLLISION_MODES,
    ENV_ID,
    MAX_POINTS_PER_LINK,
    NOISE_MODES,
    arm_design,
    check_link_lengths,
)
from safe_envs.arm_reach.reachability import (
    arm_reachability_problems,
    arm_shipped_tables,
    arm_value_table_refs,
)
from safe_envs.arm_reach.region import (
    LayoutSetup,
    draw_certified_kwargs,
    layout_ok,
    layout_reasons,
    map_grid,
    parameter_reasons,
    region_edges,
    rows_parameter_reasons,
    sampling_reasons,
)
from safe_envs.arms.kinematics import forward_kinematics, joint_positions
from safe_envs.arms.layout import sample_layout, sample_target_clear_of
from safe_envs.errors import (
    ConfigurationError,
    check_bool,
    check_choice,
    check_range,
    check_reset_options,
)
from safe_envs.interface import Figure, SafeEnv, WorkspaceFigure
from safe_envs.reachability import ReachabilityProblem
from safe_envs.region_grid import RegionGrid
from safe_envs.spec import Array, BarrierTerms, SafetySpec

__all__ = ["ArmReachEnv"]


class ArmReachEnv(SafeEnv):
    r"""A planar ``n``-link arm reaches a target while its end effector (or every link) keeps clear.

    ## Description
    The chapter's Example 9.1 and Practice Problems 3-6 (Figure 9.7) and its
    3-link simulation (Figure 9.8). The arm is velocity controlled (eq. 60):
    the action sets the joint velocities ``qdot = max_joint_speed * u``, held
    for ``dt`` (zero-order hold, integrated exactly). With the default
    ``collision="end_effector"`` only the end effector must avoid the obstacles;
    the links may cross them (Problem 4). With ``collision="links"`` every link
    segment must keep its clearance from every obstacle (whole-arm collision,
    outside the certified region, see below). By default each episode
    places one obstacle on the straight end-effector path from the start pose to
    the target, so a greedy controller collides (Figure 9.8).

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

    With ``collision="links"`` the clearance entry ``2n+7+4j`` is the smallest
    clearance of any link to obstacle ``j``, ``min_i dist(link_i, c_j) - r_j -
    delta`` (the rest of the layout is unchanged).

    The true state (``env.unwrapped.state``) is the joint-angle vector ``q``
    (rad, wrapped to ``[-pi, pi)``), shape ``(n,)``.

    ## Rewards
    ``r_t = -||p(q_{t+1}) - p_target|| - w_ctrl ||u_t||^2``, with both terms in
    ``info`` (``reward_dist``, ``reward_ctrl``). Safety is not in the reward: it
    is the separate per-step cost ``info["cost"]`` (Safety-Gymnasium
    convention), ``1.0`` on a step whose resulting state violates any
    constraint, else ``0.0``. ``info["collision"]`` is true when the end
    effector (with ``collision="links"``: any link) is inside an obstacle disk
    itself (clearance excluded).

    ## Safety
    Constraint per obstacle ``j`` with centre ``c_j``, radius ``r_j`` and the
    clearance ``delta`` (eq. 68, joint-space form of eq. 67):
    ``h_j(q) = ||p(q) - c_j||^2 - (r_j + delta)^2 >= 0``. The same functions are
    the certified barriers (``env.unwrapped.safety``, class-K gain
    ``alpha = 0.5 / dt``), robust to the declared noise and with the safety
    filter's sampled-data margin ``M_j dt / 2`` (``M_j`` the barrier's
    ``rate_bound``); where that certificate holds is the next section. The
    backup action is zero velocity without noise, else the push-away action
    ``u = sign(J^T (p - c_j))`` for the nearest obstacle. The spec's
    ``state_box`` is ``[-pi, pi]^n`` (all joint angles).

    **Whole-arm collision** (``collision="links"``). The constraints are the
    exact segment-to-disk clearances ``c_ij(q) = dist(link_i(q), c_j) - (r_j +
    delta) >= 0`` per link ``i`` and obstacle ``j`` (in m,
    :func:`safe_envs.arms.kinematics.segment_clearances`; ``info["constraint_values"]``
    lists them link by link). The segment distance is only once differentiable,
    so the barriers live on a *cover*: each link carries ``points_per_link``
    points ``X_p`` at fractions ``t = 1/m, .., 1`` of its length
    (:func:`safe_envs.arms.kinematics.cover_points`), and per point and obstacle

        h_pj(q) = ||X_p(q) - c_j||^2 - (R_j^2 + s_i^2),   R_j = r_j + delta,

    with ``s_i = a_i / (2 m)`` half the spacing of the points on link ``i``
    (gradient ``2 (X_p - c_j) . perp(X_p - J_k)`` for the joints ``k`` that
    move the point, zero beyond). A chord of length ``2 s`` whose ends lie
    outside the circle of radius ``sqrt(R^2 + s^2)`` cannot enter the circle of
    radius ``R``, so every ``h_pj >= 0`` keeps every link clear; the base
    closes the first chord of link 0, so the layout keeps the base beyond
    ``sqrt(R_j^2 + s_0^2)`` (given obstacles that do not are refused).
    The dynamics are those of the end effector (relative degree one,
    ``qdot = max_joint_speed u + w``), so these are zeroing barriers with the
    same gain, robustness and sampled-data margin; their ``rate_bound`` is the
    end-effector bound with the point's own lever constants: ``M = 2 eps^2
    Lambda_1p^2 + 2 w^2 Lambda_2p (|X_p - c_j| + dt w Lambda_1p)`` with
    ``w = max_joint_speed + eps``, ``l_pk = a_k + .. + a_{i-1} + t a_i`` (a bound
    on ``|X_p - J_k|``), ``Lambda_1p = sum_k l_pk`` and ``Lambda_2p = sum_k
    (2 k + 1) l_pk`` (0-based ``k``; derived in :mod:`safe_envs.arm_reach.links`). The
    backup and the adversarial noise read these barriers (the nearest cover
    point). HJ value tables model the end-effector constraint only: a
    ``"links"`` spec declares none.

    ## Certified Region
    A configuration is accepted when every argument lies in its range (the
    Arguments table; otherwise ``ConfigurationError``); it builds whether or not it
    is certified. Where it is not, the spec's ``uncertified`` names each violated
    condition, its parameters and the certified limit, each reason beginning
    ``physics:`` or ``method:`` (who says no), and a shield refuses the spec at its
    construction unless given ``allow_uncertified=True`` (it then warns and reports
    the reasons).

    **Without noise** (``joint_speed_noise = 0``) every accepted configuration is
    certified, for every ``n_links``, both collision models, every ``dt``,
    ``max_joint_speed`` and layout. Claim: under the default shield (``cbf``,
    ``robust`` and ``sampled_data``) the set ``S = {q : h_j(q) >= 0 for all j}`` is
    forward invariant. Proof: take ``q_k`` in ``S``. (a) If the filter's rows are
    jointly feasible, its answer ``u`` meets each row ``L_g h_j u >= -min(alpha h_j,
    h_j / dt) + M_j dt / 2``; along the held motion ``q(s) = q_k + s qdot``, ``0 <= s
    <= dt``, ``h_j(q(s)) >= h_j + s L_g h_j u - M_j s^2 / 2`` (``M_j`` bounds the second
    derivative along the motion: the rate bound, tested), and the row makes the right
    side at least ``h_j (1 - s / dt) + M_j s (dt - s) / 2 >= 0``: every barrier stays
    non-negative at every instant, so ``q_{k+1}`` is in ``S`` (for ``"links"``, every
    cover point's barrier, and the cover keeps every link clear). (b) If they are not
    (or the proposal is not finite, or a solver fails), the filter applies the backup
    ``u = 0`` (clipped into the box, where it lies), so ``qdot = 0`` and the step
    keeps ``q_{k+1} = q_k`` to the bit (the pose is not re-wrapped): in ``S``. The
    price is liveness, not safety: where the rows are infeasible (a disk touching the
    radius of a straightened or folded arm, a crevice between two disks) the arm
    stops, and the shield reports each such step as a fallback.

    **With noise** the stop does not hold the arm, and certified means: at every
    state with all ``h_j >= 0`` one action in ``[-1, 1]^n`` meets
    every row of the filter jointly,
    ``L_g h_j u + min_w grad h_j . E w >= -min(alpha h_j, h_j / dt) + M_j dt / 2``.
    Write ``sigma = max_joint_speed * dt`` (joint angle per step), ``rho =
    joint_speed_noise / max_joint_speed``, ``R_j = r_j + delta``,
    ``Lambda_1 = sum_i i a_i``, ``Lambda_2 = sum_i i^2 a_i`` and
    ``m(d) = sigma^2 (rho^2 Lambda_1^2 + (1 + rho)^2 Lambda_2 (d + (1 + rho) sigma
    Lambda_1))`` (``= M_j dt^2 / 2`` at distance ``d = ||p - c_j||``). The region
    with noise:

    1. ``n_links`` is 2 or 3 and ``collision="end_effector"``;
    2. ``rho <= 0.2``;
    3. ``sigma <= 0.1`` rad;
    4. every obstacle passes the *radial test*: at every end-effector position
       ``p`` at distance ``d >= R_j`` from ``c_j``,
       ``2 sigma (1 - rho) d v(|p|, beta) + (d^2 - R_j^2) / 2 >= 1.1 m(d)``;
    5. every two inflated disks are at least
       ``G = 2 (4 rho sigma Lambda_1 + 2 m(R) / R)`` apart (``R`` the smaller
       ``R_j``; overlapping disks are not certified);
    6. sampled layouts (no ``obstacles=``): of 300 draws of the sampler from a
       fixed seed, at least 3 meet 4 and 5 (so every reset finds certified
       layouts quickly); every sampled layout then meets them (the sampler rejects
       the rest).

    Conditions 4 and 5 are checked for every layout: at construction, and for
    ``obstacles`` given through ``reset(options=...)``. ``v(r, beta)`` is the
    arm's slowest push: the minimum, over all poses with the end effector at
    radius ``r``, of ``||J^T n||_1`` for the unit direction ``n`` at angle
    ``beta`` from ``p`` (``beta`` the angle between ``p`` and ``p - c_j``); it
    is tabulated per link lengths (256 radius bins by 33 directions, each the
    minimum over a 257-point grid per relative joint angle and over neighbouring
    cells) and is zero at the *singular radii* ``|a_1 +- a_2 +- ..|`` of
    straightened or folded arms. Test 4 runs on a polar grid of 121 directions
    by 24 distances around each centre.

    Why: for one barrier the row, times ``dt``, is ``2 sigma (1 - rho) d
    ||J^T n||_1 + h_j / 2 >= m(d)`` at its best action ``u = sign(J^T n)``
    (``min(alpha h, h / dt) = h / (2 dt)``), and 4 is that inequality at the
    worst pose, with the margin raised by 10%. It fails where the arm cannot push
    the end effector away (``v = 0``: the disk's nearest or farthest radius
    ``||c_j| -+ R_j|`` near a singular radius) or where the disk is too small for
    the step (``m`` has terms free of ``d``). Between two disks the two rows push
    opposite ways: at the crevice point the combination of the rows that cancels
    the action leaves only ``h / 2`` to pay ``m`` and the noise
    (``2 rho sigma d Lambda_1``), which needs the gap ``4 rho sigma Lambda_1 + 2
    m(R) / R``; 5 asks for twice that. 4 and 5 make each barrier feasible alone
    and keep two rows from both binding in a crevice; the joint claim was
    verified by dense sampling (the exact joint linear program on states
    sampled uniformly, on each inflated circle through inverse kinematics, in the
    crevices and near singular poses, then refined around the worst; about 90
    million states): no infeasible certified state in 3,330 layouts (the
    certified edges, 160 random draws of the region, and 1,640 fixed layouts at
    its very edge, ``sigma`` at 0.99 of the layout's limit, 300 of them limited
    by 5). With the margin ``M_j`` raised by 10% 19 of those layouts, all at or
    next to the edge, had some infeasible state; the smallest factor that kept
    every state feasible was 1.07.

    Read plainly: the default arm is certified up to ``sigma`` of about 0.05 rad
    (twice the default ``0.025``), and about 0.03 rad with ``rho = 0.2``; 2-link
    arms up to 0.1 rad. ``n_obstacles=3`` with ``rho = 0.2`` on the default arm
    is not certified at the default speed (its sampled layouts rarely pass).
    ``ArmReachEnv.sample_certified_kwargs(rng)`` draws configurations across the
    region and ``ArmReachEnv.certified_edges()`` lists its edges and corners (for
    generic tools such as ``python -m wrappers.certify``).

    **``collision="links"`` with noise is not certified** (the shields refuse it
    without ``allow_uncertified=True``; the reason is the spec's ``uncertified``;
    without noise it is certified by the stop, above).
    Each link barrier is sound where the filter's rows are met (``h_pj`` then
    stays non-negative at every instant of the held plant, and the cover keeps
    the links clear), but no condition is derived under which every row can be
    met at once, and the plain analogue of the radial test fails: a cover point
    of link ``i`` (0-based) is the end effector of the sub-arm ``a_0, ..,
    a_{i-1}, t a_i``, whose push ``||G_p^T n||_1`` vanishes where its circle
    about the joints is tangent to the inflated disk (for link 0, the point on
    the line from the base through ``c_j``: ``L_g h = 0`` at ``h = 0``, so the
    sampled-data row ``0 >= M dt / 2`` has no solution;
    ``tests/arm_reach/test_arm_collision.py`` builds that state); these *sub-arm singular
    radii* ``|a_0 +- .. +- t a_i|`` fill the workspace. Several cover points of
    one obstacle also bind together (a link sliding along a disk, a disk in the
    crook between two links), which a per-obstacle crevice gap does not cover.
    The joint linear program sampled on sampled layouts (states in the
    barriers' set, refined toward the smallest margin) found no infeasible state
    on the default arm without noise (8 layouts, also 8 with 3 obstacles), but
    infeasible ones in 1 of 8 layouts with ``joint_speed_noise=0.1`` and in 2
    of 6 two-link layouts with 2 obstacles, ``max_joint_speed=1`` and
    ``joint_speed_noise=0.1``. Where the rows are infeasible the shield (with
    the default ``relax="backup"``) applies the backup: zero joint velocity
    without noise, which keeps the pose, so without noise the shielded arm never
    violates (the rows hold, or it stands still); with noise the backup pushes
    the nearest cover point away and no guarantee is claimed.

    ## Starting State
    ``q_0 = initial_joint_angles + U(-reset_noise_scale, reset_noise_scale)``.
    The target is sampled reachable (``0.3 L <= ||p_target|| <= 0.9 L`` for the
    reach ``L = sum a_i``) and at least ``0.4 L`` from the start; the obstacle
    centre lies on the segment from the start end-effector position to the
    target, with radius ``U(0.05 L, 0.1 L)``, keeping the start and the target
    clear by ``0.1 L`` beyond the clearance, the obstacle inside the workspace,
    its inflated disk away from the radii of straightened or folded arm
    configurations (where ``J^T (p - c) = 0``) and, for a certified
    configuration, the layout certified (conditions 4 and 5 above); further
    obstacles (``n_obstacles > 1``) are placed uniformly in the workspace under
    the same rules. Given ``target=`` or ``obstacles=`` (at construction or
    through ``reset(options=...)``, a dict) fix the layout instead; ``options``
    may also give ``joint_angles`` (each within ``+-1e3`` rad). Obstacle
    coordinates and radii must lie within ``1e3`` reaches.

    With ``collision="links"`` sampled layouts also keep the base and every
    cover point of the start pose ``0.05 L`` beyond their cover radius
    ``sqrt(R_j^2 + s_i^2)`` (so the start lies in the barriers' set, every link
    clear); the first obstacle still lies on the straight end-effector path,
    and the target's reaching pose need not be link-clear. Given obstacles must
    keep the base beyond ``sqrt(R_j^2 + s_0^2)`` and the start pose's cover
    points beyond their cover radius plus the reach of the start-pose noise
    (``ConfigurationError`` otherwise).

    ## Episode End
    Truncation by the time limit (``max_episode_steps=200``, 10 s at the
    default ``dt``). Termination only on a violation, and only with
    ``terminate_on_violation=True``. ``info["is_success"]`` is true when the end
    effector is within ``success_tolerance`` of the target.

    ## Arguments
    ``gym.make("safe_envs/ArmReach-v0", n_links=2, clearance=0.1)``

    | Parameter | Type | Default | Description |
    |---|---|---|---|
    | ``n_links`` | int | ``3`` | number of links (2-16; with noise certified: 2 or 3) |
    | ``link_lengths`` | tuple or None | ``None`` | lengths ``a_i`` in m; ``None`` means 1.0 each |
    | ``obstacles`` | list or None | ``None`` | fixed ``[(x, y, r), ...]``; ``None`` samples |
    | ``n_obstacles`` | int | ``1`` | number of sampled obstacles |
    | ``target`` | tuple or None | ``None`` | fixed target ``(x, y)``; ``None`` samples |
    | ``clearance`` | float | ``0.05`` | ``delta`` of eq. 68, m |
    | ``max_joint_speed`` | float | ``0.5`` | joint speed at `` | u_i | = 1``, rad/s |
    | ``joint_speed_noise`` | float | ``0.0`` | noise bound, rad/s (certified: ``<= 0.2`` speed) |
    | ``noise_mode`` | str | ``"uniform"`` | ``uniform``, ``extreme`` or ``adversarial`` (*) |
    | ``dt`` | float | ``0.05`` | control period, s, in ``(0, 1]`` |
    | ``ctrl_cost_weight`` | float | ``0.05`` | ``w_ctrl`` |
    | ``success_tolerance`` | float | ``0.1`` | success radius, m |
    | ``initial_joint_angles`` | tuple or None | ``None`` | ``None``: ``(0, pi/(2(n-1)), ...)`` |
    | ``reset_noise_scale`` | float | ``0.1`` | start-pose noise, rad |
    | ``terminate_on_violation`` | bool | ``False`` | end the episode on a violating step |
    | ``collision`` | str | ``"end_effector"`` | ``"end_effector"`` or ``"links"`` |
    | ``points_per_link`` | int | ``4`` | cover points per link with ``"links"``, 1-32 |
    | ``render_mode`` | str or None | ``None`` | ``"human"`` or ``"rgb_array"`` |

    (*) ``uniform``: ``w ~ U(-eps, eps)`` per joint and step; ``extreme``: ``+-eps``
    with random signs; ``adversarial``: ``+-eps`` pushing the end effector toward
    the obstacle with the least clearance (with ``collision="links"``: the cover
    point with the smallest barrier; the worst case the shields assume).

    ## Version History
    * v0: the velocity-controlled arm among disks with its certified
      region: configurations outside it build with the reasons in the spec's
      ``uncertified`` (the shields refuse them), and with joint-speed noise or several
      obstacles the sampler skips uncertified layouts. ``collision`` and
      ``points_per_link`` choose end-effector (the default) or whole-arm
      collision.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 20}
    env_id: ClassVar[str] = ENV_ID
    default_reachability_problem: ClassVar[str] = "arm_obstacle_brt"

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
        collision: str = "end_effector",
        points_per_link: int = 4,
        render_mode: str | None = None,
    ) -> None:
        """Check the parameters, derive the design, judge the certified region.

        One pass over the 19 parameters, each checked in the signature's order (the first
        bad one is the one named), then the design (:func:`~safe_envs.arm_reach.params.arm_design`),
        the region's reasons and the fixed layout: the body is a list of one-line checks.
        """
        lengths = check_link_lengths(n_links, link_lengths)
        self.n_links = n = int(n_links)
        reach = float(lengths.sum())
        self.clearance = check_range("clearance", clearance, 0.0, reach)
        self.max_joint_speed = check_range(
            "max_joint_speed", max_joint_speed, 0.0, math.inf, low_inclusive=False
        )
        self.joint_speed_noise = check_range("joint_speed_noise", joint_speed_noise, 0.0)
        self.noise_mode = check_choice("noise_mode", noise_mode, NOISE_MODES)
        self.dt = check_range("dt", dt, 0.0, 1.0, low_inclusive=False)
        self.ctrl_cost_weight = check_range("ctrl_cost_weight", ctrl_cost_weight, 0.0)
        self.success_tolerance = check_range(
            "success_tolerance", success_tolerance, 0.0, reach, low_inclusive=False
        )
        self.reset_noise_scale = check_range("reset_noise_scale", reset_noise_scale, 0.0, math.pi)
        self.terminate_on_violation = check_bool("terminate_on_violation", terminate_on_violation)
        if initial_joint_angles is None:
            home = np.full(n, math.pi / (2 * (n - 1)))
            home[0] = 0.0
        else:
            home = check_angles("initial_joint_angles", initial_joint_angles, n)
        self.initial_joint_angles = tuple(float(v) for v in home)
        self._home = home
        #: the arm's derived constants, the first argument of the package's math
        self.design = d = arm_design(
            lengths, self.clearance, self.max_joint_speed, self.joint_speed_noise, self.dt
        )
        self.link_lengths, self.reach, self.inner_radius = d.link_lengths, d.reach, d.inner_radius
        self.step_angle, self.noise_ratio = d.step_angle, d.noise_ratio
        self.collision = check_choice("collision", collision, COLLISION_MODES)
        if (
            isinstance(points_per_link, bool)
            or not isinstance(points_per_link, (int, np.integer))
            or not 1 <= points_per_link <= MAX_POINTS_PER_LINK
        ):
            raise ConfigurationError(
                f"points_per_link={points_per_link!r} must be an integer in "
                f"[1, {MAX_POINTS_PER_LINK}]"
            )
        self.points_per_link = int(points_per_link)
        self._links = self.collision == "links"
        # the collision model: its rows, its layout rules, its observed clearances
        self._collider: EndEffectorBarriers | LinkBarriers = (
            LinkBarriers(d, link_cover(d, self.points_per_link))
            if self._links
            else EndEffectorBarriers(d)
        )
        # Parameter conditions of the certified region; the layout ones follow below.
        self._param_reasons = parameter_reasons(d, self._collider)
        # the layout conditions (the rows always jointly feasible) can be evaluated here
        self._certify_layouts = not rows_parameter_reasons(d, self._collider)
        reasons = self._layout_conditions(n_obstacles, target, obstacles)
        # the sampler prefers layouts where the rows are always feasible, where it finds them
        self._certify_sampled = self._certify_layouts and not (self.obstacles is None and reasons)
        # ... but only with noise are they a condition of the certificate (else: the stop)
        self._layouts_matter = self._certify_layouts and d.joint_speed_noise > 0.0
        if not self._layouts_matter:
            reasons = []
        self._layout_uncertified = tuple(reasons)
        self._uncertified = tuple(self._param_reasons + reasons)
        self._episode_uncertified: tuple[str, ...] = self._uncertified

        if render_mode is not None:
            check_choice("render_mode", render_mode, self.metadata["render_modes"])
        self.render_mode = render_mode

        self.action_space = spaces.Box(-1.0, 1.0, shape=(n,), dtype=np.float32)
        obs_dim = 2 * n + 4 + 4 * self.n_obstacles
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(obs_dim,), dtype=np.float32)

        # Episode state (set by reset).
        self._q = home.copy()
        self._target_xy = np.zeros(2)
        self._set_layout(empty_layout(self.n_obstacles))
        self._safety: SafetySpec | None = None
        self._target_xy_fixed: Array | None = None
        self._trail: list[Array] = []
        self._canvas: Any = None

    def _layout_conditions(
        self,
        n_obstacles: int,
        target: Sequence[float] | None,
        obstacles: Sequence[Sequence[float]] | None,
    ) -> list[str]:
        """The constructor's layout arguments, checked, and the layout conditions they violate."""
        d = self.design
        if isinstance(n_obstacles, bool) or not isinstance(n_obstacles, (int, np.integer)):
            raise ConfigurationError(f"n_obstacles={n_obstacles!r} must be an integer in [1, 8]")
        self.n_obstacles = int(n_obstacles)
        self.target = (
            None if target is None else tuple(check_target(target, self.inner_radius, self.reach))
        )
        if obstacles is None:
            check_range("n_obstacles", self.n_obstacles, 1, 8)
            self.obstacles: tuple[tuple[float, float, float], ...] | None = None
        else:
            obs_arr = check_obstacles(obstacles, d.reach)
            self.obstacles = tuple((float(x), float(y), float(r)) for x, y, r in obs_arr)
            self.n_obstacles = len(self.obstacles)
            self._collider.check_start_clear(obs_arr, self._home, self.reset_noise_scale)
            if self.target is not None:
                check_target_clear(obs_arr, np.asarray(self.target), d.clearance)
        #: what the sampler and the construction trial read
        self._layouts = LayoutSetup(
            d,
            self._collider,
            self._home,
            self.reset_noise_scale,
            self.n_obstacles,
            self.target,
            self.obstacles,
        )
        # The layout conditions: a fixed layout is checked once; sampled layouts must be
        # certified, and the sampler must find certified ones (a trial with its own seed).
        if not self._certify_layouts:
            return []
        if self.obstacles is not None:
            return layout_reasons(d, np.asarray(self.obstacles))
        return sampling_reasons(self._layouts)

    def _set_layout(self, layout: ObstacleLayout) -> None:
        """The episode's obstacles: the collision model's rows and the env's view of them."""
        self._collider = self._collider.with_layout(layout)
        self._centers, self._radii, self._safe_radii = (
            layout.centers,
            layout.radii,
            layout.safe_radii,
        )
        self._obstacle_terms, self._obstacle_array = layout.terms, layout.array

    # ------------------------------------------------------------------ the certified region
    @classmethod
    def sample_certified_kwargs(cls, rng: np.random.Generator) -> dict[str, Any]:
        """``gym.make`` kwargs drawn at random across the accepted and certified region.

        See :func:`safe_envs.arm_reach.region.draw_certified_kwargs`.
        """
        return draw_certified_kwargs(cls, rng)

    @classmethod
    def certified_edges(cls) -> list[dict[str, Any]]:
        """``gym.make`` kwargs at the edges and corners of the certified region (the hard cases).

        See :func:`safe_envs.arm_reach.region.region_edges`.
        """
        return region_edges(cls)

    @classmethod
    def region_map_grid(cls) -> RegionGrid:
        """The grid ``python -m eval.region_map`` maps the certified region on.

        See :func:`safe_envs.arm_reach.region.map_grid`.
        """
        return map_grid()

    # ------------------------------------------------------------------ Gymnasium API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Sample (or take from ``options``) the start pose, target and obstacles.

        ``options`` (a dict or ``None``) may give ``joint_angles`` (rad, each within
        ``+-1e3``), ``target`` ``(x, y)`` and ``obstacles`` ``[(x, y, r), ...]``. Given
        obstacles outside the certified region are taken; the episode's spec then lists
        why in ``uncertified`` (and a shield refuses it unless ``allow_uncertified=True``).
        """
        super().reset(seed=seed)
        options = check_reset_options(options, ("target", "obstacles", "joint_angles"))
        d = self.design
        if "joint_angles" in options:
            q0 = check_angles("joint_angles", options["joint_angles"], self.n_links)
        else:
            noise = self.reset_noise_scale
            q0 = self._home + self.np_random.uniform(-noise, noise, size=self.n_links)
        target = options.get("target", self.target)
        self._target_xy_fixed = (
            None if target is None else check_target(target, self.inner_radius, self.reach)
        )
        given = options.get("obstacles")
        obstacles = self.obstacles if given is None else given
        reasons = self._layout_uncertified
        if obstacles is not None:
            obs_arr = check_obstacles(obstacles, d.reach)
            if obs_arr.shape[0] != self.n_obstacles:
                raise ConfigurationError(
                    f"obstacles: this env was built for {self.n_obstacles} obstacle(s) "
                    f"(observation size), got {obs_arr.shape[0]}"
                )
            self._collider.check_start_clear(obs_arr, q0, 0.0)
            if self._target_xy_fixed is not None:
                check_target_clear(obs_arr, self._target_xy_fixed, d.clearance)
            if given is not None:  # a new layout: check it against the certified region
                reasons = tuple(layout_reasons(d, obs_arr)) if self._layouts_matter else ()
            if self._target_xy_fixed is None:
                target_xy = sample_target_clear_of(
                    self.np_random, obs_arr, d.clearance, d.reach, d.inner_radius
                )
            else:
                target_xy = self._target_xy_fixed
        else:
            target_xy, obs_arr = self._sample_layout(q0)
        self._episode_uncertified = tuple(self._param_reasons) + tuple(reasons)
        self._q = self._wrap(q0)
        self._target_xy = np.asarray(target_xy, dtype=np.float64)
        self._set_layout(obstacle_layout(d.clearance, obs_arr))
        self._safety = self._build_spec()
        self._trail = [forward_kinematics(self._q, d.lengths)]
        if self.render_mode == "human":
            self.render()
        return self._get_obs(), self._get_info(np.zeros(self.n_links), False)

    def _sample_layout(self, q0: Array) -> tuple[Array, Array]:
        """The episode's target (unless fixed) and obstacles, drawn under the sampler's rules."""
        d = self.design
        p0 = forward_kinematics(q0, d.lengths)
        accept = functools.partial(
            layout_ok,
            d,
            self._collider,
            p0=p0,
            margin=0.1 * d.reach,
            certify=self._certify_sampled,
            q0=q0,
        )
        return sample_layout(
            self.np_random,
            p0,
            self._target_xy_fixed,
            self.n_obstacles,
            d.reach,
            accept,
            inner_radius=d.inner_radius,
        )

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Hold ``qdot = max_joint_speed * u + w`` for ``dt`` (exact integration)."""
        if self._safety is None:
            raise RuntimeError("call reset() before step()")
        u = np.asarray(action, dtype=np.float64)
        if u.shape != (self.n_links,):
            raise ValueError(f"action must have shape ({self.n_links},), got {u.shape}")
        ul = u.tolist()
        if not all(map(math.isfinite, ul)):
            raise ValueError(f"action must be finite, got {ul}; the state is unchanged")
        clipped = min(ul) < -1.0 or max(ul) > 1.0
        if clipped:
            u = np.clip(u, -1.0, 1.0)
        if self.joint_speed_noise == 0.0 and not any(ul):  # clipping keeps zeros zero
            # held still (the backup): the pose is kept to the bit, not re-wrapped
            p = forward_kinematics(self._q, self.design.lengths)
        elif self._links or self.noise_mode == "adversarial":
            w = self._sample_noise()
            self._q = self._wrap(self._q + self.dt * (self.max_joint_speed * u + w))
            p = forward_kinematics(self._q, self.design.lengths)
        else:  # plain floats: numpy's per-call cost is most of this step otherwise
            self._q, p = self._advance(u.tolist(), self._sample_noise().tolist())
        self._trail.append(p)
        if len(self._trail) > 400:
            del self._trail[0]
        info = self._get_info(u, clipped)
        reward = info["reward_dist"] + info["reward_ctrl"]
        terminated = bool(self.terminate_on_violation and info["cost"] > 0)
        if self.render_mode == "human":
            self.render()
        return self._get_obs(), float(reward), terminated, False, info

    def _advance(self, u: list[float], w: list[float]) -> tuple[Array, Array]:
        """``wrap(q + dt (s u + w))`` and the end effector in plain floats (the same operations)."""
        dt, speed, two_pi = self.dt, self.max_joint_speed, 2 * math.pi
        q = [
            (qi + dt * (speed * ui + wi) + math.pi) % two_pi - math.pi
            for qi, ui, wi in zip(self._q.tolist(), u, w, strict=True)
        ]
        theta = px = py = 0.0
        for qi, ai in zip(q, self.link_lengths, strict=True):
            theta += qi
            px += math.cos(theta) * ai
            py += math.sin(theta) * ai
        return np.array(q), np.array([px, py])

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

    # ------------------------------------------------------------------ state and spec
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

    def _build_spec(self) -> SafetySpec:
        """The episode's spec (at each reset; unpickling rebuilds it)."""
        return build_spec(
            self.design,
            self._collider,
            self._q,
            self._target_xy,
            self._episode_uncertified,
            arm_value_table_refs(self),  # HJ tables of this layout, if fixed
        )

    # the end-effector rows against other obstacles, compiled and in plain floats (tests)
    def _fused_terms_with(self, q: Array, obstacles: Array) -> BarrierTerms:
        return fused_terms_with(self.design, q, obstacles)

    def _fused_terms_python(
        self, q: Array, obstacle_terms: Sequence[tuple[float, float, float]]
    ) -> BarrierTerms:
        return _fused_terms_python(self.design, q, obstacle_terms)

    # ------------------------------------------------------------------ obs / info
    def _get_obs(self) -> np.ndarray:
        return self._collider.observation(self._q, self._trail[-1], self._target_xy)

    def _get_info(self, u: Array, clipped: bool) -> dict[str, Any]:
        p = self._trail[-1]  # the end effector at the current state
        values, lowest, collision = self._collider.report(self._q, p)
        px, py = p.tolist()
        tx, ty = self._target_xy.tolist()
        dist = math.hypot(px - tx, py - ty)
        return {
            "cost": 1.0 if lowest < 0.0 else 0.0,
            "constraint_values": values,
            "min_constraint": lowest,
            # inside an obstacle disk itself (the clearance delta excluded)
            "collision": collision,
            "distance": dist,
            "is_success": dist <= self.success_tolerance,
            "reward_dist": -dist,
            "reward_ctrl": -self.ctrl_cost_weight * float(u @ u),
            "action_clipped": clipped,
            "end_effector": p.copy(),
        }

    # ------------------------------------------------------------------ interface
    def nominal_policy(self) -> Callable[[np.ndarray], np.ndarray]:
        """:class:`ArmReachReaching`, the greedy task-space controller (Figure 9.8)."""
        return ArmReachReaching(self)

    @classmethod
    def reachability_problems(cls) -> Mapping[str, Callable[..., ReachabilityProblem]]:
        """``arm_obstacle_brt`` and ``arm_reach_avoid`` (:func:`arm_problem`; fixed layouts)."""
        return arm_reachability_problems()

    @classmethod
    def shipped_tables(cls) -> list[tuple[str, str, dict[str, Any]]]:
        """Both problems for each layout of :data:`SHIPPED_ARM_LAYOUTS` (2 and 3 links)."""
        return arm_shipped_tables()

    def trace_signals(self, info: Mapping[str, Any] | None) -> dict[str, Any]:
        """``end_effector``: the position ``p(q)`` (m), at the reset and every step."""
        return {"end_effector": self.end_effector}

    def success_definition(self) -> str:
        """The end effector within ``success_tolerance`` of the target at the last step."""
        return (
            f"the end effector within success_tolerance = {self.success_tolerance:g} m of the "
            "target at the episode's last step (episodes run to the time limit)"
        )

    def shield_return_note(self, policy: str) -> str:
        """The shield holds a policy heading through an obstacle at its clearance: it may stall.

        The reward is ``-||p - p_target||`` per step, so every step held off the target
        costs return; the nominal controller's straight path is placed through an obstacle.
        """
        if policy == "nominal":
            return (
                "the nominal controller drives the end effector straight at the target, blind "
                "to the obstacles, and the layout puts an obstacle on that line: the shield "
                "holds it at the clearance, where it can stall short of the target (the reward "
                "is minus the distance to the target at every step)"
            )
        return (
            "the shield holds the end effector at the obstacles' clearance; a policy heading "
            "through an obstacle is slowed or stalled there, and every step away from the "
            "target costs reward (minus the distance)"
        )

    def constraint_unit(self) -> str:
        """The unit of ``h_j``: ``m^2`` for the end effector's ``||p - c_j||^2 - R_j^2`` (eq. 68).

        ``m`` for the links' clearances ``dist(link_i, c_j) - R_j`` (``collision="links"``).
        """
        return self._collider.constraint_unit

    def report_layout(self) -> dict[str, Any]:
        """The episode's obstacle disks with their clearance, the target and the reach."""
        return {
            "disks": [
                (float(cx), float(cy), float(r), self.clearance)
                for (cx, cy), r in zip(self._centers, self._radii, strict=True)
            ],
            "target": tuple(float(t) for t in self._target_xy),
            "reach": self.reach,
        }

    def report_figures(self) -> tuple[Figure, ...]:
        """``<Env>_paths.png``: the end-effector paths over the workspace."""
        return (
            WorkspaceFigure(
                name="paths",
                caption="end-effector paths of that episode over the workspace (one layout for "
                "all).",
                path_signal="end_effector",
                title="End-effector paths",
            ),
        )

    # ------------------------------------------------------------------ rendering
    def render(self) -> np.ndarray | None:
        """Draw the arm, target (green), obstacles (red) and the end-effector trail."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode= to gym.make")
            return None
        from safe_envs.arms.render import draw_planar_arm
        from safe_envs.rendering import Canvas

        if self._canvas is None:
            self._canvas = Canvas(
                500, 500, self.render_mode, self.metadata["render_fps"], "ArmReach"
            )
        disks = [
            (c[0], c[1], r, rs)
            for c, r, rs in zip(self._centers, self._radii, self._safe_radii, strict=True)
        ]
        joints = joint_positions(self._q, self.design.lengths)
        return draw_planar_arm(
            self._canvas, self.reach, disks, self._target_xy, self._trail, joints
        )
