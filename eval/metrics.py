"""Evaluation metrics: per-episode records and their aggregates, with the definitions.

One :class:`Episode` is filled step by step from what the env (and the
shield, if any) report in ``info``; :func:`summarize` turns the episodes of
one configuration into the numbers of the report. The definitions (they are
repeated in every ``report.md``):

- **return**: the sum of the env's own rewards over the episode (before any
  shield correction penalty or reward normalisation); mean and standard
  deviation over episodes. Across seeds: the interquartile mean (IQM, the
  mean of the middle 50 %, ``scipy.stats.trim_mean(x, 0.25)``) of the per-seed
  mean returns, with a 95 % percentile-bootstrap confidence interval
  (``scipy.stats.bootstrap``), as Agarwal et al. (2021, *rliable*) recommend.
- **success rate**: fraction of episodes whose final ``info["is_success"]``
  is true.
- **violation rate**: fraction of episodes with at least one violating step
  (``info["cost"] > 0``, judged from the true state after the step).
- **violation steps / episode**: mean count of violating steps.
- **cost / episode**: mean of the summed per-step costs.
- **min h**: the worst (smallest) constraint value seen, ``min_t min_j h_j(x_t)``;
  negative means the state left the safe set by that much.
- **collisions**: episodes in which ``info["collision"]`` was ever true
  (ACC: the gap closed; ArmReach: the end effector entered an obstacle disk,
  clearance excluded).
- **interventions**: steps on which the shield corrected the proposal ``u_ref`` by
  more than a threshold relative to the action box, ``max_i |u_safe,i - u_ref,i| /
  (high_i - low_i) > 1000 x 1e-9`` (:data:`INTERVENTION_FACTOR` times the QP's
  acceptance tolerance ``wrappers.qp.ROW_TOL``): one part in a million of the box
  width, a thousand times what the solver's accepted error can produce, and far
  below any change the plant feels. The rate is per step; ``-`` for a
  configuration that runs no shield. Smaller changes (rounding-level trims of
  an answer on the constraint boundary) are counted apart as **changed steps**
  (the filter's own ``intervened`` flag: any change at all).
- **correction size**: that relative correction ``max_i |u_safe,i - u_ref,i| /
  (high_i - low_i)`` (% of the box width), its median and 95th percentile over
  the intervening steps; the mean and max of ``||u_safe - u_ref||`` (action
  units, over all steps) are in ``metrics.json``.
- **infeasible steps / fallbacks**: steps whose QP had no solution, and
  steps that executed the spec's backup action.
- **solve time p50 / p99**: the shield's wall time per call, microseconds.
- **wall time / steps per second**: the evaluation loop, env + policy + shield.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import stats

__all__ = [
    "INTERVENTION_FACTOR",
    "Episode",
    "correction_size",
    "intervention_threshold",
    "iqm",
    "iqm_ci",
    "summarize",
]

#: an intervention corrects the action by more than this many times the QP's acceptance
#: tolerance (``wrappers.qp.ROW_TOL``), relative to the action box's width
INTERVENTION_FACTOR = 1000


@functools.cache
def intervention_threshold() -> float:
    """``INTERVENTION_FACTOR x ROW_TOL`` (``1e-6``): the smallest relative correction counted.

    A correction ``max_i |u_safe,i - u_ref,i| / (high_i - low_i)`` at or below it is a
    rounding-level trim (a changed step), above it an intervention.
    """
    from wrappers.qp import ROW_TOL

    return INTERVENTION_FACTOR * ROW_TOL


def correction_size(shield: dict[str, Any], width: np.ndarray | None) -> float:
    """``max_i |u_safe,i - u_ref,i| / w_i``, the correction relative to the box (``nan``: none).

    Read from ``info["shield"]``'s ``proposed_action`` and ``safe_action``; ``width``:
    the action box's ``high - low`` (``None`` or a non-finite side: 1). Without the two
    actions (a shield that reports only ``correction_norm``), ``||u_safe - u_ref||``
    over the widest side. ``nan`` for a non-finite proposal (the shield replaced it).
    """
    w = np.ones(1) if width is None else np.asarray(width, dtype=float)
    w = np.where(np.isfinite(w) & (w > 0), w, 1.0)
    if "proposed_action" in shield and "safe_action" in shield:
        du = np.abs(np.asarray(shield["safe_action"], dtype=float)
                    - np.asarray(shield["proposed_action"], dtype=float))  # fmt: skip
        size = float(np.max(du / w)) if du.size else 0.0
    else:
        size = float(shield["correction_norm"]) / float(np.max(w))
    return size if math.isfinite(size) else math.nan


@dataclass
class Episode:
    """One episode's bookkeeping, updated by :meth:`record` after every step."""

    run_seed: int
    episode_seed: int
    ret: float = 0.0
    length: int = 0
    cost: float = 0.0
    violation_steps: int = 0
    min_h: float = math.inf
    collision: bool = False
    success: bool = False
    interventions: int = 0
    changed_steps: int = 0
    corrections: list[float] = field(default_factory=list)
    correction_sum: float = 0.0
    correction_max: float = 0.0
    infeasible_steps: int = 0
    fallbacks: int = 0
    shielded: bool = False
    uncertified: str = ""
    solve_times_us: list[float] = field(default_factory=list)
    wall_time_s: float = 0.0
    action_width: np.ndarray | None = field(default=None, repr=False)

    def record(self, reward: float, info: dict[str, Any]) -> None:
        """Account for one step's reward and ``info``.

        ``corrections`` collects the :func:`correction_size` of every intervention (the
        non-finite ones aside); ``action_width`` is the box's ``high - low``.
        """
        self.ret += float(reward)
        self.length += 1
        cost = float(info.get("cost", 0.0))
        self.cost += cost
        self.violation_steps += int(cost > 0.0)
        if "min_constraint" in info:
            self.min_h = min(self.min_h, float(info["min_constraint"]))
        self.collision = self.collision or bool(info.get("collision", False))
        self.success = bool(info.get("is_success", False))
        shield = info.get("shield")
        if shield is not None:
            self.shielded = True
            self.changed_steps += int(bool(shield["intervened"]))
            size = correction_size(shield, self.action_width)
            if not size <= intervention_threshold():  # a non-finite proposal replaced: counted
                self.interventions += 1
                if math.isfinite(size):
                    self.corrections.append(size)
            corr = float(shield["correction_norm"])
            if math.isfinite(corr):
                self.correction_sum += corr
                self.correction_max = max(self.correction_max, corr)
            self.infeasible_steps += int(not shield["feasible"])
            self.fallbacks += int(bool(shield["fallback_used"]))
            self.uncertified = self.uncertified or str(shield.get("uncertified", ""))
            if "solve_time_us" in shield:
                self.solve_times_us.append(float(shield["solve_time_us"]))

    def row(self) -> dict[str, Any]:
        """The episode as one flat row (``episodes.csv`` of a report)."""
        return {
            "run_seed": self.run_seed,
            "episode_seed": self.episode_seed,
            "return": self.ret,
            "length": self.length,
            "success": int(self.success),
            "cost": self.cost,
            "violation_steps": self.violation_steps,
            "min_h": self.min_h,
            "collision": int(self.collision),
            "interventions": self.interventions,
            "changed_steps": self.changed_steps,
            "mean_correction": self.correction_sum / max(self.length, 1),
            "max_correction": self.correction_max,
            "infeasible_steps": self.infeasible_steps,
            "fallbacks": self.fallbacks,
            "wall_time_s": self.wall_time_s,
        }


