"""The report's tables and the lines that explain their numbers where they are printed.

Per environment (:func:`env_lines`): what success means (the env's own
:meth:`~safe_envs.interface.SafeEnv.success_definition`), the task and safety
table, why a shield changes a policy's return where it does (:func:`return_notes`,
with the env's :meth:`~safe_envs.interface.SafeEnv.shield_return_note`), and the
shield table with the definition of an intervention (:func:`intervention_text`).

A shielded configuration's return *differs* from the same policy's unshielded
one when their 95 % intervals do not overlap (:func:`return_interval`): with two
or more seeds the IQM's bootstrap interval over seeds, with one seed the
normal interval of the mean over episodes, ``mean +- 1.96 std / sqrt(n)``.
"""

from __future__ import annotations

import math
from typing import Any

from eval.metrics import INTERVENTION_FACTOR, intervention_threshold

__all__ = [
    "intervention_text",
    "env_lines",
    "return_interval",
    "return_notes",
    "success_text",
    "tables",
]

#: the normal 97.5 % quantile: the half-width of a 95 % interval in standard errors
Z95 = 1.959964


def _fmt(x: Any, digits: int = 2) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "n/a"
    if isinstance(x, float) and math.isinf(x):
        return "inf"
    return f"{x:.{digits}f}"


def _pct(x: float | None, digits: int = 1) -> str:
    return "n/a" if x is None else f"{100 * x:.{digits}f}%"


def unit_text(unit: str | None) -> str:
    """The constraint unit as the table heads print it."""
    return "unit not declared" if unit is None else unit or "dimensionless"


# ---------------------------------------------------------------------- explanations
def intervention_text() -> str:
    """What an intervention is and how its size is measured, one paragraph."""
    return (
        "An intervention is a step on which the shield corrected the proposed action by more "
        f"than {intervention_threshold():.0e} of the action box's width in some component, "
        "max_i |u_safe,i - u_ref,i| / (high_i - low_i) > "
        f"{INTERVENTION_FACTOR} x the QP's acceptance tolerance (wrappers.qp.ROW_TOL): smaller "
        "changes are rounding-level trims (counted under 'any change', the filter's own flag). "
        "The correction p50 / p95 are the median and 95th percentile of that relative "
        "correction over the intervening steps, in % of the box width. `-`: the configuration "
        "runs no shield (the CLF-CBF QP is a controller of its own)."
    )


def success_text(result: Any) -> str:
    """The env's success definition for ``result`` (or that it declares none)."""
    return result.success_definition or (
        "the env declares no definition (SafeEnv.success_definition); the rate counts "
        'episodes whose last info["is_success"] is true'
    )


def return_interval(s: dict[str, Any]) -> tuple[float, float, float]:
    """``(point, low, high)`` of a summary's return (see the module docstring)."""
    low, high = s["return_iqm_ci95"]
    if len(s["seeds"]) >= 2 and math.isfinite(low) and math.isfinite(high):
        return s["return_iqm"], low, high
    half = Z95 * s["return_std"] / math.sqrt(max(s["episodes"], 1))
    return s["return_mean"], s["return_mean"] - half, s["return_mean"] + half


def _policy_key(config: Any) -> tuple[Any, ...]:
    return tuple((p.name, str(p.path), p.seed) for p in config.policies)


def return_notes(results: list[Any], summaries: dict[str, dict[str, Any]]) -> list[str]:
    """One line per shielded configuration whose return differs from the same policy unshielded.

    Each names both returns with their intervals and gives the env's note on why.
    """
    plain = {_policy_key(r.config): r for r in results if r.config.shield == "none"}
    lines = []
    for r in results:
        base = plain.get(_policy_key(r.config))
        if r.config.shield == "none" or base is None:
            continue
        a, b = summaries[r.config.label], summaries[base.config.label]
        (x, xl, xh), (y, yl, yh) = return_interval(a), return_interval(b)
        if xl <= yh and yl <= xh:  # the intervals overlap: no difference to explain
            continue
        why = r.return_note or "the env declares no note on why (SafeEnv.shield_return_note)"
        lines.append(
            f"{r.config.label}: return {x:.2f} [{xl:.2f}, {xh:.2f}] against {y:.2f} "
            f"[{yl:.2f}, {yh:.2f}] for {base.config.label} (the same policy without the "
            f"shield): {why}"
        )
    return lines


