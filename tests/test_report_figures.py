"""Report figures a reader can trust, read back from the matplotlib Figures.

Coinciding runs are drawn once with a combined label, a short path is not hidden under a
long one, the zoom on ``h = 0`` zooms, every axis names its unit (the barrier's from the env's
declared :meth:`~safe_envs.interface.SafeEnv.constraint_unit`), a summary chart puts return
against violations, and every animation reads out the time and the violations.
"""

from __future__ import annotations

import re
from dataclasses import replace
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import safe_envs
from eval import report
from eval.animation import (
    READOUT_HEIGHT,
    SAFE_COLOUR,
    VIOLATING_COLOUR,
    Clip,
    compose,
    frame_stride,
    playback,
    readout,
)
from eval.metrics import summarize
from eval.plotting import pyplot, unit_label
from eval.policies import resolve_policy
from eval.runner import Configuration, Result, run_configuration
from safe_envs.interface import WorkspaceFigure

ARM, ACC = "safe_envs/ArmReach-v0", "safe_envs/AdaptiveCruise-v0"


def _configs(env_id: str) -> list[Configuration]:
    nominal, qp = resolve_policy("nominal"), resolve_policy("clf_cbf")
    return [
        Configuration("nominal + no shield", env_id, [nominal], "none"),
        Configuration("nominal + CBF shield", env_id, [nominal], "cbf"),
        Configuration("CLF-CBF QP", env_id, [qp], "none"),
        Configuration("CLF-CBF QP + CBF shield", env_id, [qp], "cbf"),
    ]


@pytest.fixture(scope="module")
def results() -> dict[str, list[Result]]:
    """One episode (seed 0) of the nominal controller and the CLF-CBF QP, without and with the
    shield: on AdaptiveCruise the three safe runs coincide, on ArmReach the shielded nominal
    controller stops against the obstacle on the other runs' path (the issue's two figures)."""
    return {env: [run_configuration(c, [0], 1) for c in _configs(env)] for env in (ARM, ACC)}


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    pyplot().close("all")


def _labelled(ax) -> dict[str, object]:
    return {ln.get_label(): ln for ln in ax.get_lines() if not ln.get_label().startswith("_")}


# ---------------------------------------------------------------------- coinciding runs
def test_coincident_groups_detects_equal_curves_numerically() -> None:
    a = np.linspace(0.0, 10.0, 50)
    groups = report.coincident_groups([a, a + 1e-4, a + 0.5, a[:40], a.copy()])
    assert groups == [[0, 1, 4], [2], [3]]  # 1e-4 is below 0.1 % of the 10.5 range; 0.5 is not


def test_coinciding_cruise_runs_are_one_line_with_a_combined_label(results) -> None:
    """The issue: four identical shielded lines lay on top of each other in the ACC figures."""
    spec = results[ACC][0].figures[0]
    fig = report.declared_figure(results[ACC], spec)
    gap = _labelled(fig.axes[0])
    combined = [label for label in gap if "identical for" in label]
    assert len(combined) == 1, gap.keys()
    flat = " ".join(combined[0].split())
    for name in ("nominal + CBF shield", "CLF-CBF QP;", "CLF-CBF QP + CBF shield"):
        assert name in flat
    assert len([label for label in gap if label.startswith("gap D")]) == 2
    barrier = _labelled(report.barrier_figure(results[ACC]).axes[0])
    assert len([label for label in barrier if "identical for" in label]) == 1
    assert len(barrier) == 3  # no shield, the combined safe runs, the h = 0 line


def test_a_stopped_path_is_drawn_on_top_with_its_own_style_and_end_marker(results) -> None:
    """The issue: the stuck 'nominal + CBF shield' path was hidden under the others."""
    spec = results[ARM][0].figures[0]
    ax = report.declared_figure(results[ARM], spec).axes[0]
    paths = {
        k: v
        for k, v in _labelled(ax).items()
        if ("nominal" in k or "CLF" in k) and not k.startswith("red x")  # the violation marks
    }
    assert len(paths) >= 3
    styles = {(ln.get_linestyle(), ln.get_marker()) for ln in paths.values()}
    assert len(styles) == len(paths)  # every drawn path its own dashes and markers

    def length(ln) -> float:
        xy = np.asarray(ln.get_xydata())
        return float(np.linalg.norm(np.diff(xy, axis=0), axis=1).sum())

    ordered = sorted(paths.values(), key=length)
    assert [ln.get_zorder() for ln in ordered] == sorted(
        (ln.get_zorder() for ln in ordered), reverse=True
    )  # the shortest path on top
    stuck = paths["nominal + CBF shield"]
    end = np.asarray(stuck.get_xydata())[-1]
    markers = [
        ln
        for ln in ax.get_lines()
        if ln.get_label().startswith("_")
        and len(ln.get_xydata()) == 1
        and np.allclose(ln.get_xydata()[0], end)
    ]
    assert markers and markers[0].get_zorder() > max(ln.get_zorder() for ln in paths.values()) - 1


