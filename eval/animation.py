"""Frames to animations: episodes side by side with captions and readouts, as GIF (and MP4).

An episode is a :class:`Clip`: its rendered frames and, per frame, the time,
the violating steps so far and whether the state shown violates a constraint
(``info["cost"] > 0``). :func:`compose` lays clips out in a grid; every panel
carries its caption at the bottom and, in a white strip above the frame (so it
covers nothing the env draws), the readout ``t = 3.2 s, violations: 0``, in red
while the state violates. A clip that ends first holds its
last frame, its readout marked ``(ended)``.
"""

from __future__ import annotations

import importlib.util
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["Clip", "compose", "readout", "save_animation"]

#: the readout's colours: dark while safe, red while the state violates a constraint
SAFE_COLOUR = (20, 20, 20)
VIOLATING_COLOUR = (210, 20, 20)
_DIVIDER = 6  # pixels between panels
READOUT_HEIGHT = 26  # the readout strip above each frame, pixels


@dataclass
class Clip:
    """One episode's frames and their readouts.

    Per frame: the time (s), the violating steps so far and whether the state
    shown violates a constraint.
    """

    caption: str
    frames: list[np.ndarray] = field(default_factory=list)
    times: list[float] = field(default_factory=list)
    violations: list[int] = field(default_factory=list)
    violating: list[bool] = field(default_factory=list)

    def add(self, frame: Any, time: float, violations: int, violating: bool) -> None:
        """Append a frame with its readout."""
        self.frames.append(np.asarray(frame))
        self.times.append(float(time))
        self.violations.append(int(violations))
        self.violating.append(bool(violating))

    def __len__(self) -> int:
        return len(self.frames)


def readout(
    time: float, violations: int, violating: bool, ended: bool = False
) -> tuple[str, tuple]:
    """The text and colour of a frame's readout, e.g. ``("t = 3.2 s, violations: 0", dark)``."""
    text = f"t = {time:.1f} s{' (ended)' if ended else ''}, violations: {violations}"
    if violating:
        text += " (violating now)"
    return text, VIOLATING_COLOUR if violating else SAFE_COLOUR


def _columns(clips: list[Clip]) -> int:
    """Side by side for two; more in two columns, or one for wide frames (width >= 2 x height)."""
    if len(clips) <= 2:
        return len(clips)
    h, w = clips[0].frames[0].shape[:2]
    return 1 if w >= 2 * h else 2


def compose(clips: list[Clip], columns: int | None = None) -> list[np.ndarray]:
    """The clips' frames in a grid (row major), each with its caption and readout."""
    from PIL import Image, ImageDraw, ImageFont

    if not clips or any(len(c) == 0 for c in clips):
        raise ValueError("compose needs at least one clip, each with at least one frame")
    font = ImageFont.load_default(size=16)
    cols = columns or _columns(clips)
    rows = -(-len(clips) // cols)
    h = max(c.frames[0].shape[0] for c in clips) + READOUT_HEIGHT
    w = max(c.frames[0].shape[1] for c in clips)
    out = []
    for i in range(max(len(c) for c in clips)):
        canvas = np.full(
            (rows * h + (rows - 1) * _DIVIDER, cols * w + (cols - 1) * _DIVIDER, 3), 40, np.uint8
        )
        texts = []
        for k, clip in enumerate(clips):
            j = min(i, len(clip) - 1)
            frame = np.asarray(clip.frames[j])[..., :3]
            y, x = (k // cols) * (h + _DIVIDER), (k % cols) * (w + _DIVIDER)
            canvas[y : y + h, x : x + w] = 255
            top = y + READOUT_HEIGHT
            canvas[top : top + frame.shape[0], x : x + frame.shape[1]] = frame
            text, colour = readout(
                clip.times[j], clip.violations[j], clip.violating[j], i >= len(clip)
            )
            texts.append((x, y, h, clip.caption, text, colour))
        image = Image.fromarray(canvas)
        draw = ImageDraw.Draw(image)
        for x, y, hh, caption, text, colour in texts:
            draw.text((x + 8, y + 4), text, fill=colour, font=font)
            draw.text((x + 8, y + hh - 22), caption, fill=SAFE_COLOUR, font=font)
        out.append(np.asarray(image))
    return out


def save_animation(frames: list, path: Path, fps: int = 10) -> list[Path]:
    """Write ``path`` as a GIF, and an MP4 beside it when an ffmpeg writer is installed."""
    import imageio.v2 as imageio

    imageio.mimsave(path, frames, duration=1000 / fps, loop=0)
    written = [path]
    if importlib.util.find_spec("imageio_ffmpeg") is not None:  # MP4 writer is optional
        mp4 = path.with_suffix(".mp4")
        imageio.mimsave(mp4, frames, fps=fps)
        written.append(mp4)
    return written
