"""What TorqueArmReach shows: the observation, the constraint margins of its infos, the figures.

Free functions of the design, the episode's obstacles and the state; the native vector
env computes the same numbers for every sub-environment at once
(:mod:`~safe_envs.torque_arm.vector`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from safe_envs.arms.kinematics import segment_clearances
from safe_envs.interface import Line, Panel, Reference, SignalFigure, WorkspaceFigure
from safe_envs.spec import Array
from safe_envs.torque_arm.barriers import _Obstacles
from safe_envs.torque_arm.design import TorqueArmDesign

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
