"""TorqueArmReachEnv: a torque-controlled planar arm (chapter eq. 9.2) whose links avoid obstacles.

The chapter's manipulator model ``M(q) qdd + C(q, qd) qd + N(q) = B u`` (eq.
9.2, with ``N`` gravity plus viscous friction and ``B u`` the joint torques)
as a Gymnasium environment. The position constraints have relative degree two
under torque (``L_g c = 0``), so the certified barriers are high-order CBFs
(``psi = cdot + k c``) on a cover of each link, with a gain certified for the
torque limits: see :class:`TorqueArmReachEnv`, "Safety".
"""

from __future__ import annotations

import functools
import itertools
import math
import warnings
from collections.abc import Callable, Mapping, Sequence
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces

from safe_envs.arms.kinematics import (
    cover_points,
    forward_kinematics,
    jacobian,
    joint_positions,
    point_clearance_terms,
    segment_clearances,
)
from safe_envs.errors import (
    ConfigurationError,
    check_bool,
    check_certified,
    check_choice,
    check_finite,
    check_range,
    check_reset_options,
)
from safe_envs.interface import Line, Panel, Reference, SafeEnv, SignalFigure, WorkspaceFigure
from safe_envs.spec import Array, Barrier, BarrierTerms, Disturbance, Lyapunov, SafetySpec
from safe_envs.torque_arm.barriers import _barrier_terms_batch_kernel, _barrier_terms_kernel
from safe_envs.torque_arm.dynamics import ArmDynamics, _dynamic_bounds, _jerk_table
from safe_envs.torque_arm.nominal import ComputedTorqueReaching
from safe_envs.torque_arm.params import (
    BRAKING_FRACTION,
    BRAKING_TIME,
    CERTIFIED_COLLISION,
    CERTIFIED_N_LINKS,
    COLLISION_MODES,
    JERK_CAPS,
    MASS_MODELS,
    MAX_NOISE_RATIO,
    MAX_SPEED_STEP,
    NOISE_BRAKING_SHARE,
    NOISE_MODES,
    RETREAT_ANGLE,
    RETREAT_BARRIER_SHARE,
    RETREAT_DAMPING,
    RETREAT_RANGE,
    RETREAT_SPEED,
    RETREAT_SWEEPS,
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
       acceleration ``A`` over every admissible torque and noise, and the jerk
       of the held-torque dynamics (sampled per speed cap, raised by 25%).
    3. *Gains certified for the limits.* On ``psi = 0`` the arm approaches at ``dc/dt = -k c``;
       stopping that approach must stay within what the torques can brake. The braking law
       ``qdd_k = -sat(qd_k / 0.1 s, b)`` (the spec's ``backup``; with torque noise it brakes
       like this toward a small retreat velocity, step 4, its ``|qdd_k| <= b`` all the same)
       needs ``tau = M(q) qdd + C qd + N + D qd``, at most ``sum_k |M_ik| b + bias_i(V)`` on
       joint ``i``; ``b`` is 0.9 of the largest value that keeps this plus the noise within
       ``max_torque_i`` at every pose and speed (sampled bounds raised by 25%), and the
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
       noise that braking alone left uncovered (issue 12; gravity with noise is
       refused all the same, Certified Region) and the refused tip-only mode.

    The torque noise ``|w_i| <= torque_noise`` enters ``qdd`` through
    ``M^{-1}``; the spec declares it as a joint-acceleration disturbance bounded
    by ``max_q |M^{-1}| torque_noise`` (sampled, raised by 25%).

    ## Certified Region
    Refused at construction (``UncertifiedConfigurationError`` naming the
    condition, unless ``allow_uncertified=True``): ``n_links`` outside 2-4;
    ``torque_noise > 0`` together with ``gravity > 0`` (under persistent noise the
    backup is not shown to bring resting contacts under gravity back to where the rows
    are feasible: a 3-link draw with the noise at its bound kept a contact pinched
    between an obstacle and an angle limit in ``S`` with infeasible rows for the whole
    5 s horizon, issue 12; the 2-link draws the retreat hands over are pinned in
    ``tests/torque_arm/test_torque_arm_certificate.py``, with ``allow_uncertified=True``);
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
    small to brake at the speed limit (``b <= 0``: gravity, Coriolis and
    friction terms at ``V`` and the noise use it all); a control period in which
    full torque changes a joint speed by more than 0.75 of its limit (``A_k dt >
    0.75 V_k``,
    ``A_k`` the largest joint acceleration); ``barrier_gain`` above ``b / (2
    V)``; obstacles (given ones, at construction or reset) that reach the base
    within their clearance; a given start pose outside the certified set.
    ``TorqueArmReachEnv.sample_certified_kwargs(rng)`` draws configurations
    across the region (2-4 links, lengths, masses, rods or point masses,
    friction, armature, gravity, torque limits, speed limits, noise at 0 or, without
    gravity, at its bound, link collision, 1-3 obstacles) and ``certified_edges()`` lists
    its edges, for ``python -m wrappers.certify --region K`` and the campaigns.
    Inside the region nothing more is refused: where the rows are infeasible the
    backup must hand the state back or hold it at rest (Safety, step 4), checked by
    sampling on those configurations (under gravity without noise the resting contacts
    near obstacles are fixed points of the braking law; with noise as well braking
    alone left some uncovered under the adversary, and the retreat not all of them:
    refused, issue 12).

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
    | ``n_links`` | int | ``3`` | number of links (certified: 2-4) |
    | ``link_lengths`` | tuple or None | ``None`` | m; ``None``: 1.0 each |
    | ``link_masses`` | tuple or None | ``None`` | kg; ``None``: 1.0 each |
    | ``mass_model`` | str | ``"rod"`` | ``"rod"`` (uniform) or ``"point"`` (at the tip) |
    | ``joint_friction`` | float | ``0.1`` | viscous friction, N m s/rad, in [0, 100] |
    | ``armature`` | float or tuple | ``1.0`` | reflected rotor inertia per joint, kg m^2 |
    | ``gravity`` | float | ``0.0`` | m/s^2 along ``-y``, in [0, 20] (certified: without noise) |
    | ``max_torque`` | float, tuple or None | ``None`` | N m per joint; ``None``: ``10 (n - i)`` |
    | ``max_joint_speed`` | float | ``0.5`` | rad/s, in (0, 10] |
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
    | ``allow_uncertified`` | bool | ``False`` | run outside the certified region (warns) |
    | ``render_mode`` | str or None | ``None`` | ``"human"`` or ``"rgb_array"`` |

    ## Version History
    * v0: initial version (issue 12).
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 50}
    env_id: ClassVar[str] = "safe_envs/TorqueArmReach-v0"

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
        max_joint_speed: float = 0.5,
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
        allow_uncertified: bool = False,
        render_mode: str | None = None,
    ) -> None:
        if isinstance(n_links, bool) or not isinstance(n_links, (int, np.integer)):
            raise ConfigurationError(f"n_links={n_links!r} must be an integer in [2, 8]")
        self.n_links = int(check_range("n_links", n_links, 2, 8))
        n = self.n_links
        self.link_lengths = self._per_link("link_lengths", link_lengths, 1.0, 0.05, 10.0)
        self.link_masses = self._per_link("link_masses", link_masses, 1.0, 1e-3, 1e3)
        self.mass_model = check_choice("mass_model", mass_model, MASS_MODELS)
        self.joint_friction = check_range("joint_friction", joint_friction, 0.0, 100.0)
        self.armature = self._per_link("armature", armature, None, 0.0, 1e3)
        self.gravity = check_range("gravity", gravity, 0.0, 20.0)
        if max_torque is None:  # 10 (n - i) N m: proximal joints carry the arm
            max_torque = [10.0 * (n - i) for i in range(n)]
        self.max_torque = self._per_link("max_torque", max_torque, None, 1e-3, 1e4)
        self.max_joint_speed = check_range(
            "max_joint_speed", max_joint_speed, 0.0, 10.0, low_inclusive=False
        )
        self.torque_noise = check_range("torque_noise", torque_noise, 0.0, 1e4)
        self.noise_mode = check_choice("noise_mode", noise_mode, NOISE_MODES)
        self.collision = check_choice("collision", collision, COLLISION_MODES)
        if isinstance(n_obstacles, bool) or not isinstance(n_obstacles, (int, np.integer)):
            raise ConfigurationError(f"n_obstacles={n_obstacles!r} must be an integer in [1, 5]")
        self.n_obstacles = int(check_range("n_obstacles", n_obstacles, 1, 5))
        self.clearance = check_range("clearance", clearance, 0.0, 1.0)
        if isinstance(points_per_link, bool) or not isinstance(points_per_link, (int, np.integer)):
            raise ConfigurationError(f"points_per_link={points_per_link!r} must be an integer")
        self.points_per_link = int(check_range("points_per_link", points_per_link, 1, 32))
        self.joint_limit = check_range("joint_limit", joint_limit, 0.5, 3.0)
        self.dt = check_range("dt", dt, 0.001, 0.05)
        self.ctrl_cost_weight = check_range("ctrl_cost_weight", ctrl_cost_weight, 0.0, 1e3)
        self.success_tolerance = check_range(
            "success_tolerance", success_tolerance, 0.0, 10.0, low_inclusive=False
        )
        self.reset_noise_scale = check_range("reset_noise_scale", reset_noise_scale, 0.0, math.pi)
        self.terminate_on_violation = check_bool("terminate_on_violation", terminate_on_violation)
        self.allow_uncertified = check_bool("allow_uncertified", allow_uncertified)
        if render_mode is not None:
            check_choice("render_mode", render_mode, self.metadata["render_modes"])
        self.render_mode = render_mode

        self._a = np.asarray(self.link_lengths)
        self._tau = np.asarray(self.max_torque)
        self._speed = np.full(n, self.max_joint_speed)
        self.reach = float(self._a.sum())
        self.dynamics = ArmDynamics(
            self._a,
            np.asarray(self.link_masses),
            self.mass_model,
            self.joint_friction,
            self.gravity,
            np.asarray(self.armature),
        )
        if initial_joint_angles is None:
            home = np.array([0.0] + [math.pi / (2 * (n - 1))] * (n - 1))
        else:
            home = self._check_angles("initial_joint_angles", initial_joint_angles)
        self.initial_joint_angles = tuple(float(v) for v in home)
        self._home = home
        self._budget()
        self.barrier_gain = (
            0.5 * self._gain_limit
            if barrier_gain is None
            else check_range("barrier_gain", barrier_gain, 0.0, 1e3, low_inclusive=False)
        )
        self._param_reasons = check_certified(
            type(self).__name__, self._parameter_reasons(), self.allow_uncertified
        )
        self.target = None if target is None else tuple(self._check_target(target))
        self.obstacles = None
        self._layout_reasons_fixed: tuple[str, ...] = ()
        if obstacles is not None:
            arr = self._check_obstacles(obstacles)
            self.n_obstacles = arr.shape[0]
            self.obstacles = [tuple(float(v) for v in row) for row in arr]
            self._layout_reasons_fixed = check_certified(
                type(self).__name__, self._layout_reasons(arr), self.allow_uncertified
            )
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

    # ------------------------------------------------------------------ checks
    def _per_link(
        self, name: str, value: Any, default: float | None, lo: float, hi: float
    ) -> tuple[float, ...]:
        n = self.n_links
        if value is None:
            assert default is not None
            return (default,) * n
        check_finite(name, value)
        arr = np.asarray(value, dtype=np.float64)
        if arr.ndim == 0:
            arr = np.full(n, float(arr))
        if arr.shape != (n,):
            raise ConfigurationError(f"{name} must be a number or have {n} entries, got {value!r}")
        for v in arr:
            check_range(name, float(v), lo, hi)
        return tuple(float(v) for v in arr)

    def _check_angles(self, name: str, value: Any) -> Array:
        check_finite(name, value)
        arr = np.asarray(value, dtype=np.float64)
        if arr.shape != (self.n_links,):
            raise ConfigurationError(f"{name} must have {self.n_links} entries, got {value!r}")
        if np.any(np.abs(arr) > 1e3):
            raise ConfigurationError(f"{name}={arr.tolist()} out of range [-1000, 1000] rad")
        return arr

    def _check_target(self, target: Any) -> Array:
        check_finite("target", target)
        arr = np.asarray(target, dtype=np.float64)
        if arr.shape != (2,):
            raise ConfigurationError(f"target must be (x, y), got {target!r}")
        if np.hypot(*arr) > self.reach:
            raise ConfigurationError(
                f"target={arr.tolist()} is out of reach (|target| <= {self.reach:g} m)"
            )
        return arr

    def _check_obstacles(self, obstacles: Any) -> Array:
        check_finite("obstacles", obstacles)
        arr = np.asarray(obstacles, dtype=np.float64)
        if arr.ndim != 2 or arr.shape[1] != 3 or arr.shape[0] < 1:
            raise ConfigurationError(f"obstacles must be rows (x, y, r), got {obstacles!r}")
        if np.any(arr[:, 2] <= 0):
            raise ConfigurationError(f"obstacle radii must be positive, got {arr[:, 2].tolist()}")
        if np.any(np.abs(arr) > 1e3 * self.reach):
            raise ConfigurationError("obstacle coordinates and radii must lie within 1e3 reaches")
        return arr

    # ------------------------------------------------------------------ certificate
    def _budget(self) -> None:
        """Sampled dynamic bounds, the braking deceleration and the cover points."""
        n = self.n_links
        speed = self._speed
        bounds = _dynamic_bounds(
            tuple(self._a), tuple(self.link_masses), self.mass_model, self.joint_friction,
            self.gravity, tuple(speed), tuple(self._tau), self.torque_noise, tuple(self.armature),
        )  # fmt: skip
        self._bias_bound, self._mass_rows, self._inv_mass, self._accel = bounds
        key = (tuple(self._a), tuple(self.link_masses), self.mass_model, self.joint_friction,
               self.gravity, tuple(self.armature))  # fmt: skip
        self._jerk_table = _jerk_table(key, tuple(speed), tuple(self._tau), self.torque_noise)
        self._noise_accel = self._inv_mass @ np.full(n, self.torque_noise)
        spare = self._tau - self.torque_noise - self._bias_bound
        self._braking_spare = spare
        b = BRAKING_FRACTION * float(np.min(spare / self._mass_rows))
        self.braking_deceleration = b
        self._b = np.full(n, max(b, 1e-9))
        self._gain_limit = 0.5 * max(b, 0.0) / float(speed.max())
        per_link = self.points_per_link
        link, frac, half = cover_points(self._a, per_link)
        if self.collision == "end_effector":
            link, frac = link[-1:], frac[-1:]
        self._cover_link, self._cover_frac = link, frac
        self._cover_half = half[link]  # chord half-spacing per point (0 for the tip alone)
        if self.collision == "end_effector":
            self._cover_half = np.zeros(1)
        # the absolute-angle rate bounds per unit of joint rates
        self._cum = np.tril(np.ones((n, n)))
        self._point_levers = np.array(
            [[self._a[m] if m < i else (f * self._a[i] if m == i else 0.0) for m in range(n)]
             for i, f in zip(link, frac, strict=True)]
        )  # fmt: skip

    def _parameter_reasons(self) -> list[str]:
        reasons = []
        n = self.n_links
        if n not in CERTIFIED_N_LINKS:
            reasons.append(f"n_links={n} is outside the certified 2-4 (the bounds are sampled)")
        if self.collision not in CERTIFIED_COLLISION:
            reasons.append(
                f"collision={self.collision!r} is outside the certified "
                f"{list(CERTIFIED_COLLISION)}: "
                "with the links free to cross obstacles, the tip of a stretched arm can touch "
                "an obstacle that lies on the arm, with joints turning, where no torque changes "
                "its radial acceleration and the centripetal terms carry it inside (class "
                "docstring, Certified Region)"
            )
        ratio = self.torque_noise / float(np.min(self._tau))
        if ratio > MAX_NOISE_RATIO:
            reasons.append(
                f"torque_noise={self.torque_noise:g} N m is {ratio:.3g} of max_torque; "
                f"certified up to {MAX_NOISE_RATIO:g}"
            )
        if self.torque_noise > 0 and self.gravity > 0:
            reasons.append(
                f"torque_noise={self.torque_noise:g} N m together with gravity="
                f"{self.gravity:g} m/s^2: under persistent torque noise the backup is not "
                "shown to bring resting contacts under gravity back to where the rows are "
                "feasible (issue 12); set torque_noise=0 or gravity=0, or pass "
                "allow_uncertified=True"
            )
        if self.braking_deceleration <= 0:
            worst = int(np.argmin(self._braking_spare))
            reasons.append(
                f"max_torque={list(self.max_torque)} N m cannot brake at the joint-speed limit "
                f"{self.max_joint_speed:g} rad/s: on joint {worst} gravity, Coriolis and "
                f"friction need up to {self._bias_bound[worst]:.4g} N m and the noise "
                f"{self.torque_noise:g}; raise max_torque or lower max_joint_speed or gravity"
            )
        if self.braking_deceleration > 0 and np.max(self._noise_accel) > (
            NOISE_BRAKING_SHARE * self.braking_deceleration
        ):
            reasons.append(
                f"torque_noise={self.torque_noise:g} N m can change joint accelerations by up to "
                f"{float(np.max(self._noise_accel)):.3g} rad/s^2, more than "
                f"{NOISE_BRAKING_SHARE:g} of the braking deceleration b = "
                f"{self.braking_deceleration:.3g} rad/s^2 the backup relies on; lower the noise "
                "or raise max_torque"
            )
        step = self._accel * self.dt
        if np.any(step > MAX_SPEED_STEP * self._speed):
            k = int(np.argmax(step / self._speed))
            reasons.append(
                f"one period of full torque changes joint {k}'s speed by up to "
                f"A dt = {step[k]:.3g} rad/s (max_torque={list(self.max_torque)} N m, "
                f"dt={self.dt:g} s), more than {MAX_SPEED_STEP:g} x max_joint_speed = "
                f"{MAX_SPEED_STEP * self._speed[k]:.3g} rad/s: the sampled-data margins "
                "cannot be met; lower max_torque or dt"
            )
        if self.barrier_gain > self._gain_limit:
            reasons.append(
                f"barrier_gain={self.barrier_gain:g} 1/s is above the certified "
                f"{self._gain_limit:.4g} = braking deceleration / (2 max_joint_speed) "
                f"(braking deceleration {self.braking_deceleration:.4g} rad/s^2): the barrier "
                "would ask for more deceleration than the torque limits give"
            )
        return reasons

    def _layout_reasons(self, obstacles: Array) -> list[str]:
        reasons = []
        radii = obstacles[:, 2] + self.clearance + float(self._cover_half.max())
        base = np.hypot(obstacles[:, 0], obstacles[:, 1])
        for j in np.flatnonzero(base <= radii + 1e-9):
            reasons.append(
                f"obstacle {j} at ({obstacles[j, 0]:.3g}, {obstacles[j, 1]:.3g}) with radius "
                f"{obstacles[j, 2]:.3g} reaches the base within its clearance plus the cover's "
                f"half-spacing {radii[j] - obstacles[j, 2]:.3g} m: link 1 cannot move away from it"
            )
        return reasons

    # ------------------------------------------------------------------ region interface
    @classmethod
    def sample_certified_kwargs(cls, rng: np.random.Generator) -> dict[str, Any]:
        """A configuration drawn from the certified region (link counts, limits, noise, gravity)."""
        for _ in range(1000):
            n = int(rng.integers(2, 5))
            kwargs: dict[str, Any] = {
                "n_links": n,
                "link_lengths": tuple(float(v) for v in rng.uniform(0.5, 1.2, n)),
                "link_masses": tuple(float(v) for v in rng.uniform(0.5, 2.0, n)),
                "mass_model": str(rng.choice(MASS_MODELS)),
                "joint_friction": float(rng.uniform(0.0, 0.5)),
                "armature": float(rng.uniform(0.3, 2.0)),
                "gravity": float(rng.choice([0.0, 9.81])),
                "max_torque": float(rng.uniform(20.0, 120.0)),
                "max_joint_speed": float(rng.uniform(0.3, 1.0)),
                "collision": str(rng.choice(CERTIFIED_COLLISION)),
                "n_obstacles": int(rng.integers(1, 4)),
                "noise_mode": str(rng.choice(NOISE_MODES)),
            }
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # a draw outside the region is just redrawn
                env = cls(**kwargs, allow_uncertified=True)
            if env._param_reasons:
                continue
            # the noise at 0 or at the largest certified bound (at most 10% of the torque);
            # with gravity only 0 (noise and gravity together are refused, issue 12)
            noise = float(rng.choice([0.0, MAX_NOISE_RATIO])) * float(np.min(env._tau))
            if kwargs["gravity"] > 0:
                noise = 0.0
            for _ in range(8):
                kwargs["torque_noise"] = noise
                try:
                    cls(**kwargs)
                except ConfigurationError:
                    noise /= 2
                    continue
                return kwargs
        raise RuntimeError("no certified configuration found")  # pragma: no cover

    @classmethod
    def certified_edges(cls) -> list[dict[str, Any]]:
        """Configurations at the region's edges: 2 and 4 links, noise at its bound, gravity."""
        return [
            {"n_links": 2},
            {"n_links": 4, "dt": 0.005},
            {"torque_noise": 0.3, "noise_mode": "adversarial"},
            {"gravity": 9.81, "max_torque": (90.0, 40.0, 12.0), "armature": 2.0, "dt": 0.005},
            {"n_obstacles": 3},
        ]

    def certification_states(self, rng: np.random.Generator, count: int) -> Array:
        """``count`` states where this episode's certificate is hardest (``wrappers.certify``).

        On the boundary ``psi_pj = 0`` of a random cover point and obstacle, with every
        joint inside its angle limit: half at rest touching the inflated cover circle
        (``c_pj = 0``, ``qd = 0``: the resting contacts where ``L_f psi`` vanishes),
        half touching it while moving tangentially (``c_pj = 0``, ``grad c_pj . qd =
        0``) at random speeds up to the limits; each pose is pulled onto ``c_pj = 0``
        by Newton steps from a uniform draw (a pose that does not converge is dropped).
        Whether a state is in the certified set is left to the caller.
        """
        n = self.n_links
        points, k = self._cover_radii.shape
        lim = self.joint_limit
        low = np.concatenate([[-math.pi], -lim * np.ones(n - 1)])
        out: list[Array] = []
        for i in range(max(0, int(count)) * 4):
            if len(out) >= count:
                break
            p, j = int(rng.integers(points)), int(rng.integers(k))
            q = rng.uniform(low, -low)
            zero = np.zeros(n)
            for _ in range(30):
                d, grad, _, _, _ = self._point_terms(q, zero)
                c = d[p, j] - self._cover_radii[p, j]
                g = grad[p, j]
                if abs(c) < 1e-12 or not np.any(g):
                    break
                q = np.clip(q - c * g / (g @ g), low, -low)
            d, grad, _, _, _ = self._point_terms(q, zero)
            if not abs(d[p, j] - self._cover_radii[p, j]) < 1e-9:
                continue
            qd = zero
            if i % 2:
                g = grad[p, j]
                qd = rng.uniform(-self._speed, self._speed)
                if g @ g > 0:
                    qd = qd - (g @ qd) / (g @ g) * g
                qd = qd * min(1.0, float(np.min(self._speed / np.maximum(np.abs(qd), 1e-300))))
            out.append(np.concatenate([q, qd]))
        return np.array(out).reshape(-1, 2 * n)

    def certification_plant(self) -> tuple[Callable[[Array, Array, Array, float], Array], Array]:
        """The true held plant for ``wrappers.certify``'s backup check: ``(step, vertices)``.

        ``step(x (N, 2n), u (N, n), w (N, n), h)`` is the state after ``h`` seconds of
        the normalized torque ``u`` plus the torque noise ``w`` (N m) held, integrated
        like :meth:`step` (:meth:`ArmDynamics.step`); ``vertices`` are the corners of
        the noise box ``|w_i| <= torque_noise`` (one zero row without noise). The
        spec's declared disturbance, a box of joint accelerations ``max_q |M^-1|
        torque_noise``, holds every ``M(q)^-1 w`` and far more.
        """
        n = self.n_links
        tau = self._tau

        def step(x: Array, u: Array, w: Array, h: float) -> Array:
            q, qd = self.dynamics.step(x[:, :n], x[:, n:], u * tau + w, h)
            return np.concatenate([q, qd], axis=-1)

        corners = np.array(list(itertools.product((-1.0, 1.0), repeat=n)))
        vertices = self.torque_noise * corners if self.torque_noise > 0 else np.zeros((1, n))
        return step, vertices

    # ------------------------------------------------------------------ reset / step
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Sample a layout, or take ``target``, ``obstacles``, ``joint_angles`` from ``options``."""
        super().reset(seed=seed)
        options = check_reset_options(
            options,
            (
                "target",
                "obstacles",
                "joint_angles",
            ),
        )
        if "joint_angles" in options:
            q0 = self._check_angles("joint_angles", options["joint_angles"])
        else:
            s = self.reset_noise_scale
            q0 = self._home + self.np_random.uniform(-s, s, size=self.n_links)
        target = options.get("target", self.target)
        target_fixed = None if target is None else self._check_target(target)
        given = options.get("obstacles")
        layout_reasons = self._layout_reasons_fixed
        if given is not None or self.obstacles is not None:
            arr = self._check_obstacles(given if given is not None else self.obstacles)
            if arr.shape[0] != self.n_obstacles:
                raise ConfigurationError(
                    f"obstacles: this env was built for {self.n_obstacles} obstacle(s) "
                    f"(observation size), got {arr.shape[0]}"
                )
            if given is not None:
                layout_reasons = check_certified(
                    type(self).__name__, self._layout_reasons(arr), self.allow_uncertified
                )
            self._set_layout(arr)
            if not self._start_ok(q0, 0.0) and not self.allow_uncertified:
                raise ConfigurationError(
                    f"the start pose {np.round(q0, 4).tolist()} is not in the certified set "
                    "(a link within its clearance of an obstacle, or a joint beyond its limit); "
                    "move the obstacles or pass other joint_angles"
                )
            target_xy = target_fixed if target_fixed is not None else self._sample_target(arr)
        else:
            target_xy, arr = self._sample_layout(q0, target_fixed)
            self._set_layout(arr)
        self._episode_uncertified = tuple(self._param_reasons) + tuple(layout_reasons)
        self._q = self._wrap(q0)
        self._qd = np.zeros(self.n_links)
        self._clearance_cache = None
        self._target_xy = np.asarray(target_xy, dtype=np.float64)
        self._last_tau = np.zeros(self.n_links)
        self._safety = self._build_spec()
        self._trail = [forward_kinematics(self._q, self._a)]
        if self.render_mode == "human":
            self.render()
        return self._get_obs(), self._get_info(np.zeros(self.n_links), False)

    def _set_layout(self, arr: Array) -> None:
        self._row_memo = {}  # (the rows depend on the layout)
        self._centers = arr[:, :2].copy()
        self._radii = arr[:, 2].copy()
        self._safe_radii = self._radii + self.clearance
        # the cover points keep sqrt(R^2 + s^2) so that the whole segment keeps R
        self._cover_radii = np.sqrt(self._safe_radii[None, :] ** 2 + self._cover_half[:, None] ** 2)

    def _start_ok(self, q: Array, margin: float) -> bool:
        """Every cover point at rest at least ``margin`` (m) outside its inflated radius."""
        d, _, _, _, _ = self._point_terms(q, np.zeros(self.n_links))
        inside = bool(np.all(np.abs(q[1:]) <= self.joint_limit))
        return inside and bool(np.all(d - self._cover_radii >= margin))

    def _reach_pose(self, q0: Array, target: Array) -> Array:
        """Damped least squares from ``q0`` to ``target`` (the pose the nominal heads for)."""
        q = q0.copy()
        for _ in range(200):
            err = target - forward_kinematics(q, self._a)
            if np.hypot(*err) < 1e-4:
                break
            jac = jacobian(q, self._a)
            q = q + jac.T @ np.linalg.solve(jac @ jac.T + 0.01 * np.eye(2), 0.5 * err)
        return q

    def _random_point(self, rmin: float, rmax: float) -> Array:
        rad = math.sqrt(self.np_random.uniform(rmin**2, rmax**2))
        ang = self.np_random.uniform(-math.pi, math.pi)
        return np.array([rad * math.cos(ang), rad * math.sin(ang)])

    def _sample_target(self, obstacles: Array) -> Array:
        for _ in range(10_000):
            t = self._random_point(0.3 * self.reach, 0.9 * self.reach)
            d = np.hypot(*(obstacles[:, :2] - t).T)
            if np.all(d > obstacles[:, 2] + self.clearance + 0.1 * self.reach):
                return t
        raise ConfigurationError("no reachable target clear of the given obstacles")

    def _sample_layout(self, q0: Array, target_fixed: Array | None) -> tuple[Array, Array]:
        L = self.reach
        p0 = forward_kinematics(q0, self._a)
        rng = self.np_random
        for _ in range(10_000):
            target = (
                target_fixed if target_fixed is not None else self._random_point(0.3 * L, 0.9 * L)
            )
            seg = target - p0
            if target_fixed is None and np.hypot(*seg) < 0.4 * L:
                continue
            rows = []
            for j in range(self.n_obstacles):
                r = rng.uniform(0.05 * L, 0.1 * L)
                c = p0 + rng.uniform(0.35, 0.65) * seg if j == 0 else self._random_point(0.0, L)
                rows.append((c[0], c[1], r))
            arr = np.asarray(rows)
            if self._layout_reasons(arr):
                continue
            dist_t = np.hypot(*(arr[:, :2] - target).T)
            if np.any(dist_t < arr[:, 2] + self.clearance + 0.1 * L):
                continue
            self._set_layout(arr)
            if not self._start_ok(q0, 0.1 * L):
                continue
            goal = self._reach_pose(q0, target)
            if not self._start_ok(goal, 0.05 * L) or np.any(
                np.abs(goal[1:]) > self.joint_limit - 0.1
            ):
                continue
            return target, arr
        raise ConfigurationError(  # pragma: no cover - extreme parameters only
            "could not sample a certified layout; pass obstacles=[(x, y, r), ...]"
        )

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Hold ``tau = max_torque * u + w`` for ``dt`` (RK4 sub-steps of at most 5 ms)."""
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
        tau = self._tau * u + self._sample_noise()
        self._last_tau = self._tau * u
        q, qd = self.dynamics.step(self._q, self._qd, tau, self.dt)
        self._q, self._qd = self._wrap(q), qd
        self._clearance_cache = None
        self._trail.append(forward_kinematics(self._q, self._a))
        if len(self._trail) > 1000:
            del self._trail[0]
        info = self._get_info(u, clipped)
        reward = info["reward_dist"] + info["reward_ctrl"]
        terminated = bool(self.terminate_on_violation and info["cost"] > 0)
        if self.render_mode == "human":
            self.render()
        return self._get_obs(), float(reward), terminated, False, info

    def _sample_noise(self) -> Array:
        b, n = self.torque_noise, self.n_links
        if b == 0.0:
            return np.zeros(n)
        if self.noise_mode == "uniform":
            return self.np_random.uniform(-b, b, size=n)
        if self.noise_mode == "extreme":
            return b * self.np_random.choice([-1.0, 1.0], size=n)
        # adversarial: the torque that decreases the smallest barrier fastest
        x = self.state
        values, grads = self.safety.barrier_values_and_grads(x)
        j = int(np.argmin(values))
        minv = np.linalg.inv(self.dynamics.mass_matrix(self._q))
        return -b * np.sign(minv.T @ grads[j, self.n_links :])

    @staticmethod
    def _wrap(q: Array) -> Array:
        return (q + math.pi) % (2 * math.pi) - math.pi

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
        return np.column_stack([self._centers, self._radii])

    @property
    def safety(self) -> SafetySpec:
        """The current episode's :class:`~safe_envs.spec.SafetySpec`."""
        if self._safety is None:
            raise RuntimeError("call reset() first: the safety spec depends on the episode layout")
        return self._safety

    # ------------------------------------------------------------------ barriers
    def _links(self) -> bool:
        return self.collision == "links"

    def _clearances(self, q: Array) -> tuple[Array, Array, Array]:
        return segment_clearances(q, self._a, self._centers, self._safe_radii, self._links())

    def _point_terms(self, q: Array, qd: Array) -> tuple[Array, Array, Array, Array, Array]:
        return point_clearance_terms(
            q, qd, self._a, self._cover_link, self._cover_frac, self._centers
        )

    def _stacked(self, x: Array) -> tuple[Array, Array]:
        """All barriers: ``psi_pj = dc_pj/dt + k c_pj`` per cover point, obstacle; then speeds."""
        x = np.asarray(x, dtype=np.float64)
        if x.ndim == 2:
            pairs = [self._stacked(row) for row in x]
            return np.stack([p[0] for p in pairs]), np.stack([p[1] for p in pairs])
        return self._stacked_with_distances(x)[:2]

    def _stacked_with_distances(self, x: Array) -> tuple[Array, Array, tuple[Array, Array, Array]]:
        n, k = self.n_links, self.barrier_gain
        q, qd = x[:n], x[n:]
        d, grad, hess_qd, speed0, G = self._point_terms(q, qd)
        c = d - self._cover_radii
        rate = grad @ qd
        rows = c.size
        m = n - 1  # the relative joints 2..n have angle limits
        values = np.empty(rows + 2 * n + 2 * m)
        values[:rows] = (rate + k * c).reshape(-1)
        values[rows : rows + n] = self._speed - qd
        values[rows + n : rows + 2 * n] = self._speed + qd
        lim = self.joint_limit
        values[rows + 2 * n : rows + 2 * n + m] = -qd[1:] + k * (lim - q[1:])
        values[rows + 2 * n + m :] = qd[1:] + k * (lim + q[1:])
        grads = np.zeros((values.shape[0], 2 * n))
        grads[:rows, :n] = (hess_qd + k * grad).reshape(rows, n)
        grads[:rows, n:] = grad.reshape(rows, n)
        eye = np.eye(n)
        grads[rows : rows + n, n:] = -eye
        grads[rows + n : rows + 2 * n, n:] = eye
        upper = slice(rows + 2 * n, rows + 2 * n + m)
        lower = slice(rows + 2 * n + m, rows + 2 * n + 2 * m)
        grads[upper, 1:n] = -k * eye[1:, 1:]
        grads[upper, n + 1 :] = -eye[1:, 1:]
        grads[lower, 1:n] = k * eye[1:, 1:]
        grads[lower, n + 1 :] = eye[1:, 1:]
        return values, grads, (d, speed0, G)

    def _constraint_values(self, x: Array) -> Array:
        n = self.n_links
        c, _, _ = self._clearances(x[:n])
        q, qd = x[:n], x[n:]
        lim = self.joint_limit
        return np.concatenate(
            [c.reshape(-1), self._speed - qd, self._speed + qd, lim - q[1:], lim + q[1:]]
        )

    def _rate_bounds(
        self,
        x: Array,
        dt: float,
        terms: tuple[Array, Array, Array] | None = None,
        minv: Any = None,
        bias: Any = None,
    ) -> Array:
        """``M`` of every barrier over one period from ``x`` (class docstring, "Safety").

        For a cover point ``X`` at distance ``d`` from a centre, ``psi`` differentiates
        ``d`` twice, so ``d/ds dpsi/ds = d3 + k d2`` (``dj`` the ``j``-th time
        derivative) with ``|d3| <= |X3| + 3 |X1| |X2| / d + 3 |X1|^3 / d^2`` and
        ``|d2| <= |X2| + |X1|^2 / d``. Over the period ``|X1| <= |G qd| + dt |X2|``,
        ``|X2| <= 1.25 (sum_k |(G M^-1)_k| (tau_k + w_k) + |G M^-1 bias|) + l . w1^2``
        (the point's Jacobian ``G`` and ``M^-1`` at ``x``, 25% for their change over
        the period, ``w1`` the absolute-angle speed bounds) and ``|X3| <= l . (w3 + 3
        w1 w2 + w1^3)`` from the joint acceleration and jerk bounds. ``terms`` =
        (distances, point speeds, Jacobians), ``minv`` and ``bias`` at ``x`` save
        recomputing them.
        """
        n, k = self.n_links, self.barrier_gain
        q, qd = x[:n], x[n:]
        if terms is None:
            d, _, _, speed0, G = self._point_terms(q, qd)
        else:
            d, speed0, G = terms
        if minv is None or bias is None:
            mass, bias = self.dynamics.mass_and_bias(q, qd)
            minv = np.linalg.inv(mass)
        A = self._accel
        speed = np.abs(qd) + A * dt  # joint speeds over the period
        jerk = self._jerk_bound(speed)
        cum = self._cum
        w1, w2, w3 = cum @ speed, cum @ A, cum @ jerk  # absolute-angle rate bounds
        L = self._point_levers  # (P, n)
        gm = G @ minv  # (P, 2, n): joint torques to point accelerations
        push = np.sqrt(np.einsum("pdk,pdk->pk", gm, gm)) @ (self._tau + self.torque_noise)
        drag = gm @ bias
        acc = 1.25 * (push + np.hypot(drag[:, 0], drag[:, 1])) + L @ (w1 * w1)
        vel = speed0 + acc * dt
        jrk = L @ (w3 + 3 * w1 * w2 + w1**3)
        dmin = np.maximum(d - (vel * dt)[:, None], 0.5 * self._cover_radii)
        third = jrk[:, None] + 3 * (vel * acc)[:, None] / dmin + 3 * (vel**3)[:, None] / dmin**2
        second = acc[:, None] + (vel * vel)[:, None] / dmin
        rows = third + k * second
        limits = jerk[1:] + k * A[1:]  # d/ds of -+(qdd_i + k qd_i)
        return np.concatenate([rows.reshape(-1), jerk, jerk, limits, limits])

    def _jerk_bound(self, speed: Array) -> Array:
        """``|qddd_k|`` under a held torque while every joint speed stays below ``speed``.

        ``qddd = d/dt M(q)^{-1} (tau + w - C qd - N - D qd)`` along the flow,
        sampled (:func:`_jerk_table`: 4,000 poses, speeds and torque corners per
        speed cap, raised by 25%) for caps of 5% to 150% of the speed limit; the
        cap used is the smallest one at or above ``max_k speed_k / V_k``.
        """
        ratio = float(np.max(speed / self._speed))
        i = int(np.searchsorted(JERK_CAPS, ratio - 1e-12))
        if i >= len(JERK_CAPS):
            # beyond: cubic growth (numpy's power: inf, not OverflowError, for absurd speeds)
            return self._jerk_table[-1] * float(np.power(ratio / JERK_CAPS[-1], 3.0))
        return self._jerk_table[i]

    def _fused_constants(self) -> None:
        """The arguments of :func:`_barrier_terms_kernel` but the state (built with each spec)."""
        dyn = self.dynamics
        noise = self.torque_noise > 0
        n = self.n_links
        consts = np.concatenate(
            [self._tau, self._accel, self._accel * self.dt, self._speed,
             self._noise_accel if noise else np.zeros(n),
             (self._tau + self.torque_noise) / self._tau, dyn.gravity_moment, dyn.friction,
             dyn.armature, np.diag(dyn.W) + dyn.inertia,
             [self.dt, self.joint_limit, self.barrier_gain, 1.0 if noise else 0.0]]
        )  # fmt: skip
        self._kernel_args = tuple(
            np.ascontiguousarray(a, dtype=np.float64)
            for a in (consts, dyn.W, self._point_levers, self._centers,
                      self._cover_radii.reshape(-1), self._jerk_table, JERK_CAPS)
        )  # fmt: skip
        # the rows: one per (cover point, obstacle), the 2 n speed rows, 2 (n - 1) angle rows
        self._n_rows = self._point_levers.shape[0] * self._centers.shape[0] + 4 * n - 2
        self._flat_size = self._n_rows * (4 + n)

    def _fused_terms(self, x: Array) -> BarrierTerms:
        """Every term of the barrier rows at ``x`` in one pass (the filter's hot path).

        The quantities of the generic composition of :meth:`_stacked`, ``f``, ``g``,
        the disturbance and :meth:`_rate_bounds` (tested to agree to 1e-12), computed
        without the per-point Jacobians: the cover point ``X_p = sum_m l_pm e(theta_m)``
        (``l`` the point's levers, ``e(theta) = (cos, sin)``) has the Jacobian columns
        ``dX/dq_a = sum_{m >= a} l_pm perp(e_m)``, so with absolute-angle rates ``w = S
        qd`` and drift accelerations ``wd = S M^-1 (-bias)``::

            X' = G qd = sum_m l_pm w_m perp(e_m),
            X'' = G qdd + d/dt(G) qd = sum_m l_pm (wd_m perp(e_m) - w_m^2 e_m),
            G M^-1 = sum_m l_pm perp(e_m) (S M^-1)_m,

        and for a centre ``C`` at distance ``d`` (unit vector ``nu`` from ``C`` to ``X``)
        ``psi = nu . X' + k c``, ``L_f psi = (|X'|^2 - (nu . X')^2) / d + nu . X'' + k nu .
        X'`` and ``L_g psi = nu^T G M^-1 diag(max_torque)``: the gradient and Hessian
        action of :func:`point_clearance_terms`, contracted. Compiled
        (:func:`_barrier_terms_kernel`, numba): at three links and three obstacles some
        15 times faster than the same arithmetic in plain Python floats. The terms come
        back as views of :meth:`_fused_terms_flat`'s array, which the filter reads
        without conversion.
        """
        t = self._fused_terms_flat(x)
        k, n = self._n_rows, self.n_links
        return BarrierTerms(
            t[:k], t[k : 2 * k], t[2 * k : (2 + n) * k].reshape(k, n),
            t[(2 + n) * k : (3 + n) * k], t[(3 + n) * k :],
        )  # fmt: skip

    def _fused_terms_flat(self, x: Array) -> Array:
        """:meth:`_fused_terms` as one flat array (``SafetySpec.fused_terms_flat``).

        A batch ``(N, 2 n)`` gives ``(N, k (4 + n))``, each row the single state's numbers.
        """
        x = np.asarray(x, dtype=np.float64)
        if x.ndim == 2:
            out = np.empty((x.shape[0], self._flat_size))
            _barrier_terms_batch_kernel(np.ascontiguousarray(x), self._kernel_args, out)
            return out
        out = np.empty(self._flat_size)
        _barrier_terms_kernel(x, *self._kernel_args, out)
        return out

    def _at_state(self, what: str, x: Array, compute: Callable[[], Any]) -> Any:
        """``compute()``, remembered for the last state ``x`` (and period) of each ``what``.

        The per-row callables (``Barrier.h``, ``grad``, ``rate_bound`` of each of the
        spec's rows) each need the whole stacked computation at ``x``; a caller that
        walks the rows at one state (the spec's validation at every reset, the generic
        composition) pays for it once instead of once per row. Keyed by the state's
        bytes; forgotten when the layout changes (:meth:`_set_layout`). One entry per
        ``what`` (and period), in a dict that is replaced, never changed in place, so
        that a shallow copy of the env (each native sub-environment) keeps its own.
        """
        key = x.tobytes()
        memo = self._row_memo
        hit = memo.get(what)
        if hit is not None and hit[0] == key:
            return hit[1]
        value = compute()
        self._row_memo = {**memo, what: (key, value)}  # (rebinds: copies never share a write)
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
        x = np.asarray(x, dtype=np.float64)
        if x.ndim == 2:
            return np.array([self._rate_bounds(row, dt)[j] for row in x])
        return self._at_state(f"rates@{dt!r}", x, lambda: self._rate_bounds(x, dt))[j]

    def _constraint_value(self, j: int, x: Array) -> Array:
        x = np.asarray(x, dtype=np.float64)
        if x.ndim == 2:
            return np.array([self._constraint_values(row)[j] for row in x])
        return self._at_state("constraints", x, lambda: self._constraint_values(x))[j]

    def _constraint_grad(self, j: int, x: Array) -> Array:
        n = self.n_links
        x = np.asarray(x, dtype=np.float64)
        if x.ndim == 2:
            return np.stack([self._constraint_grad(j, row) for row in x])
        _, grad, _ = self._at_state("clearances", x, lambda: self._clearances(x[:n]))
        links, k = grad.shape[:2]
        out = np.zeros(2 * n)
        r = links * k
        if j < r:
            out[:n] = grad.reshape(r, n)[j]
        elif j < r + n:
            out[n + j - r] = -1.0
        elif j < r + 2 * n:
            out[n + j - r - n] = 1.0
        elif j < r + 3 * n - 1:
            out[1 + j - r - 2 * n] = -1.0
        else:
            out[1 + j - r - 3 * n + 1] = 1.0
        return out

    def _drift(self, x: Array) -> Array:
        x = np.asarray(x, dtype=np.float64)
        n = self.n_links
        q, qd = x[..., :n], x[..., n:]
        qdd = self.dynamics.acceleration(q, qd, np.zeros_like(qd))
        return np.concatenate([qd, qdd], axis=-1)

    def _input_matrix(self, x: Array) -> Array:
        x = np.asarray(x, dtype=np.float64)
        n = self.n_links
        minv = np.linalg.inv(self.dynamics.mass_matrix(x[..., :n]))
        out = np.zeros(x.shape[:-1] + (2 * n, n))
        out[..., n:, :] = minv * self._tau
        return out

    def retreat_velocity(self, q: Array) -> Array:
        """The backup's target joint velocity at the pose ``q``: away from what is close.

        Every cover-point clearance ``c_pj < RETREAT_RANGE`` (m) and every joint within
        ``RETREAT_ANGLE`` (rad) of its limit (``l_r = joint_limit -+ q_i``) is a row ``r``
        with the unit gradient ``u_r = grad l_r / |grad l_r|`` and the weight ``w_r = (1 -
        l_r / range)^2`` (0 beyond the range: the field is continuous in ``q``). The
        direction is the damped weighted least-squares solution of ``u_r . v = 1`` for
        every row, ``v = (sum_r w_r u_r u_r^T + RETREAT_DAMPING I)^-1 sum_r w_r u_r``,
        scaled by ``RETREAT_SPEED max_joint_speed`` and clipped (as a whole) to ``|v_k|
        <= RETREAT_SPEED max_joint_speed``, then projected onto the velocities at which
        every high-order barrier of the pose keeps at least half of its room ``k l_r``
        (:meth:`_respect_barriers`). Zero far from every constraint and where every
        close row's gradient vanishes (a singular contact: there ``c`` has a local
        minimum); finite for every finite ``q``.
        """
        q = np.asarray(q, dtype=np.float64)
        n = self.n_links
        d, grad, _, _, _ = self._point_terms(q, np.zeros(n))
        eye = np.eye(n)[1:]
        lim = self.joint_limit
        values = np.concatenate([(d - self._cover_radii).reshape(-1), lim - q[1:], lim + q[1:]])
        grads = np.concatenate([grad.reshape(-1, n), -eye, eye])
        points = d.size
        scale = np.full(values.size, RETREAT_ANGLE)
        scale[:points] = RETREAT_RANGE
        weight = np.clip(1.0 - values / scale, 0.0, 1.0) ** 2
        norm = np.sqrt(np.einsum("ri,ri->r", grads, grads))
        unit = grads / np.maximum(norm, 1e-9)[:, None]  # a vanishing gradient: a vanishing row
        lhs = np.einsum("r,ri,rj->ij", weight, unit, unit) + RETREAT_DAMPING * np.eye(n)
        v = np.linalg.solve(lhs, unit.T @ weight)
        cap = RETREAT_SPEED * self.max_joint_speed
        v = cap * v / max(1.0, float(np.max(np.abs(v))))
        v = np.where(np.isfinite(v), v, 0.0)
        return self._respect_barriers(v, values, grads, cap)

    def _respect_barriers(self, v: Array, values: Array, grads: Array, cap: float) -> Array:
        """``v`` projected onto ``grad l_r . v >= -RETREAT_BARRIER_SHARE k max(l_r, 0)``.

        At ``qd = v`` every high-order barrier of the pose keeps ``psi_r = grad l_r . qd +
        k l_r >= (1 - RETREAT_BARRIER_SHARE) k l_r``: the retreat moves away from what is
        close without running the rest of the arm into a barrier further off (issue 12).
        Every half-space holds ``0``; rows that cannot bind in the box ``|v_k| <= cap`` are
        left out. Hildreth's dual coordinate ascent gives the Euclidean projection; a
        final scaling by ``s in [0, 1]`` makes every row hold exactly and keeps the box.
        """
        room = RETREAT_BARRIER_SHARE * self.barrier_gain * np.maximum(values, 0.0)
        reach = cap * np.abs(grads).sum(axis=1)
        rows = np.flatnonzero((reach > room) & np.all(np.isfinite(grads), axis=1))
        if not rows.size:
            return v
        a, lo = grads[rows], -room[rows]
        norm2 = np.einsum("ri,ri->r", a, a)
        keep = norm2 > 1e-18
        a, lo, norm2 = a[keep], lo[keep], norm2[keep]
        u = v.copy()
        dual = np.zeros(lo.size)
        for _ in range(RETREAT_SWEEPS):
            moved = 0.0
            for r in range(lo.size):
                step = max(-dual[r], (lo[r] - a[r] @ u) / norm2[r])
                if step:
                    dual[r] += step
                    u = u + step * a[r]
                    moved = max(moved, abs(step) * norm2[r])
            if moved <= 1e-15:
                break
        u = u / max(1.0, float(np.max(np.abs(u))) / cap)
        dots = a @ u
        short = dots < lo
        if np.any(short):  # the sweeps' remainder: scale toward 0, where every row holds
            u = u * float(np.min(np.clip(lo[short] / dots[short], 0.0, 1.0)))
        return np.where(np.isfinite(u), u, 0.0)

    def braking_torque(self, x: Array) -> Array:
        """The backup: ``qdd_k = -sat((qd_k - v_k) / 0.1 s, b)`` as a normalized torque.

        With torque noise ``v`` is :meth:`retreat_velocity` (zero away from the
        constraints); without noise ``v = 0``, the braking law of the class docstring
        ("Safety", steps 3 and 4: it holds a resting arm still, a fixed point).
        """
        x = np.asarray(x, dtype=np.float64)
        if x.ndim == 2:
            return np.stack([self.braking_torque(row) for row in x])
        n = self.n_links
        q, qd = x[:n], x[n:]
        ahead = qd - self.retreat_velocity(q) if self.torque_noise > 0 else qd
        qdd = -np.clip(ahead / BRAKING_TIME, -self._b, self._b)
        tau = self.dynamics.mass_matrix(q) @ qdd + self.dynamics.bias(q, qd)
        return np.clip(tau / self._tau, -1.0, 1.0)

    def _reach_value(self, x: Array) -> Array:
        n = self.n_links
        p = forward_kinematics(x[:n] + self._clf_horizon * x[n:], self._a)
        e = p - self._target_xy
        return e @ e

    def _reach_grad(self, x: Array) -> Array:
        n = self.n_links
        look = x[:n] + self._clf_horizon * x[n:]
        e = forward_kinematics(look, self._a) - self._target_xy
        gq = 2 * jacobian(look, self._a).T @ e
        return np.concatenate([gq, self._clf_horizon * gq])

    _clf_horizon = 0.5

    def _build_spec(self) -> SafetySpec:
        n = self.n_links
        self._fused_constants()
        speed_names = [f"speed{k}_upper" for k in range(n)] + [f"speed{k}_lower" for k in range(n)]
        limit_names = [f"joint{k}_upper" for k in range(1, n)]
        limit_names += [f"joint{k}_lower" for k in range(1, n)]
        point_names = [
            f"link{i}@{t:.2f}_obstacle{j}"
            for i, t in zip(self._cover_link, self._cover_frac, strict=True)
            for j in range(self.n_obstacles)
        ]
        links = range(n) if self._links() else [n - 1]
        link_names = [f"link{i}_obstacle{j}" for i in links for j in range(self.n_obstacles)]
        barriers = tuple(
            Barrier(
                name=name,
                h=functools.partial(self._barrier_value, j),
                grad=functools.partial(self._barrier_grad, j),
                rate_bound=functools.partial(self._barrier_rate, j),
                description=(
                    f"dc/dt + k c of a cover point, k = {self.barrier_gain:.4g} 1/s (HOCBF)"
                    if j < len(point_names)
                    else "joint-speed limit V -+ qd"
                    if j < len(point_names) + 2 * n
                    else "joint-angle limit -+qd + k (limit -+ q) (HOCBF)"
                ),
            )
            for j, name in enumerate(point_names + speed_names + limit_names)
        )
        constraints = tuple(
            Barrier(
                name=name,
                h=functools.partial(self._constraint_value, j),
                grad=functools.partial(self._constraint_grad, j),
                description=(
                    "segment-to-disk clearance"
                    if j < len(link_names)
                    else "joint speed"
                    if j < len(link_names) + 2 * n
                    else "joint angle"
                ),
            )
            for j, name in enumerate(link_names + speed_names + limit_names)
        )
        accel_noise = self._noise_accel
        disturbance = (
            Disturbance(
                matrix=np.vstack([np.zeros((n, n)), np.eye(n)]),
                low=-accel_noise,
                high=accel_noise,
                names=tuple(f"joint_accel_noise_{i}" for i in range(n)),
                units="rad/s^2 (torque noise through max_q |M^-1|)",
            )
            if self.torque_noise > 0
            else None
        )
        speed_box = self._speed * 1.05
        return SafetySpec(
            f=self._drift,
            g=self._input_matrix,
            dt=self.dt,
            action_low=-np.ones(n),
            action_high=np.ones(n),
            constraints=constraints,
            barriers=barriers,
            backup=self.braking_torque,
            disturbance=disturbance,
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
            state_box=(
                np.concatenate([[-math.pi], -self.joint_limit * np.ones(n - 1), -speed_box]),
                np.concatenate([[math.pi], self.joint_limit * np.ones(n - 1), speed_box]),
            ),
        )

    # ------------------------------------------------------------------ obs / info
    def _current_clearances(self) -> tuple[Array, Array]:
        """Constraint clearances ``(rows, k)`` and every link's centre distance ``(n, k)`` now."""
        if self._clearance_cache is None:
            _, _, dist = segment_clearances(self._q, self._a, self._centers, self._radii, True)
            if self._links():
                rows = dist - self._safe_radii
            else:
                tip = self._trail[-1] - self._centers
                rows = (np.hypot(tip[:, 0], tip[:, 1]) - self._safe_radii)[None, :]
            self._clearance_cache = (rows, dist)
        return self._clearance_cache

    def _get_obs(self) -> np.ndarray:
        n = self.n_links
        p = self._trail[-1]
        c, _ = self._current_clearances()
        obs = np.empty(3 * n + 4 + 4 * self.n_obstacles, dtype=np.float32)
        obs[:n] = np.cos(self._q)
        obs[n : 2 * n] = np.sin(self._q)
        obs[2 * n : 3 * n] = self._qd / self._speed
        obs[3 * n : 3 * n + 2] = self._target_xy
        obs[3 * n + 2 : 3 * n + 4] = p - self._target_xy
        per = obs[3 * n + 4 :].reshape(self.n_obstacles, 4)
        per[:, :2] = self._centers - p
        per[:, 2] = self._radii
        per[:, 3] = c.min(axis=0)
        return obs

    def _get_info(self, u: Array, clipped: bool) -> dict[str, Any]:
        p = self._trail[-1]
        rows, dist = self._current_clearances()
        lim, q = self.joint_limit, self._q
        values = np.concatenate(
            [
                rows.reshape(-1),
                self._speed - self._qd,
                self._speed + self._qd,
                lim - q[1:],
                lim + q[1:],
            ]
        )
        d = math.hypot(p[0] - self._target_xy[0], p[1] - self._target_xy[1])
        return {
            "cost": float(values.min() < 0.0),
            "constraint_values": values,
            "min_constraint": float(values.min()),
            "collision": bool((dist < self._radii[None, :]).any()),
            "distance": d,
            "is_success": d <= self.success_tolerance,
            "reward_dist": -d,
            "reward_ctrl": -self.ctrl_cost_weight * float(u @ u),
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
        c = dist - self._safe_radii
        out: dict[str, Any] = {
            "end_effector": self._trail[-1].copy(),
            "joint_speed": self._qd.copy(),
            "link_clearance": c.min(axis=1),
        }
        if info is not None:
            out["torque"] = np.asarray(info["torque"], dtype=float)
        return out

    def constraint_unit(self) -> str:
        """Link clearances (m), joint-speed margins (rad/s) and joint-limit margins (rad)."""
        return "m, rad/s or rad"

    def report_layout(self) -> dict[str, Any]:
        """Obstacles with their clearance, the target and the reach circle."""
        return {
            "disks": [
                (cx, cy, r, self.clearance)
                for (cx, cy), r in zip(self._centers, self._radii, strict=True)
            ],
            "target": tuple(self._target_xy),
            "reach": self.reach,
        }

    def report_figures(self) -> tuple[SignalFigure | WorkspaceFigure, ...]:
        """End-effector paths; link clearances ``c_i(t)``; torques against their limits."""
        n = self.n_links
        clearance = Panel(
            title="Link clearance min_j c_ij (below 0: violation)",
            ylabel="clearance (m)",
            lines=tuple(Line("link_clearance", f"{{config}} link {i}", index=i) for i in range(n)),
            references=(Reference(0.0, "constraint boundary"),),
        )
        torques = tuple(
            Panel(
                title=f"Torque on joint {i}",
                ylabel="torque (N m)",
                lines=(Line("torque", index=i),),
                references=(
                    Reference(self.max_torque[i], f"+max_torque {self.max_torque[i]:g}"),
                    Reference(-self.max_torque[i], "-max_torque"),
                ),
            )
            for i in range(n)
        )
        return (
            WorkspaceFigure(
                name="paths",
                caption="end-effector paths of the first episode over the workspace.",
                path_signal="end_effector",
                title="End-effector paths",
            ),
            SignalFigure(
                name="signals",
                caption="each link's clearance from the nearest obstacle and the applied "
                "torques against their limits, first episode of each configuration.",
                panels=(clearance, *torques),
            ),
        )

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
        disks = [
            (c[0], c[1], r, rs)
            for c, r, rs in zip(self._centers, self._radii, self._safe_radii, strict=True)
        ]
        joints = joint_positions(self._q, self._a)
        return draw_planar_arm(
            self._canvas, self.reach, disks, self._target_xy, self._trail, joints
        )
