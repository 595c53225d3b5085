"""The layout sampler both arm envs share (:mod:`safe_envs.arms.layout`)."""

from __future__ import annotations

import numpy as np
import pytest

from safe_envs.arms import layout
from safe_envs.errors import ConfigurationError


@pytest.mark.parametrize("inner", [0.0, 0.9])
def test_every_draw_follows_the_rules(inner: float) -> None:
    rng = np.random.default_rng(0)
    reach, p0 = 3.0, np.array([2.0, 0.5])
    drawn = 0
    for _ in range(500):
        out = layout.draw_layout(rng, p0, None, 3, reach, inner)
        if out is None:
            continue
        drawn += 1
        target, obstacles = out
        assert max(0.3 * reach, inner) - 1e-12 <= np.hypot(*target) <= 0.9 * reach + 1e-12
        assert np.hypot(*(target - p0)) >= 0.4 * reach
        assert obstacles.shape == (3, 3)
        assert np.all((obstacles[:, 2] >= 0.05 * reach) & (obstacles[:, 2] <= 0.1 * reach))
        # the first centre lies on the segment p0 -> target, between 0.35 and 0.65 of it
        seg, rel = target - p0, obstacles[0, :2] - p0
        frac = float(rel @ seg / (seg @ seg))
        assert 0.35 <= frac <= 0.65 and abs(seg[0] * rel[1] - seg[1] * rel[0]) < 1e-9
        for c in obstacles[1:, :2]:
            assert max(inner, 0.0) - 1e-12 <= np.hypot(*c) <= reach + 1e-12
    assert drawn > 100


def test_a_fixed_target_is_kept_and_never_refused() -> None:
    rng = np.random.default_rng(1)
    target = np.array([0.1, 0.0])  # 0.1 from p0, well inside the 0.4 L the draw needs
    out = layout.draw_layout(rng, np.array([0.0, 0.0]), target, 2, 2.0)
    assert out is not None and out[0] is target


def test_the_acceptance_test_reads_target_then_obstacles() -> None:
    rng = np.random.default_rng(2)
    seen: list[tuple[np.ndarray, np.ndarray]] = []

    def accept(target: np.ndarray, obstacles: np.ndarray) -> bool:
        seen.append((target, obstacles))
        return len(seen) == 3

    target, obstacles = layout.sample_layout(rng, np.array([1.0, 0.0]), None, 2, 2.0, accept)
    assert target.shape == (2,) and obstacles.shape == (2, 3)
    assert seen[-1][0] is target and seen[-1][1] is obstacles


def test_a_sampler_that_never_succeeds_names_the_way_out(monkeypatch) -> None:
    monkeypatch.setattr(layout, "MAX_DRAWS", 20)
    rng = np.random.default_rng(3)
    with pytest.raises(ConfigurationError, match=r"obstacles=\[\(x, y, r\)"):
        layout.sample_layout(rng, np.zeros(2), None, 1, 2.0, lambda t, o: False)
    wall = np.array([[0.0, 0.0, 100.0]])
    with pytest.raises(ConfigurationError, match=r"target=\(x, y\)"):
        layout.sample_target_clear_of(rng, wall, 0.0, 2.0)


def test_a_target_drawn_for_given_obstacles_clears_them() -> None:
    rng = np.random.default_rng(4)
    obstacles = np.array([[1.0, 0.0, 0.2], [-1.0, 0.5, 0.3]])
    for _ in range(50):
        t = layout.sample_target_clear_of(rng, obstacles, 0.1, 2.0, inner_radius=0.5)
        assert np.all(np.hypot(*(obstacles[:, :2] - t).T) > obstacles[:, 2] + 0.1 + 0.2)
        assert 0.6 - 1e-12 <= np.hypot(*t) <= 1.8 + 1e-12
