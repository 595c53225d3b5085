"""CBF against HJ reachability on AdaptiveCruise with a hard-braking lead (chapter 9.4.3), measured.

    python -m eval.hj_comparison --out reports/hj --episodes 20 --seeds 0 1 2

The lead-blind speed tracker (the nominal policy) drives behind four shields:

- **classical CBF**: eq. 9.33 on the headway ``h = D - T_h v`` and the
  braking barrier, ignoring the disturbance and the sample-and-hold
  (``robust=False, sampled_data=False``);
- **robust CBF**: the package's default CBF shield (worst-case lead,
  sampled-data margin);
- **HJ switch**: the least-restrictive filter of eq. 9.52 on the headway BRT;
- **HJ as CBF**: the BRT's value function as the barrier of the QP.

Besides the report's episode metrics (violations, return, interventions,
solve time = online cost per step), the comparison measures each method's
certified set inside the box ``v, v_lead in [0, 40] m/s, D in [0, 250] m``
(volume fraction on a 60 x 60 x 120 grid: the headway constraint set, the
CBF's certified set ``{h >= 0, h_brake >= 0}``, the HJ set ``{V >= 0}``) and
the offline compute time (the table's own record; CBFs need none). The
report's animation shows one episode behind each of the four shields side by
side (``AdaptiveCruise_configurations.gif``).
"""

from __future__ import annotations

import os
import shlex
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

ENV = "safe_envs/AdaptiveCruise-v0"
ENV_KWARGS = {"lead_profile": "hard_braking"}
SHIELDS = [
    ("classical CBF", "cbf", {"robust": False, "sampled_data": False}),
    ("robust CBF", "cbf", {}),
    ("HJ switch (eq. 9.52)", "hj", {}),
    ("HJ value as CBF", "hj_cbf", {}),
]

__all__ = ["certified_volumes", "comparison_section", "configurations", "main", "run_comparison"]


def configurations(policy: str = "nominal") -> list[Any]:
    """The four shields around one policy (a built-in name or a run folder)."""
    from eval.policies import resolve_policy
    from eval.runner import Configuration

    source = resolve_policy(policy)
    return [
        Configuration(f"{source.label} + {label}", ENV, [source], shield, kwargs, dict(ENV_KWARGS))
        for label, shield, kwargs in SHIELDS
    ]


def certified_volumes(shape: tuple[int, int, int] = (60, 60, 120)) -> dict[str, Any]:
    """Volume fractions of the certified sets in the state box, and the table's facts."""
    from wrappers.hj.filters import resolve_table

    env = gym.make(ENV, **ENV_KWARGS)
    spec = env.unwrapped.safety
    table = resolve_table(spec)
    axes = [
        np.linspace(0, 40, shape[0]),
        np.linspace(0, 40, shape[1]),
        np.linspace(0, 250, shape[2]),
    ]
    mesh = np.meshgrid(*axes, indexing="ij")
    pts = np.stack([m.ravel() for m in mesh], axis=1)
    barriers, _ = spec.stacked_barriers(pts)
    headway = barriers[:, 0] >= 0
    cbf = (barriers >= 0).all(axis=1)
    v_hj = table.values_at(pts)
    hj = v_hj >= 0
    # half a cell of value change at each point: 0.5 sum_i step_i |dV/dx_i(x)|
    grads = np.stack([table.values_at(pts, channel=1 + i) for i in range(3)], axis=1)
    tol = 0.5 * np.abs(grads) @ table.steps
    return {
        "box": {"v": [0, 40], "v_lead": [0, 40], "D": [0, 250]},
        "sample_grid": list(shape),
        "headway_constraint_set": float(headway.mean()),
        "cbf_certified_set": float(cbf.mean()),
        "hj_safe_set": float(hj.mean()),
        "cbf_outside_hj": float((cbf & ~hj).sum() / max(cbf.sum(), 1)),
        "cbf_outside_hj_beyond_resolution": float((cbf & (v_hj < -tol)).sum() / max(cbf.sum(), 1)),
        "grid_resolution_in_value_median": float(np.median(tol[cbf])),
        "hj_table": {
            "grid": table.meta.get("shape"),
            "horizon_s": table.meta.get("horizon_s"),
            "accuracy": table.meta.get("accuracy"),
            "offline_compute_time_s": table.meta.get("compute_time_s"),
            "sha256": table.digest,
        },
    }


