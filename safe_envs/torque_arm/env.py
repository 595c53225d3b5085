"""TorqueArmReachEnv: a torque-controlled planar arm (chapter eq. 9.2) whose links avoid obstacles.

The env itself: its parameters, reset and step, the spec it builds each episode and the
hooks the reports read. The math lives beside it as free functions of the design
(:mod:`~safe_envs.torque_arm.design`) and the state: the rows in
:mod:`~safe_envs.torque_arm.barriers`, the backup in :mod:`~safe_envs.torque_arm.backup`,
the certified region in :mod:`~safe_envs.torque_arm.region`, the layouts in
:mod:`~safe_envs.torque_arm.layout`, the observation and infos in
:mod:`~safe_envs.torque_arm.observe`.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces

from safe_envs.arms.kinematics import forward_kinematics, joint_positions
from safe_envs.arms.layout import sample_layout, sample_target_clear_of
from safe_envs.errors import (
    ConfigurationError,
    check_bool,
    check_choice,
    check_range,
    check_reset_options,
)
from safe_envs.interface import SafeEnv, SignalFigure, WorkspaceFigure
from safe_envs.region_grid import RegionGrid
from safe_envs.spec import Array, BarrierTerms, Lyapunov, SafetySpec
from safe_envs.torque_arm.backup import _braking_torque, _retreat_velocity
from safe_envs.torque_arm.barriers import (
    _as_barriers,
    _clearances,
    _constraint_grad,
    _disturbance,
    _flat_terms,
    _kernel_args,
    _Obstacles,
    _obstacles,
    _rate_bounds,
    _reach_clf,
    _reach_clf_grad,
    _remembered,
    _row_count,
    _row_names,
    _split_terms,
    _stacked_barriers,
    _stacked_constraints,
    _state_box,
)
from safe_envs.torque_arm.design import torque_arm_design
from safe_envs.torque_arm.dynamics import (
    _drift_of,
    _input_matrix_of,
    _random_torque_noise,
    _wrap,
)
from safe_envs.torque_arm.layout import _layout_accepted
from safe_envs.torque_arm.nominal import ComputedTorqueReaching
from safe_envs.torque_arm.observe import (
    _constraint_margins,
    _link_clearances,
    _observation,
    _report_figures,
    _return_note,
    _step_kernel,
    _success_text,
)
from safe_envs.torque_arm.params import (
    COLLISION_MODES,
    MASS_MODELS,
    MAX_SUBSTEP,
    NOISE_MODES,
    _check_angles,
    _check_count,
    _check_obstacles,
    _check_target,
    _defaults_for,
    _per_link,
)
from safe_envs.torque_arm.region import (
    _certification_plant,
    _certification_states,
    _certified_edges,
    _layout_reasons,
    _map_grid,
    _parameter_reasons,
    _sample_certified_kwargs,
    _start_certified,
)

__all__ = ["TorqueArmReachEnv"]


class TorqueArmReachEnv(SafeEnv):
    r"""A torque-controlled planar ``n``-link arm reaches a target; its links avoid obstacles.

    ## Description
    The manipulator of the chapter's eq. 9.2, ``M(q) qdd + C(q, qd) qd + N(q) =
    tau`` (:class:`ArmDynamics`: rods or point masses, viscous joint friction,
    optional gravity in the plane, the motors' reflected inertia), with torque
    limits ``|tau_i| <= max_torque_i``, joint-speed limits ``|qd_i| <=
    max_joint_speed`` and angle limits ``|q_i| <= joint_limit`` on the relative
    joints. The action is held for ``dt`` (zero-order hold) and integrated with
    RK4 in sub-steps of at most 5 ms (within 1e-9 of scipy's DOP853 at 1e-12 per
    step, tested). The nominal controller (:meth:`nominal_policy`) is
    :class:`ComputedTorqueReaching` on a route planned around the obstacle disks
    (grazing the constraints; it needs the shield); :class:`ClfReaching`
    (Sontag's formula) and ``ComputedTorqueReaching(route=False)`` are blind to
    the obstacles. With
    ``collision="links"`` (the default) every link segment must keep its
    clearance from every obstacle; with ``"end_effector"`` only the tip (the
    chapter's simplification, Problem 4). Targets and layouts follow ArmReach:
    one obstacle on the straight end-effector path to the target, so a greedy
    controller collides.

    ## Action Space
    ``Box(-1, 1, (n_links,), float32)``: joint torques as fractions of ``max_torque``.
    An action outside the box is clipped (``info["action_clipped"]``); a
    non-finite action raises ``ValueError`` and leaves the state unchanged.

    ## Observation Space
    ``Box(-inf, inf, (3 n + 4 + 4 k,), float32)`` for ``n`` links and ``k`` obstacles:

    | Index          | Observation                                              | Unit |
    |----------------|----------------------------------------------------------|------|
    | 0 .. n-1       | ``cos(q_i)`` (relative joint angles)                      | -    |
    | n .. 2n-1      | ``sin(q_i)``                                             | -    |
    | 2n .. 3n-1     | ``qd_i / max_joint_speed_i``                              | -    |
    | 3n, 3n+1       | target ``(x, y)``                                        | m    |
    | 3n+2, 3n+3     | end effector minus target ``p - p_target``                | m    |
    | 3n+4+4j .. +1  | obstacle ``j`` centre minus end effector                  | m    |
    | 3n+6+4j        | obstacle ``j`` radius                                     | m    |
    | 3n+7+4j        | obstacle ``j`` clearance of the closest link (or the tip) | m    |

    The true state (``env.unwrapped.state``) is ``(q_1..q_n, qd_1..qd_n)``
    (rad, angles wrapped to ``[-pi, pi)``; rad/s), shape ``(2 n,)``.

    ## Rewards
    ``r_t = -||p - p_target|| - w_ctrl ||u_t||^2`` (terms in ``info`` as
    ``reward_dist``, ``reward_ctrl``), like ArmReach. ``info["cost"]`` is
    ``1.0`` on a step whose resulting state violates a constraint: a link (or
    the tip) within ``r_j + clearance`` of an obstacle centre, a joint faster
    than its speed limit, or a joint beyond its angle limit.
    ``info["collision"]`` is true when a link enters an obstacle disk itself.

    ## Safety
    Constraints (what ``info["cost"]`` charges): ``c_ij(q) = dist(link_i(q),
    C_j) - (r_j + delta) >= 0``, the exact segment-to-disk distance
    (:func:`safe_envs.arms.kinematics.segment_clearances`; only the tip with
    ``"end_effector"``), the joint-speed limits ``V_k -+ qd_k >= 0`` and the
    joint-angle limits ``joint_limit -+ q_i >= 0`` of the relative joints
    ``i >= 2`` (a folded arm's links would lie on each other, and there no
    joint moves the tip away from an obstacle: the barrier rows lose their
    authority).

    Under torque a position constraint has relative degree two (``L_g c =
    0``): the plain position barrier gives the QP nothing to act on and the
    shields refuse it. The certified barriers are **high-order CBFs** (Xiao and
    Belta 2019; the exponential CBF of Nguyen and Sreenath 2016) on a cover of
    each link by ``points_per_link`` points ``X_p`` (the segment distance is only
    once differentiable: its Hessian jumps where the closest point leaves the
    segment's interior, and a high-order barrier differentiates twice):

        psi_pj(q, qd) = dc_pj/dt + k c_pj = grad c_pj(q) . qd + k c_pj(q),
        c_pj(q) = ||X_p(q) - C_j|| - sqrt(R_j^2 + s_i^2),

    with ``R_j = r_j + delta``, ``s_i = a_i / (2 points_per_link)`` half the
    spacing of the points on link ``i`` and the gain ``k`` (``barrier_gain``),
    plus the speed barriers ``V_k -+ qd_k`` themselves and the high-order
    barriers ``-+qd_i + k (joint_limit -+ q_i)`` of the angle limits. The argument:

    1. *Cover.* A chord of length ``2 s`` whose ends keep ``sqrt(R^2 + s^2)``
       from a centre cannot come within ``R`` of it, so ``c_pj >= 0`` for every
       point implies ``c_ij >= 0`` for the link.
    2. *Invariance.* ``psi >= 0`` is ``dc/dt >= -k c``, so ``c(t) >= c(0)
       e^{-k t} >= 0`` while ``psi`` stays non-negative. The certified set is
       ``S = {c_pj >= 0, psi_pj >= 0, |qd_k| <= V_k}`` (the constraints hold
       ``c``; ``{psi >= 0}`` alone is not inside them). The shield keeps every
       ``psi`` non-negative at every instant of the held plant with the
       sampled-data margin ``M dt / 2`` (``rate_bound``): ``M`` bounds
       ``d/ds dpsi/ds`` over one period from kinematic bounds on the point's
       speed, acceleration and jerk (``|d^3 ||X - C|| / ds^3| <= |X'''| + 3 |X'|
       |X''| / d + 3 |X'|^3 / d^2``, ``|d^2 ||X - C|| / ds^2| <= |X''| + |X'|^2 /
       d``) with joint speeds up to ``|qd| + A dt``, the largest joint
       acceleration ``A`` over every torque of the spec's action box and noise (an
       analytic bound, :mod:`~safe_envs.torque_arm.bounds`, item 5), and the jerk
       of the held-torque dynamics (sampled per speed cap, raised by 25%).
    3. *Gains certified for the limits.* On ``psi = 0`` the arm approaches at ``dc/dt = -k c``;
       stopping that approach must stay within what the torques can brake. The braking law
       ``qdd_k = -sat(qd_k / 0.1 s, b)`` (the spec's ``backup``; with torque noise it brakes
       like this toward a small retreat velocity, step 4, its ``|qdd_k| <= b`` all the same)
       needs ``tau = M(q) qdd + C qd + N + D qd``, at most ``sum_k |M_ik| b + bias_i(V)`` on
       joint ``i``; ``b`` is 0.9 of the largest value that keeps this plus the noise within
       the action box's ``s max_torque_i`` at every pose and speed (the analytic bounds of
       :mod:`~safe_envs.torque_arm.bounds`: the mass rows exact, the bias), and the
       certified gains are ``k <= b / (2 V)`` (default ``b / (4 V)``). A larger gain demands
       decelerations the motors do not have near obstacles, and the arm collides
       (``tests/torque_arm/test_torque_arm.py`` shows it). This bounds the continuous-time
       approach only: it leaves out the sampled-data margin ``M dt / 2`` every row adds and
       the centripetal term ``nu . (dG/dt) qd`` of ``d2c/dt2`` (its curvature term
       ``(|X'|^2 - (nu . X')^2) / d`` is non-negative).
    4. *Rows feasible, or the backup brings the state back.* Joint feasibility of
       the rows is not certified everywhere, and cannot be: at a singular contact
       (a cover point at the end of a straight sub-chain, at rest, touching an
       obstacle whose centre lies on that line beyond it) ``L_g psi = 0`` and
       ``L_f psi = 0``, so the row asks ``0 >= M dt / 2 > 0`` for every gain,
       period and torque limit, although the plant is safe there (``c`` has a
       local minimum: at rest ``nu . G = 0`` and ``dG/dt = 0``, ``psi`` is flat
       to third order; any two-sided Taylor bound fails). Elsewhere the margin
       ``M dt / 2`` is what the torques fail to cover near such poses, at high
       joint speeds or near an angle limit. Without noise the backup
       (:meth:`braking_torque`) is the braking law, and from rest it holds the arm
       still (``tau = N(q)``): every resting state is a fixed point. With torque noise
       it steers: ``qdd_k = -sat((qd_k - v_k(q)) / 0.1 s, b)``, braking toward
       the retreat velocity ``v(q)`` (:meth:`retreat_velocity`: at most ``0.1 V`` per
       joint, along the damped weighted least-squares direction that raises every
       cover-point clearance ``c_pj`` within 0.1 m and every joint-angle room within
       0.2 rad of its limit; zero away from them; projected so that at ``qd = v``
       every high-order barrier keeps at least half of its ``k c``: retreating from one
       constraint never drives another ``psi`` negative). Its accelerations stay within
       ``b``, so its torques are within the budget of step 3 (and clipped to the
       action box); with ``v = 0`` it is the braking law. Braking only damps the
       speed: under persistent noise it has no restoring term, and at resting
       contacts where gravity and ``M dt / 2`` make the rows infeasible the arm
       would drift without ever handing over; the retreat moves it to where the
       rows are feasible. What is checked instead of feasibility everywhere
       (``python -m wrappers.certify``, ``--hard N`` adds
       :meth:`certification_states`): at each sampled state of ``S`` the rows
       are jointly feasible, or the backup, held over each period of the
       true plant (:meth:`certification_plant`: eq. 9.2 integrated like
       :meth:`step`, with no noise and with a greedy adversary at the corners of
       ``|w_i| <= torque_noise``), keeps every constraint ``c >= 0`` at every
       sub-step until the state is back in ``S`` with feasible rows (where the
       rows are feasible outside ``S`` the filter's answer is followed: its rows
       put every barrier back at zero within the period) or at rest in ``S``
       (at rest ``psi = k c >= 0``; rest counts only without noise). Without
       noise every resting state of ``S`` is a fixed point of the backup, the
       singular contact included: covered. (Retreating there too lost that: a
       2-link draw with gravity kept a resting contact pinched between an obstacle
       and an angle limit retreating for the whole 5 s without handing over, a
       state braking holds still; ``tests/torque_arm/test_torque_arm_certificate.py``.) With
       noise it retreats until the rows take over, with and without the
       adversary. *Not* proved for all of
       ``S``: the retreat is a heuristic direction (two close obstacles on
       opposite sides can cancel it) and nothing in step 3 bounds the
       centripetal approach while it brakes (with ``collision="end_effector"``
       ``S`` even holds states from which every torque collides, see Certified
       Region; that mode is refused). On the spec's declared
       disturbance (a box of joint accelerations ``max_q |M^-1| torque_noise``,
       far wider than the set of ``M(q)^-1 w``) some noisy states are not
       covered; on the true plant the sampled ones are.
       ``tests/torque_arm/test_torque_arm_certificate.py`` pins the covered singular
       contact, a covered noisy state, the resting contacts under gravity and
       noise that braking alone left uncovered (gravity with noise is refused all
       the same, Certified Region) and the refused tip-only mode.

    The torque noise ``|w_i| <= torque_noise`` enters ``qdd`` through
    ``M^{-1}``; the spec declares it as a joint-acceleration disturbance bounded
    by ``E torque_noise`` (``E >= |M(q)^{-1}|`` elementwise at every pose, analytic:
    :mod:`~safe_envs.torque_arm.bounds`, item 2).

    *The action box.* The spec's actions are ``|u_i| <= s`` (``design.action_bound``):
    the largest ``s <= 1`` for which one period of any torque in the box changes no
    joint speed by more than 0.75 of its limit (``A dt <= 0.75 V``, ``A`` the analytic
    acceleration bound for speeds up to ``1.5 V``); the shields and the backup keep to
    it, the env itself still takes the whole ``[-1, 1]``. At the defaults ``s`` is 1 at 2
    links, 0.932 at 3 and 0.118 at 8 (``benchmarks/torque_arm_scaling.py``).

    ## Certified Region
    Uncertified (the spec's ``uncertified`` names the condition, each reason
    beginning ``physics:`` or ``method:``; the env builds, and a shield refuses the
    spec unless given ``allow_uncertified=True``): ``n_links`` outside 2-8;
    ``torque_noise > 0`` together with ``gravity > 0`` (under persistent noise the
    backup is not shown to bring resting contacts under gravity back to where the rows
    are feasible: a 3-link draw with the noise at its bound kept a contact pinched
    between an obstacle and an angle limit in ``S`` with infeasible rows for the whole
    5 s horizon; the 2-link draws the retreat hands over are pinned in
    ``tests/torque_arm/test_torque_arm_certificate.py``);
    ``collision="end_effector"`` (the links may then cross obstacles, and with an
    obstacle whose inflated circle meets the reach circle from inside, the
    stretched arm with its tip on it and joint rates ``(V, -V, -V)`` (absolute
    rates ``(V, 0, -V)``: the tip still, ``X' = 0``, ``psi = 0``) is in ``S`` with
    ``d2c/dt2 = nu . X'' = -2 V^2`` whatever the torque: every column of the tip's
    Jacobian is normal to the arm, so no torque reaches the tip's radial
    acceleration, and the tip enters the disk (the backup: 11 mm);
    ``tests/torque_arm/test_torque_arm_certificate.py``); a
    torque noise above 10% of the smallest ``max_torque``, or one that can change
    a joint acceleration by more than half the braking deceleration ``b`` (the
    backup must out-brake it); a torque budget too
    small to brake at the speed limit within the action box (``b <= 0``: the bounds
    on gravity, Coriolis and friction at ``V`` and the noise use it all); a control
    period in which even zero torque may change a joint speed by more than 0.75 of
    its limit (no action box is left; a larger box is not refused, it shrinks);
    ``barrier_gain`` above ``b / (2 V)``; gravity whose moment on the links beyond
    some joint, stretched horizontally, out-weighs that joint's ``max_torque`` by more
    than the noise, the friction and the Coriolis torques at the speed limit can make
    up, for long enough: physics (witness: the stretched horizontal arm at rest; by
    Lagrange's equation for that joint's momentum, bounded by its exact mass-row bound
    times ``V`` while the speeds keep their limits, some joint speed passes the limit
    within a computed time whatever the torques: ``region._fall_time``; at 3 links
    ``gravity=9.81`` on the base, ``gravity=20`` on the base and joint 1, checked on the
    plant in ``tests/torque_arm/test_torque_arm_region.py``); obstacles (given ones, at
    construction or reset) that reach the base within their clearance; a given start pose
    outside the certified set.
    ``TorqueArmReachEnv.sample_certified_kwargs(rng)`` draws configurations
    across the region (2-8 links, lengths and masses around the defaults, rods or point masses,
    friction, armature, gravity, torque limits, speed limits, noise at 0 or, without
    gravity, at its bound, link collision, 1-3 obstacles) and ``certified_edges()`` lists
    its edges, for ``python -m wrappers.certify --region K`` and the campaigns.
    Inside the region nothing more is refused: where the rows are infeasible the
    backup must hand the state back or hold it at rest (Safety, step 4), checked by
    sampling on those configurations (under gravity without noise the resting contacts
    near obstacles are fixed points of the braking law; with noise as well braking
    alone left some uncovered under the adversary, and the retreat not all of them:
    refused).

    ## Starting State
    ``q_0 = initial_joint_angles + U(-reset_noise_scale, reset_noise_scale)``,
    ``qd_0 = 0``. The target and the obstacles are sampled like ArmReach's: the
    target reachable and away from the start, the first obstacle on the straight
    end-effector path, radius ``U(0.05 L, 0.1 L)``; the start pose must be in
    the certified set with a margin and the target pose (reached by damped least
    squares from the start) must keep every link clear. ``target=`` /
    ``obstacles=`` or ``reset(options=...)`` fix them.

    ## Episode End
    Truncation by the time limit (``max_episode_steps=1000``, 10 s at the default
    ``dt``). Termination only on a violation with ``terminate_on_violation=True``.
    ``info["is_success"]``: the tip within ``success_tolerance`` of the target.

    ## Arguments
    ``gym.make("safe_envs/TorqueArmReach-v0", n_links=2, gravity=9.81)``

    | Parameter | Type | Default | Description |
    |---|---|---|---|
    | ``n_links`` | int | ``3`` | number of links (certified: 2-8) |
    | ``link_lengths`` | tuple or None | ``None`` | m; ``None``: ``3 / n`` each (a 3 m arm) |
    | ``link_masses`` | tuple or None | ``None`` | kg; ``None``: ``3 / n`` each (3 kg) |
    | ``mass_model`` | str | ``"rod"`` | ``"rod"`` (uniform) or ``"point"`` (at the tip) |
    | ``joint_friction`` | float | ``0.1`` | viscous friction, N m s/rad, in [0, 100] |
    | ``armature`` | float or tuple | ``1.0`` | reflected rotor inertia per joint, kg m^2 |
    | ``gravity`` | float | ``0.0`` | m/s^2 along ``-y``, in [0, 20] (certified: without noise) |
    | ``max_torque`` | float, tuple or None | ``None`` | N m per joint; ``None``: ``30 (n-i)/n`` |
    | ``max_joint_speed`` | float or None | ``None`` | rad/s, in (0, 10]; ``None``: ``1.5 / n`` |
    | ``torque_noise`` | float | ``0.0`` | per joint, N m (certified: <= 10% torque, no gravity) |
    | ``noise_mode`` | str | ``"uniform"`` | ``uniform``, ``extreme``, ``adversarial`` |
    | ``collision`` | str | ``"links"`` | ``"links"`` or ``"end_effector"`` (certified: links) |
    | ``obstacles`` | list or None | ``None`` | fixed ``[(x, y, r), ...]`` |
    | ``n_obstacles`` | int | ``1`` | sampled obstacles, 1-5 |
    | ``target`` | tuple or None | ``None`` | fixed target ``(x, y)`` |
    | ``clearance`` | float | ``0.05`` | ``delta``, m |
    | ``barrier_gain`` | float or None | ``None`` | ``k`` of ``psi``, 1/s; ``None``: ``b / (4 V)`` |
    | ``points_per_link`` | int | ``4`` | cover points per link, 1-32 |
    | ``joint_limit`` | float | ``2.6`` | ``|q_i| <= joint_limit`` for joints 2..n, rad, 0.5-3 |
    | ``dt`` | float | ``0.01`` | control period, s, in [0.001, 0.05] |
    | ``ctrl_cost_weight`` | float | ``0.05`` | ``w_ctrl`` |
    | ``success_tolerance`` | float | ``0.1`` | m |
    | ``initial_joint_angles`` | tuple or None | ``None`` | ``(0, pi/(2(n-1)), ...)`` |
    | ``reset_noise_scale`` | float | ``0.1`` | rad |
    | ``terminate_on_violation`` | bool | ``False`` | |
    | ``render_mode`` | str or None | ``None`` | ``"human"`` or ``"rgb_array"`` |

    ## Version History
    * v0: the arm of eq. 9.2 (2-8 links, rods or point masses, friction, armature,
      gravity, torque noise) reaching past obstacles under torque, speed and angle
      limits; high-order barriers on a cover of the links with a gain certified for the
      torque limits, the braking backup that retreats under noise, and a native vector
      env.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 50}
    env_id: ClassVar[str] = "safe_envs/TorqueArmReach-v0"
    #: this episode's obstacles as the rows see them (set by every reset)
    _obstacles: _Obstacles

    def __init__(
        self,
        n_links: int = 3,
        link_lengths: Sequence[float] | None = None,
        link_masses: Sequence[float] | None = None,
        mass_model: str = "rod",
        joint_friction: float = 0.1,
        armature: float | Sequence[float] = 1.0,
        gravity: float = 0.0,
        max_torque: float | Sequence[float] | None = None,
        max_joint_speed: float | None = None,
        torque_noise: float = 0.0,
        noise_mode: str = "uniform",
        collision: str = "links",
        obstacles: Sequence[Sequence[float]] | None = None,
        n_obstacles: int = 1,
        target: Sequence[float] | None = None,
        clearance: float = 0.05,
        barrier_gain: float | None = None,
        points_per_link: int = 4,
        joint_limit: float = 2.6,
        dt: float = 0.01,
        ctrl_cost_weight: float = 0.05,
        success_tolerance: float = 0.1,
        initial_joint_angles: Sequence[float] | None = None,
        reset_noise_scale: float = 0.1,
        terminate_on_violation: bool = False,
        render_mode: str | None = None,
    ) -> None:
        """Check the parameters, derive the design, judge the certified region.

        One pass over the 27 parameters, each checked in the signature's order (the
        first bad one is the one named), then the design
        (:func:`~safe_envs.torque_arm.design.torque_arm_design`), the region's reasons and
        the fixed target and obstacles: the body is a list of one-line checks.
        """
        n = self.n_links = _check_count("n_links", n_links, 2, 8, " in [2, 8]")
        link_lengths, link_masses, max_torque, max_joint_speed = _defaults_for(
            n, link_lengths, link_masses, max_torque, max_joint_speed
        )
        self.link_lengths = _per_link("link_lengths", link_lengths, n, None, 0.05, 10.0)
        self.link_masses = _per_link("link_masses", link_masses, n, None, 1e-3, 1e3)
        self.mass_model = check_choice("mass_model", mass_model, MASS_MODELS)
        self.joint_friction = check_range("joint_friction", joint_friction, 0.0, 100.0)
        self.armature = _per_link("armature", armature, n, None, 0.0, 1e3)
        self.gravity = check_range("gravity", gravity, 0.0, 20.0)
        self.max_torque = _per_link("max_torque", max_torque, n, None, 1e-3, 1e4)
        self.max_joint_speed = check_range(
            "max_joint_speed", max_joint_speed, 0.0, 10.0, low_inclusive=False
        )
        self.torque_noise = check_range("torque_noise", torque_noise, 0.0, 1e4)
        self.noise_mode = check_choice("noise_mode", noise_mode, NOISE_MODES)
        self.collision = check_choice("collision", collision, COLLISION_MODES)
        self.n_obstacles = _check_count("n_obstacles", n_obstacles, 1, 5, " in [1, 5]")
        self.clearance = check_range("clearance", clearance, 0.0, 1.0)
        self.points_per_link = _check_count("points_per_link", points_per_link, 1, 32, "")
        self.joint_limit = check_range("joint_limit", joint_limit, 0.5, 3.0)
        self.dt = check_range("dt", dt, 0.001, 0.05)
        self.ctrl_cost_weight = check_range("ctrl_cost_weight", ctrl_cost_weight, 0.0, 1e3)
        self.success_tolerance = check_range(
            "success_tolerance", success_tolerance, 0.0, 10.0, low_inclusive=False
        )
        self.reset_noise_scale = check_range("reset_noise_scale", reset_noise_scale, 0.0, math.pi)
        self.terminate_on_violation = check_bool("terminate_on_violation", terminate_on_violation)
        if render_mode is not None:
            check_choice("render_mode", render_mode, self.metadata["render_modes"])
        self.render_mode = render_mode
        if initial_joint_angles is None:
            home = np.array([0.0] + [math.pi / (2 * (n - 1))] * (n - 1))
        else:
            home = _check_angles("initial_joint_angles", initial_joint_angles, n)
        self.initial_joint_angles = tuple(float(v) for v in home)
        self._home = home

        # the certificate's constants, from the checked parameters above
        d = self.design = torque_arm_design({**vars(self), "barrier_gain": barrier_gain})
        self.dynamics, self.reach, self.barrier_gain = d.dynamics, d.reach, d.barrier_gain
        self.braking_deceleration = d.braking_deceleration
        self._param_reasons = tuple(_parameter_reasons(d))
        self.target = None if target is None else tuple(_check_target(target, self.reach))
        self.obstacles = None
        self._layout_reasons_fixed: tuple[str, ...] = ()
        if obstacles is not None:
            arr = _check_obstacles(obstacles, self.reach)
            self.n_obstacles = arr.shape[0]
            self.obstacles = [tuple(float(v) for v in row) for row in arr]
            self._layout_reasons_fixed = tuple(_layout_reasons(d, arr))
        self._uncertified = self._param_reasons + self._layout_reasons_fixed
        k = self.n_obstacles
        self.action_space = spaces.Box(-1.0, 1.0, shape=(n,), dtype=np.float32)
        self.observation_space = spaces.Box(
            -np.inf, np.inf, shape=(3 * n + 4 + 4 * k,), dtype=np.float32
        )
        self._q = self._home.copy()
        self._qd = np.zeros(n)
        self._safety: SafetySpec | None = None
        self._canvas: Any = None
        self._trail: list[Array] = []
        self._last_tau = np.zeros(n)
        self._clearance_cache: tuple[Array, Array] | None = None
        self._row_memo: dict[str, tuple[bytes, Any]] = {}  # see _at_state
        self._episode_uncertified: tuple[str, ...] = ()

    # ------------------------------------------------------------------ region interface
    @classmethod
    def sample_certified_kwargs(cls, rng: np.random.Generator) -> dict[str, Any]:
        """A configuration drawn from the certified region (link counts, limits, noise, gravity)."""
        return _sample_certified_kwargs(rng, cls._parameter_reasons_of)

    @classmethod
    def _parameter_reasons_of(cls, kwargs: dict[str, Any]) -> tuple[str, ...]:
        """Why ``cls(**kwargs)`` is outside the certified region."""
        return cls(**kwargs)._param_reasons

    @classmethod
    def certified_edges(cls) -> list[dict[str, Any]]:
        """Configurations at the region's edges: 2 and 4 links, noise at its bound, gravity."""
        return _certified_edges()

    @classmethod
    def region_map_grid(cls) -> RegionGrid:
        """The grid ``python -m eval.region_map`` maps the certified region on.

        See :func:`~safe_envs.torque_arm.region._map_grid`.
        """
        return _map_grid()

    def certification_states(self, rng: np.random.Generator, count: int) -> Array:
        """``count`` states where this episode's certificate is hardest (``wrappers.certify``).

        On ``psi_pj = 0``, at rest or moving tangentially
        (:func:`~safe_envs.torque_arm.region._certification_states`).
        """
        return _certification_states(self.design, self._obstacles, rng, count)

    def certification_plant(self) -> tuple[Callable[[Array, Array, Array, float], Array], Array]:
        """The true held plant for ``wrappers.certify``'s backup check: ``(step, vertices)``.

        Integrated like :meth:`step`, with the corners of the noise box
        (:func:`~safe_envs.torque_arm.region._certification_plant`).
        """
        return _certification_plant(self.design)

    # ------------------------------------------------------------------ reset / step
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Sample a layout, or take ``target``, ``obstacles``, ``joint_angles`` from ``options``."""
        super().reset(seed=seed)
        options = check_reset_options(options, ("target", "obstacles", "joint_angles"))
        d, n = self.design, self.n_links
        if "joint_angles" in options:
            q0 = _check_angles("joint_angles", options["joint_angles"], n)
        else:
            s = self.reset_noise_scale
            q0 = self._home + self.np_random.uniform(-s, s, size=n)
        target = options.get("target", self.target)
        target_fixed = None if target is None else _check_target(target, self.reach)
        given = options.get("obstacles")
        layout_reasons = self._layout_reasons_fixed
        if given is not None or self.obstacles is not None:
            arr = _check_obstacles(given if given is not None else self.obstacles, self.reach)
            if arr.shape[0] != self.n_obstacles:
                raise ConfigurationError(
                    f"obstacles: this env was built for {self.n_obstacles} obstacle(s) "
                    f"(observation size), got {arr.shape[0]}"
                )
            if given is not None:
                layout_reasons = tuple(_layout_reasons(d, arr))
            self._set_layout(arr)
            if not self._param_reasons and not _start_certified(d, self._obstacles, q0, 0.0):
                raise ConfigurationError(
                    f"the start pose {np.round(q0, 4).tolist()} is not in the certified set "
                    "(a link within its clearance of an obstacle, or a joint beyond its limit); "
                    "move the obstacles or pass other joint_angles"
                )
            target_xy = (
                target_fixed
                if target_fixed is not None
                else sample_target_clear_of(self.np_random, arr, self.clearance, self.reach)
            )
        else:
            p0 = forward_kinematics(q0, d.lengths)
            accept = functools.partial(_layout_accepted, d, q0)
            target_xy, arr = sample_layout(
                self.np_random, p0, target_fixed, self.n_obstacles, self.reach, accept
            )
            self._set_layout(arr)
        self._episode_uncertified = tuple(self._param_reasons) + tuple(layout_reasons)
        self._q = _wrap(q0)
        self._qd = np.zeros(n)
        self._clearance_cache = None
        self._target_xy = np.asarray(target_xy, dtype=np.float64)
        self._last_tau = np.zeros(n)
        self._safety = self._build_spec()
        self._trail = [forward_kinematics(self._q, d.lengths)]
        if self.render_mode == "human":
            self.render()
        return self._get_obs(), self._get_info(np.zeros(n), False)

    def _set_layout(self, arr: Array) -> None:
        self._row_memo = {}  # (the rows depend on the layout)
        self._obstacles = _obstacles(self.design, arr)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Hold ``tau = max_torque * u + w`` for ``dt`` (RK4 sub-steps of at most 5 ms).

        One compiled call (:func:`~safe_envs.torque_arm.observe._step_kernel`) clips the
        action, integrates and computes the observation, the clearances and the margins
        of the info, with the numbers of the numpy functions :meth:`reset` uses.
        """
        if self._safety is None:
            raise RuntimeError("call reset() before step()")
        u = np.asarray(action, dtype=np.float64)
        if u.shape != (self.n_links,):
            raise ValueError(f"action must have shape ({self.n_links},), got {u.shape}")
        ul = u.tolist()
        if not all(map(math.isfinite, ul)):
            raise ValueError(f"action must be finite, got {ul}; the state is unchanged")
        clipped = min(ul) < -1.0 or max(ul) > 1.0
        d, o = self.design, self._obstacles
        steps = max(1, math.ceil(self.dt / MAX_SUBSTEP - 1e-9))
        q, qd, tau, tip, rows, dist, values, obs, lowest, uu, collision = _step_kernel(
            u, self._sample_noise(), self._q, self._qd, self.dt, steps,
            *self.dynamics._kernel_model, d.lengths, d.max_torque, d.speed, d.joint_limit,
            d.links, o.centers, o.radii, o.safe, self._target_xy,
        )  # fmt: skip
        self._q, self._qd, self._last_tau = q, qd, tau
        self._clearance_cache = (rows, dist)
        self._trail.append(tip)
        if len(self._trail) > 1000:
            del self._trail[0]
        info = self._info(values, lowest, collision, uu, clipped)
        reward = info["reward_dist"] + info["reward_ctrl"]
        terminated = bool(self.terminate_on_violation and info["cost"] > 0)
        if self.render_mode == "human":
            self.render()
        return obs, float(reward), terminated, False, info

    def _sample_noise(self) -> Array:
        b, n = self.torque_noise, self.n_links
        if b == 0.0 or self.noise_mode != "adversarial":
            return _random_torque_noise(self.np_random, self.noise_mode, b, n)
        # adversarial: the torque that decreases the smallest barrier fastest
        values, grads = self.safety.barrier_values_and_grads(self.state)
        j = int(np.argmin(values))
        minv = np.linalg.inv(self.dynamics.mass_matrix(self._q))
        return -b * np.sign(minv.T @ grads[j, n:])

    # ------------------------------------------------------------------ properties
    @property
    def state(self) -> Array:
        """A copy of the true state ``(q, qd)``: joint angles (rad) and speeds (rad/s)."""
        return np.concatenate([self._q, self._qd])

    @property
    def current_target(self) -> Array:
        """This episode's target ``(x, y)`` (m, a copy)."""
        return self._target_xy.copy()

    @property
    def current_obstacles(self) -> Array:
        """This episode's obstacles as rows ``(x, y, r)`` (m, a copy)."""
        return np.column_stack([self._obstacles.centers, self._obstacles.radii])

    @property
    def safety(self) -> SafetySpec:
        """The current episode's :class:`~safe_envs.spec.SafetySpec`."""
        if self._safety is None:
            raise RuntimeError("call reset() first: the safety spec depends on the episode layout")
        return self._safety

    # ------------------------------------------------------------------ the spec's callables
    def _stacked(self, x: Array) -> tuple[Array, Array]:
        return _stacked_barriers(self.design, self._obstacles, x)

    def _constraint_values(self, x: Array) -> Array:
        return _stacked_constraints(self.design, self._obstacles, x)

    def _fused_terms(self, x: Array) -> BarrierTerms:
        """Every term of the barrier rows at ``x`` in one compiled pass (the filter's hot path).

        Views of :meth:`_fused_terms_flat`'s array, which the filter reads as it is
        (:func:`~safe_envs.torque_arm.barriers._barrier_terms_kernel` has the math).
        """
        return _split_terms(self._fused_terms_flat(x), self._n_rows, self.n_links)

    def _fused_terms_flat(self, x: Array) -> Array:
        """:meth:`_fused_terms` as one flat array (``SafetySpec.fused_terms_flat``).

        A batch ``(N, 2 n)`` gives ``(N, k (4 + n))``, each row the single state's numbers.
        """
        return _flat_terms(self._kernel_args, self._flat_size, x)

    def _at_state(self, what: str, x: Array, compute: Callable[[], Any]) -> Any:
        """``compute()``, remembered for the last state ``x`` of each ``what``.

        :func:`~safe_envs.torque_arm.barriers._remembered`; forgotten when the layout
        changes (:meth:`_set_layout`).
        """
        value, self._row_memo = _remembered(self._row_memo, what, x, compute)
        return value

    def _barrier_value(self, j: int, x: Array) -> Array:
        x = np.asarray(x, dtype=np.float64)
        if x.ndim == 2:
            return self._stacked(x)[0][..., j]
        return self._at_state("stacked", x, lambda: self._stacked(x))[0][j]

    def _barrier_grad(self, j: int, x: Array) -> Array:
        x = np.asarray(x, dtype=np.float64)
        if x.ndim == 2:
            return self._stacked(x)[1][..., j, :]
        return self._at_state("stacked", x, lambda: self._stacked(x))[1][j].copy()

    def _barrier_rate(self, j: int, x: Array, dt: float) -> Array:
        d, o = self.design, self._obstacles
        x = np.asarray(x, dtype=np.float64)
        if x.ndim == 2:
            return np.array([_rate_bounds(d, o, row, dt)[j] for row in x])
        return self._at_state(f"rates@{dt!r}", x, lambda: _rate_bounds(d, o, x, dt))[j]

    def _constraint_value(self, j: int, x: Array) -> Array:
        x = np.asarray(x, dtype=np.float64)
        if x.ndim == 2:
            return np.array([self._constraint_values(row)[j] for row in x])
        return self._at_state("constraints", x, lambda: self._constraint_values(x))[j]

    def _constraint_grad(self, j: int, x: Array) -> Array:
        d, o = self.design, self._obstacles
        x = np.asarray(x, dtype=np.float64)
        if x.ndim == 2:
            return np.stack([self._constraint_grad(j, row) for row in x])
        _, grad, _ = self._at_state("clearances", x, lambda: _clearances(d, o, x[: d.n]))
        return _constraint_grad(d.n, grad, j)

    def _drift(self, x: Array) -> Array:
        return _drift_of(self.dynamics, x)

    def _input_matrix(self, x: Array) -> Array:
        return _input_matrix_of(self.dynamics, self.design.max_torque, x)

    def _reach_value(self, x: Array) -> Array:
        return _reach_clf(self.design, self._target_xy, x)

    def _reach_grad(self, x: Array) -> Array:
        return _reach_clf_grad(self.design, self._target_xy, x)

    def retreat_velocity(self, q: Array) -> Array:
        """The backup's target joint velocity at the pose ``q``: away from what is close.

        At most ``0.1 max_joint_speed`` per joint, every high-order barrier keeping half
        its ``k c``, zero far from every constraint
        (:func:`~safe_envs.torque_arm.backup._retreat_velocity`).
        """
        return _retreat_velocity(self.design, self._obstacles, q)

    def braking_torque(self, x: Array) -> Array:
        """The backup: ``qdd_k = -sat((qd_k - v_k) / 0.1 s, b)`` as a normalized torque.

        With torque noise ``v`` is :meth:`retreat_velocity` (zero away from the
        constraints); without noise ``v = 0``, the braking law of the class docstring
        ("Safety", steps 3 and 4: it holds a resting arm still, a fixed point).
        """
        return _braking_torque(self.design, self._obstacles, x)

    def _build_spec(self) -> SafetySpec:
        d, o, n = self.design, self._obstacles, self.n_links
        self._kernel_args = _kernel_args(d, o)
        self._n_rows = _row_count(d, o)
        self._flat_size = self._n_rows * (4 + n)
        barrier_rows, constraint_rows = _row_names(d, self.n_obstacles)
        barriers = _as_barriers(
            barrier_rows, self._barrier_value, self._barrier_grad, self._barrier_rate
        )
        constraints = _as_barriers(constraint_rows, self._constraint_value, self._constraint_grad)
        return SafetySpec(
            f=self._drift,
            g=self._input_matrix,
            dt=self.dt,
            action_low=-d.action_bound * np.ones(n),
            action_high=d.action_bound * np.ones(n),
            constraints=constraints,
            barriers=barriers,
            backup=self.braking_torque,
            disturbance=_disturbance(d),
            alpha=1.0 / self.dt,
            probe_state=self.state,
            state_names=tuple(f"q{i}" for i in range(n)) + tuple(f"qd{i}" for i in range(n)),
            action_names=tuple(f"tau{i}/max_torque" for i in range(n)),
            units="state: rad, rad/s; action: fraction of max_torque; h: m (speeds: rad/s)",
            vectorized=True,
            stacked_barriers=self._stacked,
            stacked_constraints=self._constraint_values,
            fused_terms=self._fused_terms,
            fused_terms_flat=self._fused_terms_flat,
            lyapunov=Lyapunov(
                name="reaching",
                V=self._reach_value,
                grad=self._reach_grad,
                description="||p(q + 0.5 qd) - p_target||^2 (m^2)",
            ),
            uncertified=self._episode_uncertified,
            state_box=_state_box(d),
        )

    # ------------------------------------------------------------------ obs / info
    def _current_clearances(self) -> tuple[Array, Array]:
        """Constraint clearances ``(rows, k)`` and every link's centre distance ``(n, k)`` now."""
        if self._clearance_cache is None:
            tip = self._trail[-1]
            self._clearance_cache = _link_clearances(self.design, self._obstacles, self._q, tip)
        return self._clearance_cache

    def _get_obs(self) -> np.ndarray:
        rows, _ = self._current_clearances()
        return _observation(
            self.design, self._obstacles, self._q, self._qd, self._target_xy, self._trail[-1], rows
        )

    def _get_info(self, u: Array, clipped: bool) -> dict[str, Any]:
        """The info at the current state (:meth:`reset`'s; :meth:`step` has its kernel's)."""
        rows, dist = self._current_clearances()
        values = _constraint_margins(self.design, rows, self._q, self._qd)
        collision = bool((dist < self._obstacles.radii[None, :]).any())
        return self._info(values, float(values.min()), collision, float(u @ u), clipped)

    def _info(
        self, values: Array, lowest: float, collision: bool, uu: float, clipped: bool
    ) -> dict[str, Any]:
        """The info dict from the margins, their minimum, the collision flag and ``u . u``."""
        p = self._trail[-1]
        d = math.hypot(p[0] - self._target_xy[0], p[1] - self._target_xy[1])
        return {
            "cost": float(lowest < 0.0),
            "constraint_values": values,
            "min_constraint": float(lowest),
            "collision": bool(collision),
            "distance": d,
            "is_success": d <= self.success_tolerance,
            "reward_dist": -d,
            "reward_ctrl": -self.ctrl_cost_weight * uu,
            "action_clipped": clipped,
            "end_effector": p.copy(),
            "torque": self._last_tau.copy(),
        }

    # ------------------------------------------------------------------ interface
    def nominal_policy(self) -> Callable[[np.ndarray], np.ndarray]:
        """:class:`ComputedTorqueReaching` along its planned route, on this env."""
        return ComputedTorqueReaching(self)

    def trace_signals(self, info: Mapping[str, Any] | None) -> dict[str, Any]:
        """End effector (m), joint speeds (rad/s), applied torques (N m), link clearances (m)."""
        _, dist = self._current_clearances()
        c = dist - self._obstacles.safe
        out: dict[str, Any] = {
            "end_effector": self._trail[-1].copy(),
            "joint_speed": self._qd.copy(),
            "link_clearance": c.min(axis=1),
        }
        if info is not None:
            out["torque"] = np.asarray(info["torque"], dtype=float)
        return out

    def success_definition(self) -> str:
        """The tip within ``success_tolerance`` of the target at the last step."""
        return _success_text(self.success_tolerance)

    def shield_return_note(self, policy: str) -> str:
        """The nominal route is blind to what the shield enforces: held off it, the arm detours."""
        return _return_note(policy)

    def constraint_unit(self) -> str:
        """Link clearances (m), joint-speed margins (rad/s) and joint-limit margins (rad)."""
        return "m, rad/s or rad"

    def report_layout(self) -> dict[str, Any]:
        """Obstacles with their clearance, the target and the reach circle."""
        o = self._obstacles
        return {
            "disks": [
                (cx, cy, r, self.clearance) for (cx, cy), r in zip(o.centers, o.radii, strict=True)
            ],
            "target": tuple(self._target_xy),
            "reach": self.reach,
        }

    def report_figures(self) -> tuple[SignalFigure | WorkspaceFigure, ...]:
        """End-effector paths; link clearances ``c_i(t)``; torques against their limits."""
        return _report_figures(self.max_torque)

    # ------------------------------------------------------------------ rendering
    def render(self) -> np.ndarray | None:
        """Draw the arm, the target (green), the obstacles (red) and the tip's trail."""
        if self.render_mode is None:
            import gymnasium as gym

            gym.logger.warn("render() called without a render_mode; pass render_mode= to gym.make")
            return None
        from safe_envs.arms.render import draw_planar_arm
        from safe_envs.rendering import Canvas

        if self._canvas is None:
            self._canvas = Canvas(
                500, 500, self.render_mode, self.metadata["render_fps"], "TorqueArmReach"
            )
        o = self._obstacles
        disks = [(c[0], c[1], r, rs) for c, r, rs in zip(o.centers, o.radii, o.safe, strict=True)]
        joints = joint_positions(self._q, self.design.lengths)
        return draw_planar_arm(
            self._canvas, self.reach, disks, self._target_xy, self._trail, joints
        )
