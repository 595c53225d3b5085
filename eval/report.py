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
  row (e.g. AdaptiveCruise's gap, speed and force); a
  :class:`~safe_envs.interface.WorkspaceFigure` is planar paths over the
  episode's workspace (e.g. ArmReach's end-effector paths, obstacles and target);
- ``<Env>_training.png`` when trained agents are evaluated: return and
  violation steps per episode against training steps, mean over seeds with
  the min-max band, read from the run folders' ``episodes.csv``;
- ``<Env>_shield.gif`` (and ``.mp4`` when an ffmpeg writer is installed): one
  episode of the first configuration's policy without and with the CBF shield,
  or (``animation="configurations"``) ``<Env>_configurations.gif``: one episode
  of every configuration, side by side; every panel reads out the time and the
  violating steps so far (red while the state violates).

Configurations drawn over each other: curves that agree to
:data:`COINCIDE_RTOL` of the data's range (same length) are detected
numerically and drawn once, labelled ``identical for: a; b``; the others get
their own line style and markers, the shorter paths drawn on top, so a run
hidden under another stays visible. The barrier's unit is the env's
:meth:`~safe_envs.interface.SafeEnv.constraint_unit`.
"""

from __future__ import annotations

import csv
import json
import math
import textwrap
import warnings
from pathlib import Path
from typing import Any

import numpy as np

import safe_envs
from eval.metrics import __doc__ as METRIC_DEFINITIONS
from eval.metrics import summarize
from eval.plotting import pyplot, save_figure, unit_label
from eval.runner import Configuration, Result, Trace, episode_seed, make_env
from safe_envs.interface import Line, Panel, SignalFigure, WorkspaceFigure, safe_env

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
    "markers at the same violation level are spread sideways by 1.5 % of the axis.",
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

COLORS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#17becf", "#7f7f7f"]
#: line styles of the curves drawn over each other, in drawing order (":" stays for the
#: declared dotted references)
DASHES: list[Any] = [
    "-",
    (0, (6, 2)),
    (0, (6, 2, 1, 2)),
    (0, (4, 1.5, 1, 1.5, 1, 1.5)),
    (0, (10, 3)),
]
MARKERS = ["o", "s", "^", "D", "v", "P", "X", "*"]
#: the summary chart spreads the markers that share an x by this fraction of the x range
SPREAD = 0.015
#: curves closer than this fraction of the data's range at every point are one curve
COINCIDE_RTOL = 1e-3


def _short(env_id: str) -> str:
    return env_id.split("/")[-1].split("-")[0]


def _unit_text(unit: str | None) -> str:
    return "unit not declared" if unit is None else unit or "dimensionless"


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
    longer ones. The view zooms on the paths, the target and the disks.
    """
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 6.5))
    traces = _first_traces(results)
    first = traces[0][2]
    layout = first.layout
    pts = _draw_workspace_layout(ax, layout)
    paths, drawn = _draw_workspace_paths(ax, traces, spec)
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


def _draw_panel(ax: Any, panel: Panel, results: list[Result]) -> None:
    traces = _first_traces(results)
    for line in panel.lines:  # signals every configuration shares: once, from the longest episode
        if line.style == "shared":
            longest = max((tr for _, _, tr in traces), key=lambda tr: len(tr.states))
            values = _values(longest, line)
            ax.plot(
                longest.times(line.signal), values, color="0.3", lw=1.2, ls="-.", label=line.label
            )
    for line in panel.lines:
        if line.style == "shared":
            continue
        drawn = [(i, r, tr) for i, r, tr in traces if line.signal in tr.signals]
        curves = [_values(tr, line) for _, _, tr in drawn]
        for rank, group in enumerate(coincident_groups(curves)):
            i, res, tr = drawn[group[0]]
            t, values = tr.times(line.signal), curves[group[0]]
            if line.style == "dotted":
                ax.plot(t, values, color=COLORS[i % len(COLORS)], lw=1, ls=":")
                continue
            names = [drawn[k][1].config.label for k in group]
            if len(names) > 1 and "{config}" in line.label:
                label = line.label.replace("{config}", _group_label(names))
            else:
                label = line.label.replace("{config}", names[0])
            ax.plot(t, values, label=label or None, **_style(rank, i, len(t)))
    for line in panel.lines:  # one legend entry for each dotted line, in black
        if line.style == "dotted" and line.label:
            ax.plot([], [], color="k", lw=1, ls=":", label=line.label)
    for ref in panel.references:
        ax.axhline(ref.value, color="k", lw=1, ls="--", label=ref.label)
    ax.set(ylabel=panel.ylabel, title=panel.title)


