r"""Interval branch-and-bound over a spec's ``state_box``: prove the certificate cell by cell.

Claim proved (for the spec's rows, :mod:`wrappers.prove.rows`): at every state ``x`` of
the certified set ``S`` inside the ``state_box`` some action ``u`` of the box meets
every row of the filter jointly, and every barrier's rate bound holds over the period
that starts at ``x`` (:mod:`wrappers.prove.reach`), so the sampled-data margin is sound.

Method, level by level over a frontier of cells (all cells of a level evaluated at once):

1. **empty**: some barrier (or constraint) provably negative on the cell: no state of
   ``S`` there; a leaf.
2. **proved**: a witness action (the parent's, the backup at the cell's centre, the box's
   vertices, then the action of largest slack at the centre by a linear program) meets
   every row over the whole cell by interval evaluation, and the rate check passes; a leaf.
3. **refuted**: the cell's centre is a concrete counterexample
   (:mod:`wrappers.prove.counterexample`: a state of ``S`` with infeasible rows, or a
   held period that breaks a rate bound); a leaf, not split further.
4. otherwise **split** at the midpoint of one dimension: the one whose halves improve the
   total deficit most (each candidate evaluated), ties to the widest dimension relative to
   the state box. Past ``max_depth`` or ``max_cells`` a cell is an **unproved** leaf,
   sampled for a counterexample (``refuted`` if one is found).

The tree (split dimensions in preorder) and its leaves are the proof
(:mod:`wrappers.prove.artifact` writes it, and checks it without this search).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from safe_envs.errors import ConfigurationError
from safe_envs.intervals import Interval
from safe_envs.spec import SafetySpec
from wrappers.point_rows import batch
from wrappers.prove.assess import assess, check_enclosures, row_slack
from wrappers.prove.counterexample import filter_rows, infeasible_states, rate_violations
from wrappers.prove.rows import RowSetting, row_setting

Array = NDArray[np.float64]

__all__ = ["Leaf", "ProofResult", "prove"]

#: verdict letters of the tree's leaves
VERDICTS = {"P": "proved", "E": "empty", "U": "unproved", "R": "refuted"}
#: states sampled in each unproved leaf for a counterexample
LEAF_SAMPLES = 64
#: states of the box where the enclosures are checked against the spec's callables first
ENCLOSURE_PROBES = 64
#: at most this many cells per level get a linear-program witness
LP_WITNESS_MAX = 2000


@dataclass
class Leaf:
    """One leaf of the proof: its box, its verdict, its witness or counterexample."""

    lo: list[float]
    hi: list[float]
    verdict: str
    witness: list[float] | None = None
    counterexample: dict[str, Any] | None = None


@dataclass
class ProofResult:
    """The outcome of :func:`prove`: the tree, its leaves and the figures a report quotes."""

    box: tuple[list[float], list[float]]
    tree: str
    leaves: list[Leaf]
    cells: int
    depth: int
    seconds: float
    enclosures: str
    row_slack: float = math.inf
    rate_slack: float = math.inf
    notes: list[str] = field(default_factory=list)

    def count(self, verdict: str) -> int:
        """Leaves with ``verdict`` (a letter of :data:`VERDICTS`)."""
        return sum(leaf.verdict == verdict for leaf in self.leaves)

    @property
    def volume_proved(self) -> float:
        """The fraction of the box's volume in proved or empty leaves."""
        lo, hi = np.array(self.box[0]), np.array(self.box[1])
        total = float(np.prod(hi - lo))
        done = sum(
            float(np.prod(np.array(f.hi) - np.array(f.lo)))
            for f in self.leaves
            if f.verdict in "PE"
        )
        return done / total if total > 0 else 1.0

    @property
    def passed(self) -> bool:
        """Every leaf proved or empty."""
        return all(leaf.verdict in "PE" for leaf in self.leaves)

    def counterexamples(self) -> list[dict[str, Any]]:
        """The counterexamples of the refuted leaves."""
        return [f.counterexample for f in self.leaves if f.counterexample is not None]

    def summary(self) -> str:
        """A few lines: the counts, depth, time, slacks and the first counterexamples."""
        lines = [
            f"proof over the state box by interval branch-and-bound ({self.enclosures})",
            f"{self.cells} cells, depth {self.depth}, {self.seconds:.2f} s: "
            + ", ".join(f"{self.count(v)} {name}" for v, name in VERDICTS.items()),
            f"{100 * self.volume_proved:.4g}% of the box's volume proved or empty; "
            f"least proved slack: rows {self.row_slack:.4g}, rate bounds {self.rate_slack:.4g}",
        ]
        for ce in self.counterexamples()[:3]:
            lines.append(f"counterexample: {ce}")
        lines.extend(self.notes)
        lines.append("PROVED" if self.passed else "NOT PROVED")
        return "\n".join(lines)


