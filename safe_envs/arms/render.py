"""The picture both arm envs draw: reach circle, obstacles with clearance, target, trail, links.

pygame is imported lazily by :class:`safe_envs.rendering.Canvas`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from safe_envs.rendering import Canvas

__all__ = ["draw_planar_arm"]


def draw_planar_arm(
    canvas: Canvas,
    reach: float,
    disks: Any,
    target: Any,
    trail: Any,
    joints: Any,
) -> np.ndarray | None:
    """The arm envs' picture: reach circle, obstacles with clearance, target, tip trail, links.

    ``disks`` are rows ``(x, y, r, r + clearance)``, ``joints`` the base, every
    joint and the tip (m); the drawing spans ``1.09 reach`` around the base.
    """
    pg, size = canvas.pygame, canvas.width
    scale = 0.46 * size / reach

    def px(xy: Any) -> tuple[int, int]:
        return int(size / 2 + scale * xy[0]), int(size / 2 - scale * xy[1])

    surface = canvas.surface
    surface.fill((250, 250, 250))
    pg.draw.circle(surface, (225, 225, 225), px((0.0, 0.0)), int(scale * reach), 1)
    for cx, cy, r, rs in disks:
        pg.draw.circle(surface, (255, 200, 200), px((cx, cy)), max(1, int(scale * rs)))
        pg.draw.circle(surface, (210, 40, 40), px((cx, cy)), max(1, int(scale * r)))
    pg.draw.circle(surface, (30, 170, 60), px(target), 8)
    if len(trail) > 1:
        pg.draw.lines(surface, (90, 120, 220), False, [px(p) for p in trail], 2)
    pts = [px(p) for p in joints]
    pg.draw.lines(surface, (40, 40, 40), False, pts, 6)
    for pt in pts[:-1]:
        pg.draw.circle(surface, (80, 80, 80), pt, 7)
    pg.draw.circle(surface, (20, 60, 200), pts[-1], 6)
    return canvas.present()
