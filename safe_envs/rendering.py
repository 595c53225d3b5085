"""Shared pygame plumbing for the environments' ``render()`` (pygame is imported lazily).

The environments draw onto a :class:`Canvas`; the canvas either returns the
pixels (``render_mode="rgb_array"``) or shows them in a window
(``render_mode="human"``). Installing the ``render`` extra brings pygame:
``pip install "safe-envs[render]"``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["Canvas", "draw_planar_arm", "import_pygame"]


def import_pygame() -> Any:
    """Import pygame or fail with the command that installs it."""
    try:
        import pygame
    except ImportError as exc:  # pragma: no cover - exercised only without the extra
        raise ImportError(
            'Rendering needs pygame: pip install "safe-envs[render]" (or pip install pygame)'
        ) from exc
    return pygame


class Canvas:
    """An off-screen pygame surface plus, in human mode, a window and a clock."""

    def __init__(self, width: int, height: int, render_mode: str, fps: int, title: str) -> None:
        self.pygame = import_pygame()
        self.width, self.height = width, height
        self.render_mode = render_mode
        self.fps = fps
        self.surface = self.pygame.Surface((width, height))
        self.window: Any = None
        self.clock: Any = None
        self.title = title
        self._font: Any = None

    def text(self, message: str, pos: tuple[int, int], color: tuple[int, int, int]) -> None:
        """Draw a line of text (pygame's bundled default font)."""
        if self._font is None:
            self.pygame.font.init()
            self._font = self.pygame.font.Font(None, 20)
        self.surface.blit(self._font.render(message, True, color), pos)

    def present(self) -> np.ndarray | None:
        """Return an ``(H, W, 3)`` uint8 frame, or show the frame in the window."""
        pg = self.pygame
        if self.render_mode == "rgb_array":
            return np.transpose(np.array(pg.surfarray.pixels3d(self.surface)), axes=(1, 0, 2))
        if self.window is None:
            pg.display.init()
            pg.display.set_caption(self.title)
            self.window = pg.display.set_mode((self.width, self.height))
            self.clock = pg.time.Clock()
        self.window.blit(self.surface, (0, 0))
        pg.event.pump()
        pg.display.flip()
        self.clock.tick(self.fps)
        return None

    def close(self) -> None:
        """Close the window if one is open."""
        if self.window is not None:
            self.pygame.display.quit()
            self.window = None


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
