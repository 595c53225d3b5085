"""Report figures a reader can trust, read back from the matplotlib Figures.

Coinciding runs are drawn once with a combined label, a short path is not hidden under a
long one, the zoom on ``h = 0`` zooms, every axis names its unit (the barrier's from the env's
declared :meth:`~safe_envs.interface.SafeEnv.constraint_unit`), a summary chart puts return
against violations, and every animation reads out the time and the violations.
"""

from __future__ import annotations

import re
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
    readout,
)
from eval.metrics import summarize
from eval.plotting import pyplot, unit_label
from eval.policies import resolve_policy
from eval.runner import Configuration, Result, run_configuration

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
    paths = {k: v for k, v in _labelled(ax).items() if "nominal" in k or "CLF" in k}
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
    rates = [100 * s["violation_rate"] for s in summaries.values()]
    spread = report.SPREAD * max(float(np.ptp(rates)), 1.0)
    drawn = []
    for label, s in summaries.items():
        key = next(k for k in points if label in " ".join(k.split()))
        x, y = np.asarray(points[key].lines[0].get_xydata())[0]
        assert abs(x - 100 * s["violation_rate"]) <= len(res) * spread  # spread sideways, at most
        assert y == pytest.approx(s["return_iqm"])
        drawn.append((key, x))
    xs = {key: x for key, x in drawn}
    assert len(set(xs.values())) == len(xs)  # markers at the same violation rate do not overlap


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
    # three square panels in two columns: a 2 x 2 grid, each frame under its readout strip
    assert frames[0].shape[:2] == (2 * (h + READOUT_HEIGHT) + 6, 2 * w + 6)


def test_training_curves_leave_out_folders_without_a_training_log(tmp_path: Path) -> None:
    """A shipped agent's folder holds the model but no episodes.csv: no curve, no crash."""
    (tmp_path / "agent").mkdir()
    assert report.training_curves([tmp_path / "agent"]) == {}
    assert report.plot_training({"agent": [tmp_path / "agent"]}, tmp_path / "t.png") is None