# ---------------------------------------------------------------------- the zoom
@pytest.mark.parametrize("env_id", [ARM, ACC])
def test_the_zoom_on_h_zero_zooms(results, env_id: str) -> None:
    """The issue: the ACC zoom spanned -50 to 30, the whole range."""
    fig = report.barrier_figure(results[env_id])
    full, zoom = fig.axes[0].get_ylim(), fig.axes[1].get_ylim()
    assert zoom[0] == pytest.approx(-zoom[1]) and zoom[1] > 0  # around 0
    assert zoom[1] - zoom[0] <= 0.5 * (full[1] - full[0])
    safe = [min(tr.h) for r in results[env_id] for tr in r.traces[:1] if min(tr.h) > 0]
    assert safe and min(safe) < zoom[1]  # the closest safe approach is in view


def test_zoom_halfwidth_follows_the_closest_safe_approach() -> None:
    curves = [np.linspace(10.0, 0.01, 100), np.linspace(10.0, -5.0, 100)]
    assert report.zoom_halfwidth(curves) == pytest.approx(15 / 200)  # 1.5 x 0.01 below the floor
    curves = [np.linspace(10.0, 1.0, 100), np.linspace(10.0, -5.0, 100)]
    assert report.zoom_halfwidth(curves) == pytest.approx(1.5)
    assert report.zoom_halfwidth([np.linspace(1.0, -1.0, 9)]) == pytest.approx(0.5)  # none safe


# ---------------------------------------------------------------------- the summary chart
def test_the_summary_chart_puts_return_against_violations(results) -> None:
    res = results[ARM]
    summaries = {r.config.label: summarize(r.episodes) for r in res}
    fig = report.summary_figure(res, summaries)
    left, right = fig.axes[:2]
    assert "violation" in left.get_xlabel() and "(%)" in left.get_xlabel()
    assert "violation steps" in right.get_xlabel()
    assert "return" in left.get_ylabel()
    points = {c.get_label(): c for c in left.containers}
    assert sum(len(" ".join(k.split()).split("; ")) for k in points) == len(res)
    for label, s in summaries.items():
        key = next(k for k in points if label in " ".join(k.split()))
        x, y = np.asarray(points[key].lines[0].get_xydata())[0]
        assert x == 100 * s["violation_rate"]  # at its value: a 0 % marker sits at 0
        assert y == pytest.approx(s["return_iqm"])
    # markers drawn over one another: the earlier larger, so each shows its rim
    stacked = [np.array(p) for p in ((0.0, 0.5), (0.0, 0.52), (0.0, 0.9), (1.0, 0.5))]
    assert report._stack_sizes(stacked) == [12.0, 9.0, 9.0, 9.0]


def test_a_report_writes_the_summary_chart_and_the_unit(tmp_path: Path, results) -> None:
    metrics = report.write_report(results[ARM], tmp_path, "test", [0], 1, animate=False)
    assert "ArmReach_summary.png" in metrics["figures"]
    assert (tmp_path / "ArmReach_summary.png").stat().st_size > 0
    assert metrics["environments"][ARM]["constraint_unit"] == "m^2"
    assert "| min h (m^2) |" in (tmp_path / "report.md").read_text()


# ---------------------------------------------------------------------- units
@pytest.mark.parametrize("env_id", sorted(safe_envs.ENV_IDS))
def test_every_env_declares_its_constraint_unit(env_id: str) -> None:
    env = gym.make(env_id)
    env.reset(seed=0)
    unit = env.unwrapped.constraint_unit()
    env.close()
    assert isinstance(unit, str) and unit, f"{env_id} declares no constraint unit"


