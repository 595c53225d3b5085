"""Frames to animations: episodes side by side with captions and readouts, as GIF (and MP4).

An episode is a :class:`Clip`: its rendered frames and, per frame, the time,
the violating steps so far and whether the state shown violates a constraint
(``info["cost"] > 0``). :func:`compose` lays clips out in a grid; every panel
carries its caption at the bottom and, in a white strip above the frame (so it
covers nothing the env draws), the readout ``t = 3.2 s, violations: 0``, in red
while the state violates. A clip that ends first holds its
last frame, its readout marked ``(ended)``.

Animations play at real time: a clip's frames are ``frame_s`` seconds of the
episode apart (the env's ``dt`` times the frame stride, :func:`frame_stride`)
and the GIF shows each for as long (:func:`playback`). A GIF counts frame
durations in centiseconds, and browsers slow frames shorter than 20 ms down to
100 ms, so the stride is chosen to make ``frame_s`` a multiple of 10 ms and at
least :data:`FRAME_S` (50 ms: 20 frames a second); where no stride does, every
readout states the speed-up (``played at 1.25 x real time``).
"""

from __future__ import annotations

import importlib.util
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "Clip",
    "compose",
    "frame_stride",
    "playback",
    "readout",
    "save_animation",
    "save_clips",
]

#: the readout's colours: dark while safe, red while the state violates a constraint
SAFE_COLOUR = (20, 20, 20)
VIOLATING_COLOUR = (210, 20, 20)
_DIVIDER = 6  # pixels between panels
READOUT_HEIGHT = 26  # the readout strip above each frame, pixels
#: the shortest GIF frame browsers show as long as it says, seconds
MIN_FRAME_S = 0.02
#: the shortest frame a clip is cut into, seconds: 20 frames a second play smoothly, and a
#: 1,000-step episode at dt = 10 ms renders 200 frames rather than 500
FRAME_S = 0.05


@dataclass
class Clip:
    """One episode's frames and their readouts.

    Per frame: the time (s), the violating steps so far and whether the state
    shown violates a constraint. ``frame_s``: the episode time between frames (``None``:
    not known, played at 10 frames per second).
    """

    caption: str
    frame_s: float | None = None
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


def frame_stride(dt: float, every: int = 2) -> int:
    """The smallest stride ``>= every`` whose ``dt x stride`` is a multiple of 10 ms, >= 50 ms.

    A GIF plays such frames at real time (:func:`playback`). When no stride up to
    ``every + 100`` gives a multiple of 10 ms (an odd ``dt``), the smallest one that is
    at least :data:`FRAME_S` long.
    """
    every = max(int(every), 1)
    for stride in range(every, every + 101):
        ms = 1000 * dt * stride
        if ms >= 1000 * FRAME_S - 1e-9 and abs(ms / 10 - round(ms / 10)) < 1e-6:
            return stride
    return max(every, math.ceil(FRAME_S / dt - 1e-9))


def playback(frame_s: float) -> tuple[int, float]:
    """``(duration_ms, speed)``: the GIF frame duration for ``frame_s`` and its speed-up.

    ``duration_ms`` is ``frame_s`` rounded to whole centiseconds, at least 20 ms;
    ``speed = frame_s / duration`` (``1.0``: real time).
    """
    duration = max(round(100 * frame_s), round(100 * MIN_FRAME_S)) * 10
    return duration, 1000 * frame_s / duration


def readout(
    time: float, violations: int, violating: bool, ended: bool = False, speed: float = 1.0
) -> tuple[str, tuple]:
    """The text and colour of a frame's readout, e.g. ``("t = 3.2 s, violations: 0", dark)``.

    ``speed`` other than 1 (to 0.1 %) is stated: ``played at 2.5 x real time``.
    """
    text = f"t = {time:.1f} s{' (ended)' if ended else ''}, violations: {violations}"
    if violating:
        text += " (violating now)"
    if abs(speed - 1.0) > 1e-3:
        text += f", played at {speed:.3g} x real time"
    return text, VIOLATING_COLOUR if violating else SAFE_COLOUR


def _columns(clips: list[Clip]) -> int:
    """Side by side for two; more in two columns, or one for wide frames (width >= 2 x height)."""
    if len(clips) <= 2:
        return len(clips)
    h, w = clips[0].frames[0].shape[:2]
    return 1 if w >= 2 * h else 2


def compose(clips: list[Clip], columns: int | None = None, speed: float = 1.0) -> list[np.ndarray]:
    """The clips' frames in a grid (row major), each with its caption and readout.

    ``speed``: the playback's speed-up, stated in the readouts unless 1 (:func:`readout`).
    """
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
                clip.times[j], clip.violations[j], clip.violating[j], i >= len(clip), speed
            )
            texts.append((x, y, h, clip.caption, text, colour))
        image = Image.fromarray(canvas)
        draw = ImageDraw.Draw(image)
        for x, y, hh, caption, text, colour in texts:
            draw.text((x + 8, y + 4), text, fill=colour, font=font)
            draw.text((x + 8, y + hh - 22), caption, fill=SAFE_COLOUR, font=font)
        out.append(np.asarray(image))
    return out


def save_animation(
    frames: list, path: Path, fps: float = 10, duration_ms: int | None = None
) -> list[Path]:
    """Write ``path`` as a GIF, and an MP4 beside it when an ffmpeg writer is installed.

    Each frame shows ``duration_ms`` (default ``1000 / fps``) milliseconds.
    """
    import imageio.v2 as imageio

    duration = duration_ms if duration_ms is not None else 1000 / fps
    imageio.mimsave(path, frames, duration=duration, loop=0)
    written = [path]
    if importlib.util.find_spec("imageio_ffmpeg") is not None:  # MP4 writer is optional
        mp4 = path.with_suffix(".mp4")
        imageio.mimsave(mp4, frames, fps=1000 / duration)
        written.append(mp4)
    return written


def save_clips(clips: list[Clip], path: Path, columns: int | None = None) -> list[Path]:
    """:func:`compose` the clips and write them at real time (the first clip's ``frame_s``).

    The speed-up, where the GIF's centiseconds cannot give real time, is in every readout;
    clips without a ``frame_s`` play at 10 frames per second.
    """
    frame_s = clips[0].frame_s if clips else None
    if frame_s is None:
        return save_animation(compose(clips, columns), path)
    duration, speed = playback(frame_s)
    return save_animation(compose(clips, columns, speed), path, duration_ms=duration)