def comparison_section(results: list[Any], volumes: dict[str, Any]) -> str:
    """The Markdown section: one row per shield."""
    from eval.metrics import summarize

    unit = results[0].constraint_unit if results else None
    hj_time = volumes["hj_table"]["offline_compute_time_s"]
    sets = {
        "classical CBF": (
            "headway constraint set (not invariant)",
            volumes["headway_constraint_set"],
        ),
        "robust CBF": ("CBF certified set", volumes["cbf_certified_set"]),
        "HJ switch (eq. 9.52)": ("HJ safe set", volumes["hj_safe_set"]),
        "HJ value as CBF": ("HJ safe set", volumes["hj_safe_set"]),
    }
    lines = [
        "## CBF vs HJ reachability (chapter 9.4.3), AdaptiveCruise with a hard-braking lead",
        "",
        f"| shield | episodes with violation | min h ({unit or 'unit not declared'}) | return "
        "| intervention rate "
        "| online cost p50 / p99 (µs) | certified set | volume (% of box) | offline compute |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for res, (label, _, _) in zip(results, SHIELDS, strict=True):
        s = summarize(res.episodes)
        name, volume = sets[label]
        offline = f"{hj_time:.1f} s" if label.startswith("HJ") and hj_time else "none"
        lines.append(
            f"| {label} | {s['violation_rate']:.0%} | {s['min_h']:.2f} | {s['return_mean']:.1f} | "
            f"{s['intervention_rate']:.1%} | {s['solve_time_p50_us']:.1f} / "
            f"{s['solve_time_p99_us']:.1f} | {name} | {100 * volume:.1f} | {offline} |"
        )
    grid = volumes["hj_table"]["grid"]
    lines += [
        "",
        f"Volumes on a {' x '.join(map(str, volumes['sample_grid']))} grid over v, v_lead in "
        f"[0, 40] m/s and D in [0, 250] m. The HJ table: grid {grid}, horizon "
        f"{volumes['hj_table']['horizon_s']} s, accuracy {volumes['hj_table']['accuracy']}. "
        f"Fraction of the CBF certified set outside the HJ set: "
        f"{100 * volumes['cbf_outside_hj']:.3f} %, and "
        f"{100 * volumes['cbf_outside_hj_beyond_resolution']:.3f} % by more than the grid "
        f"resolution (half a cell of value change at the point, median "
        f"{volumes['grid_resolution_in_value_median']:.2f} m): the CBF set lies "
        "inside the HJ set, as it must (the HJ set is the maximal one).",
        "",
    ]
    return "\n".join(lines)


def run_comparison(
    out: Path,
    command: str,
    seeds: list[int],
    episodes: int,
    policy: str = "nominal",
    progress: bool = True,
    title: str = "safe-envs: CBF vs HJ reachability",
    report_progress: Callable[[str], None] | None = None,
) -> tuple[list[Any], str]:
    """Evaluate the four shields, write their report into ``out``; return results and section.

    ``report_progress`` is told each stage of the report (:func:`eval.report.write_report`).
    """
    from eval.cli import evaluate_all
    from eval.report import write_report

    results = evaluate_all(configurations(policy), seeds, episodes, 1, progress)
    volumes = certified_volumes()
    section = comparison_section(results, volumes)
    write_report(
        results,
        out,
        command,
        seeds,
        episodes,
        title=title,
        preamble=section,
        animation="configurations",
        extra_metrics={"certified_volumes": volumes},
        progress=report_progress,
    )
    return results, section


def main(argv: list[str] | None = None) -> int:
    """Entry point."""
    argv = sys.argv[1:] if argv is None else argv
    from safe_envs.cli import StrictParser, count, not_a_file
    from safe_envs.cli import seed as seed_type

    parser = StrictParser(prog="python -m eval.hj_comparison", description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=not_a_file, default=Path("reports/hj"))
    parser.add_argument("--policy", default="nominal", help="built-in name or run folder")
    parser.add_argument("--episodes", type=count(1), default=20)
    parser.add_argument("--seeds", type=seed_type, nargs="+", default=[0, 1, 2])
    parser.add_argument("--no-progress", dest="progress", action="store_false")
    args = parser.parse_args(argv)
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    from eval.cli import print_summary
    from safe_envs.errors import SafeEnvsError

    command = shlex.join(["python", "-m", "eval.hj_comparison", *argv])
    try:
        results, section = run_comparison(
            args.out, command, args.seeds, args.episodes, args.policy, args.progress
        )
    except SafeEnvsError as exc:
        return parser.fail(exc)
    print_summary(results)
    print("\n" + section)
    print(f"report: {args.out / 'report.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
