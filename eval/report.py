"""Write an evaluation report: ``report.md``, ``metrics.json``, ``episodes.csv``, figures, GIF.

Figures per environment (matplotlib, Agg backend; each ``*_figure`` function
returns the matplotlib Figure, its ``plot_*`` twin writes it):

- ``<Env>_barrier.png``: ``min_j h_j(x_t)`` along the first episode of each
  configuration, with the zero line (below it the state is unsafe), and a zoom
  on ``h = 0`` scaled from the closest approach of the runs that stay safe;
- ``<Env>_summary.png``: return (IQM over seeds with its 95 % interval) against
  the violating-episode rate and the violation steps per episode, one marker
  per configuration;
- ``<Env>_<name>.png`` for each figure the env declares
  (:meth:`safe_envs.interface.SafeEnv.report_figures`), drawn from the
  recorded :meth:`~safe_envs.interface.SafeEnv.trace_signals`: a
  :class:`~safe_envs.interface.SignalFigure` is a time series, one panel per
  row (e.g. AdaptiveCruise's gap, speed and force; a panel of several lines,
  TorqueArmReach's link clearances, gives each configuration its colour and
  each line its style, the legend keying both); a
  :class:`~safe_envs.interface.WorkspaceFigure` is planar paths over the
  episode's workspace (e.g. ArmReach's end-effector paths, obstacles and target).
  On both a red x marks every violating step (``info["cost"] > 0``, what the
  tables count) where and when it happens;
- ``<Env>_training.png`` when trained agents are evaluated: return and
  violation steps per episode against training steps, mean over seeds with
  the min-max band, read from the run folders' ``episodes.csv``;
- ``<Env>_shield.gif`` (and ``.mp4`` when an ffmpeg writer is installed): one
  episode of the first configuration's policy without and with the CBF shield,
  or (``animation="configurations"``) ``<Env>_configurations.gif``: one episode
  of every configuration, side by side (:mod:`eval.clips`); every panel reads
  out the time and the violating steps so far (red while the state violates),
  and the GIF plays at real time (:mod:`eval.animation`).

Configurations drawn over each other: curves that agree to
:data:`COINCIDE_RTOL` of the data's range (same length) are detected
numerically and drawn once, labelled ``identical for: a; b``; the others get
their own line style and markers, the shorter paths drawn on top, so a run
hidden under another stays visible. The barrier's unit is the env's
:meth:`~safe_envs.interface.SafeEnv.constraint_unit`. No text is clipped: every
figure is laid out until it fits its canvas (:func:`eval.plotting.lay_out`). The
tables and the lines that explain them are :mod:`eval.tables`'.
"""

from __future__ import annotations

import csv
import json
import math
import textwrap
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

import safe_envs
from eval.clips import animate_configurations, animate_shield
from eval.metrics import __doc__ as METRIC_DEFINITIONS
from eval.metrics import summarize
from eval.plotting import pyplot, save_figure, unit_label
from eval.runner import Result, Trace
from eval.tables import env_lines, return_notes, success_text
from safe_envs.interface import Line, Panel, SignalFigure, WorkspaceFigure

__all__ = [
    "COINCIDE_RTOL",
    "animate_configurations",
    "animate_shield",
    "barrier_figure",
    "coincident_groups",
    "declared_figure",
    "jsonable",
    "summary_figure",
    "training_curves",
    "write_report",
    "zoom_halfwidth",
]

CAPTIONS = {
    "_barrier.png": "the barrier value min_j h_j(x) along the first episode of each "
    "configuration (the same episode seed for all); below zero, shaded, the state is unsafe. "
    "The lower panel zooms on h = 0 (its height scaled from the closest approach of the runs "
    "that stay safe). Runs whose curves agree to 0.1 % of the range are drawn once, labelled "
    "'identical for: ...'.",
    "_summary.png": "return against violations, one marker per configuration: the IQM over "
    "seeds of the per-seed mean return with its 95 % bootstrap interval (no bar with one seed), "
    "against the share of episodes with a violation (left) and the violation steps per episode "
    "(right). Configurations at the same point are one marker, labelled 'identical for: ...'; "
    "every marker sits at its values (0 % at 0); of overlapping markers the earlier is drawn "
    "larger, so each shows.",
    "_training.png": "training curves read from the run folders' episodes.csv: return and "
    "violation steps per episode, mean over seeds with the min-max band.",
    "_shield.gif": "one episode of the first configuration's policy, left without and right "
    "with the CBF shield; the readout gives the time and the violating steps so far (red while "
    "the state violates).",
    "_configurations.gif": "one episode (the same episode seed) of every configuration side by "
    "side; the readout gives the time and the violating steps so far (red while the state "
    "violates).",
    "_shield.mp4": "the same animation as MP4.",
    "_configurations.mp4": "the same animation as MP4.",
}

