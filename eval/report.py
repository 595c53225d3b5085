"""Write an evaluation report: ``report.md``, ``metrics.json``, ``episodes.csv``, figures, GIF.

Figures per environment (matplotlib, Agg backend):

- ``<Env>_barrier.png``: ``min_j h_j(x_t)`` along the first episode of each
  configuration, with the zero line (below it the state is unsafe);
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
  episode of the first configuration's policy without and with the CBF shield.
"""

from __future__ import annotations

import csv
import json
import math
import warnings
from pathlib import Path
from typing import Any

import numpy as np

import safe_envs
from eval.metrics import __doc__ as METRIC_DEFINITIONS
from eval.metrics import summarize
from eval.plotting import pyplot, save_figure
from eval.runner import Result, Trace, episode_seed, make_env
from safe_envs.interface import Line, Panel, SignalFigure, WorkspaceFigure

__all__ = ["animate_shield", "jsonable", "training_curves", "write_report"]

CAPTIONS = {
    "_barrier.png": "the barrier value min_j h_j(x) along the first episode of each "
    "configuration (the same episode seed for all); below zero, shaded, the state is unsafe.",
    "_training.png": "training curves read from the run folders' episodes.csv: return and "
    "violation steps per episode, mean over seeds with the min-max band.",
    "_shield.gif": "one episode of the first configuration's policy, left without and right "
    "with the CBF shield.",
    "_shield.mp4": "the same animation as MP4.",
}

COLORS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#17becf", "#7f7f7f"]


def _short(env_id: str) -> str:
    return env_id.split("/")[-1].split("-")[0]


# ---------------------------------------------------------------------- figures
def plot_barrier(results: list[Result], path: Path) -> Path:
    """h(t) of the first recorded episode of each configuration, with the zero line.

    Two panels: the whole range, and a zoom on the safe-set boundary ``h = 0``.
    """
    plt = pyplot()
    fig, axes = plt.subplots(2, 1, figsize=(10.5, 6.5), sharex=True)
    lows, starts, t_end = [], [], 0.0
    for i, res in enumerate(results):
        if not res.traces:
            continue
        tr = res.traces[0]
        t = np.arange(1, len(tr.h) + 1) * tr.dt
        lw = max(3.0 - 0.4 * i, 1.0)  # earlier lines wider, so coinciding runs stay visible
        for ax in axes:
            ax.plot(
                t,
                tr.h,
                color=COLORS[i % len(COLORS)],
                lw=lw,
                label=res.config.label if ax is axes[0] else None,
            )
        lows.append(min(tr.h))
        starts.append(abs(tr.h[0]))
        t_end = max(t_end, float(t[-1]))
    scale = float(np.median(starts)) if starts else 1.0
    low = min(min(lows, default=0.0), 0.0)
    closest = [v for v in lows if v > 0.0]  # the safe runs' closest approach to h = 0
    top = (
        min(max(2.0 * min(closest, default=0.0), 0.05 * scale), scale) if closest else 0.25 * scale
    )
    for ax in axes:
        ax.axhline(0.0, color="k", lw=1.2, ls="--")
        ax.axhspan(min(low * 1.2, -0.05 * scale), 0.0, color="#f4b6b6", alpha=0.5, lw=0)
        ax.set_xlim(0.0, t_end)
        ax.grid(alpha=0.3)
    axes[0].plot([], [], color="k", lw=1.2, ls="--", label="h = 0 (below: unsafe, shaded)")
    axes[0].set(ylabel="min$_j$ h$_j$(x)", title="Barrier value along the first episode")
    axes[0].legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    axes[1].set_ylim(min(low * 1.2, -0.05 * scale), top)
    axes[1].set(xlabel="time (s)", ylabel="min$_j$ h$_j$(x)", title="Zoom on the boundary h = 0")
    return save_figure(fig, path, dpi=110)


def _first_traces(results: list[Result]) -> list[tuple[int, Result, Trace]]:
    """``(colour index, result, first trace)`` of every configuration that recorded one."""
    return [(i, r, r.traces[0]) for i, r in enumerate(results) if r.traces]


def _values(trace: Trace, line: Line) -> np.ndarray:
    values = np.asarray(trace.signals.get(line.signal, []), dtype=float)
    if line.index is not None and values.size:
        values = values[:, line.index]
    return values * line.scale


