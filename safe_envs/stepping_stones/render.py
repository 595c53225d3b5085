"""The walker's picture: the stones, the walker, the step's circles and safe interval, the trail.

pygame is imported lazily by :class:`safe_envs.rendering.Canvas`, which the env builds.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from safe_envs.spec import Array
from safe_envs.stepping_stones.design import WalkerDesign
from safe_envs.stepping_stones.terrain import Terrain, _swing_world, _world_circles

if TYPE_CHECKING:
    from safe_envs.rendering import Canvas

__all__: list[str] = []

_SCALE = 220.0  # pixels per metre
_GROUND = 250  # the pixel row of height 0


def _draw_walker(
    canvas: Canvas,
    d: WalkerDesign,
    terrain: Terrain,
    n_real: int,
    k: int,
    p: float,
    x: Array,
    trail: list[tuple[float, float]],
    landings: int,
    com_height: float,
) -> np.ndarray | None:
    """The picture of one step, 220 pixels per metre, the stance foot 1.2 m from the left.

    The stance foot is at ``p`` (world x) on stone ``k`` of ``terrain`` (its first ``n_real``
    stones drawn), the state is ``x``, ``trail`` the swing foot's world positions so far and
    ``landings`` the steps taken; the torso stands ``com_height`` above the stance foot.
    Returns what the canvas presents (the pixels in ``rgb_array`` mode).
    """
    cv, pg = canvas, canvas.pygame
    px = functools.partial(_pixels, p - 1.2)
    _draw_stones(cv, px, d, terrain, n_real, k, p, x)
    if len(trail) > 1:
        pg.draw.lines(cv.surface, (60, 160, 90), False, [px(*pt) for pt in trail[-200:]], 2)
    y, v = x[0], x[1]
    stance = (p, float(terrain.heights[k]))
    torso = (p + y, stance[1] + com_height)
    swing = _swing_world(terrain, k, p, x)
    pg.draw.line(cv.surface, (30, 30, 30), px(*torso), px(*stance), 4)
    pg.draw.line(cv.surface, (90, 90, 90), px(*torso), px(*swing), 3)
    pg.draw.circle(cv.surface, (20, 20, 20), px(*torso), 10)
    pg.draw.circle(cv.surface, (20, 60, 200), px(*swing), 6)
    xi = p + y + v / d.omega
    pg.draw.circle(cv.surface, (200, 30, 160), px(xi, stance[1]), 5)
    cv.text(
        f"step {landings}  stone {k}/{n_real - 1}  v = {v:4.2f} m/s  capture point {xi - p:+.2f} m",
        (10, 10),
        (20, 20, 20),
    )
    return cv.present()


def _pixels(origin_x: float, wx: float, wz: float) -> tuple[int, int]:
    """A world point (m) in pixels, ``origin_x`` at the picture's left edge."""
    return int((wx - origin_x) * _SCALE), int(_GROUND - wz * _SCALE)


def _draw_stones(
    cv: Canvas,
    px: Callable[[float, float], tuple[int, int]],
    d: WalkerDesign,
    tr: Terrain,
    n_real: int,
    k: int,
    p: float,
    x: Array,
) -> None:
    """The sky, the ground, the stones (the target lighter), the safe interval, both circles."""
    pg, width, height, ground = cv.pygame, cv.width, cv.height, _GROUND
    cv.surface.fill((236, 242, 250))
    pg.draw.rect(cv.surface, (60, 70, 90), (0, ground + 60, width, height - ground - 60))
    for i, (s, e, h) in enumerate(tr.rows()[:n_real]):
        left, top = px(s, h)
        right, _ = px(e, h)
        if right < 0 or left > width:
            continue
        color = (150, 130, 110) if i != k + 1 else (170, 140, 100)
        pg.draw.rect(cv.surface, color, (left, top, max(1, right - left), ground + 60 - top))
    circles = _world_circles(d, tr, k, p, x)
    xa, xb, top = circles["safe_interval"]
    pg.draw.line(cv.surface, (210, 30, 30), px(xa, top), px(xb, top), 5)
    for key, color in (("outer", (40, 110, 220)), ("inner", (220, 120, 30))):
        cx, cz, r = circles[key]
        pg.draw.circle(cv.surface, color, px(cx, cz), max(1, int(r * _SCALE)), 2)