def test_the_arm_barrier_is_in_square_metres(results) -> None:
    """The issue: min h had no unit for ArmReach (m^2)."""
    fig = report.barrier_figure(results[ARM])
    assert all("(m$^{2}$)" in ax.get_ylabel() for ax in fig.axes)
    assert "(m)" in report.barrier_figure(results[ACC]).axes[0].get_ylabel()
    assert unit_label(None) == "(unit not declared)" and unit_label("") == "(dimensionless)"


_UNIT = re.compile(r"\(.+\)\s*$")


def test_every_axis_of_the_report_figures_names_its_unit(results) -> None:
    figures = []
    for res in results.values():
        summaries = {r.config.label: summarize(r.episodes) for r in res}
        figures += [report.barrier_figure(res), report.summary_figure(res, summaries)]
        figures += [report.declared_figure(res, spec) for spec in res[0].figures]
    for fig in figures:
        for ax in fig.axes:
            if not ax.get_lines() and not ax.containers:
                continue
            ylabels = [a.get_ylabel() for a in ax.get_shared_y_axes().get_siblings(ax)]
            assert any(_UNIT.search(label) for label in ylabels), ylabels
        bottom = [ax for ax in fig.axes if ax.get_xlabel()]
        assert bottom and all(_UNIT.search(ax.get_xlabel()) for ax in bottom)


# ---------------------------------------------------------------------- animations
def test_the_readout_gives_time_and_violations_red_when_violating() -> None:
    assert readout(3.21, 0, False) == ("t = 3.2 s, violations: 0", SAFE_COLOUR)
    text, colour = readout(4.0, 3, True)
    assert text.startswith("t = 4.0 s, violations: 3") and colour == VIOLATING_COLOUR
    assert "(ended)" in readout(9.9, 3, False, ended=True)[0]


def _red(image: np.ndarray) -> int:
    r, g, b = (image[..., k].astype(int) for k in range(3))
    return int(((r > 180) & (g < 60) & (b < 60)).sum())


def test_composed_frames_carry_the_readout_in_red_while_violating() -> None:
    white = np.full((120, 260, 3), 255, dtype=np.uint8)
    clip = Clip("left")
    clip.add(white, 0.0, 0, False)
    clip.add(white, 0.1, 1, True)
    other = Clip("right")
    other.add(white, 0.0, 0, False)
    frames = compose([clip, other])
    assert len(frames) == 2 and frames[0].shape == (120 + READOUT_HEIGHT, 2 * 260 + 6, 3)
    band = slice(0, READOUT_HEIGHT)
    assert _red(frames[0][band]) == 0
    assert _red(frames[1][band, :260]) > 20  # the violating left panel's readout
    assert _red(frames[1][band, 266:]) == 0  # the right one held its last (safe) frame
    assert (frames[0][band, :200] < 100).any()  # dark text while safe


def test_the_hj_comparison_animates_every_shield(monkeypatch: pytest.MonkeyPatch, tmp_path) -> None:
    """The issue: the HJ sub-report's animation showed no HJ filter."""
    from eval import hj_comparison

    animated: list[list[str]] = []

    def record(res, path, frames_every=2):
        animated.append([r.config.label for r in res])
        return []

    monkeypatch.setattr(report, "animate_configurations", record)
    monkeypatch.setattr(report, "animate_shield", lambda *a, **k: pytest.fail("no HJ filter"))
    hj_comparison.run_comparison(tmp_path, "test", [0], 1, progress=False)
    assert len(animated) == 1
    labels = " | ".join(animated[0])
    for shield, *_ in hj_comparison.SHIELDS:
        assert shield in labels


def test_animate_configurations_writes_one_panel_per_configuration(tmp_path, results) -> None:
    import imageio.v2 as imageio

    written = report.animate_configurations(results[ARM][:3], tmp_path / "a.gif", frames_every=60)
    env = gym.make(ARM, render_mode="rgb_array")
    env.reset(seed=0)
    h, w = env.render().shape[:2]
    env.close()
    frames = imageio.mimread(written[0])
    assert len(frames) >= 2  # the first frame, every 60th step and the last
    from PIL import Image

    with Image.open(written[0]) as gif:  # real time: 60 steps of 0.05 s a frame
        assert gif.info["duration"] == 60 * 1000 * env.unwrapped.dt
    # three square panels in two columns: a 2 x 2 grid, each frame under its readout strip
    assert frames[0].shape[:2] == (2 * (h + READOUT_HEIGHT) + 6, 2 * w + 6)