def plot_workspace(results: list[Result], spec: WorkspaceFigure, path: Path) -> Path:
    """Planar paths of ``spec.path_signal`` over the first recorded episode's workspace.

    The layout (:meth:`~safe_envs.interface.SafeEnv.report_layout` of that
    episode): ``disks`` drawn with their clearance, the ``target``, the
    ``reach`` circle; the start marker is the first configuration's first point.
    The view zooms on the paths, the target and the disks.
    """
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 6.5))
    traces = _first_traces(results)
    first = traces[0][2]
    layout = first.layout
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
    for i, res, tr in traces:
        p = np.asarray(tr.signals[spec.path_signal], dtype=float)
        lw = max(3.0 - 0.4 * i, 1.0)  # earlier lines wider, so coinciding runs stay visible
        ax.plot(p[:, 0], p[:, 1], color=COLORS[i % len(COLORS)], lw=lw, label=res.config.label)
        pts.append(p)
    start = np.asarray(first.signals[spec.path_signal][0], dtype=float)
    ax.plot(*start, "ks", ms=7, label="start")
    if layout.get("target") is not None:
        ax.plot(*layout["target"], "o", color="#1e9e4a", ms=11, label="target")
        pts.append(np.atleast_2d(np.asarray(layout["target"], dtype=float)))
    ax.set(
        xlabel="x (m)",
        ylabel="y (m)",
        aspect="equal",
        title=f"{spec.title} (episode seed {first.episode_seed})",
    )
    # zoom on what happens: the paths, the target and the obstacles, with a margin
    allp = np.concatenate(pts)
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    half = max(float((hi - lo).max()) / 2 + 0.3, 0.5)
    mid = (lo + hi) / 2
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    return save_figure(fig, path, dpi=110)


def _draw_panel(ax: Any, panel: Panel, results: list[Result]) -> None:
    traces = _first_traces(results)
    for line in panel.lines:  # signals every configuration shares: once, from the longest episode
        if line.style == "shared":
            longest = max((tr for _, _, tr in traces), key=lambda tr: len(tr.states))
            values = _values(longest, line)
            ax.plot(
                longest.times(line.signal), values, color="0.3", lw=1.2, ls="-.", label=line.label
            )
    for i, res, tr in traces:
        color = COLORS[i % len(COLORS)]
        lw = max(3.0 - 0.4 * i, 1.0)  # earlier lines wider, so coinciding runs stay visible
        for line in panel.lines:
            if line.style == "shared" or line.signal not in tr.signals:
                continue
            t, values = tr.times(line.signal), _values(tr, line)
            if line.style == "dotted":
                ax.plot(t, values, color=color, lw=1, ls=":")
            else:
                label = line.label.replace("{config}", res.config.label)
                ax.plot(t, values, color=color, lw=lw, label=label or None)
    for line in panel.lines:  # one legend entry for each dotted line, in black
        if line.style == "dotted" and line.label:
            ax.plot([], [], color="k", lw=1, ls=":", label=line.label)
    for ref in panel.references:
        ax.axhline(ref.value, color="k", lw=1, ls="--", label=ref.label)
    ax.set(ylabel=panel.ylabel, title=panel.title)


def plot_signals(results: list[Result], spec: SignalFigure, path: Path) -> Path:
    """The panels of ``spec`` over time, for the first recorded episode of each configuration."""
    plt = pyplot()
    n = len(spec.panels)
    fig, axes = plt.subplots(n, 1, figsize=(11, 2.2 + 2.1 * n), sharex=True, squeeze=False)
    for ax, panel in zip(axes[:, 0], spec.panels, strict=True):
        _draw_panel(ax, panel, results)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    axes[-1, 0].set(xlabel="time (s)")
    return save_figure(fig, path, dpi=110)