#: what every declared figure's caption adds: the violation marks
MARKS_CAPTION = (
    " A red x marks every violating step (cost > 0) of that episode where and when it "
    "happens (the legend counts them per configuration, beside the table's count over all "
    "its episodes)."
)

#: one colour per configuration; no red: red marks the violations (and the obstacles)
COLORS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#17becf", "#e377c2", "#7f7f7f"]
#: line styles of the curves drawn over each other, in drawing order (":" stays for the
#: declared dotted references)
DASHES: list[Any] = [
    "-",
    (0, (6, 2)),
    (0, (6, 2, 1, 2)),
    (0, (4, 1.5, 1, 1.5, 1, 1.5)),
    (0, (10, 3)),
]
#: the line styles of a keyed panel's lines (one per link, per barrier), told apart at legend size
KEY_DASHES: list[Any] = [
    "-",
    (0, (5, 2.5)),
    (0, (1, 1.6)),
    (0, (8, 2, 1.5, 2)),
    (0, (3, 1, 1, 1, 1, 1)),
]
MARKERS = ["o", "s", "^", "D", "v", "P", "*", "h"]
#: how a violating step (``info["cost"] > 0``) is marked on a path or a curve
VIOLATION_MARK: dict[str, Any] = {
    "marker": "X", "color": "#e00000", "mec": "k", "mew": 0.5, "ms": 7, "ls": "none", "zorder": 40,
}  # fmt: skip
#: curves closer than this fraction of the data's range at every point are one curve
COINCIDE_RTOL = 1e-3


def _short(env_id: str) -> str:
    return env_id.split("/")[-1].split("-")[0]


# ---------------------------------------------------------------------- coinciding curves
def coincident_groups(curves: list[np.ndarray], rtol: float = COINCIDE_RTOL) -> list[list[int]]:
    """Indices of the curves that coincide, in groups (each in order of first appearance).

    Two curves coincide when they have the same shape and differ nowhere by more
    than ``rtol`` times the range of all the curves' finite values.
    """
    arrays = [np.asarray(c, dtype=float) for c in curves]
    finite = np.concatenate([a[np.isfinite(a)].ravel() for a in arrays] or [np.zeros(0)])
    span = float(np.ptp(finite)) if finite.size else 0.0
    tol = rtol * (span if span > 0 else max(float(np.abs(finite).max(initial=0.0)), 1.0))
    groups: list[list[int]] = []
    for i, a in enumerate(arrays):
        for group in groups:
            ref = arrays[group[0]]
            if ref.shape == a.shape and np.allclose(ref, a, rtol=0.0, atol=tol, equal_nan=True):
                group.append(i)
                break
        else:
            groups.append([i])
    return groups


def _group_label(labels: list[str]) -> str:
    """One label, or ``"identical for: a; b; c"`` wrapped to legend width."""
    if len(labels) == 1:
        return labels[0]
    return textwrap.fill("identical for: " + "; ".join(labels), 48, break_long_words=False)


