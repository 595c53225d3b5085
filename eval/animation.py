"""Frames to animations: side-by-side episodes with captions, as GIF (and MP4 if possible)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np

__all__ = ["save_animation", "side_by_side"]


def side_by_side(left: list, right: list, captions: tuple[str, str]) -> list:
    """Pair frames (the shorter episode holds its last frame) with a divider and captions."""
    from PIL import Image, ImageDraw, ImageFont

    font = ImageFont.load_default(size=16)
    n = max(len(left), len(right))
    out = []
    for i in range(n):
        a, b = left[min(i, len(left) - 1)], right[min(i, len(right) - 1)]
        bar = np.full((a.shape[0], 6, 3), 40, dtype=np.uint8)
        image = Image.fromarray(np.concatenate([a, bar, b], axis=1))
        draw = ImageDraw.Draw(image)
        for x, caption in ((8, captions[0]), (a.shape[1] + 14, captions[1])):
            draw.text((x, a.shape[0] - 22), caption, fill=(20, 20, 20), font=font)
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