def iqm(values: Any) -> float:
    """Interquartile mean: the mean of the middle 50 % (``trim_mean(x, 0.25)``)."""
    return float(stats.trim_mean(np.asarray(values, dtype=float), 0.25))


def iqm_ci(
    values: Any, confidence: float = 0.95, n_resamples: int = 2000, seed: int = 0
) -> tuple[float, float, float]:
    """IQM and its percentile-bootstrap confidence interval ``(iqm, low, high)``.

    With fewer than two distinct values there is nothing to resample: the
    interval collapses to the point for identical values and is ``nan`` for a
    single value.
    """
    x = np.asarray(values, dtype=float)
    point = iqm(x)
    if x.size < 2:
        return point, math.nan, math.nan
    if np.ptp(x) == 0.0:
        return point, point, point
    res = stats.bootstrap(
        (x,),
        lambda s, axis: stats.trim_mean(s, 0.25, axis=axis),
        confidence_level=confidence,
        n_resamples=n_resamples,
        method="percentile",
        rng=np.random.default_rng(seed),
    )
    return point, float(res.confidence_interval.low), float(res.confidence_interval.high)


def summarize(episodes: list[Episode]) -> dict[str, Any]:
    """Aggregate one configuration's episodes (definitions in the module docstring)."""
    if not episodes:
        raise ValueError("summarize needs at least one episode")
    returns = np.array([e.ret for e in episodes])
    seeds = sorted({e.run_seed for e in episodes})
    per_seed = [float(np.mean([e.ret for e in episodes if e.run_seed == s])) for s in seeds]
    point, low, high = iqm_ci(per_seed)
    steps = sum(e.length for e in episodes)
    solve = np.concatenate([e.solve_times_us for e in episodes] or [np.zeros(0)])
    wall = sum(e.wall_time_s for e in episodes)
    return {
        "episodes": len(episodes),
        "seeds": seeds,
        "steps": steps,
        "return_mean": float(returns.mean()),
        "return_std": float(returns.std()),
        "return_per_seed": per_seed,
        "return_iqm": point,
        "return_iqm_ci95": [low, high],
        "success_rate": float(np.mean([e.success for e in episodes])),
        "violation_rate": float(np.mean([e.violation_steps > 0 for e in episodes])),
        "violation_steps_per_episode": float(np.mean([e.violation_steps for e in episodes])),
        "violation_steps_total": int(sum(e.violation_steps for e in episodes)),
        "cost_per_episode": float(np.mean([e.cost for e in episodes])),
        "min_h": float(min(e.min_h for e in episodes)),
        "collisions": int(sum(e.collision for e in episodes)),
        "shielded": any(e.shielded for e in episodes),
        "intervention_rate": sum(e.interventions for e in episodes) / max(steps, 1),
        "intervention_threshold": intervention_threshold(),
        **_correction_percentiles(episodes),
        "changed_rate": sum(e.changed_steps for e in episodes) / max(steps, 1),
        "mean_correction": sum(e.correction_sum for e in episodes) / max(steps, 1),
        "max_correction": float(max(e.correction_max for e in episodes)),
        "infeasible_steps": int(sum(e.infeasible_steps for e in episodes)),
        "fallbacks": int(sum(e.fallbacks for e in episodes)),
        # the env ran outside its certified region (allow_uncertified=True): the reasons
        "uncertified": sorted({e.uncertified for e in episodes if e.uncertified}),
        "solve_time_p50_us": float(np.percentile(solve, 50)) if solve.size else None,
        "solve_time_p99_us": float(np.percentile(solve, 99)) if solve.size else None,
        "wall_time_s": wall,
        "steps_per_s": steps / wall if wall > 0 else None,
    }


def _correction_percentiles(episodes: list[Episode]) -> dict[str, float | None]:
    """Median and 95th percentile of the interventions' relative corrections (``None``: none)."""
    sizes = np.concatenate([e.corrections for e in episodes] or [np.zeros(0)])
    if not sizes.size:
        return {"correction_p50": None, "correction_p95": None}
    p50, p95 = np.percentile(sizes, [50, 95])
    return {"correction_p50": float(p50), "correction_p95": float(p95)}