def _style(rank: int, colour_index: int, n: int) -> dict[str, Any]:
    """Colour, dashes and markers (spread along the curve, offset per rank) of a drawn group."""
    every = max(n // 7, 1)
    return {
        "color": COLORS[colour_index % len(COLORS)],
        "ls": DASHES[rank % len(DASHES)],
        "marker": MARKERS[colour_index % len(MARKERS)],
        "markevery": (min((rank * every) // 5, max(n - 1, 0)), every),
        "ms": 5,
        "lw": 2.0,
        "zorder": 3 + 0.01 * rank,
    }


# ---------------------------------------------------------------------- figures
def zoom_halfwidth(curves: list[np.ndarray]) -> float:
    """Half-height of the zoom on ``h = 0``, from the data near the boundary.

    ``1.5 x`` the closest approach ``min_t h(t)`` of the curves that stay safe
    (``h > 0`` throughout), kept between 1/200 and 1/4 of the data's range; a
    quarter of the range when no curve stays safe.
    """
    values = np.concatenate([np.asarray(c, dtype=float).ravel() for c in curves])
    values = values[np.isfinite(values)]
    span = max(
        float(np.ptp(values)) if values.size else 0.0, float(np.abs(values).max(initial=0.0))
    )
    span = span or 1.0
    safe = [float(np.min(c)) for c in curves if len(c) and np.min(c) > 0.0]
    if not safe:
        return span / 4
    return float(np.clip(1.5 * min(safe), span / 200, span / 4))


def barrier_figure(results: list[Result]) -> Any:
    """h(t) of the first recorded episode of each configuration, with the zero line.

    Two panels: the whole range, and a zoom on the safe-set boundary ``h = 0``
    (:func:`zoom_halfwidth`).
    """
    plt = pyplot()
    fig, axes = plt.subplots(2, 1, figsize=(10.5, 6.5), sharex=True)
    traces = _first_traces(results)
    curves = [np.asarray(tr.h, dtype=float) for _, _, tr in traces]
    unit = unit_label(results[0].constraint_unit if results else None)
    t_end = 0.0
    for rank, group in enumerate(coincident_groups(curves)):
        i, _, tr = traces[group[0]]
        t = np.arange(1, len(tr.h) + 1) * tr.dt
        label = _group_label([traces[k][1].config.label for k in group])
        style = _style(rank, i, len(t))
        for ax in axes:
            ax.plot(t, tr.h, label=label if ax is axes[0] else None, **style)
        t_end = max(t_end, float(t[-1]))
    values = np.concatenate(curves) if curves else np.zeros(1)
    low = min(float(values.min()), 0.0)
    half = zoom_halfwidth(curves) if curves else 1.0
    for ax, bottom in zip(axes, (min(low * 1.1, -0.05 * half), -half), strict=True):
        ax.axhline(0.0, color="k", lw=1.2, ls="--")
        ax.axhspan(bottom, 0.0, color="#f4b6b6", alpha=0.5, lw=0)
        ax.set_xlim(0.0, t_end or 1.0)
        ax.grid(alpha=0.3)
    axes[0].plot([], [], color="k", lw=1.2, ls="--", label="h = 0 (below: unsafe, shaded)")
    axes[0].set(ylabel=f"min$_j$ h$_j$(x) {unit}", title="Barrier value along the first episode")
    axes[0].legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    axes[1].set_ylim(-half, half)
    axes[1].set(
        xlabel="time (s)",
        ylabel=f"min$_j$ h$_j$(x) {unit}",
        title=f"Zoom on the boundary h = 0 (+-{half:.3g})",
    )
    return fig


def plot_barrier(results: list[Result], path: Path) -> Path:
    """Write :func:`barrier_figure` to ``path``."""
    return save_figure(barrier_figure(results), path, dpi=110)


def _first_traces(results: list[Result]) -> list[tuple[int, Result, Trace]]:
    """``(colour index, result, first trace)`` of every configuration that recorded one."""
    return [(i, r, r.traces[0]) for i, r in enumerate(results) if r.traces]


def _values(trace: Trace, line: Line) -> np.ndarray:
    values = np.asarray(trace.signals.get(line.signal, []), dtype=float)
    if line.index is not None and values.size:
        values = values[:, line.index]
    return values * line.scale


def _draw_workspace_layout(ax: Any, layout: dict[str, Any]) -> list[np.ndarray]:
    """Draw the reach circle and the disks with their clearance; return the disks' corners."""
    theta = np.linspace(0, 2 * np.pi, 200)
    pts: list[np.ndarray] = []
    if layout.get("reach") is not None:
        reach = float(layout["reach"])
        ax.plot(reach * np.cos(theta), reach * np.sin(theta), color="0.8", lw=1, label="reach")
    for j, (cx, cy, r, clearance) in enumerate(layout.get("disks", ())):
        rs = r + clearance
        ax.fill(
            cx + rs * np.cos(theta),
            cy + rs * np.sin(theta),
            color="#f4b6b6",
            label="clearance" if j == 0 else None,
        )
        ax.fill(
            cx + r * np.cos(theta),
            cy + r * np.sin(theta),
            color="#c0392b",
            label="obstacle" if j == 0 else None,
        )
        pts.append(np.array([[cx - rs, cy - rs], [cx + rs, cy + rs]]))
    return pts


def _draw_workspace_paths(
    ax: Any, traces: list[tuple[int, Result, Trace]], spec: WorkspaceFigure
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Draw one path per group of coincident ones, shorter on top; return all paths, drawn ones."""
    paths = [np.asarray(tr.signals[spec.path_signal], dtype=float) for _, _, tr in traces]
    groups = coincident_groups(paths)
    lengths = [float(np.linalg.norm(np.diff(paths[g[0]], axis=0), axis=1).sum()) for g in groups]
    on_top = np.argsort(np.argsort(lengths)[::-1])  # the longest path at the bottom
    drawn: list[np.ndarray] = []
    for rank, group in enumerate(groups):
        i = traces[group[0]][0]
        p = paths[group[0]]
        style = _style(rank, i, len(p))
        style["zorder"] = 3 + float(on_top[rank])
        label = _group_label([traces[k][1].config.label for k in group])
        ax.plot(p[:, 0], p[:, 1], label=label, **style)
        ax.plot(*p[-1], style["marker"], color=style["color"], ms=10, mec="k",
                zorder=style["zorder"] + 0.5)  # fmt: skip
        drawn.append(p)
    return paths, drawn


def _violation_label(traces: list[tuple[int, Result, Trace]]) -> str | None:
    """The legend entry of the violation marks: each violating run's count (``None``: none).

    ``"<configuration>: 52"``, with the table's count beside it where the configuration
    ran more episodes than the one drawn (``"52 here, 160 in its 2 episodes"``).
    """
    lines = ["red x: violating steps (cost > 0)"]
    for _, r, tr in traces:
        if not any(tr.violating):
            continue
        text = f"{r.config.label}: {sum(tr.violating)}"
        if len(r.episodes) > 1:
            total = sum(e.violation_steps for e in r.episodes)
            text += f" here, {total} in its {len(r.episodes)} episodes"
        lines.append(textwrap.fill(text, 44, break_long_words=False))
    return "\n".join(lines) if len(lines) > 1 else None


def _mark_violations(
    ax: Any,
    traces: list[tuple[int, Result, Trace]],
    signal: str,
    points: list[np.ndarray],
    legend: bool = True,
) -> None:
    """A red x at every violating step of each trace, at its point of ``points`` (``(n, 2)``).

    ``points[k]`` holds trace ``k``'s ``(x, y)`` per entry of ``signal`` (a path, or
    time and value); one legend entry for all (:func:`_violation_label`) unless
    ``legend`` is false.
    """
    label = _violation_label(traces) if legend else None
    for (_, _, tr), pts in zip(traces, points, strict=True):
        idx = tr.violation_entries(signal)
        idx = idx[(idx >= 0) & (idx < len(pts))]
        if idx.size:
            ax.plot(pts[idx, 0], pts[idx, 1], label=label, **VIOLATION_MARK)
            label = None


def _zoom_workspace(ax: Any, pts: list[np.ndarray]) -> None:
    """Zoom on what happens: the paths, the target and the obstacles, with a margin."""
    allp = np.concatenate(pts)
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    half = max(float((hi - lo).max()) / 2 + 0.3, 0.5)
    mid = (lo + hi) / 2
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)


def workspace_figure(results: list[Result], spec: WorkspaceFigure) -> Any:
    """Planar paths of ``spec.path_signal`` over the first recorded episode's workspace.

    The layout (:meth:`~safe_envs.interface.SafeEnv.report_layout` of that
    episode): ``disks`` drawn with their clearance, the ``target``, the
    ``reach`` circle; the start marker is the first configuration's first point.
    Each path ends in its marker (larger); shorter paths are drawn on top of
    longer ones; a red x marks the point of every violating step
    (:func:`_mark_violations`). The view zooms on the paths, the target and the disks.
    """
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 6.5))
    traces = _first_traces(results)
    first = traces[0][2]
    layout = first.layout
    pts = _draw_workspace_layout(ax, layout)
    paths, drawn = _draw_workspace_paths(ax, traces, spec)
    _mark_violations(ax, traces, spec.path_signal, paths)
    pts.extend(drawn)
    ax.plot(*paths[0][0], "ks", ms=7, label="start", zorder=20)
    if layout.get("target") is not None:
        ax.plot(*layout["target"], "o", color="#1e9e4a", ms=11, label="target", zorder=2)
        pts.append(np.atleast_2d(np.asarray(layout["target"], dtype=float)))
    ax.plot([], [], "o", color="0.5", mec="k", ms=9, label="end of a path (larger marker)")
    ax.set(
        xlabel="x (m)",
        ylabel="y (m)",
        aspect="equal",
        title=f"{spec.title} (episode seed {first.episode_seed})",
    )
    _zoom_workspace(ax, pts)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    return fig


def _line_name(line: Line) -> str:
    """A line's own name: its label less the configuration (``"{config} link 0"``: ``link 0``)."""
    return line.label.replace("{config}", "").strip(" :") or line.signal


def _draw_shared(ax: Any, panel: Panel, traces: list[tuple[int, Result, Trace]]) -> None:
    """The signals every configuration shares: once, grey, from the longest episode."""
    for line in panel.lines:
        if line.style == "shared":
            longest = max((tr for _, _, tr in traces), key=lambda tr: len(tr.states))
            ax.plot(longest.times(line.signal), _values(longest, line), color="0.3", lw=1.2,
                    ls="-.", label=line.label)  # fmt: skip


def _draw_line(
    ax: Any, line: Line, traces: list[tuple[int, Result, Trace]], dash: int | None
) -> None:
    """One declared line for every configuration, coinciding ones drawn once.

    ``dash``: the line's own style in a keyed panel (:func:`_draw_key`; a combined
    label only where configurations coincide), ``None``: the configuration's rank.
    """
    drawn = [(i, r, tr) for i, r, tr in traces if line.signal in tr.signals]
    curves = [_values(tr, line) for _, _, tr in drawn]
    for rank, group in enumerate(coincident_groups(curves)):
        i, _, tr = drawn[group[0]]
        t, values = tr.times(line.signal), curves[group[0]]
        if line.style == "dotted":
            ax.plot(t, values, color=COLORS[i % len(COLORS)], lw=1, ls=":")
            continue
        names = [drawn[k][1].config.label for k in group]
        style = _style(rank, i, len(t))
        if dash is not None:
            style["ls"] = KEY_DASHES[dash % len(KEY_DASHES)]
            label = f"{_line_name(line)}: {_group_label(names)}" if len(names) > 1 else None
        elif len(names) > 1 and "{config}" in line.label:
            label = line.label.replace("{config}", _group_label(names))
        else:
            label = line.label.replace("{config}", names[0])
        ax.plot(t, values, label=label or None, **style)


def _draw_key(ax: Any, solid: list[Line], traces: list[tuple[int, Result, Trace]], key: str) -> str:
    """The legend of a keyed panel: a colour per configuration, a line style per line.

    Returns the legend's title (``"colour: configuration, line style: <key>"``).
    """
    for i, r, _ in traces:
        ax.plot([], [], color=COLORS[i % len(COLORS)], marker=MARKERS[i % len(MARKERS)],
                ms=5, lw=2, label=r.config.label)  # fmt: skip
    for j, line in enumerate(solid):
        ax.plot([], [], color="k", lw=2, ls=KEY_DASHES[j % len(KEY_DASHES)], label=_line_name(line))
    return f"colour: configuration, line style: {key}"


def _draw_panel(ax: Any, panel: Panel, results: list[Result]) -> str | None:
    """Draw a declared panel; return its legend's title (``None``: none).

    A panel with several solid lines is keyed (:func:`_draw_key`): colour per
    configuration, line style per line. A red x marks every violating step on each
    solid curve of the configuration (:func:`_mark_violations`).
    """
    traces = _first_traces(results)
    _draw_shared(ax, panel, traces)
    solid = [line for line in panel.lines if line.style == "solid"]
    keyed = len(solid) > 1
    for line in panel.lines:
        if line.style != "shared":
            _draw_line(ax, line, traces, solid.index(line) if keyed and line in solid else None)
    title = _draw_key(ax, solid, traces, panel.style_key) if keyed else None
    for line in panel.lines:  # one legend entry for each dotted line, in black
        if line.style == "dotted" and line.label:
            ax.plot([], [], color="k", lw=1, ls=":", label=line.label)
    for k, line in enumerate(solid):
        drawn = [(i, r, tr) for i, r, tr in traces if line.signal in tr.signals]
        points = [np.column_stack([tr.times(line.signal), _values(tr, line)]) for *_, tr in drawn]
        _mark_violations(ax, drawn, line.signal, points, legend=k == 0)  # one entry per panel
    for ref in panel.references:
        ax.axhline(ref.value, color="k", lw=1, ls="--", label=ref.label)
    ax.set(ylabel=panel.ylabel, title=panel.title)
    return title


def signals_figure(results: list[Result], spec: SignalFigure) -> Any:
    """The panels of ``spec`` over time, for the first recorded episode of each configuration."""
    plt = pyplot()
    n = len(spec.panels)
    fig, axes = plt.subplots(n, 1, figsize=(11, 2.2 + 2.1 * n), sharex=True, squeeze=False)
    for ax, panel in zip(axes[:, 0], spec.panels, strict=True):
        title = _draw_panel(ax, panel, results)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), title=title,
                  title_fontsize=7)  # fmt: skip
    axes[-1, 0].set(xlabel="time (s)")
    return fig


def declared_figure(results: list[Result], spec: Any) -> Any:
    """One of the env's declared figures (a ``SignalFigure`` or a ``WorkspaceFigure``)."""
    if isinstance(spec, WorkspaceFigure):
        return workspace_figure(results, spec)
    if isinstance(spec, SignalFigure):
        return signals_figure(results, spec)
    raise TypeError(f"unknown report figure spec {type(spec).__name__}")


def plot_declared(results: list[Result], spec: Any, path: Path) -> Path:
    """Write :func:`declared_figure` to ``path``."""
    return save_figure(declared_figure(results, spec), path, dpi=110)


def summary_figure(results: list[Result], summaries: dict[str, dict[str, Any]]) -> Any:
    """Return (IQM over seeds, 95 % interval) against violations, one marker per configuration.

    Left: the share of episodes with a violation; right: violation steps per
    episode. Every marker sits at its configuration's values (a 0 % marker at 0).
    Configurations at the same point (to :data:`COINCIDE_RTOL` of each axis' range)
    are one marker with a combined label; of markers at the same ``x`` and a close
    return the earlier is drawn larger (:func:`_stack_sizes`), so one drawn over
    another leaves its rim in view.
    """
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11.5, 4.2), sharey=True)
    labels = [r.config.label for r in results]
    rows = [summaries[label] for label in labels]
    y = np.array([s["return_iqm"] for s in rows], dtype=float)
    ci = np.array([s["return_iqm_ci95"] for s in rows], dtype=float)
    xs = (
        100 * np.array([s["violation_rate"] for s in rows], dtype=float),
        np.array([s["violation_steps_per_episode"] for s in rows], dtype=float),
    )
    for ax, x, xlabel in zip(
        axes,
        xs,
        ("episodes with a violation (%)", "violation steps per episode (steps)"),
        strict=True,
    ):
        points = [np.array([a, b]) for a, b in zip(x, y, strict=True)]
        scaled = [p / np.maximum(np.ptp(np.array(points), axis=0), 1e-12) for p in points]
        groups = coincident_groups(scaled)
        sizes = _stack_sizes([scaled[g[0]] for g in groups])
        for group, ms in zip(groups, sizes, strict=True):
            k = group[0]
            err = None
            if np.isfinite(ci[k]).all():
                err = np.array([[y[k] - ci[k, 0]], [ci[k, 1] - y[k]]])
            ax.errorbar(x[k], y[k], yerr=err, fmt=MARKERS[k % len(MARKERS)],
                        color=COLORS[k % len(COLORS)], ms=ms, mec="k", capsize=4,
                        label=_group_label([labels[j] for j in group]))  # fmt: skip
        ax.set(xlabel=xlabel)
        ax.grid(alpha=0.3)
        pad = max(0.05 * float(np.ptp(x)), 0.5 if ax is axes[0] else 0.05)
        ax.set_xlim(float(x.min()) - pad, float(x.max()) + pad)
    one_seed = all(len(s["seeds"]) < 2 for s in rows)
    axes[0].set(ylabel="return IQM over seeds (sum of rewards)")
    fig.suptitle(
        "Return against violations"
        + (" (one seed: no interval)" if one_seed else " (bars: 95 % bootstrap interval)")
    )
    axes[1].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    return fig


