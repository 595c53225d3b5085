"""Matplotlib helpers shared by the reports and the chapter's examples (headless, Agg)."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

__all__ = ["lay_out", "pyplot", "save_figure", "unit_label"]


def pyplot() -> Any:
    """``matplotlib.pyplot`` on the Agg backend (imported on first use)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


#: the most ``tight_layout`` passes :func:`lay_out` makes
LAYOUT_PASSES = 3


def lay_out(fig: Any) -> bool:
    """``tight_layout`` until everything drawn lies inside the canvas; whether it does.

    One pass can leave a label clipped: the axes it shrinks pick other ticks, whose
    labels (``-0.025`` for ``0.00``) push the y label further out. Each pass draws
    the figure and checks its tight bounding box (every visible artist, texts
    included) against the canvas; at most :data:`LAYOUT_PASSES` passes.
    """
    for _ in range(LAYOUT_PASSES):
        fig.tight_layout()
        fig.canvas.draw()
        tight, canvas = fig.get_tightbbox(), fig.bbox_inches
        slack = 0.5 / fig.dpi  # half a pixel
        if (tight.x0 >= canvas.x0 - slack and tight.y0 >= canvas.y0 - slack
                and tight.x1 <= canvas.x1 + slack and tight.y1 <= canvas.y1 + slack):  # fmt: skip
            return True
    return False


def save_figure(fig: Any, path: Path, dpi: int = 120) -> Path:
    """Lay out (:func:`lay_out`), write and close ``fig``; return ``path``."""
    lay_out(fig)
    fig.savefig(path, dpi=dpi)
    pyplot().close(fig)
    return path


def unit_label(unit: str | None) -> str:
    """A unit for an axis label, in parentheses: ``"m^2"`` -> ``"(m$^{2}$)"``.

    ``""`` is ``"(dimensionless)"``; ``None`` (an env that declares no unit) is
    ``"(unit not declared)"``.
    """
    if unit is None:
        return "(unit not declared)"
    if unit == "":
        return "(dimensionless)"
    return "(" + re.sub(r"\^(-?\d+)", r"$^{\1}$", unit) + ")"
