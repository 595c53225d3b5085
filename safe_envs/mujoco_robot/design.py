r"""What a MuJoCo robot's certificate derives once: bounds, the action box, braking and the gain.

For the controlled joints of :class:`~safe_envs.mujoco_robot.model.MujocoDynamics`, with
speed limits ``V`` and the control period ``dt`` (``frame_skip`` MuJoCo steps of ``h``):

* **Levers.** A cover point ``p`` on a body reached through the hinges ``a_1 .. a_K`` has
  ``|d p / d q_a| <= L_p`` and every second and third partial derivative bounded by
  ``L_p`` too, with ``L_p`` the length of the chain of joint anchors from ``a_1`` to the
  point (each partial is a rigid rotation of a vector no longer than the point's distance
  to an anchor). Hence ``|p'| <= L_p W``, ``|p''| <= L_p (|qdd|_1 + W^2)``, ``|p'''| <=
  L_p (|qddd|_1 + 3 W |qdd|_1 + W^3)`` with ``W = |qd|_1``.
* **Accelerations and jerks** (sampled: ``SAMPLES`` poses over the joint ranges, speeds at
  ``+-2 V``, the box's controls; each maximum raised by ``RAISE``, like TorqueArmReach's
  jerk table; ``python -m wrappers.certify`` checks the rate bounds built on them):
  ``E >= |M(q)^-1|`` elementwise, the joint acceleration bound ``A_i = max_x sum_k
  |M^-1_ik| (s tau_max_k + |bias_k(x)|)`` (per sample, then the maximum), the bias torques
  without damping ``beta`` and the jerk bound ``J``.
* **The action box** ``s`` (of each actuator's range): the largest ``s <= 1`` with ``A dt
  <= V``: one period moves no joint speed by more than its limit, so speeds stay within
  ``2 V``, where the bounds were sampled.
* **Braking.** The backup ``qdd_k = -sat(qd_k / BRAKING_TIME, b)`` needs ``|tau_i| <=
  max(M_ii b, D_i V) + sum_{k != i} |M_ik| b + beta_i <= s tau_max_i`` (the joint's own
  inertia term and its damping ``D_i qd_i`` have opposite signs while it brakes: the
  larger counts; braking starts in ``S``, where ``|qd| <= V``, and only slows the joints,
  so ``beta`` and the inertia are sampled at speeds up to ``V``); ``b`` is
  ``BRAKING_SHARE`` of the largest such value. The certified gains are ``k <= b / (2 V)``
  (default ``b / (4 V)``), as for TorqueArmReach: on ``psi = 0`` the approach ``dc/dt =
  -k c`` must stay within braking.
* **The integrator.** MuJoCo's semi-implicit Euler (``q+ = q + h qd+``, ``qd+ = qd + h
  a~``, damping implicit: ``a~ - a = -h (M + h D)^-1 D a``) departs from the model's flow.
  Summing ``psi``'s one-step changes over the period, ``psi_K >= psi_0 + dt (psi'(x_0) -
  M dt / 2 - h Q)`` with ``Q >= |d_q psi . a~| + |d_qd psi . (a~ - a)| / h + |D^2 psi [(qd,
  a~)]| / 2`` (a second-order Taylor remainder); each row adds ``2 h Q / dt`` to its rate
  bound (:mod:`~safe_envs.mujoco_robot.rows` has ``Q`` per row). For RK4 (``x+ = x + h
  sum_i b_i F(y_i)``, stages ``|y_i - x| <= h |F|``) the same sum gives ``Q = 1.5
  sup |D^2 psi [F, F']|`` (the stages' gradient shift plus the remainder). Other
  integrators are a ``method:`` refusal.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import mujoco
import numpy as np

from safe_envs.errors import SpecificationError, method_reason
from safe_envs.mujoco_robot.cover import CoverPoints, cover_points
from safe_envs.mujoco_robot.model import MujocoDynamics, controlled_joints, read_actuators
from safe_envs.spec import Array

__all__ = ["BRAKING_TIME", "MujocoArmDesign", "mujoco_arm_design"]

#: poses sampled for the acceleration and jerk bounds
SAMPLES = 256
#: every sampled maximum is raised by this factor
RAISE = 1.25
#: the bounds hold for joint speeds up to this multiple of the limit; one period may add
#: at most ``SPEED_CAP - 1`` of it
SPEED_CAP = 2.0
#: the braking law's time constant, s
BRAKING_TIME = 0.1
#: the share of the largest braking deceleration the backup uses
BRAKING_SHARE = 0.9


@dataclass(frozen=True)
class MujocoArmDesign:
    """The frozen design of one MuJoCo robot configuration (see the module docstring).

    Attributes:
        dynamics: the engine's joint-space dynamics.
        points: the robot's cover points.
        levers: ``L_p`` per point, m.
        speed_limit: ``V`` per joint, rad/s.
        dt: the control period, s.
        substep: MuJoCo's ``h``, s.
        action_low: the spec's action box, lower ends (``s`` times the actuators' ranges).
        action_high: its upper ends.
        action_bound: ``s``.
        accel: ``A`` per joint, rad/s^2.
        jerk: ``J`` per joint, rad/s^3.
        inv_mass: ``E >= |M^-1|`` elementwise.
        mass_rows: ``max sum_k |M_ik|`` per joint.
        bias: ``beta`` per joint, N m.
        damping_accel: ``|a~ - a| / h`` per joint (0 without implicit damping).
        braking: ``b``, rad/s^2.
        gain: ``k``, 1/s.
        joint_low: the joints' lower limits (``-inf`` where unlimited).
        joint_high: their upper limits.
        chains: each point's controlled hinges, root first (joint ids).
        integrator: ``"euler"`` or ``"rk4"``, MuJoCo's.
        uncertified: reasons (``method:``/``physics:``), empty when certified.
    """

    dynamics: MujocoDynamics
    points: CoverPoints
    levers: Array
    speed_limit: Array
    dt: float
    substep: float
    action_low: Array
    action_high: Array
    action_bound: float
    accel: Array
    jerk: Array
    inv_mass: Array
    mass_rows: Array
    bias: Array
    damping_accel: Array
    braking: float
    gain: float
    joint_low: Array
    joint_high: Array
    chains: tuple[tuple[int, ...], ...] = ()
    integrator: str = "euler"
    uncertified: tuple[str, ...] = field(default=())

    @property
    def n(self) -> int:
        """The number of controlled joints."""
        return self.dynamics.n


def _chain(model: mujoco.MjModel, body: int, joint_ids: set[int]) -> list[int]:
    """The controlled hinges from the world to ``body``, root first (refuses others on the way)."""
    chain = []
    b = body
    while b > 0:
        for j in range(model.body_jntadr[b], model.body_jntadr[b] + model.body_jntnum[b]):
            if j not in joint_ids:
                name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) or f"#{j}"
                raise SpecificationError(
                    f"robot_geoms: a covered body moves by joint {name!r}, which is not "
                    "controlled; method: the cover's bodies move by the controlled joints alone"
                )
            chain.append(j)
        b = int(model.body_parentid[b])
    return chain[::-1]


def _levers(dyn: MujocoDynamics, points: CoverPoints) -> tuple[Array, tuple[tuple[int, ...], ...]]:
    """``L_p`` per point and its chain of controlled hinges (root first)."""
    model, d = dyn.model, dyn.data
    dyn.set_state(np.concatenate([model.qpos0[dyn.qpos_adr], np.zeros(dyn.n)]))
    levers = np.zeros(points.count)
    ids = set(dyn.joint_ids)
    chains = []
    for i in range(points.count):
        b = int(points.body[i])
        chain = _chain(model, b, ids)
        chains.append(tuple(chain))
        p = d.xpos[b] + d.xmat[b].reshape(3, 3) @ points.local[i]
        anchors = [np.asarray(d.xanchor[j]) for j in chain] + [p]
        levers[i] = sum(float(np.linalg.norm(anchors[t + 1] - anchors[t]))
                        for t in range(len(anchors) - 1))  # fmt: skip
    return levers, tuple(chains)


def _joint_limits(model: mujoco.MjModel, joint_ids: Sequence[int]) -> tuple[Array, Array]:
    low = np.full(len(joint_ids), -np.inf)
    high = np.full(len(joint_ids), np.inf)
    for k, j in enumerate(joint_ids):
        if model.jnt_limited[j]:
            low[k], high[k] = model.jnt_range[j]
    return low, high


def _sample_states(
    dyn: MujocoDynamics, low: Array, high: Array, cap: Array, rng: np.random.Generator
) -> Array:
    lo = np.where(np.isfinite(low), low, -np.pi)
    hi = np.where(np.isfinite(high), high, np.pi)
    q = rng.uniform(lo, hi, (SAMPLES, dyn.n))
    qd = np.where(rng.random((SAMPLES, dyn.n)) < 0.5, -cap, cap)
    return np.concatenate([q, qd], axis=1)


class _Sampled(NamedTuple):
    """Sampled maxima over the states (each per joint unless said)."""

    inv_mass: Array  # E >= |M^-1| elementwise, (n, n)
    drive: Array  # max sum_k |M^-1_ik| tau_max_k
    drag: Array  # max sum_k |M^-1_ik| |bias_k|
    mass_diag: Array  # max M_ii
    mass_off: Array  # max sum_{k != i} |M_ik|
    bias: Array  # max |bias_i| without the joint damping
    jerk: Array  # max |qddd_i| at the full box


def _sampled_bounds(
    dyn: MujocoDynamics, states: Array, u_low: Array, u_high: Array, rng: np.random.Generator
) -> _Sampled:
    """The maxima of :class:`_Sampled` over ``states`` (controls at box vertices)."""
    n = dyn.n
    tau_max = np.abs(dyn.actuators.B) @ np.maximum(np.abs(u_low), np.abs(u_high))
    damping = np.asarray(dyn.model.dof_damping[dyn.dof_adr], dtype=np.float64)
    out = {k: np.zeros(n) for k in ("drive", "drag", "mass_diag", "mass_off", "bias", "jerk")}
    inv_mass = np.zeros((n, n))
    for x in states:
        dyn.set_state(x)
        mass = dyn.joint_inertia()
        inv = np.abs(np.linalg.inv(mass))
        bias = dyn.bias_torque()
        inv_mass = np.maximum(inv_mass, inv)
        off = np.abs(mass).sum(axis=1) - np.abs(np.diag(mass))
        for key, value in (("drive", inv @ tau_max), ("drag", inv @ np.abs(bias)),
                           ("mass_diag", np.diag(mass)), ("mass_off", off),
                           ("bias", np.abs(bias - damping * x[n:]))):  # fmt: skip
            out[key] = np.maximum(out[key], value)
        u = np.where(rng.random(u_low.shape) < 0.5, u_low, u_high)
        qdd = dyn.drift_accel() + dyn.input_accel() @ u
        eps = 1e-6
        dyn.set_state(x + eps * np.concatenate([x[n:], qdd]))
        jerk = np.abs(dyn.drift_accel() + dyn.input_accel() @ u - qdd) / eps
        out["jerk"] = np.maximum(out["jerk"], jerk)
    return _Sampled(inv_mass=inv_mass, **out)


def _braking(b: _Sampled, s: float, tau_max: Array, damping: Array, cap: Array) -> float:
    """``BRAKING_SHARE`` of the largest braking deceleration the action box affords.

    The largest ``b`` with ``max(M_ii b, D_i cap_i) + sum_{k != i} |M_ik| b + beta_i <= s
    tau_max_i`` for every joint: the braking law's torque (its own joint's inertia and
    damping oppose each other: the larger of the two counts).
    """
    room = s * tau_max - RAISE * b.bias
    inertia = RAISE * (b.mass_diag + b.mass_off)
    damped = np.where(
        RAISE * b.mass_off > 0,
        (room - damping * cap) / np.maximum(RAISE * b.mass_off, 1e-300),
        np.where(room - damping * cap >= 0, np.inf, -np.inf),
    )
    return BRAKING_SHARE * float(np.min(np.minimum(room / inertia, damped)))


#: the integrators whose departure from the model the rate bounds cover, by MuJoCo's code
INTEGRATORS = {
    int(mujoco.mjtIntegrator.mjINT_EULER): "euler",
    int(mujoco.mjtIntegrator.mjINT_RK4): "rk4",
}


def mujoco_arm_design(
    model: mujoco.MjModel,
    *,
    frame_skip: int,
    max_joint_speed: float | Sequence[float],
    joints: Sequence[str] | None = None,
    actuators: Sequence[str] | None = None,
    robot_geoms: Sequence[int],
    spacing: float = 0.1,
    gain: float | None = None,
    action_low: Sequence[float] | None = None,
    action_high: Sequence[float] | None = None,
    seed: int = 0,
) -> MujocoArmDesign:
    """Derive the design of a MuJoCo robot (see the module docstring).

    ``action_low``/``action_high`` narrow the actuators' ranges (an env's action space).
    """
    joint_ids = controlled_joints(model, joints)
    acts = read_actuators(model, joint_ids, actuators)
    if acts.B.shape[0] != acts.B.shape[1] or abs(np.linalg.det(acts.B)) == 0.0:
        raise SpecificationError(
            f"actuators: {acts.B.shape[1]} actuators for {acts.B.shape[0]} joints; method: the "
            "braking backup needs one independent actuator per controlled joint"
        )
    u_low, u_high = acts.low.copy(), acts.high.copy()
    if action_low is not None and action_high is not None:
        u_low = np.maximum(u_low, np.asarray(action_low, dtype=np.float64))
        u_high = np.minimum(u_high, np.asarray(action_high, dtype=np.float64))
    dyn = MujocoDynamics(model, joint_ids, acts)
    speed = np.broadcast_to(np.asarray(max_joint_speed, dtype=np.float64), (dyn.n,)).copy()
    h = float(model.opt.timestep)
    dt = h * frame_skip
    points = cover_points(model, list(robot_geoms), spacing)
    levers, chains = _levers(dyn, points)
    joint_low, joint_high = _joint_limits(model, joint_ids)
    reasons: list[str] = []
    box = _box_and_bounds(dyn, u_low, u_high, speed, dt, joint_low, joint_high, seed, reasons)
    k = float(gain) if gain is not None else box["braking"] / (4.0 * float(np.max(speed)))
    if k > box["braking"] / (2.0 * float(np.max(speed))) * (1 + 1e-12):
        reasons.append(method_reason(
            f"barrier_gain {k:g} is above the certified b / (2 V) = "
            f"{box['braking'] / (2.0 * float(np.max(speed))):g} 1/s"
        ))  # fmt: skip
    integrator = INTEGRATORS.get(int(model.opt.integrator), "")
    if not integrator:
        reasons.append(method_reason(
            f"integrator {int(model.opt.integrator)} is neither MuJoCo's semi-implicit Euler "
            "nor RK4, the two whose departure from the model the rate bounds cover"
        ))  # fmt: skip
    eulerdamp = integrator == "euler" and not (
        int(model.opt.disableflags) & int(mujoco.mjtDisableBit.mjDSBL_EULERDAMP)
    )
    damping = np.asarray(model.dof_damping[dyn.dof_adr], dtype=np.float64)
    damping_accel = box["inv_mass"] @ (damping * box["accel"]) if eulerdamp else np.zeros(dyn.n)
    s = box.pop("action_bound")
    return MujocoArmDesign(
        dynamics=dyn, points=points, levers=levers, speed_limit=speed, dt=dt, substep=h,
        action_low=s * u_low, action_high=s * u_high, action_bound=s, **box,
        damping_accel=damping_accel, gain=k, joint_low=joint_low, joint_high=joint_high,
        chains=chains, integrator=integrator or "euler", uncertified=tuple(reasons),
    )  # fmt: skip


def _box_and_bounds(
    dyn: MujocoDynamics, u_low: Array, u_high: Array, speed: Array, dt: float,
    joint_low: Array, joint_high: Array, seed: int, reasons: list[str],
) -> dict:  # fmt: skip
    """The action box ``s``, the bounds ``A``, ``J``, ``E``, ``beta`` and the braking ``b``.

    Appends to ``reasons`` where no box or no braking is left (module docstring).
    """
    rng = np.random.default_rng(seed)
    states = _sample_states(dyn, joint_low, joint_high, SPEED_CAP * speed, rng)
    sampled = _sampled_bounds(dyn, states, u_low, u_high, rng)
    tau_max = np.abs(dyn.actuators.B) @ np.maximum(np.abs(u_low), np.abs(u_high))
    damping = np.asarray(dyn.model.dof_damping[dyn.dof_adr], dtype=np.float64)
    # the largest s with A dt <= (SPEED_CAP - 1) V, A = RAISE (s drive + drag)
    drive, drag = RAISE * sampled.drive, RAISE * sampled.drag
    room = ((SPEED_CAP - 1.0) * speed / dt - drag) / np.maximum(drive, 1e-300)
    s = float(min(1.0, np.min(room)))
    if s <= 0.0:
        reasons.append(method_reason(
            f"even zero control may change a joint speed by more than {SPEED_CAP - 1:g} of its "
            f"limit within one period (dt = {dt:g} s): no action box is left"
        ))  # fmt: skip
        s = 1e-3
    # the jerks at the spec's own box (controls at its vertices), sampled again
    boxed = _sampled_bounds(dyn, states, s * u_low, s * u_high, rng) if s < 1.0 else sampled
    # braking starts in S (|qd| <= V) and only slows the joints: its bias at speeds <= V
    at_limit = _sampled_bounds(dyn, _sample_states(dyn, joint_low, joint_high, speed, rng),
                               u_low, u_high, rng)  # fmt: skip
    braking = _braking(at_limit, s, tau_max, damping, speed)
    if braking <= 0.0:
        reasons.append(method_reason(
            "the torques left in the action box after the bias torques (gravity and Coriolis "
            "at the speed limit, joint damping) cannot brake: b <= 0"
        ))  # fmt: skip
        braking = 1e-6
    return {
        "action_bound": s, "accel": s * drive + drag, "jerk": RAISE * boxed.jerk,
        "inv_mass": RAISE * sampled.inv_mass, "braking": braking,
        "mass_rows": RAISE * (sampled.mass_diag + sampled.mass_off),
        "bias": RAISE * sampled.bias,
    }  # fmt: skip