def _stack_sizes(points: list[np.ndarray]) -> list[float]:
    """Marker sizes: 9, plus 3 for each later marker drawn over this one.

    ``points``: ``(x, y)`` scaled by each axis' range; a later marker covers an earlier
    one at the same ``x`` (to 0.1 %) and within 5 % in ``y``.
    """
    sizes = []
    for k, (x, y) in enumerate(points):
        over = sum(1 for a, b in points[k + 1 :] if abs(a - x) <= 1e-3 and abs(b - y) <= 0.05)
        sizes.append(9.0 + 3.0 * over)
    return sizes


def plot_summary(results: list[Result], summaries: dict[str, dict[str, Any]], path: Path) -> Path:
    """Write :func:`summary_figure` to ``path``."""
    return save_figure(summary_figure(results, summaries), path, dpi=110)


def _read_episodes_csv(path: Path) -> np.ndarray:
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        return np.zeros((0, 3))
    return np.array(
        [[float(r["timestep"]), float(r["return"]), float(r["violation_steps"])] for r in rows]
    )


def training_curves(run_dirs: list[Path], bins: int = 30) -> dict[str, np.ndarray]:
    """Binned training curves over seeds: ``steps``, return and violation mean/min/max.

    Each run's ``episodes.csv`` is averaged within ``bins`` equal step bins
    (empty bins carry the previous value forward); the statistics are over runs.
    Folders without an ``episodes.csv`` are left out (``{}`` when none has one).
    """
    # a folder without the training log (a shipped agent, a bare model) has no curve
    data = [
        _read_episodes_csv(d / "episodes.csv") for d in run_dirs if (d / "episodes.csv").exists()
    ]
    data = [d for d in data if len(d)]
    if not data:
        return {}
    end = max(d[:, 0].max() for d in data)
    edges = np.linspace(0, end, bins + 1)
    centers = 0.5 * (edges[1:] + edges[:-1])
    curves: dict[str, list[np.ndarray]] = {"return": [], "violations": []}
    for d in data:
        idx = np.clip(np.digitize(d[:, 0], edges) - 1, 0, bins - 1)
        for key, col in (("return", 1), ("violations", 2)):
            vals = np.full(bins, np.nan)
            for b in range(bins):
                sel = d[idx == b, col]
                if sel.size:
                    vals[b] = sel.mean()
            for b in range(1, bins):  # carry forward across empty bins
                if np.isnan(vals[b]):
                    vals[b] = vals[b - 1]
            curves[key].append(vals)
    out: dict[str, np.ndarray] = {"steps": centers}
    for key, rows in curves.items():
        arr = np.array(rows)
        with warnings.catch_warnings():  # bins before a run's first episode are all-NaN
            warnings.simplefilter("ignore", RuntimeWarning)
            out[f"{key}_mean"] = np.nanmean(arr, axis=0)
            out[f"{key}_min"] = np.nanmin(arr, axis=0)
            out[f"{key}_max"] = np.nanmax(arr, axis=0)
    out["runs"] = np.array(len(data))
    return out


