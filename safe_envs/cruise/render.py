"""The picture AdaptiveCruise draws: the road, both cars, the gap and the safe distance.

pygame is imported lazily by :class:`safe_envs.rendering.Canvas`.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from safe_envs.rendering import Canvas

__all__ = ["draw_road"]


def draw_road(
    cv: Canvas, headway: float, x: tuple[float, float, float], ego_pos: float
) -> np.ndarray | None:
    """Draw the state ``x = (v, v_lead, D)`` with the ego's front at ``ego_pos`` (m).

    The view follows the ego and spans at least 80 m (more for a larger gap or ``T_h v``);
    the marker at ``T_h v`` ahead of the ego is green while ``h = D - T_h v >= 0``.
    """
    width = cv.width
    pg = cv.pygame
    v, vl, d = x
    span = max(80.0, 1.3 * max(d, headway * v) + 20.0)
    scale = (width - 40) / span
    origin = ego_pos - 10.0
    road_y = 110

    def px(pos: float) -> int:
        return int(20 + (pos - origin) * scale)

    cv.surface.fill((235, 240, 235))
    pg.draw.rect(cv.surface, (90, 90, 95), (0, road_y - 30, width, 60))
    first = math.floor(origin / 10.0) * 10.0
    for k in range(int(span / 10.0) + 3):
        x0 = px(first + 10.0 * k)
        pg.draw.line(cv.surface, (230, 230, 230), (x0, road_y), (x0 + int(3 * scale), road_y), 2)
    car_len = 4.5
    ego_front = ego_pos
    lead_back = ego_pos + d
    pg.draw.rect(
        cv.surface,
        (30, 90, 220),
        (px(ego_front - car_len), road_y - 12, int(car_len * scale), 24),
    )
    pg.draw.rect(cv.surface, (200, 60, 50), (px(lead_back), road_y - 12, int(car_len * scale), 24))
    safe_x = px(ego_front + headway * v)
    h = d - headway * v
    marker = (30, 160, 60) if h >= 0 else (230, 120, 0)
    pg.draw.line(cv.surface, marker, (safe_x, road_y - 40), (safe_x, road_y + 40), 3)
    pg.draw.line(
        cv.surface,
        (250, 250, 250),
        (px(ego_front), road_y + 22),
        (px(lead_back), road_y + 22),
        1,
    )
    cv.text(f"v = {v:5.1f} m/s   v_lead = {vl:5.1f} m/s", (10, 10), (20, 20, 20))
    cv.text(
        f"D = {d:6.1f} m   T_h v = {headway * v:6.1f} m   h = {h:6.1f} m",
        (10, 30),
        (20, 20, 20),
    )
    cv.text("safe distance T_h v", (max(0, safe_x - 60), road_y + 45), marker)
    return cv.present()