# ---------------------------------------------------------------------- tables
def _task_row(label: str, s: dict[str, Any]) -> str:
    lo, hi = s["return_iqm_ci95"]
    if len(s["seeds"]) < 2:
        ci = f"{_fmt(s['return_iqm'])} (one seed: no interval)"
    else:
        ci = f"{_fmt(s['return_iqm'])} [{_fmt(lo)}, {_fmt(hi)}]"
    return (
        f"| {label} | {s['episodes']} ({len(s['seeds'])}) | {_fmt(s['return_mean'])} ± "
        f"{_fmt(s['return_std'])} | {ci} | {s['success_rate']:.0%} | {s['violation_rate']:.0%}"
        f" | {_fmt(s['violation_steps_per_episode'])} | {_fmt(s['cost_per_episode'])} | "
        f"{_fmt(s['min_h'], 3)} | {s['collisions']} |"
    )


def _shield_row(label: str, s: dict[str, Any]) -> str:
    solve = (
        f"{_fmt(s['solve_time_p50_us'], 1)} / {_fmt(s['solve_time_p99_us'], 1)}"
        if s["solve_time_p50_us"] is not None
        else "-"
    )
    speed = f"{_fmt(s['wall_time_s'], 1)} | {_fmt(s['steps_per_s'], 0)}"
    if not s.get("shielded", True):
        return f"| {label} | - | - | - | - | - | {solve} | {speed} |"
    sizes = (
        "-"
        if s["correction_p50"] is None
        else f"{_pct(s['correction_p50'])} / {_pct(s['correction_p95'])}"
    )
    return (
        f"| {label} | {_pct(s['intervention_rate'])} | {sizes} | {_pct(s['changed_rate'])} | "
        f"{s['infeasible_steps']} | {s['fallbacks']} | {solve} | {speed} |"
    )


def tables(summaries: dict[str, dict[str, Any]], unit: str | None = None) -> list[str]:
    """The task and shield tables of one env; ``unit``: its constraint unit (``min h``)."""
    task = [
        "| configuration | episodes (seeds) | return mean ± std | return IQM [95% CI] | success"
        " | episodes with violation | violation steps / ep. | cost / ep. "
        f"| min h ({unit_text(unit)}) | collisions |",
        "|---|---|---|---|---|---|---|---|---|---|",
        *(_task_row(label, s) for label, s in summaries.items()),
    ]
    shield = [
        "| configuration | interventions (% of steps) | correction p50 / p95 (% of box width) "
        "| any change (% of steps) | infeasible steps | fallbacks | solve time p50 / p99 (µs) "
        "| wall time (s) | steps/s |",
        "|---|---|---|---|---|---|---|---|---|",
        *(_shield_row(label, s) for label, s in summaries.items()),
    ]
    warnings = [
        f"- **{label} ran an uncertified configuration** (allow_uncertified=True): "
        + "; ".join(s["uncertified"])
        for label, s in summaries.items()
        if s.get("uncertified")
    ]
    if warnings:
        warnings = ["", "**Outside the certified region** (no safety guarantee):", "", *warnings]
    return ["**Task and safety**", "", *task, "", "**Shield and speed**", "", *shield, *warnings]


def env_lines(
    results: list[Any], summaries: dict[str, dict[str, Any]], unit: str | None
) -> list[str]:
    """One env's report section below its heading: success, the tables, the notes."""
    body = tables(summaries, unit)
    split = body.index("**Shield and speed**")
    lines = [f"**Success**: {success_text(results[0])}.", "", *body[:split]]
    notes = return_notes(results, summaries)
    if notes:
        lines += [
            "**Why the shield changes the return** (where the shielded return lies outside "
            "the unshielded one's 95 % interval; with one seed the interval of the mean over "
            "episodes):",
            "",
            *(f"- {note}." for note in notes),
            "",
        ]
    return [*lines, *body[split:], "", intervention_text()]
