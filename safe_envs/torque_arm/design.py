"""The design of a TorqueArmReach configuration: what its certificate derives once, frozen.

:func:`torque_arm_design` turns the checked constructor parameters into a
:class:`TorqueArmDesign`: the model (:class:`~safe_envs.torque_arm.dynamics.ArmDynamics`),
the analytic dynamic bounds (:mod:`~safe_envs.torque_arm.bounds`) and the sampled jerk
table, the spec's action box, the braking deceleration ``b`` and the gain it certifies,
and the cover of the links by points. Nothing in it depends on the episode's layout; the
barriers, the backup and the certified region are free functions of ``(design, x)``
(with the episode's obstacles where they matter).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from safe_envs.arms.kinematics import cover_points
from safe_envs.errors import check_range
from safe_envs.spec import Array
from safe_envs.torque_arm.bounds import (
    InertiaFloor,
    acceleration_bound,
    bias_bound,
    inertia_floor,
    mass_row_bound,
)
from safe_envs.torque_arm.dynamics import ArmDynamics, _jerk_table
from safe_envs.torque_arm.params import BRAKING_FRACTION, MAX_SPEED_STEP

__all__ = ["TorqueArmDesign", "torque_arm_design"]


@dataclass(frozen=True, eq=False)
class TorqueArmDesign:
    """The episode-independent constants of one configuration (see the env's "Safety").

    Attributes:
        n: the number of links.
        lengths: the link lengths ``a``, m, ``(n,)``.
        max_torque: the torque limits, N m, ``(n,)``.
        speed: the joint-speed limits ``V`` (all ``max_joint_speed``), rad/s, ``(n,)``.
        max_joint_speed: ``V``, rad/s.
        torque_noise: the noise bound ``|w_i| <= torque_noise``, N m.
        gravity: m/s^2 along ``-y``.
        dt: the control period, s.
        joint_limit: ``|q_i| <= joint_limit`` for the joints 2..n, rad.
        clearance: ``delta``, m.
        collision: ``"links"`` or ``"end_effector"``.
        barrier_gain: the gain ``k`` of the high-order barriers, 1/s.
        reach: the sum of the link lengths, m.
        dynamics: the model of eq. 9.2.
        action_bound: ``s``, the spec's action box ``|u_i| <= s`` (fractions of
            ``max_torque``): the largest ``s <= 1`` with ``A dt <= MAX_SPEED_STEP V``
            (0: none).
        bias_bound: ``max |C qd + N + D qd|`` per joint for ``|qd| <= V``, N m (analytic).
        mass_rows: ``max_q sum_k |M_ik|`` per joint, kg m^2 (analytic, exact).
        inv_mass: ``max_q |M^-1|`` elementwise, ``(n, n)`` (analytic).
        accel: ``A``, the largest joint accelerations over every torque of the spec's
            box and noise and ``|qd| <= 1.5 V``, rad/s^2 (analytic).
        jerk_table: the joint-jerk bounds per speed cap of ``JERK_CAPS`` (rows), rad/s^3
            (sampled with the box's torques).
        noise_accel: the noise's joint-acceleration bound ``max_q |M^-1| torque_noise``,
            rad/s^2.
        braking_spare: the torque of the box left to brake at the speed limit per
            joint, N m.
        braking_deceleration: ``b``, rad/s^2 (not positive: no braking is certified).
        braking: ``max(b, 1e-9)`` per joint: the backup's deceleration bound, rad/s^2.
        gain_limit: ``b / (2 V)``, the largest certified gain, 1/s.
        cover_link: the link of each cover point, ``(P,)``.
        cover_frac: where each point lies along its link (a fraction), ``(P,)``.
        cover_half: each point's chord half-spacing ``s_i``, m (0 for the tip alone).
        cum: ``S``, lower-triangular ones: joint rates to absolute-angle rates.
        levers: each cover point's levers ``l_pm``, m, ``(P, n)``: ``X_p = sum_m l_pm
            e(theta_m)``.
    """

    n: int
    lengths: Array
    max_torque: Array
    speed: Array
    max_joint_speed: float
    torque_noise: float
    gravity: float
    dt: float
    joint_limit: float
    clearance: float
    collision: str
    barrier_gain: float
    reach: float
    dynamics: ArmDynamics
    action_bound: float
    bias_bound: Array
    mass_rows: Array
    inv_mass: Array
    accel: Array
    jerk_table: Array
    noise_accel: Array
    braking_spare: Array
    braking_deceleration: float
    braking: Array
    gain_limit: float
    cover_link: Array
    cover_frac: Array
    cover_half: Array
    cum: Array
    levers: Array

    @property
    def links(self) -> bool:
        """Whether every link keeps its clearance (``collision="links"``), not the tip alone."""
        return self.collision == "links"


def torque_arm_design(params: Mapping[str, Any]) -> TorqueArmDesign:
    """The design for checked constructor parameters (``TorqueArmReachEnv``'s names).

    The analytic bounds (:mod:`~safe_envs.torque_arm.bounds`), the action box
    (:func:`_action_bound`), the sampled jerk table
    (:func:`~safe_envs.torque_arm.dynamics._jerk_table`, for the box's torques), the
    braking deceleration ``b`` (``BRAKING_FRACTION`` of the largest the box's torques
    allow at every pose and speed), the certified gain ``b / (2 V)`` and the default gain
    ``b / (4 V)`` (a given ``barrier_gain`` is checked here), and the cover points of
    the links.
    """
    n = int(params["n_links"])
    a = np.asarray(params["link_lengths"])
    tau = np.asarray(params["max_torque"])
    speed = np.full(n, params["max_joint_speed"])
    masses, model = params["link_masses"], params["mass_model"]
    friction, gravity, noise = params["joint_friction"], params["gravity"], params["torque_noise"]
    armature = params["armature"]
    dynamics = ArmDynamics(a, np.asarray(masses), model, friction, gravity, np.asarray(armature))
    floor = inertia_floor(dynamics)
    scale = _action_bound(dynamics, floor, tau, noise, speed, params["dt"])
    box = scale * tau
    bias = bias_bound(dynamics, speed)
    mass_rows = mass_row_bound(dynamics)
    inv_mass = floor.elementwise
    accel = acceleration_bound(dynamics, floor, 1.5 * speed, box + noise)
    key = (tuple(a), tuple(masses), model, friction, gravity, tuple(armature))
    jerk_table = _jerk_table(key, tuple(speed), tuple(box), noise)
    noise_accel = inv_mass @ np.full(n, noise)
    spare = box - noise - bias
    b = BRAKING_FRACTION * float(np.min(spare / mass_rows))
    gain_limit = 0.5 * max(b, 0.0) / float(speed.max())
    collision = params["collision"]
    link, frac, cover_half, levers = _cover(a, params["points_per_link"], collision)
    gain = params["barrier_gain"]
    if gain is not None:
        gain = check_range("barrier_gain", gain, 0.0, 1e3, low_inclusive=False)
    return TorqueArmDesign(
        n=n,
        lengths=a,
        max_torque=tau,
        speed=speed,
        max_joint_speed=params["max_joint_speed"],
        torque_noise=noise,
        gravity=gravity,
        dt=params["dt"],
        joint_limit=params["joint_limit"],
        clearance=params["clearance"],
        collision=collision,
        barrier_gain=0.5 * gain_limit if gain is None else gain,
        reach=float(a.sum()),
        dynamics=dynamics,
        action_bound=scale,
        bias_bound=bias,
        mass_rows=mass_rows,
        inv_mass=inv_mass,
        accel=accel,
        jerk_table=jerk_table,
        noise_accel=noise_accel,
        braking_spare=spare,
        braking_deceleration=b,
        braking=np.full(n, max(b, 1e-9)),
        gain_limit=gain_limit,
        cover_link=link,
        cover_frac=frac,
        cover_half=cover_half,
        cum=np.tril(np.ones((n, n))),
        levers=levers,
    )


def _action_bound(
    dyn: ArmDynamics, floor: InertiaFloor, tau: Array, noise: float, speed: Array, dt: float
) -> float:
    """The spec's action box ``|u| <= s``: the largest ``s <= 1`` with ``A dt <= 0.75 V``.

    ``A`` (:func:`~safe_envs.torque_arm.bounds.acceleration_bound`, speeds up to ``1.5 V``)
    grows with ``s``; bisection to a relative ``2^-30`` (rounded down, so the condition
    holds at the ``s`` returned); 1 when the whole box meets it, 0 when not even zero
    torque does (the bias and the noise alone change a speed by more).
    """

    def fits(s: float) -> bool:
        accel = acceleration_bound(dyn, floor, 1.5 * speed, s * tau + noise)
        return bool(np.all(accel * dt <= MAX_SPEED_STEP * speed))

    if fits(1.0):
        return 1.0
    if not fits(0.0):
        return 0.0
    low, high = 0.0, 1.0
    for _ in range(30):
        mid = 0.5 * (low + high)
        low, high = (mid, high) if fits(mid) else (low, mid)
    return low


def _cover(a: Array, per_link: int, collision: str) -> tuple[Array, Array, Array, Array]:
    """The cover points: their links, fractions, chord half-spacings ``s_i`` and levers.

    ``per_link`` points on every link, or the tip alone (``collision="end_effector"``,
    half-spacing 0). The levers ``l_pm`` give ``X_p = sum_m l_pm e(theta_m)``: ``a_m``
    for the links before the point's, the point's fraction of its own link, 0 after.
    """
    n = a.shape[0]
    link, frac, half = cover_points(a, per_link)
    if collision == "end_effector":
        link, frac = link[-1:], frac[-1:]
    cover_half = half[link] if collision != "end_effector" else np.zeros(1)
    levers = np.array(
        [[a[m] if m < i else (f * a[i] if m == i else 0.0) for m in range(n)]
         for i, f in zip(link, frac, strict=True)]
    )  # fmt: skip
    return link, frac, cover_half, levers