def _candidates(spec: SafetySpec, centres: Array, inherited: Array) -> list[Array]:
    """Witness candidates per cell: the parent's, the backup at the centre, the vertices."""
    lo, hi = spec.action_low, spec.action_high
    n = len(centres)
    out = [inherited]
    try:
        out.append(np.clip(batch(spec.backup, spec, centres).reshape(n, -1), lo, hi))
    except Exception:  # noqa: BLE001 - a backup that fails at a centre is one candidate fewer
        pass
    m = lo.shape[0]
    if m <= 4:
        for corner in np.ndindex(*([2] * m)):
            u = np.where(np.array(corner) == 1, hi, lo)
            out.append(np.broadcast_to(u, (n, m)).copy())
    return out


def _lp_witness(spec: SafetySpec, centres: Array) -> Array:
    """The action of largest common slack at each centre: ``max t`` s.t. ``G u + t <= b``."""
    from scipy.optimize import linprog

    G, b, _ = filter_rows(spec, centres)
    m = spec.action_dim
    out = np.full((len(centres), m), np.nan)
    bounds = list(zip(spec.action_low.tolist(), spec.action_high.tolist(), strict=True))
    cost = np.zeros(m + 1)
    cost[-1] = -1.0
    for i in range(len(centres)):
        a_ub = np.hstack([G[i], np.ones((G.shape[1], 1))])
        res = linprog(cost, A_ub=a_ub, b_ub=b[i], bounds=[*bounds, (None, 1e6)], method="highs")
        if res.status == 0:
            out[i] = np.clip(res.x[:m], spec.action_low, spec.action_high)
    return out


def _best_witness(
    spec: SafetySpec, setting: RowSetting, terms: Any, cells: Interval, inherited: Array
) -> tuple[Array, Array]:
    """Per cell, the candidate with the largest row slack, and that slack."""
    centres = cells.mid
    best = np.full(len(centres), -np.inf)
    witness = np.full((len(centres), spec.action_dim), np.nan)
    for u in _candidates(spec, centres, inherited):
        slack = row_slack(terms, setting, u)
        better = slack > best
        best, witness = np.where(better, slack, best), np.where(better[:, None], u, witness)
    todo = np.flatnonzero(best < 0.0)[:LP_WITNESS_MAX]
    if len(todo):
        u = witness.copy()
        u[todo] = _lp_witness(spec, centres[todo])
        sub = Interval(cells.lo[todo], cells.hi[todo])
        slack = np.full(len(centres), -np.inf)
        slack[todo] = row_slack(spec.enclosures.terms(sub), setting, u[todo])  # type: ignore[union-attr]
        better = slack > best
        best, witness = np.where(better, slack, best), np.where(better[:, None], u, witness)
    return witness, best


def _split_dims(
    spec: SafetySpec, setting: RowSetting, cells: Interval, witness: Array, scale: Array
) -> NDArray[np.int64]:
    """The dimension to split each cell along: the least deficit left, ties to the widest.

    The deficit of a half is how far its worst slack (rows or rates) is below zero (none
    when it is empty or proved); the split that leaves the least total deficit wins.
    """
    enc = spec.enclosures
    assert enc is not None
    n = cells.shape[1]
    widths = (cells.hi - cells.lo) / scale
    scores = np.empty((len(witness), n))
    mid = cells.mid
    for d in range(n):
        halves = []
        for low_half in (True, False):
            lo, hi = cells.lo.copy(), cells.hi.copy()
            (hi if low_half else lo)[:, d] = mid[:, d]
            a, _ = assess(spec, enc, setting, Interval(lo, hi), witness)
            worst = np.where(a.empty, 0.0, np.minimum(a.rows, a.rates))
            halves.append(np.minimum(np.nan_to_num(worst, neginf=-1e300), 0.0))
        scores[:, d] = halves[0] + halves[1]  # the deficit left: a half proved has none
    scores = np.where(widths > 0, scores, -np.inf)
    best = scores.max(axis=1, keepdims=True)
    tie = np.isclose(scores, best, rtol=1e-9, atol=1e-12) | ~np.isfinite(best)
    return np.argmax(np.where(tie & (widths > 0), widths, -1.0), axis=1)


