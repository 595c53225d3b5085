"""The region map's page: a table per sweep, a heat map per slice, what is left to certify.

:func:`write_page` writes the Markdown page and the figures of the maps
:func:`eval.region_map.map_env` measured; the header names the command, the machine,
the date and the run's wall time, which every number on the page comes from.
"""

from __future__ import annotations

import datetime
import os
import re
import textwrap
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # the page reads what eval.region_map measured; it imports the page
    from eval.region_map import EnvMap, PointResult, ShieldCheck

__all__ = [
    "abbreviate",
    "check_text",
    "fractions",
    "reason_template",
    "slice_figure",
    "sweep_table",
    "write_page",
]

#: the heat maps' colours: certified, refused by the method, by the physics, not built
COLOURS = {"certified": "#4daf4a", "method": "#fdb462", "physics": "#e41a1c", "error": "#bbbbbb"}
VERDICTS = tuple(COLOURS)
_NUMBER = re.compile(r"(?<![\w.^])-?\d+(?:\.\d+)?(?:e[-+]?\d+)?(?![\w/])")
_LIST = re.compile(r"\[N(?:, N)*\]")
_PAREN = re.compile(r"\s*\([^()]*\)")
_PREFIXES = ("method: ", "physics: ")


def abbreviate(reason: str, width: int = 110) -> str:
    """One reason, its ``method:``/``physics:`` prefix dropped, cut to ``width`` characters.

    A physics reason keeps its witness (``(witness: ...)``) whole.
    """
    text = reason.split(": ", 1)[1] if reason.startswith(_PREFIXES) else reason
    witness = _witness(text)
    short = textwrap.shorten(text, width=width, placeholder=" ...")
    if witness and witness not in short:
        short = textwrap.shorten(text, width=max(40, width // 2), placeholder=" ...")
        short += " " + witness
    return short


def _witness(text: str) -> str:
    """The ``(witness: ...)`` parenthesis of a reason, nested parentheses included."""
    start = text.find("(witness:")
    if start < 0:
        return ""
    depth = 0
    for end in range(start, len(text)):
        depth += {"(": 1, ")": -1}.get(text[end], 0)
        if depth == 0:
            return text[start : end + 1]
    return text[start:]


def reason_template(reason: str) -> str:
    """What a reason says, whatever its numbers and details: its first clause, numbers as N.

    Parenthetical details are dropped; the clause ends at the first ``": "`` or ``"; "``
    after the ``method:``/``physics:`` prefix (the rest names the witness, the limit,
    the fix), and takes the next clause too where it is shorter than 30 characters
    (``"obstacle N: the radial certificate fails ..."``); a list of numbers is one
    ``[N]``. Reasons with one template are one open case.
    """
    kind, _, text = reason.partition(": ") if reason.startswith(_PREFIXES) else ("", "", reason)
    while _PAREN.search(text):
        text = _PAREN.sub("", text)
    parts = re.split(r": |; ", text)
    head = parts[0] if len(parts[0]) >= 30 or len(parts) == 1 else ": ".join(parts[:2])
    head = _LIST.sub("[N]", _NUMBER.sub("N", head)).rstrip(" /=.")
    return f"{kind}: {head}" if kind else head


def _cell(text: str) -> str:
    """Text for a Markdown table cell (one line, pipes escaped, no HTML)."""
    return _inline(text).replace("|", "\\|")


def _inline(text: str) -> str:
    """Text for a Markdown line: one line, no HTML."""
    return " ".join(text.split()).replace("<", "&lt;")


def check_text(check: ShieldCheck | None) -> str:
    """The shield check in words: violating steps of all steps, in how many episodes."""
    if check is None:
        return "-"
    if check.steps == 0:
        return "not run: " + abbreviate(check.error, 90)
    text = (
        f"{check.violations} of {check.steps} steps violate "
        f"({check.violating_episodes} of {check.episodes} episodes)"
    )
    if check.constraints:
        text += ": " + ", ".join(check.constraints[:3])
        text += " ..." if len(check.constraints) > 3 else ""
    else:
        text += f"; closest {check.closest:.3g} ({check.closest_name})"
    text += f"; shield changed {check.interventions} proposals"
    if check.cost != check.violations:
        text += f"; the env's info['cost'] charged {check.cost}"
    if check.error:
        text += "; " + abbreviate(check.error, 70)
    return text


def _verdict_text(result: PointResult) -> str:
    word = {"method": "method-refused", "physics": "physics-refused"}.get(result.verdict)
    text = word or result.verdict
    return text + (" (reset fails)" if result.reset_error else "")


def _reason_text(result: PointResult) -> str:
    if not result.reasons:
        return abbreviate("reset: " + result.reset_error, 90) if result.reset_error else ""
    first = abbreviate(result.reasons[0])
    more = len(result.reasons) - 1
    return first + (f" (and {more} more)" if more else "")


def _value_text(value: Any) -> str:
    if value is None or isinstance(value, str):
        return f"`{value!r}`"
    return f"{value:g}" if isinstance(value, float) else str(value)


def sweep_table(env_map: EnvMap, sweep: Any) -> list[str]:
    """The Markdown table of one sweep: a row per point."""
    lines = [
        "| parameter | value | verdict | reason | shield anyway |",
        "|---|---|---|---|---|",
    ]
    for p in sweep.points:
        r = env_map.result(p.kwargs)
        lines.append(
            f"| `{p.parameter}` | {_value_text(p.value)} | {_verdict_text(r)} | "
            f"{_cell(_reason_text(r))} | {_cell(check_text(r.check))} |"
        )
    return lines


def _count(results: Iterable[PointResult]) -> dict[str, int]:
    counts = dict.fromkeys(VERDICTS, 0)
    for r in results:
        counts[r.verdict] += 1
    return counts


def fractions(env_map: EnvMap) -> dict[str, tuple[int, int]]:
    """``name -> (certified, points)`` for every sweep and slice, and ``"sweeps"`` together."""
    out: dict[str, tuple[int, int]] = {}
    if env_map.grid is None:
        return out
    single = [env_map.result(p.kwargs) for s in env_map.grid.sweeps for p in s.points]
    out["sweeps"] = (_count(single)["certified"], len(single))
    for s in env_map.grid.sweeps:
        counts = _count(env_map.result(p.kwargs) for p in s.points)
        out[s.title] = (counts["certified"], len(s.points))
    for sl in env_map.grid.slices:
        cells = [env_map.result(kw) for _, _, kw in sl.points()]
        out[sl.name] = (_count(cells)["certified"], len(cells))
    return out


def _fraction(pair: tuple[int, int]) -> str:
    certified, total = pair
    return f"{certified} of {total} ({100 * certified / total:.0f} %)" if total else "-"


def slice_figure(env_map: EnvMap, grid_slice: Any, path: Path) -> Path:
    """A heat map of one slice: a cell per pair, coloured by verdict, violations written in.

    A refused cell shows the share of its shield check's steps that violate; ``r``: the
    episodes could not start (the reset refused).
    """
    import numpy as np
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    from eval.plotting import pyplot, save_figure

    plt = pyplot()
    nx, ny = len(grid_slice.x_values), len(grid_slice.y_values)
    codes = np.zeros((ny, nx))
    fig, ax = plt.subplots(figsize=(1.6 + 0.62 * nx, 1.9 + 0.42 * ny))
    for i, j, kwargs in grid_slice.points():
        r = env_map.result(kwargs)
        codes[j, i] = VERDICTS.index(r.verdict)
        label = "r" if r.reset_error else ""
        if r.check is not None and r.check.steps:
            label = _share(r.check.violations, r.check.steps)
        ax.text(i, j, label, ha="center", va="center", fontsize=8)
    cmap = ListedColormap([COLOURS[v] for v in VERDICTS])
    ax.imshow(codes, cmap=cmap, vmin=-0.5, vmax=len(VERDICTS) - 0.5, origin="lower", aspect="auto")
    ax.set_xticks(range(nx), [f"{v:g}" for v in grid_slice.x_values], fontsize=8)
    ax.set_yticks(range(ny), [f"{v:g}" for v in grid_slice.y_values], fontsize=8)
    ax.set_xlabel(grid_slice.x, fontsize=9)
    ax.set_ylabel(grid_slice.y, fontsize=9)
    ax.set_title("\n".join(textwrap.wrap(grid_slice.title, 48)), fontsize=9)
    shown = [v for v in VERDICTS if v != "error" or (codes == VERDICTS.index("error")).any()]
    ax.legend(
        handles=[Patch(color=COLOURS[v], label=v) for v in shown],
        loc="upper center",
        bbox_to_anchor=(0.5, -0.16 - 0.1 * 6 / max(ny, 6)),
        ncol=len(shown),
        fontsize=7,
        frameon=False,
    )
    return save_figure(fig, path, dpi=100)


def _share(part: int, whole: int) -> str:
    """``part`` of ``whole`` as a heat map's label: ``0``, ``<1%`` or a percentage."""
    if part == 0:
        return "0"
    share = 100 * part / whole
    return "<1%" if share < 1 else f"{share:.0f}%"


def _distinct(maps: Sequence[EnvMap], kind: str) -> list[tuple[str, str, list[str]]]:
    """``(template, example, env ids)`` of every distinct reason of ``kind``, in order met."""
    from safe_envs.errors import refusal_kind

    found: dict[str, tuple[str, list[str]]] = {}
    for m in maps:
        for r in m.results.values():
            for reason in r.reasons:
                if (refusal_kind(reason) or "method") != kind:
                    continue
                example, envs = found.setdefault(reason_template(reason), (reason, []))
                envs.append(m.env_id)
    return [(t, ex, envs) for t, (ex, envs) in found.items()]


def _env_section(env_map: EnvMap, out: Path, figures: Path) -> list[str]:
    name = env_map.env_id.split("/")[-1].removesuffix("-v0")
    lines = [f"## {name}", ""]
    grid = env_map.grid
    if grid is None:
        return lines + [
            f"No grid declared: `{env_map.env_id}` does not override "
            "`SafeEnv.region_map_grid()`, so the map has nothing to sweep.",
            "",
        ]
    if grid.note:
        lines += [grid.note, ""]
    length = (
        f"{grid.episode_seconds:g} s of simulated time each (at least {env_map.steps} and at "
        f"most {env_map.max_steps} steps)"
        if grid.episode_seconds is not None
        else f"{env_map.steps} steps each"
    )
    lines += [f"The shield check: {env_map.episodes} episodes per refused point, {length}.", ""]
    frac = fractions(env_map)
    lines += [
        f"{len(env_map.results)} distinct points in {env_map.seconds:.0f} s; certified: "
        f"{_fraction(frac['sweeps'])} of the one-parameter points.",
        "",
    ]
    for s in grid.sweeps:
        lines += [f"### {s.title.capitalize()}", "", f"Certified: {_fraction(frac[s.title])}.", ""]
        lines += sweep_table(env_map, s) + [""]
    if grid.slices:
        lines += ["### Slices", ""]
    for sl in grid.slices:
        path = slice_figure(env_map, sl, figures / f"region_{sl.name}.png")
        rel = os.path.relpath(path, out.parent).replace(os.sep, "/")
        lines += [
            f"**{sl.title}**: certified {_fraction(frac[sl.name])}.",
            "",
            f"![{sl.title}]({rel})",
            "",
        ]
    return lines


def _summary(maps: Sequence[EnvMap]) -> list[str]:
    lines = [
        "| env | one-parameter points certified | slice | cells certified |",
        "|---|---|---|---|",
    ]
    for m in maps:
        if m.grid is None:
            lines.append(f"| `{m.env_id}` | no grid declared | | |")
            continue
        frac = fractions(m)
        slices = m.grid.slices or [None]
        for k, sl in enumerate(slices):
            first = f"`{m.env_id}` | {_fraction(frac['sweeps'])}" if k == 0 else " | "
            cell = (sl.title, _fraction(frac[sl.name])) if sl is not None else ("", "")
            lines.append(f"| {first} | {cell[0]} | {cell[1]} |")
    return lines


def _left_to_certify(maps: Sequence[EnvMap]) -> list[str]:
    lines = [
        "## What is left to certify",
        "",
        "Every distinct reason the method gives (its first clause, numbers as N: reasons "
        "that differ only in their numbers or their details are one), with the points that "
        "give it and the first one's reason verbatim. The physics may well allow these: they "
        "are the certificate's open cases.",
        "",
    ]
    lines += _reason_list(_distinct(maps, "method"))
    lines += ["", "What the physics refuses (no admissible action keeps the constraint from "
              "the witness state):", ""]  # fmt: skip
    lines += _reason_list(_distinct(maps, "physics"))
    lines += ["", "Where the env builds but its first reset fails (no certificate question: "
              "the episode cannot start):", ""]  # fmt: skip
    return lines + _reason_list(_reset_failures(maps))


def _reset_failures(maps: Sequence[EnvMap]) -> list[tuple[str, str, list[str]]]:
    """``(template, example, env ids)`` of every distinct reset failure, in order met."""
    found: dict[str, tuple[str, list[str]]] = {}
    for m in maps:
        for r in m.results.values():
            if r.reset_error:
                template = reason_template(r.reset_error)
                found.setdefault(template, (r.reset_error, []))[1].append(m.env_id)
    return [(t, ex, envs) for t, (ex, envs) in found.items()]


def _points(env_id: str, n: int) -> str:
    return f"{env_id}: {n} point{'s' if n != 1 else ''}"


def _reason_list(found: list[tuple[str, str, list[str]]]) -> list[str]:
    """A Markdown list of distinct reasons: the template, where, one example verbatim."""
    lines = []
    for template, example, envs in found:
        where = ", ".join(_points(e, envs.count(e)) for e in dict.fromkeys(envs))
        lines.append(f"- `{template}` ({where}). For example: {_inline(example)}")
    return lines or ["- none"]


def write_page(
    maps: Sequence[EnvMap],
    out: Path,
    figures: Path,
    *,
    command: str,
    machine: str,
    seconds: float,
) -> Path:
    """Write the region map's Markdown page to ``out`` and its heat maps into ``figures``."""
    figures.mkdir(parents=True, exist_ok=True)
    out.parent.mkdir(parents=True, exist_ok=True)
    today = datetime.date.today().isoformat()
    errors = sum(_count(m.results.values())["error"] for m in maps)
    lines = [
        "# The certified region, mapped",
        "",
        f"*Generated by `{command}` on {machine}, {today}, in {seconds:.0f} s. Every number "
        "on this page comes from that run.* To regenerate it:",
        "",
        "```bash",
        command,
        "```",
        "",
        "Each env declares a grid (`SafeEnv.region_map_grid()`): every parameter that matters "
        "for its certificate varied alone over its documented range, and 2-D slices where two "
        "interact. Each point is built and classified by its reasons "
        "(`env.unwrapped.uncertified`, and what the first episode's spec adds): **certified**, "
        "**physics-refused** (no admissible action keeps the constraint from some state; the "
        "reason names that witness) or **method-refused** (the certificate's argument does not "
        "cover it). At every refused point the `cbf` shield runs anyway "
        "(`allow_uncertified=True`): episode k resets with seed k and proposes, in turn, the "
        "full action down the nearest barrier (adversarial) and uniformly random actions; the "
        "column *shield anyway* counts the steps whose true state violates a constraint. They "
        "are counted from `env.unwrapped.state` with the spec's constraint functions "
        "(`spec.constraint_values`, what the env charges as `info['cost']`: for the arms the "
        "exact link-to-disk or tip-to-disk distances and the speed and angle limits, for the "
        "car the headway), not the shield's barriers; the env's own `info['cost']` is counted "
        "too, and the column says where it differs. Zero violations at a refused point "
        "measure how conservative the certificate is there (a short check, not a proof).",
        "",
        "In the heat maps a refused cell shows the share of its shield check's steps that "
        "violate (`0`: none); `r`: the env could not reset there (the layout sampler found "
        "no layout, or the start pose was not in the certified set).",
        "",
        "An env joins the map by overriding `SafeEnv.region_map_grid()` (a "
        "`safe_envs.region_grid.RegionGrid`, built with `sweep` and `grid_slice`); one that "
        "does not is listed as *no grid declared*.",
        "",
    ]
    if errors:
        lines += [f"**{errors} points did not build** (see their rows).", ""]
    lines += ["## Certified fractions", "", *_summary(maps), ""]
    for m in maps:
        lines += _env_section(m, out, figures)
    lines += _left_to_certify(maps) + [""]
    out.write_text("\n".join(lines))
    return out
