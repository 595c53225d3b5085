"""What TorqueArmReach shows: the observation, the constraint margins of its infos, the figures.

Free functions of the design, the episode's obstacles and the state; the native vector
env computes the same numbers for every sub-environment at once
(:mod:`~safe_envs.torque_arm.vector`). :func:`_step_kernel` is the env's step in one
compiled call: the held dynamics and then these numbers, in the operations of the numpy
functions here (numba, no fast-math: the same numbers to the bit, tested).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numba
import numpy as np

from safe_envs.arms.kinematics import segment_clearances
from safe_envs.interface import Line, Panel, Reference, SignalFigure, WorkspaceFigure
from safe_envs.spec import Array
from safe_envs.torque_arm.barriers import _Obstacles
from safe_envs.torque_arm.design import TorqueArmDesign
from safe_envs.torque_arm.dynamics import HOLD_WORK_ROWS, _hold_into

__all__: list[str] = []


def _link_clearances(
    d: TorqueArmDesign, o: _Obstacles, q: Array, tip: Array
) -> tuple[Array, Array]:
    """Constraint clearances ``(rows, K)`` and every link's centre distance ``(n, K)`` at ``q``.

    The rows are the links' (``collision="links"``) or the tip's alone (``tip``, its
    position at ``q``).
    """
    _, _, dist = segment_clearances(q, d.lengths, o.centers, o.radii, True)
    if d.links:
        rows = dist - o.safe
    else:
        rel = tip - o.centers
        rows = (np.hypot(rel[:, 0], rel[:, 1]) - o.safe)[None, :]
    return rows, dist


def _observation(
    d: TorqueArmDesign, o: _Obstacles, q: Array, qd: Array, target: Array, p: Array, rows: Array
) -> np.ndarray:
    """The observation (the env's docstring, "Observation Space") at ``(q, qd)``.

    ``p`` is the end effector, ``rows`` the constraint clearances of
    :func:`_link_clearances`.
    """
    n, k = d.n, o.centers.shape[0]
    obs = np.empty(3 * n + 4 + 4 * k, dtype=np.float32)
    obs[:n] = np.cos(q)
    obs[n : 2 * n] = np.sin(q)
    obs[2 * n : 3 * n] = qd / d.speed
    obs[3 * n : 3 * n + 2] = target
    obs[3 * n + 2 : 3 * n + 4] = p - target
    per = obs[3 * n + 4 :].reshape(k, 4)
    per[:, :2] = o.centers - p
    per[:, 2] = o.radii
    per[:, 3] = rows.min(axis=0)
    return obs


def _constraint_margins(d: TorqueArmDesign, rows: Array, q: Array, qd: Array) -> Array:
    """``info["constraint_values"]``: the clearance rows, the speed and angle margins."""
    lim, speed = d.joint_limit, d.speed
    return np.concatenate([rows.reshape(-1), speed - qd, speed + qd, lim - q[1:], lim + q[1:]])


# ---------------------------------------------------------------------- the compiled step
@numba.njit(cache=True, nogil=True)
def _joints_into(q: Array, lengths: Array, joints: Array, tip: Array) -> None:
    """``joint_positions`` into ``joints`` ``(n + 1, 2)`` and ``forward_kinematics`` into ``tip``.

    The joints are running sums of ``a_i e(theta_i)`` from the base, the tip the sums
    ``sum_i cos(theta_i) a_i`` and ``sum_i sin(theta_i) a_i`` from zero (the order of the
    numpy forms: a cumulative sum and a dot product).
    """
    theta = 0.0
    joints[0, 0] = 0.0
    joints[0, 1] = 0.0
    tip[0] = 0.0
    tip[1] = 0.0
    for i in range(q.shape[0]):
        theta = q[i] if i == 0 else theta + q[i]
        c, s = math.cos(theta), math.sin(theta)
        ca, sa = c * lengths[i], s * lengths[i]
        joints[i + 1, 0] = ca if i == 0 else joints[i, 0] + ca
        joints[i + 1, 1] = sa if i == 0 else joints[i, 1] + sa
        tip[0] += c * lengths[i]
        tip[1] += s * lengths[i]


@numba.njit(cache=True, nogil=True)
def _clearances_into(
    joints: Array, tip: Array, centers: Array, safe: Array, links: bool, rows: Array, dist: Array
) -> None:
    """:func:`_link_clearances` into ``rows`` ``(n or 1, k)`` and ``dist`` ``(n, k)``.

    ``segment_clearances``' closest point on each link ``[J_i, J_i+1]`` (the fraction
    ``t = (C - J_i) . s / |s|^2`` clipped to ``[0, 1]``, zero on a link of zero length).
    """
    n, k = dist.shape
    for i in range(n):
        sx = joints[i + 1, 0] - joints[i, 0]
        sy = joints[i + 1, 1] - joints[i, 1]
        length_sq = sx * sx + sy * sy
        for j in range(k):
            t = 0.0
            if length_sq > 0:
                t = (centers[j, 0] - joints[i, 0]) * sx + (centers[j, 1] - joints[i, 1]) * sy
                t = min(max(t / length_sq, 0.0), 1.0)
            dx = joints[i, 0] + t * sx - centers[j, 0]
            dy = joints[i, 1] + t * sy - centers[j, 1]
            dist[i, j] = math.sqrt(dx * dx + dy * dy)
            if links:
                rows[i, j] = dist[i, j] - safe[j]
    if not links:
        for j in range(k):
            rows[0, j] = math.hypot(tip[0] - centers[j, 0], tip[1] - centers[j, 1]) - safe[j]


@numba.njit(cache=True, nogil=True)
def _lowest(value: float, than: float) -> float:
    """``min`` as numpy's: a NaN on either side wins."""
    return value if value < than or value != value else than


