"""Matplotlib helpers shared by the reports and the chapter's examples (headless, Agg)."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

__all__ = ["pyplot", "save_figure", "unit_label"]


def pyplot() -> Any:
    """``matplotlib.pyplot`` on the Agg backend (imported on first use)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig: Any, path: Path, dpi: int = 120) -> Path:
    """Lay out, write and close ``fig``; return ``path``."""
    fig.tight_layout()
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
