"""The region map: every declared grid builds, and the tool classifies and counts as it says.

* every env's declared grid lies in its documented ranges: the ends of each swept
  parameter and the corners of each slice build without ``ConfigurationError`` (the
  ranges are intervals, so the values between the ends build too; the whole map
  builds every point);
* the tool on a tiny grid: a known certified point, known method- and physics-refused
  points, the violations of a refused point counted with the shield allowed (and equal
  to the env's own ``info["cost"]``), the page's tables and heat map, an env without a
  grid listed as such;
* the command line writes the page and names its command and machine.
"""

from __future__ import annotations

import numbers
from pathlib import Path

import gymnasium as gym
import pytest

import safe_envs
from eval.region_map import main, map_env, shield_check, verdict_of
from eval.region_page import reason_template, write_page
from safe_envs.interface import env_class
from safe_envs.region_grid import RegionGrid, grid_slice, sweep

ARM, ACC = "safe_envs/ArmReach-v0", "safe_envs/AdaptiveCruise-v0"
TORQUE = "safe_envs/TorqueArmReach-v0"
GRIDS = [e for e in sorted(safe_envs.ENV_IDS) if env_class(e).region_map_grid() is not None]


def _ends(grid: RegionGrid) -> list[dict]:
    """The points at the ends of each swept parameter (every non-number) and slice corners."""
    out = []
    for s in grid.sweeps:
        by_parameter: dict[str, list] = {}
        for p in s.points:
            by_parameter.setdefault(p.parameter, []).append(p)
        for points in by_parameter.values():
            numeric = [p for p in points if isinstance(p.value, numbers.Real)]
            out += [p.kwargs for p in points if p not in numeric]
            if numeric:
                out += [min(numeric, key=lambda p: p.value).kwargs]
                out += [max(numeric, key=lambda p: p.value).kwargs]
    for sl in grid.slices:
        out += [sl.cells[j][i] for j in (0, -1) for i in (0, -1)]
    return out


def test_the_envs_declare_grids() -> None:
    assert {ARM, ACC, TORQUE} <= set(GRIDS)


@pytest.mark.parametrize("env_id", GRIDS)
def test_every_declared_grid_value_lies_in_the_documented_ranges(env_id: str) -> None:
    grid = env_class(env_id).region_map_grid()
    assert grid.sweeps and all(s.points for s in grid.sweeps)
    for sl in grid.slices:
        assert len(sl.cells) == len(sl.y_values) and all(
            len(r) == len(sl.x_values) for r in sl.cells
        )
    for kwargs in _ends(grid):
        gym.make(env_id, **kwargs).close()  # a ConfigurationError fails the test


def test_the_verdict_of_reasons() -> None:
    assert verdict_of([]) == "certified"
    assert verdict_of(["method: a", "physics: b"]) == "physics"
    assert verdict_of(["method: a"]) == verdict_of(["a reason that says neither"]) == "method"


def test_reasons_that_differ_in_numbers_are_one() -> None:
    a = "method: n_links=4 with joint_speed_noise=0.05 rad/s: the noisy certificate covers"
    b = "method: n_links=7 with joint_speed_noise=0.1 rad/s: the noisy certificate covers"
    assert (
        reason_template(a)
        == reason_template(b)
        == "method: n_links=N with joint_speed_noise=N rad/s"
    )
    lists = "method: max_torque=[30.0, 20.0] N m cannot brake (at 0.5): on joint 0"
    assert reason_template(lists) == "method: max_torque=[N] N m cannot brake"


def test_the_tool_on_a_tiny_grid(tmp_path: Path) -> None:
    tiny = {
        ARM: RegionGrid((sweep("tiny", {"joint_speed_noise": [0.0, 0.25]}),)),
        TORQUE: RegionGrid((sweep("tiny", {"gravity": [9.81], "collision": ["end_effector"]}),)),
        ACC: RegionGrid(
            (sweep("tiny", {"headway": [1.8, 0.5]}),),
            (
                grid_slice(
                    "tiny_dt_headway", "dt x headway", ("dt", [0.1]), ("headway", [0.5, 1.8])
                ),
            ),
        ),
    }
    maps = [map_env(e, g, episodes=2, steps=20, max_steps=20) for e, g in tiny.items()]
    maps.append(map_env("safe_envs/NoGrid-v0", None))
    arm, torque, acc, _ = maps
    assert arm.result({"joint_speed_noise": 0.0}).verdict == "certified"
    assert arm.result({"joint_speed_noise": 0.0}).check is None  # certified: not run
    noisy = arm.result({"joint_speed_noise": 0.25})
    assert noisy.verdict == "method" and "joint_speed_noise" in noisy.reasons[0]
    assert noisy.check.episodes == 2 and noisy.check.steps == 40
    assert acc.result({"headway": 0.5}).verdict == "method"
    assert torque.result({"collision": "end_effector"}).verdict == "physics"
    falls = torque.result({"gravity": 9.81}).check  # no action box left: the arm falls
    assert falls.violations > 0 and falls.violations == falls.cost, falls
    assert any(name.startswith("speed") for name in falls.constraints), falls

    page = write_page(maps, tmp_path / "map.md", tmp_path / "figures", command="cmd",
                      machine="here", seconds=1.0)  # fmt: skip
    text = page.read_text()
    assert "| `joint_speed_noise` | 0.25 | method-refused |" in text
    assert "| `collision` | `'end_effector'` | physics-refused |" in text
    assert "| `headway` | 1.8 | certified |" in text
    assert f"{falls.violations} of {falls.steps} steps violate" in text
    assert "No grid declared: `safe_envs/NoGrid-v0`" in text
    assert "(figures/region_tiny_dt_headway.png)" in text
    assert (tmp_path / "figures" / "region_tiny_dt_headway.png").stat().st_size > 1000
    assert "## What is left to certify" in text and "`method: headway" not in text
    assert "- `method: no dt >= N s certifies headway=N s" in text


def test_a_reset_that_fails_is_reported_not_raised() -> None:
    check = shield_check(ARM, {"clearance": 2.0}, episodes=1, steps=5)  # no layout fits
    assert check.steps == 0 and "reset 0" in check.error


def test_the_command_line_writes_the_page(tmp_path: Path) -> None:
    out, figures = tmp_path / "map.md", tmp_path / "figures"
    argv = ["--out", str(out), "--figures", str(figures), "--envs", ACC, "--limit", "2",
            "--episodes", "1", "--steps", "5", "--max-steps", "5"]  # fmt: skip
    assert main(argv) == 0
    text = out.read_text()
    assert "Generated by `python -m eval.region_map --out" in text and "cores" in text
    assert sorted(p.name for p in figures.iterdir()) == [
        "region_AdaptiveCruise_dt_headway.png",
        "region_AdaptiveCruise_dt_headway_harsh.png",
    ]