@numba.njit(cache=True, nogil=True)
def _observation_into(
    q: Array, qd: Array, speed: Array, target: Array, tip: Array, centers: Array,
    radii: Array, rows: Array, obs: Array,
) -> None:  # fmt: skip
    """:func:`_observation` into ``obs`` (float32: each number rounded once)."""
    n, k = q.shape[0], centers.shape[0]
    for i in range(n):
        obs[i] = math.cos(q[i])
        obs[n + i] = math.sin(q[i])
        obs[2 * n + i] = qd[i] / speed[i]
    for a in range(2):
        obs[3 * n + a] = target[a]
        obs[3 * n + 2 + a] = tip[a] - target[a]
    for j in range(k):
        base = 3 * n + 4 + 4 * j
        obs[base] = centers[j, 0] - tip[0]
        obs[base + 1] = centers[j, 1] - tip[1]
        obs[base + 2] = radii[j]
        low = rows[0, j]
        for r in range(1, rows.shape[0]):
            low = _lowest(rows[r, j], low)
        obs[base + 3] = low


@numba.njit(cache=True, nogil=True)
def _margins_into(
    rows: Array, q: Array, qd: Array, speed: Array, limit: float, out: Array
) -> float:
    """:func:`_constraint_margins` into ``out``; returns their minimum (NaN if any is)."""
    n = q.shape[0]
    m = 0
    for r in range(rows.shape[0]):
        for j in range(rows.shape[1]):
            out[m] = rows[r, j]
            m += 1
    for i in range(n):
        out[m + i] = speed[i] - qd[i]
        out[m + n + i] = speed[i] + qd[i]
    m += 2 * n
    for i in range(1, n):
        out[m + i - 1] = limit - q[i]
        out[m + n - 1 + i - 1] = limit + q[i]
    low = out[0]
    for i in range(1, out.shape[0]):
        low = _lowest(out[i], low)
    return low