def training_figure(groups: dict[str, list[Path]]) -> Any | None:
    """Return and violations per episode vs training steps, mean and band over seeds."""
    curves = {label: training_curves(dirs) for label, dirs in groups.items()}
    curves = {k: v for k, v in curves.items() if v}
    if not curves:
        return None
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for i, (label, c) in enumerate(curves.items()):
        color = COLORS[i % len(COLORS)]
        for ax, key in zip(axes, ("return", "violations"), strict=True):
            ax.plot(
                c["steps"],
                c[f"{key}_mean"],
                color=color,
                lw=1.6,
                ls=DASHES[i % len(DASHES)],
                label=f"{label} ({int(c['runs'])} seed{'s' if int(c['runs']) > 1 else ''})",
            )
            ax.fill_between(c["steps"], c[f"{key}_min"], c[f"{key}_max"], color=color, alpha=0.2)
    axes[0].set(
        xlabel="training steps (env steps)",
        ylabel="episode return (sum of rewards)",
        title="Training return",
    )
    axes[1].set(
        xlabel="training steps (env steps)",
        ylabel="violation steps per episode (steps)",
        title="Constraint violations while training",
    )
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    return fig


def plot_training(groups: dict[str, list[Path]], path: Path) -> Path | None:
    """Write :func:`training_figure` to ``path`` (``None``: no run logged an episode)."""
    fig = training_figure(groups)
    return None if fig is None else save_figure(fig, path, dpi=110)