def signals_figure(results: list[Result], spec: SignalFigure) -> Any:
    """The panels of ``spec`` over time, for the first recorded episode of each configuration."""
    plt = pyplot()
    n = len(spec.panels)
    fig, axes = plt.subplots(n, 1, figsize=(11, 2.2 + 2.1 * n), sharex=True, squeeze=False)
    for ax, panel in zip(axes[:, 0], spec.panels, strict=True):
        _draw_panel(ax, panel, results)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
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
    episode. Configurations at the same point (to :data:`COINCIDE_RTOL` of each
    axis' range) are one marker with a combined label; markers at the same ``x``
    but another return are spread sideways by :data:`SPREAD` of the x range, so
    their intervals do not hide each other.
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
        shift = _spread([x[g[0]] for g in groups], SPREAD * max(float(np.ptp(x)), 1.0))
        for group, dx in zip(groups, shift, strict=True):
            k = group[0]
            err = None
            if np.isfinite(ci[k]).all():
                err = np.array([[y[k] - ci[k, 0]], [ci[k, 1] - y[k]]])
            ax.errorbar(
                x[k] + dx,
                y[k],
                yerr=err,
                fmt=MARKERS[k % len(MARKERS)],
                color=COLORS[k % len(COLORS)],
                ms=9,
                mec="k",
                capsize=4,
                label=_group_label([labels[j] for j in group]),
            )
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


def _spread(xs: list[float], step: float) -> list[float]:
    """Offsets that spread the points sharing an ``x`` (to ``step / 10``) ``step`` apart."""
    out = [0.0] * len(xs)
    order = sorted(range(len(xs)), key=lambda i: xs[i])
    i = 0
    while i < len(order):
        j = i
        while j + 1 < len(order) and xs[order[j + 1]] - xs[order[i]] <= step / 10:
            j += 1
        for rank, k in enumerate(order[i : j + 1]):
            out[k] = (rank - (j - i) / 2) * step
        i = j + 1
    return out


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


# ---------------------------------------------------------------------- animations
def _clip(
    config: Configuration,
    shield: str,
    shield_kwargs: dict[str, Any],
    run: tuple[int, Any],
    caption: str,
    frames_every: int,
) -> Any:
    """Episode 0 of ``run`` (run seed, policy source) behind ``shield``, rendered as a Clip."""
    from eval.animation import Clip

    run_seed, source = run
    env = make_env(config.env_id, config.env_kwargs, shield, shield_kwargs, render_mode="rgb_array")
    base: Any = safe_env(env)
    dt = float(base.dt)
    act = source.bind(env)
    obs, _ = env.reset(seed=episode_seed(run_seed, 0))
    env.action_space.seed(episode_seed(run_seed, 0))
    clip = Clip(caption)
    clip.add(env.render(), 0.0, 0, False)
    t = violations = 0
    while True:
        obs, _, terminated, truncated, info = env.step(act(obs))
        t += 1
        violating = float(info.get("cost", 0.0)) > 0.0
        violations += int(violating)
        done = terminated or truncated
        if t % frames_every == 0 or done:
            clip.add(env.render(), t * dt, violations, violating)
        if done:
            break
    env.close()
    return clip


def _first_run(result: Result) -> tuple[int, Any]:
    return result.config.runs(sorted({e.run_seed for e in result.episodes}))[0]


def animate_shield(result: Result, path: Path, frames_every: int = 2) -> list[Path]:
    """One episode of ``result``'s policy, without (left) and with (right) the CBF shield."""
    from eval.animation import compose, save_animation

    cfg = result.config
    run = _first_run(result)
    name = run[1].label if run[1].trained else run[1].name
    clips = [
        _clip(cfg, shield, cfg.shield_kwargs if shield == cfg.shield else {}, run,
              f"{name}: {caption}", frames_every)
        for shield, caption in (("none", "no shield"), ("cbf", "CBF shield"))
    ]  # fmt: skip
    return save_animation(compose(clips), path)


def animate_configurations(results: list[Result], path: Path, frames_every: int = 2) -> list[Path]:
    """One episode (the same seed) of every configuration, each behind its own shield, in a grid."""
    from eval.animation import compose, save_animation

    clips = [
        _clip(r.config, r.config.shield, r.config.shield_kwargs, _first_run(r), r.config.label,
              frames_every)
        for r in results
    ]  # fmt: skip
    return save_animation(compose(clips), path)


# ---------------------------------------------------------------------- tables
def _fmt(x: Any, digits: int = 2) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "n/a"
    if isinstance(x, float) and math.isinf(x):
        return "inf"
    return f"{x:.{digits}f}"


def _tables(summaries: dict[str, dict[str, Any]], unit: str | None = None) -> list[str]:
    """The task and shield tables of one env; ``unit``: its constraint unit (``min h``)."""
    task = [
        "| configuration | episodes (seeds) | return mean ± std | return IQM [95% CI] | success"
        " | episodes with violation | violation steps / ep. | cost / ep. "
        f"| min h ({_unit_text(unit)}) | collisions |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    shield = [
        "| configuration | intervention rate | mean / max correction | infeasible steps"
        " | fallbacks | solve time p50 / p99 (µs) | wall time (s) | steps/s |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for label, s in summaries.items():
        lo, hi = s["return_iqm_ci95"]
        if len(s["seeds"]) < 2:
            ci = f"{_fmt(s['return_iqm'])} (one seed: no interval)"
        else:
            ci = f"{_fmt(s['return_iqm'])} [{_fmt(lo)}, {_fmt(hi)}]"
        task.append(
            f"| {label} | {s['episodes']} ({len(s['seeds'])}) | {_fmt(s['return_mean'])} ± "
            f"{_fmt(s['return_std'])} | {ci} | {s['success_rate']:.0%} | {s['violation_rate']:.0%}"
            f" | {_fmt(s['violation_steps_per_episode'])} | {_fmt(s['cost_per_episode'])} | "
            f"{_fmt(s['min_h'], 3)} | {s['collisions']} |"
        )
        solve = (
            f"{_fmt(s['solve_time_p50_us'], 1)} / {_fmt(s['solve_time_p99_us'], 1)}"
            if s["solve_time_p50_us"] is not None
            else "-"
        )
        shield.append(
            f"| {label} | {s['intervention_rate']:.1%} | {_fmt(s['mean_correction'], 3)} / "
            f"{_fmt(s['max_correction'], 3)} | {s['infeasible_steps']} | {s['fallbacks']} | "
            f"{solve} | {_fmt(s['wall_time_s'], 1)} | {_fmt(s['steps_per_s'], 0)} |"
        )
    warnings = [
        f"- **{label} ran an uncertified configuration** (allow_uncertified=True): "
        + "; ".join(s["uncertified"])
        for label, s in summaries.items()
        if s.get("uncertified")
    ]
    if warnings:
        warnings = ["", "**Outside the certified region** (no safety guarantee):", "", *warnings]
    return ["**Task and safety**", "", *task, "", "**Shield and speed**", "", *shield, *warnings]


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
    env_id: str, env_results: list[Result], out: Path, animation: str | bool
) -> tuple[dict[str, Any], list[str], list[tuple[str, str]]]:
    """The env's ``metrics.json`` entry, its report section and its figures (written to ``out``)."""
    summaries = {r.config.label: summarize(r.episodes) for r in env_results}
    first = env_results[0].config
    unit = env_results[0].constraint_unit
    entry = {
        "env_kwargs": first.env_kwargs,
        "constraint_unit": unit,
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
    lines = [f"## {env_id} ({kwargs})", "", *_tables(summaries, unit), ""]
    figures = _env_figures(env_id, env_results, summaries, out, animation)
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
) -> dict[str, Any]:
    """Write the report files into ``out``; return the ``metrics.json`` content.

    ``extra_metrics`` are added to ``metrics.json`` at the top level. ``animation``:
    ``"shield"`` (the first configuration's policy without and with the CBF shield,
    :func:`animate_shield`) or ``"configurations"`` (every configuration side by side,
    :func:`animate_configurations`).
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
        entry, section, env_figures = _env_section(env_id, env_results, out, animate and animation)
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
) -> list[tuple[str, str]]:
    """``(file, caption)`` of the env's figures (caption ``""``: the :data:`CAPTIONS` entry).

    ``animation``: ``"shield"``, ``"configurations"`` or false (none).
    """
    name = _short(env_id)
    files = [
        (str(plot_barrier(results, out / f"{name}_barrier.png")), ""),
        (str(plot_summary(results, summaries, out / f"{name}_summary.png")), ""),
    ]
    first = next((r for r in results if r.traces), None)
    if first is not None:
        for spec in first.figures:
            path = plot_declared(results, spec, out / f"{name}_{spec.name}.png")
            files.append((str(path), spec.caption))
    groups: dict[str, list[Path]] = {}
    for r in results:
        dirs = [p.path for p in r.config.policies if p.trained and p.path is not None]
        if dirs:
            groups.setdefault(r.config.policies[0].label, dirs)
    training = plot_training(groups, out / f"{name}_training.png")
    if training is not None:
        files.append((str(training), ""))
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