def test_training_curves_leave_out_folders_without_a_training_log(tmp_path: Path) -> None:
    """A shipped agent's folder holds the model but no episodes.csv: no curve, no crash."""
    (tmp_path / "agent").mkdir()
    assert report.training_curves([tmp_path / "agent"]) == {}
    assert report.plot_training({"agent": [tmp_path / "agent"]}, tmp_path / "t.png") is None


# ---------------------------------------------------------------------- what the tables say
TORQUE, STONES = "safe_envs/TorqueArmReach-v0", "safe_envs/SteppingStones-v0"
RED_X = report.VIOLATION_MARK


@pytest.fixture(scope="module")
def every_env() -> dict[str, list[Result]]:
    """One episode of the nominal controller alone, behind the shield and of the CLF-CBF QP on
    every env: TorqueArmReach cut at 150 steps (its unshielded arm violates from about 0.9 s),
    ArmReach and AdaptiveCruise at 100, SteppingStones whole (late in the shielded walk the
    swing foot dips below the landing plane, and the wider tick labels pushed its y label off
    the canvas)."""
    steps = {ARM: 100, ACC: 100, TORQUE: 150, STONES: None}
    out = {}
    for env_id, n in steps.items():
        kwargs = {} if n is None else {"max_episode_steps": n}
        configs = [replace(c, env_kwargs=kwargs) for c in _configs(env_id)[:3]]
        out[env_id] = [run_configuration(c, [0], 1) for c in configs]
    return out


def _text_outside_the_canvas(fig) -> list[str]:
    """The texts drawn (tick labels in view, labels, titles, legends) that reach off the canvas."""
    from matplotlib.text import Text

    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    hidden = set()
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            lo, hi = sorted(axis.get_view_interval())
            eps = 1e-9 * max(hi - lo, 1e-300)
            for tick in axis.get_major_ticks() + axis.get_minor_ticks():
                if not lo - eps <= tick.get_loc() <= hi + eps:  # not drawn
                    hidden |= {id(tick.label1), id(tick.label2)}
    box, out = fig.bbox, []
    for text in fig.findobj(Text):
        if id(text) in hidden or not text.get_visible() or not text.get_text().strip():
            continue
        bb = text.get_window_extent(renderer)
        if bb.x0 < box.x0 - 1 or bb.y0 < box.y0 - 1 or bb.x1 > box.x1 + 1 or bb.y1 > box.y1 + 1:
            out.append(text.get_text())
    return out