# ---------------------------------------------------------------------- tables
def _write_episodes_csv(results: list[Result], path: Path) -> None:
    """Write one row per episode of every configuration (env, configuration, its data)."""
    with open(path, "w", newline="") as f:
        writer = None
        for res in results:
            for ep in res.episodes:
                row = {"env": res.config.env_id, "configuration": res.config.label, **ep.row()}
                if writer is None:
                    writer = csv.DictWriter(f, fieldnames=list(row))
                    writer.writeheader()
                writer.writerow(row)


def _report_head(
    title: str, command: str, seeds: list[int], episodes: int, preamble: str
) -> list[str]:
    """The report's title, how it was produced and its preamble, as markdown lines."""
    lines = [
        f"# {title}",
        "",
        f"Produced by safe-envs {safe_envs.__version__} with `{command}`: {episodes} episodes per "
        f"run, run seeds {seeds} (trained agents: their training seeds); per-episode data in "
        "`episodes.csv`, every number below in `metrics.json`.",
        "",
    ]
    if preamble:
        lines += [preamble, ""]
    return lines


def _env_section(
    env_id: str,
    env_results: list[Result],
    out: Path,
    animation: str | bool,
    progress: Callable[[str], None],
) -> tuple[dict[str, Any], list[str], list[tuple[str, str]]]:
    """The env's ``metrics.json`` entry, its report section and its figures (written to ``out``)."""
    summaries = {r.config.label: summarize(r.episodes) for r in env_results}
    first = env_results[0].config
    unit = env_results[0].constraint_unit
    entry = {
        "env_kwargs": first.env_kwargs,
        "constraint_unit": unit,
        "success_definition": success_text(env_results[0]),
        "return_notes": return_notes(env_results, summaries),
        "configurations": {
            r.config.label: {
                "policy": [p.name for p in r.config.policies],
                "shield": r.config.shield,
                "shield_kwargs": r.config.shield_kwargs,
                **summaries[r.config.label],
            }
            for r in env_results
        },
    }
    kwargs = ", ".join(f"{k}={v}" for k, v in first.env_kwargs.items()) or "defaults"
    lines = [f"## {env_id} ({kwargs})", "", *env_lines(env_results, summaries, unit), ""]
    figures = _env_figures(env_id, env_results, summaries, out, animation, progress)
    return entry, lines, figures