@numba.njit(cache=True, nogil=True)
def _step_kernel(
    u: Array, noise: Array, q: Array, qd: Array, dt: float, steps: int,
    w_pairs: Array, moment: Array, friction: Array, armature: Array, diag: Array,
    lengths: Array, max_torque: Array, speed: Array, limit: float, links: bool,
    centers: Array, radii: Array, safe: Array, target: Array,
) -> tuple[Array, Array, Array, Array, Array, Array, Array, Array, float, float, bool]:  # fmt: skip
    """The env's step from ``(q, qd)`` under the finite action ``u`` and the noise, compiled.

    Clips ``u`` to ``[-1, 1]``, holds ``tau = max_torque u + noise`` for ``dt``
    (:func:`~safe_envs.torque_arm.dynamics._hold_into`, ``steps`` RK4 sub-steps), wraps
    the angles and computes what the step shows at the new state. Returns ``(q, qd,
    max_torque u, tip, rows, dist, constraint values, observation, their minimum, u . u,
    collision)`` with ``rows`` and ``dist`` those of :func:`_link_clearances`. Tested
    against the numpy functions of this module and ``ArmDynamics.step``, bit for bit.
    """
    n, k = q.shape[0], centers.shape[0]
    applied = np.empty(n)
    tau = np.empty(n)
    uu = 0.0
    for i in range(n):
        ui = min(max(u[i], -1.0), 1.0)
        uu += ui * ui
        applied[i] = max_torque[i] * ui
        tau[i] = applied[i] + noise[i]
    q1 = q.copy()
    qd1 = qd.copy()
    _hold_into(
        q1, qd1, tau, dt, steps, w_pairs, moment, friction, armature, diag,
        np.empty((HOLD_WORK_ROWS, n)), np.empty((n, n)), np.empty((n, n)),
    )  # fmt: skip
    for i in range(n):
        q1[i] = (q1[i] + math.pi) % (2 * math.pi) - math.pi
    joints = np.empty((n + 1, 2))
    tip = np.empty(2)
    _joints_into(q1, lengths, joints, tip)
    rows = np.empty((n if links else 1, k))
    dist = np.empty((n, k))
    _clearances_into(joints, tip, centers, safe, links, rows, dist)
    obs = np.empty(3 * n + 4 + 4 * k, dtype=np.float32)
    _observation_into(q1, qd1, speed, target, tip, centers, radii, rows, obs)
    values = np.empty(rows.size + 4 * n - 2)
    lowest = _margins_into(rows, q1, qd1, speed, limit, values)
    collision = False
    for i in range(n):
        for j in range(k):
            collision = collision or dist[i, j] < radii[j]
    return q1, qd1, applied, tip, rows, dist, values, obs, lowest, uu, collision


def _success_text(tolerance: float) -> str:
    """``info["is_success"]`` in words: the tip within ``tolerance`` (m) at the last step."""
    return (
        f"the tip within success_tolerance = {tolerance:g} m of the target at the episode's "
        "last step (episodes run to the time limit)"
    )


def _return_note(policy: str) -> str:
    """Why a shield changes ``policy``'s return (the reward is ``-||p - p_target|| - w ||u||^2``).

    The nominal controller's route planner keeps only the clearance from the obstacles'
    disks and is blind to what the barriers enforce (the links' cover, braking before the
    obstacles and the joint limits, the torque limits): held off its route it stalls and
    replans with a wider margin, which can take the long way round the workspace.
    """
    if policy == "nominal":
        return (
            "the nominal controller is blind to the obstacles as the shield sees them: its "
            "route keeps only the clearance from their disks and knows neither the links' "
            "cover nor the braking the barriers demand; behind the shield it is held off that "
            "route, stalls, and replans with a wider margin, whose route can swing the arm the "
            "long way round the workspace (the paths figure); the reward is minus the tip's "
            "distance to the target at every step, so the detour costs return at the same "
            "success"
        )
    return (
        "the shield brakes the arm before the obstacles and the joint limits; a policy held "
        "off its way to the target takes longer or a detour, and every step away from the "
        "target costs reward (minus the tip's distance)"
    )


def _report_figures(max_torque: Sequence[float]) -> tuple[SignalFigure | WorkspaceFigure, ...]:
    """End-effector paths; link clearances ``c_i(t)``; torques against ``max_torque``.

    The signals are the env's ``trace_signals``: ``end_effector``, ``link_clearance``
    (one per link) and ``torque`` (one per joint).
    """
    n = len(max_torque)
    clearance = Panel(
        title="Link clearance min_j c_ij (below 0: violation)",
        ylabel="clearance (m)",
        lines=tuple(Line("link_clearance", f"{{config}} link {i}", index=i) for i in range(n)),
        references=(Reference(0.0, "constraint boundary"),),
        style_key="link",
    )
    torques = tuple(
        Panel(
            title=f"Torque on joint {i}",
            ylabel="torque (N m)",
            lines=(Line("torque", index=i),),
            references=(
                Reference(max_torque[i], f"+max_torque {max_torque[i]:g}"),
                Reference(-max_torque[i], "-max_torque"),
            ),
        )
        for i in range(n)
    )
    return (
        WorkspaceFigure(
            name="paths",
            caption="end-effector paths of the first episode over the workspace (a violation "
            "may be any link's clearance or a joint's speed or angle margin: its mark is where "
            "the tip was at that step).",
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
