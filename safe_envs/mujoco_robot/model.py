"""A MuJoCo model's joint-space dynamics, read from the engine: ``M(q) qdd = tau(q, qd) + B u``.

For the controlled hinge joints ``q`` of a MuJoCo model (``x = (q, qd)``, ``2 n``) and
its actuators (``u``, ``m``), MuJoCo's smooth dynamics are control-affine::

    qdd = M(q)^-1 (qfrc_passive - qfrc_bias + qfrc_actuator(q, qd, 0))  +  M(q)^-1 B u
        = a(x) + G(q) u,

with ``M`` the joint-space inertia (armature included, ``mj_fullM``), ``qfrc_bias`` the
Coriolis, centrifugal and gravity forces (``mj_rne``), ``qfrc_passive`` the joint damping
and stiffness, the actuators' bias (a position servo's ``-kp q - kv qd``) at zero control,
and ``B`` the actuators' gains times their gears. MuJoCo computes every term:
:class:`MujocoDynamics` sets the state in a private ``MjData`` of a copy of the model with
contacts and constraints disabled (``qacc`` is then ``qacc_smooth``: no joint-limit or
contact forces, which the spec does not model) and reads them. What is control-affine is
checked at construction (:func:`read_actuators`): an actuator must act on one controlled
hinge through a joint transmission, with a fixed gain, an affine or no bias, no activation
dynamics (``dyntype`` none) and, for a servo, no force clamp; anything else is refused by
name, as is a controlled joint coupled in ``M`` to a degree of freedom outside the set.

The state's angles are MuJoCo's ``qpos`` of the joints (not wrapped), its rates ``qvel``.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from safe_envs.errors import SpecificationError
from safe_envs.spec import Array

__all__ = ["ActuatorMap", "MujocoDynamics", "controlled_joints", "read_actuators"]

_HINGE = int(mujoco.mjtJoint.mjJNT_HINGE)
_TRN_JOINT = int(mujoco.mjtTrn.mjTRN_JOINT)
_GAIN_FIXED = int(mujoco.mjtGain.mjGAIN_FIXED)
_BIAS_NONE = int(mujoco.mjtBias.mjBIAS_NONE)
_BIAS_AFFINE = int(mujoco.mjtBias.mjBIAS_AFFINE)
_DYN_NONE = int(mujoco.mjtDyn.mjDYN_NONE)


def _name(model: mujoco.MjModel, kind: mujoco.mjtObj, i: int) -> str:
    return mujoco.mj_id2name(model, kind, i) or f"#{i}"


def controlled_joints(model: mujoco.MjModel, joints: Sequence[str] | None = None) -> list[int]:
    """The joint ids of ``joints`` (names), or of every actuated hinge when ``None``.

    Raises :class:`SpecificationError` naming a joint that does not exist or is not a
    hinge (slide, ball and free joints are outside this module's kinematic bounds).
    """
    if joints is None:
        ids = sorted(
            {int(model.actuator_trnid[a, 0]) for a in range(model.nu)
             if model.actuator_trntype[a] == _TRN_JOINT}
        )  # fmt: skip
    else:
        ids = []
        for name in joints:
            j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
            if j < 0:
                names = [_name(model, mujoco.mjtObj.mjOBJ_JOINT, i) for i in range(model.njnt)]
                raise SpecificationError(f"joints: no joint named {name!r}; the model has {names}")
            ids.append(j)
    for j in ids:
        if model.jnt_type[j] != _HINGE:
            raise SpecificationError(
                f"joints: {_name(model, mujoco.mjtObj.mjOBJ_JOINT, j)!r} is not a hinge "
                f"(type {int(model.jnt_type[j])}); method: the spec's kinematic bounds cover "
                "hinge joints only"
            )
    if not ids:
        raise SpecificationError("joints: the model has no actuated hinge joint to control")
    return ids


@dataclass(frozen=True)
class ActuatorMap:
    """How each action coordinate reaches the joints: ``tau = B u`` plus the zero-control bias.

    Attributes:
        ids: the actuator ids, in action order.
        B: ``(n, m)``, joint torque per unit control (gain times gear).
        low: the largest admissible control box, lower ends (the model's ``ctrlrange``
            where limited, a motor's ``forcerange / gain`` where force-limited).
        high: its upper ends.
        names: the actuators' names.
    """

    ids: tuple[int, ...]
    B: Array
    low: Array
    high: Array
    names: tuple[str, ...]


def _actuator_problem(model: mujoco.MjModel, a: int, dof_of: dict[int, int]) -> str:
    """Why actuator ``a`` is not a control-affine torque on a controlled hinge (``""``: it is)."""
    if model.actuator_trntype[a] != _TRN_JOINT:
        return "acts through a non-joint transmission"
    if int(model.actuator_trnid[a, 0]) not in dof_of:
        return "drives a joint outside the controlled set"
    if model.actuator_dyntype[a] != _DYN_NONE:
        return "has activation dynamics (dyntype is not none: the control enters a filter state)"
    if model.actuator_gaintype[a] != _GAIN_FIXED:
        return "has a state-dependent gain (gaintype is not fixed)"
    if model.actuator_biastype[a] not in (_BIAS_NONE, _BIAS_AFFINE):
        return "has a non-affine bias"
    if model.actuator_forcelimited[a] and model.actuator_biastype[a] != _BIAS_NONE:
        return "clamps its force while its bias depends on the state (a force-limited servo)"
    if model.actuator_gainprm[a, 0] == 0.0:
        return "has zero gain"
    return ""


def read_actuators(
    model: mujoco.MjModel, joint_ids: Sequence[int], actuators: Sequence[str] | None = None
) -> ActuatorMap:
    """The control-affine map of ``actuators`` (names; every actuator when ``None``).

    Raises :class:`SpecificationError` (``method:``) for an actuator that is not a
    fixed-gain, activation-free torque on one controlled hinge (see the module docstring).
    """
    dof_of = {int(j): k for k, j in enumerate(joint_ids)}
    if actuators is None:
        ids = list(range(model.nu))
    else:
        ids = []
        for name in actuators:
            a = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, name)
            if a < 0:
                raise SpecificationError(f"actuators: no actuator named {name!r}")
            ids.append(a)
    B = np.zeros((len(joint_ids), len(ids)))
    low, high = np.full(len(ids), -np.inf), np.full(len(ids), np.inf)
    for col, a in enumerate(ids):
        problem = _actuator_problem(model, a, dof_of)
        if problem:
            raise SpecificationError(
                f"actuators: {_name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, a)!r} {problem}; "
                "method: the spec's model is control-affine torques on the controlled hinges"
            )
        gain = float(model.actuator_gainprm[a, 0]) * float(model.actuator_gear[a, 0])
        B[dof_of[int(model.actuator_trnid[a, 0])], col] = gain
        if model.actuator_ctrllimited[a]:
            low[col], high[col] = model.actuator_ctrlrange[a]
        if model.actuator_forcelimited[a]:  # a motor: |gain0 u| within forcerange
            lo, hi = sorted(model.actuator_forcerange[a] / model.actuator_gainprm[a, 0])
            low[col], high[col] = max(low[col], lo), min(high[col], hi)
    if not np.all(np.isfinite(low) & np.isfinite(high)):
        raise SpecificationError(
            "actuators: every actuator needs a bounded control (ctrllimited or a motor's "
            "forcelimited); method: the certificate's braking budget needs a bounded input"
        )
    names = tuple(_name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, a) for a in ids)
    return ActuatorMap(tuple(ids), B, low, high, names)


class MujocoDynamics:
    """``a(x)``, ``G(q)``, ``M(q)`` and the point kinematics of the controlled joints, from MuJoCo.

    Holds a copy of the model with contacts and constraints disabled and its own
    ``MjData``; every other degree of freedom stays at the model's ``qpos0`` and rest.
    Not thread-safe (one private ``MjData``): give each thread its own.

    Args:
        model: the MuJoCo model (not modified).
        joint_ids: the controlled hinge joints (:func:`controlled_joints`).
        actuators: their actuators (:func:`read_actuators`).
    """

    def __init__(
        self, model: mujoco.MjModel, joint_ids: Sequence[int], actuators: ActuatorMap
    ) -> None:
        self.model = copy.copy(model)
        self.model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT) | int(
            mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
        )
        self.data = mujoco.MjData(self.model)
        self.joint_ids = tuple(int(j) for j in joint_ids)
        self.qpos_adr = np.array([model.jnt_qposadr[j] for j in self.joint_ids])
        self.dof_adr = np.array([model.jnt_dofadr[j] for j in self.joint_ids])
        self.n = len(self.joint_ids)
        self.actuators = actuators
        self._full_m = np.zeros((model.nv, model.nv))
        self._jacp = np.zeros((3, model.nv))
        self._set(self.model.qpos0[self.qpos_adr], np.zeros(self.n))
        self._check_decoupled()

    def _check_decoupled(self) -> None:
        """Refuse a controlled joint coupled in ``M`` to a degree of freedom outside the set."""
        full = self.full_mass()
        others = np.setdiff1d(np.arange(self.model.nv), self.dof_adr)
        if others.size and np.any(np.abs(full[np.ix_(self.dof_adr, others)]) > 0.0):
            raise SpecificationError(
                "joints: the controlled joints are coupled in the mass matrix to other degrees "
                "of freedom (a floating base or a joint left out between them); method: the "
                "spec models the controlled joints alone"
            )

    # ------------------------------------------------------------------ state
    def _set(self, q: Array, qd: Array) -> None:
        d = self.data
        d.qpos[self.qpos_adr] = q
        d.qvel[self.dof_adr] = qd
        d.ctrl[:] = 0.0
        mujoco.mj_forward(self.model, d)

    def set_state(self, x: Array) -> None:
        """Put ``x = (q, qd)`` into the private data and run MuJoCo's forward pass (no control)."""
        x = np.asarray(x, dtype=np.float64)
        self._set(x[: self.n], x[self.n :])

    # ------------------------------------------------------------ at the set state
    def full_mass(self) -> Array:
        """The whole model's ``M`` at the set state (``mj_fullM``), ``(nv, nv)``."""
        mujoco.mj_fullM(self.model, self.data, self._full_m)
        return self._full_m.copy()

    def joint_inertia(self) -> Array:
        """``M(q)`` of the controlled joints at the set state, ``(n, n)``."""
        return self.full_mass()[np.ix_(self.dof_adr, self.dof_adr)]

    def drift_accel(self) -> Array:
        """``a(x)``, the joint accelerations at zero control, ``(n,)``."""
        return self.data.qacc[self.dof_adr].copy()

    def input_accel(self) -> Array:
        """``G(q) = M^-1 B``, ``(n, m)`` (``mj_solveM`` on each column)."""
        full = np.zeros((self.actuators.B.shape[1], self.model.nv))
        full[:, self.dof_adr] = self.actuators.B.T
        out = np.zeros_like(full)
        mujoco.mj_solveM(self.model, self.data, out, full)
        return out[:, self.dof_adr].T.copy()

    def bias_torque(self) -> Array:
        """``qfrc_bias - qfrc_passive - qfrc_actuator(u = 0)`` on the joints: ``M a = -this``."""
        d = self.data
        return (d.qfrc_bias - d.qfrc_passive - d.qfrc_actuator)[self.dof_adr].copy()

    def point_terms(self, body: int, local: Array) -> tuple[Array, Array, Array]:
        """``(p, J, Jdot qd)`` of the point ``local`` (body frame) of ``body`` at the set state.

        ``p`` the world position (3), ``J`` its Jacobian on the controlled joints (3, n)
        (``mj_jac``), ``Jdot qd`` the velocity-product acceleration (3) (``mj_jacDot``).
        """
        d = self.data
        p = d.xpos[body] + d.xmat[body].reshape(3, 3) @ local
        mujoco.mj_jac(self.model, d, self._jacp, None, p, body)
        jac = self._jacp[:, self.dof_adr].copy()
        mujoco.mj_jacDot(self.model, d, self._jacp, None, p, body)
        jdot_qd = self._jacp[:, self.dof_adr] @ d.qvel[self.dof_adr]
        return p, jac, jdot_qd

    def point_jacobian_partials(self, body: int, local: Array) -> Array:
        """``dJ/dq_k`` for every controlled ``k``, ``(n, 3, n)``, of a point at the set state.

        ``mj_jacDot`` at ``qvel = e_k`` is ``sum_l dJ/dq_l (e_k)_l = dJ/dq_k``; the set
        velocity is restored afterwards.
        """
        d = self.data
        qvel = d.qvel.copy()
        p = d.xpos[body] + d.xmat[body].reshape(3, 3) @ local
        out = np.zeros((self.n, 3, self.n))
        for k, dof in enumerate(self.dof_adr):
            d.qvel[:] = 0.0
            d.qvel[dof] = 1.0
            mujoco.mj_comVel(self.model, d)
            mujoco.mj_jacDot(self.model, d, self._jacp, None, p, body)
            out[k] = self._jacp[:, self.dof_adr]
        d.qvel[:] = qvel
        mujoco.mj_comVel(self.model, d)
        return out
