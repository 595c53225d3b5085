"""Shared pygame plumbing for the environments' ``render()`` (pygame is imported lazily).

The environments draw onto a :class:`Canvas`; the canvas either returns the
pixels (``render_mode="rgb_array"``) or shows them in a window
(``render_mode="human"``). Installing the ``render`` extra brings pygame:
``pip install "safe-envs[render]"``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["Canvas", "import_pygame"]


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