def test_no_text_of_any_figure_is_clipped(every_env, tmp_path, monkeypatch) -> None:
    """The issue: a y label of SteppingStones_gait.png was cut off. Every figure the report and
    the chapter's examples write is checked as it is saved (laid out, at its dpi)."""
    from matplotlib.figure import Figure

    from eval import examples

    checked: dict[str, list[str]] = {}
    save = Figure.savefig

    def checking(fig, path, *args, **kwargs):
        checked[Path(path).name] = _text_outside_the_canvas(fig)
        return save(fig, path, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", checking)
    results = [r for res in every_env.values() for r in res]
    metrics = report.write_report(results, tmp_path / "report", "test", [0], 1, animate=False)
    run = tmp_path / "run"
    run.mkdir()
    (run / "episodes.csv").write_text("timestep,return,violation_steps\n100,-5,2\n200,-3,0\n")
    report.plot_training({"agent": [run]}, tmp_path / "training.png")
    assert examples.main(["--out", str(tmp_path / "examples"), "--quick"]) == 0
    assert set(metrics["figures"]) <= set(checked) and "training.png" in checked
    assert {"example_9_3.png", "figure_9_8_paths.png", "cruise_clf_cbf.png"} <= set(checked)
    assert len(checked) >= 4 * 3 + 1 + 6
    clipped = {name: texts for name, texts in checked.items() if texts}
    assert not clipped, clipped


def _marks(ax) -> np.ndarray:
    xy = [ln.get_xydata() for ln in ax.get_lines() if ln.get_marker() == RED_X["marker"]
          and ln.get_color() == RED_X["color"]]  # fmt: skip
    return np.concatenate(xy) if xy else np.zeros((0, 2))


@pytest.mark.parametrize("env_id", [ARM, TORQUE])
def test_every_violation_is_marked_on_the_paths_and_the_signals(every_env, env_id) -> None:
    """The issue: the paths and signals figures showed none of the violations the table
    reports for every unshielded episode. A red x at each violating step: on its path at the
    point of that step, on each curve of its configuration at that time."""
    res = every_env[env_id]
    first = [r.traces[0] for r in res]
    steps = [np.flatnonzero(tr.violating) + 1 for tr in first]
    assert len(steps[0]) > 0 and all(len(s) == 0 for s in steps[1:])  # only the unshielded one
    tr, violating = first[0], steps[0]
    for spec in res[0].figures:
        fig = report.declared_figure(res, spec)
        if isinstance(spec, WorkspaceFigure):
            path = np.asarray(tr.signals[spec.path_signal])
            np.testing.assert_allclose(_marks(fig.axes[0]), path[violating])
            assert any(lbl.startswith("red x") for lbl in _labelled(fig.axes[0]))
            continue
        for ax, panel in zip(fig.axes, spec.panels, strict=True):
            solid = [line for line in panel.lines if line.style == "solid"]
            marks = _marks(ax)
            assert len(marks) == len(solid) * len(violating), panel.title
            expected = np.concatenate([report._values(tr, line)[tr.violation_entries(line.signal)]
                                       for line in solid])  # fmt: skip
            np.testing.assert_allclose(np.sort(marks[:, 1]), np.sort(expected))
            assert set(np.round(marks[:, 0] / tr.dt).astype(int)) == set(violating)


def test_a_panel_of_several_links_gives_each_its_line_style(every_env) -> None:
    """The issue: TorqueArmReach_signals drew a configuration's three links in one style."""
    res = every_env[TORQUE]
    spec = next(f for f in res[0].figures if not isinstance(f, WorkspaceFigure))
    ax = report.declared_figure(res, spec).axes[0]
    n = len(spec.panels[0].lines)
    assert n == 3
    drawn = [ln for ln in ax.get_lines() if len(ln.get_xydata()) > 1 and ln.get_linewidth() > 1.5]
    by_colour: dict[str, set] = {}
    for ln in drawn:
        by_colour.setdefault(ln.get_color(), set()).add(
            str(ln.get_linestyle()) + str(ln._dash_pattern)
        )
    assert len(by_colour) == 3 and all(len(styles) == n for styles in by_colour.values())
    legend = ax.get_legend()
    assert legend.get_title().get_text() == "colour: configuration, line style: link"
    texts = [t.get_text() for t in legend.get_texts()]
    assert {"link 0", "link 1", "link 2"} <= set(texts)
    assert {r.config.label for r in res} <= set(texts)


@pytest.mark.parametrize("env_id", sorted(safe_envs.ENV_IDS))
def test_every_env_says_what_success_means_and_why_a_shield_changes_the_return(env_id) -> None:
    env = gym.make(env_id)
    env.reset(seed=0)
    base = env.unwrapped
    texts = [base.success_definition(), base.shield_return_note("nominal"),
             base.shield_return_note("agent")]  # fmt: skip
    env.close()
    assert all(isinstance(t, str) and len(t) > 40 for t in texts), texts


# ---------------------------------------------------------------------- real time
def test_animations_play_at_real_time() -> None:
    """Every env's GIF plays at real time, in frames of at least 50 ms (whole centiseconds)."""
    assert [frame_stride(dt) for dt in (0.01, 0.02, 0.05, 0.1)] == [5, 3, 2, 2]
    assert frame_stride(0.005) == 10 and frame_stride(0.0125) == 4  # 50 ms each
    assert frame_stride(0.05, 60) == 60
    assert playback(0.02) == (20, pytest.approx(1.0)) and playback(0.2) == (200, pytest.approx(1.0))
    duration, speed = playback(0.025)  # a GIF counts centiseconds
    assert duration in (20, 30) and speed != pytest.approx(1.0)
    assert f"played at {speed:.3g} x real time" in readout(1.0, 0, False, speed=speed)[0]
    assert "played at" not in readout(1.0, 0, False, speed=1.0)[0]