def _counterexamples(spec: SafetySpec, xs: Array) -> list[dict[str, Any] | None]:
    """Per state of ``xs``, a concrete counterexample there (infeasible rows, a rate bound)."""
    out: list[dict[str, Any] | None] = [None] * len(xs)
    if not len(xs):
        return out
    bad, source = infeasible_states(spec, xs)
    for i in np.flatnonzero(bad):
        out[i] = {"kind": "infeasible rows", "state": xs[i].tolist(), "rows": source}
    broke, found = rate_violations(spec, xs)
    for i, ce in zip(np.flatnonzero(broke), found, strict=True):
        if out[i] is None:
            out[i] = {"kind": "rate bound broken", **ce}
    return out


def _counterexample(spec: SafetySpec, xs: Array) -> dict[str, Any] | None:
    """The first concrete counterexample among ``xs``, or ``None``."""
    return next((ce for ce in _counterexamples(spec, xs) if ce is not None), None)


def _check_spec(spec: SafetySpec) -> tuple[Array, Array]:
    if spec.enclosures is None:
        raise ConfigurationError(
            "spec.enclosures is None: --prove needs a spec that declares interval enclosures "
            "of its rows (SafetySpec.enclosures; docs/proofs.md lists the specs that do); "
            "without them certify it by sampling (drop --prove)"
        )
    if spec.state_box is None:
        raise ConfigurationError("spec.state_box is None: --prove needs a box of states to cover")
    if any(b.rate_bound is None for b in spec.barriers):
        raise ConfigurationError(
            "a barrier's rate_bound is None: the filter's sampled-data rows need one per barrier"
        )
    return np.asarray(spec.state_box[0]), np.asarray(spec.state_box[1])


class _Tree:
    """The tree under construction: per node a split dimension or a leaf."""

    def __init__(self) -> None:
        self.kind: list[Any] = [None]
        self.children: dict[int, tuple[int, int]] = {}
        self.leaf: dict[int, Leaf] = {}

    def set_leaf(self, node: int, leaf: Leaf) -> None:
        self.kind[node] = leaf.verdict
        self.leaf[node] = leaf

    def split(self, node: int, dim: int) -> tuple[int, int]:
        left, right = len(self.kind), len(self.kind) + 1
        self.kind[node] = dim
        self.kind.extend([None, None])
        self.children[node] = (left, right)
        return left, right


def _split_level(
    tree: _Tree, nodes: Array, cells: Interval, dims: NDArray[np.int64]
) -> tuple[Array, Array, Array]:
    """Split each cell at the midpoint of its dimension: the children's boxes and nodes."""
    new_lo, new_hi, new_nodes = [], [], []
    mid = cells.mid
    for i, node in enumerate(nodes):
        d = int(dims[i])
        left, right = tree.split(int(node), d)
        l_hi, r_lo = cells.hi[i].copy(), cells.lo[i].copy()
        l_hi[d], r_lo[d] = mid[i, d], mid[i, d]
        new_lo += [cells.lo[i], r_lo]
        new_hi += [l_hi, cells.hi[i]]
        new_nodes += [left, right]
    return np.array(new_lo), np.array(new_hi), np.array(new_nodes)


def _close_leaves(
    spec: SafetySpec, tree: _Tree, nodes: Array, cells: Interval, rng: np.random.Generator
) -> None:
    """Cells past the budget: unproved leaves, refuted where a sample is a counterexample."""
    for i, node in enumerate(nodes):
        lo, hi = cells.lo[i], cells.hi[i]
        ce = _counterexample(spec, rng.uniform(lo, hi, size=(LEAF_SAMPLES, lo.shape[0])))
        verdict = "R" if ce is not None else "U"
        tree.set_leaf(int(node), Leaf(lo.tolist(), hi.tolist(), verdict, counterexample=ce))