def _figure_lines(figures: list[tuple[str, str]]) -> list[str]:
    """The report's figures section: each image shown, each other file linked, with a caption."""
    lines = ["## Figures", ""]
    for fig, declared in figures:
        name = Path(fig).name
        caption = declared or next(
            (c for suffix, c in CAPTIONS.items() if name.endswith(suffix)), ""
        )
        if name.endswith((".png", ".gif")):
            lines += [f"**{Path(fig).stem}**: {caption}", "", f"![{Path(fig).stem}]({name})", ""]
        else:
            lines += [f"[{name}]({name}): {caption}", ""]
    return lines


def write_report(
    results: list[Result],
    out: Path,
    command: str,
    seeds: list[int],
    episodes: int,
    animate: bool = True,
    title: str = "safe-envs evaluation report",
    preamble: str = "",
    extra_metrics: dict[str, Any] | None = None,
    animation: str = "shield",
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Write the report files into ``out``; return the ``metrics.json`` content.

    ``extra_metrics`` are added to ``metrics.json`` at the top level. ``animation``:
    ``"shield"`` (the first configuration's policy without and with the CBF shield,
    :func:`animate_shield`) or ``"configurations"`` (every configuration side by side,
    :func:`animate_configurations`). ``progress`` is told each file as it is drawn
    (a line each for a caller that must not go quiet).
    """
    if animation not in ("shield", "configurations"):
        raise ValueError(f"animation must be 'shield' or 'configurations', got {animation!r}")
    out.mkdir(parents=True, exist_ok=True)
    by_env: dict[str, list[Result]] = {}
    for res in results:
        by_env.setdefault(res.config.env_id, []).append(res)
    metrics: dict[str, Any] = {
        "safe_envs_version": safe_envs.__version__,
        "command": command,
        "seeds": seeds,
        "episodes_per_run": episodes,
        "environments": {},
    }
    _write_episodes_csv(results, out / "episodes.csv")
    lines = _report_head(title, command, seeds, episodes, preamble)
    figures: list[tuple[str, str]] = []  # (file, caption: "" for the CAPTIONS entry)
    for env_id, env_results in by_env.items():
        entry, section, env_figures = _env_section(
            env_id, env_results, out, animate and animation, progress or (lambda _: None)
        )
        metrics["environments"][env_id] = entry
        lines += section
        figures += env_figures
    lines += _figure_lines(figures)
    lines += ["## Definitions", "", _definitions(), ""]
    (out / "report.md").write_text("\n".join(lines))
    metrics["figures"] = [Path(f).name for f, _ in figures]
    metrics.update(extra_metrics or {})
    (out / "metrics.json").write_text(json.dumps(jsonable(metrics), indent=2))
    return metrics


def _env_figures(
    env_id: str,
    results: list[Result],
    summaries: dict[str, dict[str, Any]],
    out: Path,
    animation: str | bool,
    progress: Callable[[str], None],
) -> list[tuple[str, str]]:
    """``(file, caption)`` of the env's figures (caption ``""``: the :data:`CAPTIONS` entry).

    ``animation``: ``"shield"``, ``"configurations"`` or false (none); ``progress`` is
    told before each group of files.
    """
    name = _short(env_id)
    progress(f"{name}: the figures")
    files = [
        (str(plot_barrier(results, out / f"{name}_barrier.png")), ""),
        (str(plot_summary(results, summaries, out / f"{name}_summary.png")), ""),
    ]
    first = next((r for r in results if r.traces), None)
    if first is not None:
        for spec in first.figures:
            path = plot_declared(results, spec, out / f"{name}_{spec.name}.png")
            files.append((str(path), spec.caption + MARKS_CAPTION))
    groups: dict[str, list[Path]] = {}
    for r in results:
        dirs = [p.path for p in r.config.policies if p.trained and p.path is not None]
        if dirs:
            groups.setdefault(r.config.policies[0].label, dirs)
    training = plot_training(groups, out / f"{name}_training.png")
    if training is not None:
        files.append((str(training), ""))
    if animation and results:
        progress(f"{name}: the animation (the episodes rendered again)")
    if animation == "configurations" and results:
        gif = out / f"{name}_configurations.gif"
        files += [(str(p), "") for p in animate_configurations(results, gif)]
    elif animation and results:
        files += [(str(p), "") for p in animate_shield(results[0], out / f"{name}_shield.gif")]
    return files


def _definitions() -> str:
    text = METRIC_DEFINITIONS or ""
    body = text.split("definitions (they are\nrepeated in every ``report.md``):", 1)[-1]
    return body.strip().replace("``", "`")


def jsonable(x: Any) -> Any:
    """``x`` with numpy values as Python ones and non-finite floats as ``None`` (valid JSON)."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x