def plot_declared(results: list[Result], spec: Any, path: Path) -> Path:
    """Draw one of the env's declared figures (a ``SignalFigure`` or a ``WorkspaceFigure``)."""
    if isinstance(spec, WorkspaceFigure):
        return plot_workspace(results, spec, path)
    if isinstance(spec, SignalFigure):
        return plot_signals(results, spec, path)
    raise TypeError(f"unknown report figure spec {type(spec).__name__}")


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
    """
    data = [_read_episodes_csv(d / "episodes.csv") for d in run_dirs]
    data = [d for d in data if len(d)]
    if not data:
        return {}
    end = max(d[:, 0].max() for d in data)
    edges = np.linspace(0, end, bins + 1)
    centers = 0.5 * (edges[1:] + edges[:-1])
    curves = {"return": [], "violations": []}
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


def plot_training(groups: dict[str, list[Path]], path: Path) -> Path | None:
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
                label=f"{label} ({int(c['runs'])} seed{'s' if int(c['runs']) > 1 else ''})",
            )
            ax.fill_between(c["steps"], c[f"{key}_min"], c[f"{key}_max"], color=color, alpha=0.2)
    axes[0].set(xlabel="training steps", ylabel="episode return", title="Training return")
    axes[1].set(
        xlabel="training steps",
        ylabel="violation steps per episode",
        title="Constraint violations while training",
    )
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    return save_figure(fig, path, dpi=110)


def animate_shield(result: Result, path: Path, frames_every: int = 2) -> list[Path]:
    """One episode of ``result``'s policy, without (left) and with (right) the CBF shield."""
    from eval.animation import save_animation, side_by_side

    cfg = result.config
    run_seed, source = cfg.runs(sorted({e.run_seed for e in result.episodes}))[0]
    videos = []
    for shield in ("none", "cbf"):
        kwargs = cfg.shield_kwargs if shield == cfg.shield else {}
        env = make_env(cfg.env_id, cfg.env_kwargs, shield, kwargs, render_mode="rgb_array")
        act = source.bind(env)
        obs, _ = env.reset(seed=episode_seed(run_seed, 0))
        env.action_space.seed(episode_seed(run_seed, 0))
        frames, t = [env.render()], 0
        while True:
            obs, _, terminated, truncated, _ = env.step(act(obs))
            t += 1
            if t % frames_every == 0:
                frames.append(env.render())
            if terminated or truncated:
                break
        env.close()
        videos.append(frames)
    name = source.label if source.trained else source.name
    frames = side_by_side(videos[0], videos[1], (f"{name}: no shield", f"{name}: CBF shield"))
    return save_animation(frames, path)


# ---------------------------------------------------------------------- tables
def _fmt(x: Any, digits: int = 2) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "n/a"
    if isinstance(x, float) and math.isinf(x):
        return "inf"
    return f"{x:.{digits}f}"


def _tables(summaries: dict[str, dict[str, Any]]) -> list[str]:
    task = [
        "| configuration | episodes (seeds) | return mean ± std | return IQM [95% CI] | success"
        " | episodes with violation | violation steps / ep. | cost / ep. | min h | collisions |",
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
) -> dict[str, Any]:
    """Write the report files into ``out``; return the ``metrics.json`` content.

    ``extra_metrics`` are added to ``metrics.json`` at the top level.
    """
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
    with open(out / "episodes.csv", "w", newline="") as f:
        writer = None
        for res in results:
            for ep in res.episodes:
                row = {"env": res.config.env_id, "configuration": res.config.label, **ep.row()}
                if writer is None:
                    writer = csv.DictWriter(f, fieldnames=list(row))
                    writer.writeheader()
                writer.writerow(row)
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
    figures: list[tuple[str, str]] = []  # (file, caption: "" for the CAPTIONS entry)
    for env_id, env_results in by_env.items():
        summaries = {r.config.label: summarize(r.episodes) for r in env_results}
        first = env_results[0].config
        metrics["environments"][env_id] = {
            "env_kwargs": first.env_kwargs,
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
        lines += [f"## {env_id} ({kwargs})", "", *_tables(summaries), ""]
        figures += _env_figures(env_id, env_results, out, animate)
    lines += ["## Figures", ""]
    for fig, declared in figures:
        name = Path(fig).name
        caption = declared or next(
            (c for suffix, c in CAPTIONS.items() if name.endswith(suffix)), ""
        )
        if name.endswith((".png", ".gif")):
            lines += [f"**{Path(fig).stem}**: {caption}", "", f"![{Path(fig).stem}]({name})", ""]
        else:
            lines += [f"[{name}]({name}): {caption}", ""]
    lines += ["## Definitions", "", _definitions(), ""]
    (out / "report.md").write_text("\n".join(lines))
    metrics["figures"] = [Path(f).name for f, _ in figures]
    metrics.update(extra_metrics or {})
    (out / "metrics.json").write_text(json.dumps(jsonable(metrics), indent=2))
    return metrics


def _env_figures(
    env_id: str, results: list[Result], out: Path, animate: bool
) -> list[tuple[str, str]]:
    """``(file, caption)`` of the env's figures (caption ``""``: the :data:`CAPTIONS` entry)."""
    name = _short(env_id)
    files = [(str(plot_barrier(results, out / f"{name}_barrier.png")), "")]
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
    if animate and results:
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
