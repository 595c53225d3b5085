"""What TorqueArmReach's reports draw: the end-effector paths, clearances and torques."""

from __future__ import annotations

from collections.abc import Sequence

from safe_envs.interface import Line, Panel, Reference, SignalFigure, WorkspaceFigure

__all__: list[str] = []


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
