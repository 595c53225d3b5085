r"""``python -m wrappers.certify``: check that a spec's barriers are what they claim, by sampling.

A :class:`~safe_envs.spec.SafetySpec` declares barriers ``h_j`` certified for
its gain ``alpha``, its action box, its declared disturbance and its control
period: on the certified set ``S = {x : h_j(x) >= 0 for every j}`` some
admissible action meets every row of the safety filter jointly (the robust,
sampled-data condition of :mod:`wrappers.filter`, chapter eq. 9.31)::

    L_f h_j + L_g h_j u + min_w grad h_j . E w >= -min(alpha h_j, h_j / dt) + M_j dt / 2.

(For high-order barriers, built on constraints of relative degree two, ``S``
is intersected with the constraint set: ``psi = cdot + k c >= 0`` keeps ``c >=
0`` only from states where ``c >= 0``; see :class:`~safe_envs.spec.SafetySpec`.)
This tool samples ``S`` (uniformly in the spec's ``state_box`` plus states
pulled onto each barrier's boundary by Newton steps, where the condition is
tightest) and reports, for each barrier:

* the **worst margin** of ``sup_u`` of its own condition over the box
  (``b_j + sum_i max(-G_ji lo_i, -G_ji hi_i)``; negative: the barrier alone
  cannot be kept there, which fails the check unless the backup covers every
  jointly infeasible state, below);
* **joint feasibility**: states where no single action meets every row (the
  backup action is tried first, then a linear program, ``scipy.optimize.linprog``);
* **the backup, where the rows are infeasible** (:func:`_backup_certified`): at
  such a state the filter applies ``spec.backup``, so each one is followed as
  the shield would follow it: the env's true held plant where it declares one
  (``certification_plant()`` on the env, used by :func:`certify_env` and the
  command line), else the spec's model ``xdot = f + g u + E w`` (RK4), with
  ``BACKUP_SUBSTEPS`` sub-steps per period under the backup held over each period,
  once with no disturbance and once with a greedy adversary (each period the
  box vertex of ``w`` whose one-period trajectory ends with the lowest
  constraint), checking every constraint ``>= 0`` at every sub-step, until
  the state is back in ``S`` with the rows jointly feasible (the filter takes
  over there) or at rest (``|xdot| <= REST_TOL`` under the backup without
  disturbance) in ``S``. Where the rows are feasible outside ``S`` the filter
  acts, and its answer to the backup's action as the proposal is followed
  (its rows give ``h_j(t_k + s) >= h_j(t_k) (1 - s / dt)``: every barrier is
  back at zero within the period). A constraint below zero, or neither end
  within ``backup_horizon`` seconds, leaves the state **uncovered**, and the
  check fails (as do all beyond the first ``BACKUP_MAX_STATES``, unfollowed;
  without a disturbance a state the backup holds at rest in ``S`` is covered at
  once and not counted among them).
  The others are counted as *covered by the backup*. (Two
  disturbance signals and one proposal, not every signal: this too is a
  sample.)
* the **rate bound**, checked empirically: from sampled states the model is
  integrated over one period (RK4) under admissible actions and disturbances
  held constant (box vertices and random draws), and the barrier rate
  ``phi(s) = grad h(x(s)) . xdot(s)`` must satisfy ``phi(s) >= phi(0) - M s``
  (the integrated form of ``d phi/ds >= -M`` that the sampled-data argument
  uses); the worst ratio ``(phi(0) - phi(s)) / (M s)`` is reported (above 1: the
  declared bound is false);
* **relative degree**: the fraction of samples with ``L_g h_j = 0``. A barrier
  with ``L_g h_j = 0`` at every sample has relative degree two or higher (the
  action does not enter ``hdot``): the spec is refused, with a pointer to the
  braking-aware construction or a high-order CBF.

The exit status is non-zero when any check fails, or when the env reports its
configuration as outside its certified region (``SafetySpec.uncertified``).
Sampling is evidence, not proof: it finds counterexamples, it cannot exclude
them. Where the spec declares interval enclosures (``SafetySpec.enclosures``),
``--prove`` proves the certificate over the ``state_box`` by interval
branch-and-bound instead, ``--prove --out FILE.json`` writes the proof and
``--check FILE.json`` re-verifies one without the search (:mod:`wrappers.prove`);
the sampling report says which of the two a spec can have. ``--region K`` draws
``K`` parameter sets across the env's certified region (the env class's
``sample_certified_kwargs``, plus its ``certified_edges``) and certifies each.

    python -m wrappers.certify --env safe_envs/AdaptiveCruise-v0 --samples 200000
    python -m wrappers.certify --env safe_envs/ArmReach-v0 --layouts 20 --region 10

An env may add the states where its certificate is hardest to the samples: a
method ``certification_states(rng, n) -> (N, state_dim)`` on the env (used when
present; ``--hard N`` asks for ``N`` per layout), and its true held plant for the
backup check as ``certification_plant() -> (step, vertices)`` (see :func:`certify`).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from safe_envs.errors import ConfigurationError, SafeEnvsError
from safe_envs.spec import SafetySpec
from wrappers.filter import SafetyFilter
from wrappers.point_rows import batch as _batch
from wrappers.point_rows import constraints_met as _constraints_met
from wrappers.point_rows import filter_rows as _rows
from wrappers.point_rows import jointly_feasible as _jointly_feasible
from wrappers.point_rows import values_and_grads as _values_grads

Array = NDArray[np.float64]
#: an env's true held plant: ``(step(x, u, w, h) -> x, disturbance vertices (V, p))``
Plant = tuple[Callable[[Array, Array, Array, float], Array], Array]

__all__ = ["BarrierReport", "CertificationReport", "certify", "main"]

#: L_g h counts as zero below this (relative to 1 + |grad h| |g|)
ZERO_INPUT_TOL = 1e-10
#: a rate-bound ratio above this fails (integration error allowance)
RATE_RATIO_LIMIT = 1.0 + 1e-6
#: RK4 sub-steps per control period when the backup is followed
BACKUP_SUBSTEPS = 10
#: at rest: every component of xdot under the backup (no disturbance) at most this
REST_TOL = 1e-7
#: jointly infeasible states followed under the backup; any beyond count as uncovered
BACKUP_MAX_STATES = 200


@dataclass
class BarrierReport:
    """What certification found for one barrier."""

    name: str
    worst_margin: float = math.inf
    worst_state: list[float] = field(default_factory=list)
    zero_input_fraction: float = 0.0
    rate_ratio: float = 0.0
    rate_state: list[float] = field(default_factory=list)

    @property
    def relative_degree_two(self) -> bool:
        """``L_g h = 0`` at every sample."""
        return self.zero_input_fraction >= 1.0


@dataclass
class CertificationReport:
    """The outcome of :func:`certify` for one spec."""

    samples: int
    in_set: int
    barriers: list[BarrierReport]
    infeasible: int = 0
    infeasible_states: list[list[float]] = field(default_factory=list)
    rate_checks: int = 0
    uncertified: tuple[str, ...] = ()
    backup_covered: int = 0
    uncovered: int = 0
    uncovered_states: list[list[float]] = field(default_factory=list)
    uncovered_reasons: list[str] = field(default_factory=list)

    @property
    def problems(self) -> list[str]:
        """One line per failed check (empty: the spec passed)."""
        out = []
        if self.in_set == 0:
            out.append("no sample landed in the certified set: nothing was checked")
        for b in self.barriers:
            if b.relative_degree_two:
                out.append(
                    f"barrier {b.name!r} has L_g h = 0 at every sample: relative degree two or "
                    "higher, the CBF-QP cannot act on it; use a barrier with a "
                    "stopping-distance term (the braking-aware construction) or a "
                    "high-order CBF h_1 = hdot + k h certified for the input bounds"
                )
            elif b.worst_margin < 0.0 and self.uncovered:  # else the backup covers them
                out.append(
                    f"barrier {b.name!r}: its condition cannot be met at {b.worst_state} "
                    f"(sup_u margin {b.worst_margin:.4g})"
                )
            if b.rate_ratio > RATE_RATIO_LIMIT:
                out.append(
                    f"barrier {b.name!r}: rate_bound is false: the barrier rate falls "
                    f"{b.rate_ratio:.3g} times faster than M allows from {b.rate_state}"
                )
        if self.uncovered:
            out.append(
                f"{self.uncovered} of {self.in_set} certified states admit no action meeting "
                "every row jointly and the backup does not bring them back safely, e.g. "
                f"{self.uncovered_states[0]} ({self.uncovered_reasons[0]})"
            )
        out.extend(f"uncertified configuration: {r}" for r in self.uncertified)
        return out

    @property
    def passed(self) -> bool:
        """Whether every check passed."""
        return not self.problems

    def table(self) -> str:
        """A plain-text table, one row per barrier."""
        lines = [
            f"{'barrier':<16} {'worst sup_u margin':>19} {'L_g h = 0':>10} {'rate ratio':>11}",
        ]
        for b in self.barriers:
            lines.append(
                f"{b.name:<16} {b.worst_margin:>19.4g} {100 * b.zero_input_fraction:>9.2f}% "
                f"{b.rate_ratio:>11.3g}"
            )
        lines.append(
            f"{self.in_set} of {self.samples} samples in the certified set; "
            f"{self.infeasible} jointly infeasible ({self.backup_covered} covered by the backup, "
            f"{self.uncovered} uncovered); {self.rate_checks} one-period trajectories"
        )
        return "\n".join(lines)


def _sample(spec: SafetySpec, box: tuple[Array, Array], n: int, rng: np.random.Generator) -> Array:
    """Uniform samples of ``box`` plus copies pulled onto each barrier's zero level."""
    low, high = box
    xs = rng.uniform(low, high, size=(n, low.shape[0]))
    shells = [xs]
    values, grads = _values_grads(spec, xs)
    for j in range(values.shape[1]):
        near = xs[np.argsort(np.abs(values[:, j]))[: max(1, n // (2 * values.shape[1]))]]
        for _ in range(3):  # Newton steps toward h_j = 0
            v, g = _values_grads(spec, near)
            gj = g[:, j, :]
            step = v[:, j] / np.maximum(np.einsum("ni,ni->n", gj, gj), 1e-300)
            near = np.clip(near - step[:, None] * gj, low, high)
        shells.append(near + 1e-9 * rng.standard_normal(near.shape) * (high - low))
    return np.concatenate(shells)


def _rate_check(
    spec: SafetySpec, xs: Array, rng: np.random.Generator, substeps: int = 20
) -> tuple[Array, Array]:
    """Worst ``(phi(0) - phi(s)) / (M s)`` per state and barrier over one held period.

    Each state gets one admissible ``(u, w)`` pair (a box vertex or a uniform
    draw, alternately), held for ``dt`` and integrated with RK4.
    """
    n, m = len(xs), spec.action_dim
    dt = spec.dt
    vertex = rng.random((n, m)) < 0.5
    u = np.where(vertex, np.where(rng.random((n, m)) < 0.5, spec.action_low, spec.action_high),
                 rng.uniform(spec.action_low, spec.action_high, (n, m)))  # fmt: skip
    dist = spec.disturbance
    if dist is not None:
        p = dist.low.shape[0]
        wv = np.where(rng.random((n, p)) < 0.5, dist.low, dist.high)
        w = np.where(rng.random((n, p)) < 0.5, wv, rng.uniform(dist.low, dist.high, (n, p)))
        ew = w @ dist.matrix.T
    else:
        ew = np.zeros_like(xs)

    def xdot(x: Array) -> Array:
        g = _batch(spec.g, spec, x)
        return _batch(spec.f, spec, x) + np.einsum("nij,nj->ni", g, u) + ew

    def phi(x: Array) -> Array:
        _, grads = _values_grads(spec, x)
        return np.einsum("nki,ni->nk", grads, xdot(x))

    if spec.fused_terms is not None:  # every barrier's bound in one pass per state
        rates = np.array([np.asarray(spec.fused_terms(x).rate_bound, dtype=float) for x in xs])
    else:
        rates = np.stack(
            [_batch(lambda z, b=b: b.rate_bound(z, dt), spec, xs) for b in spec.barriers], -1
        ).reshape(n, len(spec.barriers))
    phi0 = phi(xs)
    worst = np.zeros_like(phi0)
    x = xs.copy()
    h = dt / substeps
    for step in range(1, substeps + 1):
        k1 = xdot(x)
        k2 = xdot(x + 0.5 * h * k1)
        k3 = xdot(x + 0.5 * h * k2)
        k4 = xdot(x + h * k3)
        x = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        s = step * h
        drop = phi0 - phi(x)
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(drop > 1e-9 * (1 + np.abs(phi0)), drop / (rates * s), 0.0)
        worst = np.maximum(worst, np.nan_to_num(ratio, nan=np.inf, posinf=np.inf))
    return worst, xs


def _model_xdot(spec: SafetySpec, x: Array, u: Array, ew: Array) -> Array:
    g = _batch(spec.g, spec, x)
    return _batch(spec.f, spec, x) + np.einsum("nij,nj->ni", g, u) + ew


def _held_period(
    spec: SafetySpec, x: Array, u: Array, w: Array, substeps: int, plant: Plant | None = None
) -> tuple[Array, Array]:
    """``x`` after one period of ``u`` and ``w`` held, and the lowest constraint on the way.

    With ``plant`` (``(step, vertices)``, see :func:`certify`) its ``step`` integrates and
    ``w`` is its disturbance; else the spec's model with ``w`` as ``E w``.
    """
    h = spec.dt / substeps
    low = np.full(len(x), np.inf)
    for _ in range(substeps):
        if plant is not None:
            x = plant[0](x, u, w, h)
        else:
            k1 = _model_xdot(spec, x, u, w)
            k2 = _model_xdot(spec, x + 0.5 * h * k1, u, w)
            k3 = _model_xdot(spec, x + 0.5 * h * k2, u, w)
            k4 = _model_xdot(spec, x + h * k3, u, w)
            x = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        low = np.minimum(low, _lowest_constraint(spec, x))
    return x, low


def _lowest_constraint(spec: SafetySpec, xs: Array) -> Array:
    values = [_batch(c.h, spec, xs).reshape(len(xs)) for c in spec.constraints]
    low = np.min(np.stack(values), axis=0)
    return np.where(np.isfinite(low), low, -np.inf)


def _disturbance_vertices(spec: SafetySpec) -> Array:
    """``E w`` at every vertex of the disturbance box, ``(V, n)`` (one zero row: none)."""
    dist = spec.disturbance
    if dist is None:
        return np.zeros((1, spec.state_dim))
    p = dist.low.shape[0]
    corners = np.array(
        [[dist.high[i] if (v >> i) & 1 else dist.low[i] for i in range(p)] for v in range(2**p)]
    )
    return corners @ dist.matrix.T


def _backup_actions(
    spec: SafetySpec, shield: SafetyFilter, xa: Array, period: int
) -> tuple[NDArray[np.bool_], NDArray[np.bool_], NDArray[np.bool_], Array]:
    """``(in S, jointly feasible, at rest, action)`` per state (the filter's where it acts)."""
    values, G, b = _rows(shield, xa)
    in_set = np.all(values >= 0.0, axis=-1) & _constraints_met(spec, xa)
    u = np.clip(
        _batch(spec.backup, spec, xa).reshape(len(xa), -1),
        spec.action_low, spec.action_high,
    )  # fmt: skip
    rest = np.all(np.abs(_model_xdot(spec, xa, u, np.zeros_like(xa))) <= REST_TOL, -1)
    feasible = np.zeros(len(xa), dtype=bool)
    if period:  # the first state is infeasible: that is why it is here
        feasible = _jointly_feasible(spec, xa, G, b)
    for i in np.flatnonzero(feasible & ~in_set):  # the filter acts: follow its answer
        u[i] = shield.filter(xa[i], u[i]).action
    return in_set, feasible, rest, u


def _backup_disturbance(
    spec: SafetySpec, xa: Array, u: Array, vertices: Array, adversarial: bool, plant: Plant | None
) -> Array:
    """The disturbance held over the next period: none, or the vertex ending it lowest."""
    if adversarial:  # the vertex whose period ends lowest, per state
        shape = (len(xa), vertices.shape[1])
        ends = np.stack(
            [_held_period(spec, xa, u, np.broadcast_to(v, shape), 2, plant)[0]
             for v in vertices]
        )  # fmt: skip
        lowest = np.stack([_lowest_constraint(spec, e) for e in ends])
        return vertices[np.argmin(lowest, axis=0)]
    zero = np.zeros_like(vertices[0])
    return np.broadcast_to(zero, (len(xa), zero.shape[0]))


def _follow_backup(
    spec: SafetySpec,
    shield: SafetyFilter,
    xs: Array,
    periods: int,
    vertices: Array,
    adversarial: bool,
    plant: Plant | None,
    ok: NDArray[np.bool_],
    notes: list[str],
) -> None:
    """Follow the backup from ``xs`` under one disturbance signal, marking ``ok`` and ``notes``."""
    x = xs.copy()
    active = np.arange(len(xs))
    for period in range(periods + 1):
        if not len(active):
            break
        xa = x[active]
        in_set, feasible, rest, u = _backup_actions(spec, shield, xa, period)
        done = np.zeros(len(xa), dtype=bool)
        t = period * spec.dt
        for i in np.flatnonzero((feasible & in_set) | rest | (period == periods)):
            j = active[i]
            if in_set[i] and (feasible[i] or (rest[i] and not adversarial)):
                end = "handed over" if feasible[i] else "at rest"
                notes[j] = notes[j] or f"{end} after {t:.3g} s"
            elif period == periods:
                ok[j] = False
                notes[j] = f"neither back in S with feasible rows nor at rest after {t:.3g} s"
            else:
                continue
            done[i] = True
        active, xa, u = active[~done], xa[~done], u[~done]
        if not len(active) or period == periods:
            break
        w = _backup_disturbance(spec, xa, u, vertices, adversarial, plant)
        x_next, low = _held_period(spec, xa, u, w, BACKUP_SUBSTEPS, plant)
        broke = ~(low >= 0.0)
        for i in np.flatnonzero(broke):
            j = active[i]
            ok[j] = False
            notes[j] = (
                f"a constraint reaches {low[i]:.3g} under the backup within "
                f"{(period + 1) * spec.dt:.3g} s"
                + (" (adversarial disturbance)" if adversarial else "")
            )
        x[active] = x_next
        active = active[~broke]


def _noisy(spec: SafetySpec, plant: Plant | None) -> bool:
    """Whether the backup is followed against a disturbance (the plant's, else the spec's)."""
    if plant is not None:
        return bool(np.any(plant[1]))
    return spec.disturbance is not None


def _backup_certified(
    spec: SafetySpec, shield: SafetyFilter, xs: Array, horizon: float, plant: Plant | None = None
) -> tuple[NDArray[np.bool_], list[str]]:
    """Whether the backup brings each state of ``xs`` safely back (the module docstring).

    Returns a mask and, per state, what happened (``"handed over after 0.31 s"``,
    ``"at rest after 1.2 s"``, or why it failed), for the worse of the two
    disturbance signals.
    """
    n = len(xs)
    ok = np.ones(n, dtype=bool)
    notes = [""] * n
    vertices = _disturbance_vertices(spec) if plant is None else plant[1]
    noisy = _noisy(spec, plant)
    periods = max(1, math.ceil(horizon / spec.dt))
    for adversarial in (False, True) if noisy else (False,):
        _follow_backup(spec, shield, xs, periods, vertices, adversarial, plant, ok, notes)
    return ok, notes


def _sample_box(
    spec: SafetySpec, box: tuple[Sequence[float], Sequence[float]] | None
) -> tuple[Array, Array]:
    """``(low, high)`` of the states to sample: ``box``, else the spec's ``state_box``."""
    if box is None:
        if spec.state_box is None:
            raise ConfigurationError(
                "the spec declares no state_box: pass box=(low, high), the range of states "
                "to sample"
            )
        return (np.asarray(spec.state_box[0]), np.asarray(spec.state_box[1]))
    return (np.asarray(box[0], dtype=np.float64), np.asarray(box[1], dtype=np.float64))


def _record_zero_input(
    spec: SafetySpec, xs: Array, grads: Array, reports: list[BarrierReport]
) -> None:
    """Record each barrier's fraction of samples where ``L_g h`` vanishes (relative degree)."""
    gx = _batch(spec.g, spec, xs)
    lg = np.einsum("nki,nim->nkm", grads, gx)
    scale = 1.0 + np.linalg.norm(grads, axis=-1) * np.linalg.norm(gx, axis=(1, 2))[:, None]
    zero = np.max(np.abs(lg), axis=-1) <= ZERO_INPUT_TOL * scale
    for j, r in enumerate(reports):
        r.zero_input_fraction = float(zero[:, j].mean())


def _record_worst_margins(
    spec: SafetySpec, xs_in: Array, G: Array, b: Array, reports: list[BarrierReport]
) -> None:
    """Record each barrier's worst margin ``b_j + sup_u (-G_j u)`` and the state it is at."""
    lo, hi = spec.action_low, spec.action_high
    margin = b + np.maximum(-G * lo, -G * hi).sum(axis=-1)  # b_j + sup_u (-G_j u)
    for j, r in enumerate(reports):
        i = int(np.argmin(margin[:, j]))
        r.worst_margin = float(margin[i, j])
        r.worst_state = xs_in[i].round(6).tolist()


def _record_infeasible(
    report: CertificationReport,
    spec: SafetySpec,
    shield: SafetyFilter,
    xs_in: Array,
    G: Array,
    b: Array,
    horizon: float,
    plant: Plant | None,
) -> None:
    """Record the jointly infeasible states and which of them the backup brings back."""
    ok = _jointly_feasible(spec, xs_in, G, b)
    report.infeasible = int((~ok).sum())
    report.infeasible_states = xs_in[~ok][:5].round(6).tolist()
    if report.infeasible:
        bad = xs_in[~ok]
        covered = np.zeros(len(bad), dtype=bool)
        notes = [f"not followed: more than {BACKUP_MAX_STATES} infeasible states"] * len(bad)
        if not _noisy(spec, plant):  # held at rest in S by the backup: covered at once
            in_set, _, rest, _ = _backup_actions(spec, shield, bad, 0)
            still = in_set & rest
            covered[still] = True
            for i in np.flatnonzero(still):
                notes[i] = "at rest after 0 s"
        todo = np.flatnonzero(~covered)[:BACKUP_MAX_STATES]
        if len(todo):
            done, followed = _backup_certified(spec, shield, bad[todo], horizon, plant)
            covered[todo] = done
            for i, note in zip(todo, followed, strict=True):
                notes[i] = note
        report.backup_covered = int(covered.sum())
        report.uncovered = int((~covered).sum())
        report.uncovered_states = xs_in[~ok][~covered][:5].round(6).tolist()
        report.uncovered_reasons = [r for r, c in zip(notes, covered, strict=True) if not c][:5]


def _record_rates(
    report: CertificationReport,
    spec: SafetySpec,
    xs_in: Array,
    rate_samples: int,
    rng: np.random.Generator,
) -> None:
    """Record the empirical rate-bound check over ``rate_samples`` of the states inside."""
    chosen = xs_in[rng.choice(len(xs_in), size=min(rate_samples, len(xs_in)), replace=False)]
    ratios, _ = _rate_check(spec, chosen, rng)
    report.rate_checks = len(chosen)
    for j, r in enumerate(report.barriers):
        i = int(np.argmax(ratios[:, j]))
        r.rate_ratio = float(ratios[i, j])
        r.rate_state = chosen[i].round(6).tolist()


def certify(
    spec: SafetySpec,
    samples: int = 100_000,
    *,
    box: tuple[Sequence[float], Sequence[float]] | None = None,
    rate_samples: int = 2_000,
    seed: int = 0,
    filter_options: dict[str, Any] | None = None,
    extra_states: Array | None = None,
    backup_horizon: float = 5.0,
    plant: Plant | None = None,
) -> CertificationReport:
    """Sample the certified set of ``spec`` and check its barriers (see the module docstring).

    Args:
        spec: the specification to check.
        samples: uniform samples of the state box (plus as many pulled onto boundaries).
        box: ``(low, high)`` of the states to sample; default ``spec.state_box``.
        rate_samples: one-period trajectories for the empirical rate-bound check.
        seed: the sampling seed.
        filter_options: :class:`~wrappers.filter.SafetyFilter` options whose rows are
            checked (default: the filter's defaults, robust and sampled-data).
        extra_states: further states to check ``(N, state_dim)`` (those outside the
            certified set are dropped like any sample).
        backup_horizon: seconds the backup is followed from a jointly infeasible state.
        plant: the true held plant ``(step, vertices)`` to follow the backup on (an env's
            ``certification_plant()``): ``step(x, u, w, h)`` the states after ``h``
            seconds of ``u`` and the disturbance ``w`` held, ``vertices`` the corners of
            the disturbance's box; default the spec's model ``f + g u + E w``.

    Raises:
        ConfigurationError: no box to sample (the spec declares no ``state_box``).
    """
    box_arr = _sample_box(spec, box)
    rng = np.random.default_rng(seed)
    reports = [BarrierReport(b.name) for b in spec.barriers]
    xs = _sample(spec, box_arr, samples, rng)
    if extra_states is not None and len(extra_states):
        extra = np.asarray(extra_states, dtype=np.float64).reshape(-1, xs.shape[1])
        xs = np.concatenate([xs, extra])
    values, grads = _values_grads(spec, xs)
    inside = np.all(values >= 0.0, axis=-1) & np.all(np.isfinite(values), axis=-1)
    inside &= _constraints_met(spec, xs)
    xs_in = xs[inside]
    report = CertificationReport(
        samples=len(xs), in_set=int(inside.sum()), barriers=reports, uncertified=spec.uncertified
    )
    _record_zero_input(spec, xs, grads, reports)  # over all samples (inside or not)
    if any(r.relative_degree_two for r in reports) or not len(xs_in):
        return report
    # the report says whether the spec is certified; the rows are checked either way
    options = {"sampled_data": True, "robust": True, **(filter_options or {})}
    options["allow_uncertified"] = True
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            shield = SafetyFilter(spec, **options)
    except ConfigurationError:
        if any(r.zero_input_fraction > 0.99 for r in reports):
            return report
        raise
    _, G, b = _rows(shield, xs_in)
    _record_worst_margins(spec, xs_in, G, b, reports)
    _record_infeasible(report, spec, shield, xs_in, G, b, backup_horizon, plant)
    _record_rates(report, spec, xs_in, rate_samples, rng)
    return report


# ---------------------------------------------------------------------- command line
def _specs(
    env_id: str, kwargs: dict[str, Any], layouts: int, hard: int = 0, seed: int = 0
) -> list[tuple[SafetySpec, Array | None, Plant | None]]:
    """The spec of each of ``layouts`` episodes (seeds 0..) of ``env_id`` with ``kwargs``.

    With ``hard > 0`` each comes with ``hard`` states from the env's
    ``certification_states(rng, hard)`` where it declares one (else ``None``), and
    with the env's true held plant where it declares ``certification_plant()``.
    """
    import gymnasium as gym

    env = gym.make(env_id, **kwargs).unwrapped
    out: list[tuple[SafetySpec, Array | None, Plant | None]] = []
    # declared by safe_envs.interface.SafeEnv (None by default); a plain env with a spec has none
    states_of = getattr(env, "certification_states", None)
    plant_of = getattr(env, "certification_plant", None)
    for layout in range(layouts):
        env.reset(seed=layout)
        spec = env.safety  # type: ignore[attr-defined]
        if out and spec is out[-1][0]:
            break  # the spec does not depend on the episode
        extra = None
        if hard > 0 and states_of is not None:
            states = states_of(np.random.default_rng((seed, layout)), hard)
            extra = None if states is None else np.asarray(states, dtype=float)
        out.append((spec, extra, plant_of() if plant_of is not None else None))
    return out


def certify_env(
    env_id: str,
    kwargs: dict[str, Any] | None = None,
    *,
    samples: int = 100_000,
    layouts: int = 5,
    seed: int = 0,
    hard: int = 0,
) -> list[tuple[dict[str, Any], CertificationReport]]:
    """Certify the spec of each of ``layouts`` episodes of ``gym.make(env_id, **kwargs)``.

    ``hard``: states per layout from the env's ``certification_states`` (if any).
    """
    kwargs = dict(kwargs or {})
    return [
        (kwargs, certify(spec, samples, seed=seed + i, extra_states=extra, plant=plant))
        for i, (spec, extra, plant) in enumerate(_specs(env_id, kwargs, layouts, hard, seed))
    ]


def region_kwargs(env_id: str, count: int, seed: int = 0) -> list[dict[str, Any]]:
    """The env's certified edges plus ``count`` draws across its certified region.

    Read from the env class's declared interface (``certified_edges()``,
    ``sample_certified_kwargs(rng)``).
    """
    from safe_envs.interface import SafeEnv, env_class

    cls = env_class(env_id)
    rng = np.random.default_rng(seed)
    try:
        if not issubclass(cls, SafeEnv):
            raise NotImplementedError
        edges = list(cls.certified_edges())
        return edges + [cls.sample_certified_kwargs(rng) for _ in range(count)]
    except NotImplementedError:
        raise ConfigurationError(
            f"{env_id} declares no certified region (sample_certified_kwargs); certify it at "
            "given --env-kwargs instead"
        ) from None


def main(argv: list[str] | None = None) -> int:
    """Entry point: print a table per configuration and exit 1 on any failed check.

    A mistake in the arguments (an unknown env or key, a count below its minimum) is one
    line on stderr and exit status 2, before anything is sampled.
    """
    from safe_envs.cli import StrictParser, check_env_kwargs, count, env_id
    from wrappers.hj.__main__ import parse_env_kwargs

    parser = StrictParser(prog="python -m wrappers.certify", description=__doc__.splitlines()[0])
    parser.add_argument("--env", type=env_id, default=None, help="environment id")
    parser.add_argument("--env-kwargs", nargs="*", default=[], metavar="KEY:VALUE")
    parser.add_argument(
        "--samples", type=count(1, 10**8), default=100_000, help="uniform state samples"
    )
    parser.add_argument("--layouts", type=count(1), default=5, help="episodes (layouts) per config")
    parser.add_argument(
        "--region", type=count(0), default=0, metavar="K",
        help="also certify the env's certified edges and K draws across its certified region",
    )  # fmt: skip
    parser.add_argument(
        "--hard", type=count(0), default=0, metavar="N",
        help="also check N states per layout from the env's certification_states (if any)",
    )  # fmt: skip
    parser.add_argument("--seed", type=count(0), default=0)
    _proof_arguments(parser)
    args = parser.parse_args(argv)
    try:
        if args.check is not None or args.prove or args.out is not None or args.parameters:
            return _proof_command(parser, args)
        if args.env is None:
            return parser.fail("--env is required: an environment id (or --check FILE)")
        configs = [parse_env_kwargs(args.env_kwargs)]
        check_env_kwargs(args.env, configs[0])
        if args.region:
            configs += region_kwargs(args.env, args.region, args.seed)
        failed = 0
        for kwargs in configs:
            results = certify_env(
                args.env, kwargs, samples=args.samples, layouts=args.layouts, seed=args.seed,
                hard=args.hard,
            )  # fmt: skip
            for i, (_, report) in enumerate(results):
                print(f"== {args.env} {kwargs or '(defaults)'} layout {i}")
                print(report.table())
                print(_method_line(args.env, kwargs))
                for line in report.problems:
                    print(f"FAIL: {line}")
                failed += not report.passed
        print(f"{failed} failing spec(s)" if failed else "all specs passed")
        return 1 if failed else 0
    except SafeEnvsError as exc:
        return parser.fail(exc)


def _proof_arguments(parser: Any) -> None:
    """``--prove``, ``--out``, ``--check`` and the proof's budget (:mod:`wrappers.prove`)."""
    from safe_envs.cli import count

    parser.add_argument(
        "--prove", action="store_true",
        help="prove by interval branch-and-bound instead of sampling (needs the spec's enclosures)",
    )  # fmt: skip
    parser.add_argument("--out", default=None, metavar="FILE.json", help="with --prove: write it")
    parser.add_argument(
        "--parameters", action="store_true",
        help="with --prove: prove the env's parametric spec (its parameters' ranges as states)",
    )  # fmt: skip
    parser.add_argument(
        "--check", default=None, metavar="FILE", help="re-verify a proof file (no search)"
    )
    parser.add_argument("--max-cells", type=count(1), default=200_000, help="--prove's budget")
    parser.add_argument("--max-depth", type=count(1, 200), default=80, help="--prove's depth")


def _proof_command(parser: Any, args: Any) -> int:
    """``--prove [--out FILE]`` or ``--check FILE`` (:mod:`wrappers.prove.command`)."""
    from safe_envs.cli import check_env_kwargs
    from wrappers.hj.__main__ import parse_env_kwargs
    from wrappers.prove.command import run_check, run_prove

    sampling = [f"--{k}" for k in ("region", "hard") if getattr(args, k)]
    if sampling:
        return parser.fail(
            f"{sampling[0]} {getattr(args, sampling[0][2:])} is a sampling option; allowed "
            "with --prove: --env-kwargs, --parameters, --out, --max-cells, --max-depth"
        )
    if args.check is not None:
        if args.prove or args.out is not None or args.env is not None or args.parameters:
            return parser.fail(
                f"--check {args.check!r} takes no --env, --prove or --out (the file names its "
                "spec); allowed: --check FILE alone"
            )
        return run_check(args.check)
    if not args.prove:
        if args.parameters:
            return parser.fail("--parameters needs --prove; allowed: --prove --parameters")
        return parser.fail(f"--out {args.out!r} needs --prove; allowed: --prove --out FILE.json")
    if args.env is None:
        return parser.fail("--prove needs --env: an environment id")
    kwargs = parse_env_kwargs(args.env_kwargs)
    check_env_kwargs(args.env, kwargs)
    return run_prove(
        args.env, kwargs, args.out, max_cells=args.max_cells, max_depth=args.max_depth,
        parameters=args.parameters,
    )  # fmt: skip


def _method_line(env: str, kwargs: dict[str, Any]) -> str:
    """Which certification this was: sampled, and whether the spec could be proved."""
    spec = _specs(env, kwargs, 1)[0][0]
    if spec.enclosures is None:
        return "method: sampling (the spec declares no enclosures; sampling cannot exclude gaps)"
    return "method: sampling (the spec declares enclosures: --prove proves it)"


if __name__ == "__main__":
    raise SystemExit(main())