def prove(
    spec: SafetySpec,
    *,
    max_depth: int = 80,
    max_cells: int = 200_000,
    seed: int = 0,
) -> ProofResult:
    """Branch-and-bound over ``spec.state_box`` (module docstring); a :class:`ProofResult`.

    Raises:
        ConfigurationError: the spec declares no enclosures, no state box or a barrier
            without a rate bound.
        SpecificationError: the enclosures do not hold the spec's own terms at states
            of the box (:func:`~wrappers.prove.assess.check_enclosures`).
    """
    t0 = time.perf_counter()
    box_lo, box_hi = _check_spec(spec)
    enc = spec.enclosures
    assert enc is not None
    setting = row_setting(spec)
    scale = np.where(box_hi > box_lo, box_hi - box_lo, 1.0)
    rng = np.random.default_rng(seed)
    probes = rng.uniform(box_lo, box_hi, size=(ENCLOSURE_PROBES, box_lo.shape[0]))
    check_enclosures(spec, probes)
    tree = _Tree()
    nodes = np.array([0])
    cells = Interval(box_lo[None].copy(), box_hi[None].copy())
    inherited = np.full((1, spec.action_dim), np.nan)
    depth, slacks = 0, [math.inf, math.inf]
    while len(nodes):
        terms = enc.terms(cells)
        witness, _ = _best_witness(spec, setting, terms, cells, inherited)
        a, _ = assess(spec, enc, setting, cells, witness)
        lo, hi = cells.lo, cells.hi
        for i in np.flatnonzero(a.empty):
            tree.set_leaf(int(nodes[i]), Leaf(lo[i].tolist(), hi[i].tolist(), "E"))
        proved = a.proved
        if proved.any():
            slacks = [min(slacks[0], float(a.rows[proved].min())),
                      min(slacks[1], float(a.rates[proved].min()))]  # fmt: skip
        for i in np.flatnonzero(proved):
            leaf = Leaf(lo[i].tolist(), hi[i].tolist(), "P", witness[i].tolist())
            tree.set_leaf(int(nodes[i]), leaf)
        rest = np.flatnonzero(~a.empty & ~proved)
        found = _counterexamples(spec, cells.mid[rest])
        for i, ce in zip(rest, found, strict=True):
            if ce is not None:
                leaf = Leaf(lo[i].tolist(), hi[i].tolist(), "R", counterexample=ce)
                tree.set_leaf(int(nodes[i]), leaf)
        keep = np.array([i for i, ce in zip(rest, found, strict=True) if ce is None], int)
        if not len(keep):
            break
        sub = Interval(lo[keep], hi[keep])
        if depth >= max_depth or len(tree.kind) + 2 * len(keep) > max_cells:
            _close_leaves(spec, tree, nodes[keep], sub, rng)
            break
        dims = _split_dims(spec, setting, sub, witness[keep], scale)
        new_lo, new_hi, nodes = _split_level(tree, nodes[keep], sub, dims)
        cells = Interval(new_lo, new_hi)
        inherited = np.repeat(witness[keep], 2, axis=0)
        depth += 1
    order, leaves = _preorder(tree.kind, tree.children, tree.leaf)
    return ProofResult(
        box=(box_lo.tolist(), box_hi.tolist()), tree=order, leaves=leaves,
        cells=len(tree.kind), depth=depth, seconds=time.perf_counter() - t0,
        enclosures=enc.description, row_slack=slacks[0], rate_slack=slacks[1],
    )  # fmt: skip


def _preorder(
    kind: list[Any], children: dict[int, tuple[int, int]], leaf: dict[int, Leaf]
) -> tuple[str, list[Leaf]]:
    """The tree as a preorder string (a digit per split, a letter per leaf) and its leaves."""
    out, leaves, stack = [], [], [0]
    while stack:
        node = stack.pop()
        k = kind[node]
        if isinstance(k, int):
            out.append(str(k) if k < 10 else f"({k})")
            left, right = children[node]
            stack.extend([right, left])
        else:
            out.append(k)
            leaves.append(leaf[node])
    return "".join(out), leaves
