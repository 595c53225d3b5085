r"""The proof as a file, and the checker that re-verifies it without the branch-and-bound.

:func:`write_proof` writes a JSON file: the spec it is about (the env id and its
``gym.make`` arguments, and the numbers the claim depends on: the state box, ``dt``,
``alpha``, the action and disturbance boxes, the barriers' names), the tree of splits
in preorder (a digit: the cell is split at the midpoint of that dimension, its lower
half first; a letter: a leaf, ``P`` proved, ``E`` empty, ``U`` unproved, ``R``
refuted) and the leaves in the same order, each with its box, its verdict and its
witness action (or counterexample).

:func:`check_proof` trusts none of the search:

1. **cover**: it walks the tree from the state box, halving each cell at the midpoint
   of the recorded dimension (the two closed halves cover their parent), and requires
   each leaf's recorded box to be the box it reaches, to the bit, the tree used up
   exactly: the leaves tile the state box;
2. **leaves**: every empty leaf again has some barrier provably negative, every proved
   leaf's witness lies in the action box and again meets every row over the whole leaf
   and the rate check passes (:func:`~wrappers.prove.assess.assess`: interval evaluation
   of the spec's enclosures, one batch, no splitting);
3. **spec**: the spec it rebuilds (or is given) has the recorded numbers.

The claim holds when every leaf is proved or empty and every check passes.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from safe_envs.errors import ConfigurationError
from safe_envs.intervals import Interval
from safe_envs.spec import SafetySpec
from wrappers.prove.assess import assess, check_enclosures
from wrappers.prove.rows import row_setting
from wrappers.prove.search import VERDICTS, Leaf, ProofResult

__all__ = ["CheckResult", "check_proof", "read_proof", "spec_record", "write_proof"]

FORMAT = "safe-envs interval proof, version 1"
_NAMES = {v: k for k, v in VERDICTS.items()}


def spec_record(spec: SafetySpec) -> dict[str, Any]:
    """The numbers of ``spec`` a proof depends on (compared by the checker, exactly)."""
    d = spec.disturbance
    return {
        "state_box": [np.asarray(b).tolist() for b in spec.state_box or ()],
        "state_names": list(spec.state_names),
        "dt": spec.dt,
        "alpha": spec.alpha,
        "action_low": spec.action_low.tolist(),
        "action_high": spec.action_high.tolist(),
        "disturbance": None if d is None else [d.low.tolist(), d.high.tolist()],
        "barriers": [b.name for b in spec.barriers],
    }


def write_proof(
    result: ProofResult,
    spec: SafetySpec,
    path: str | Path,
    *,
    env_id: str | None = None,
    env_kwargs: dict[str, Any] | None = None,
    parameters: bool = False,
) -> Path:
    """Write ``result`` for ``spec`` (built by ``env_id`` with ``env_kwargs``) to ``path``.

    ``parameters``: ``spec`` is the env's ``parametric_safety()`` (the checker rebuilds that).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    leaves = []
    for f in result.leaves:
        entry: dict[str, Any] = {"box": [f.lo, f.hi], "verdict": VERDICTS[f.verdict]}
        if f.witness is not None:
            entry["witness"] = f.witness
        if f.counterexample is not None:
            entry["counterexample"] = f.counterexample
        leaves.append(entry)
    doc = {
        "format": FORMAT,
        "env": env_id,
        "env_kwargs": dict(env_kwargs or {}),
        "parameters": parameters,
        "spec": spec_record(spec),
        "enclosures": result.enclosures,
        "figures": {
            "cells": result.cells,
            "depth": result.depth,
            "seconds": round(result.seconds, 3),
            "volume_proved": result.volume_proved,
            "row_slack": result.row_slack,
            "rate_slack": result.rate_slack,
        },  # fmt: skip
        "tree": result.tree,
        "leaves": leaves,
    }
    path.write_text(json.dumps(doc, separators=(",", ":")) + "\n")
    return path


def read_proof(path: str | Path) -> dict[str, Any]:
    """The proof file at ``path`` as a dict.

    Raises:
        ConfigurationError: no such file, or not a proof this checker reads.
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigurationError(
            f"--check: no file {str(path)!r}; allowed: a proof written by "
            "python -m wrappers.certify --prove --out FILE.json"
        )
    try:
        doc = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise ConfigurationError(
            f"--check: {str(path)!r} is not JSON ({error}); allowed: a proof written by --prove "
            "--out"
        ) from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise ConfigurationError(
            f"--check: {str(path)!r} is not a proof of format {FORMAT!r}; allowed: a proof "
            "written by --prove --out"
        )
    kinds = {"spec": dict, "tree": str, "leaves": list, "env_kwargs": dict}
    bad = [k for k, kind in kinds.items() if not isinstance(doc.get(k), kind)]
    if bad or not isinstance(doc["spec"].get("state_box"), list):
        raise ConfigurationError(
            f"--check: {str(path)!r} lacks {', '.join(bad) or 'spec.state_box'} (or has the "
            "wrong kind); allowed: a proof written by --prove --out, unedited"
        )
    return doc


@dataclass
class CheckResult:
    """What :func:`check_proof` found."""

    leaves: int = 0
    proved: int = 0
    empty: int = 0
    open: int = 0
    problems: list[str] = field(default_factory=list)

    @property
    def passed(self) -> bool:
        """Every leaf re-verified proved or empty, the cover and the spec checked."""
        return not self.problems and self.open == 0

    def summary(self) -> str:
        """One line of counts, then one per problem, then the verdict."""
        lines = [
            f"{self.leaves} leaves tile the state box: {self.proved} proved, {self.empty} "
            f"empty, {self.open} unproved or refuted (re-verified by interval evaluation)"
        ]
        lines += [f"FAIL: {p}" for p in self.problems[:10]]
        lines.append("CHECKED" if self.passed else "NOT CHECKED")
        return "\n".join(lines)


def _walk(tree: str, lo: list[float], hi: list[float]) -> list[tuple[list[float], list[float]]]:
    """The leaf boxes the preorder ``tree`` reaches from ``[lo, hi]`` (the cover check)."""
    boxes: list[tuple[list[float], list[float]]] = []
    stack = [(np.array(lo), np.array(hi))]
    i = 0
    while i < len(tree):
        if not stack:
            raise ValueError(f"the tree has tokens left after its last leaf (at {i})")
        low, high = stack.pop()
        token = tree[i]
        i += 1
        if token in VERDICTS:
            boxes.append((low.tolist(), high.tolist()))
            continue
        if token == "(":
            end = tree.index(")", i)
            token, i = tree[i:end], end + 1
        d = int(token)
        at = float(np.clip(0.5 * low[d] + 0.5 * high[d], low[d], high[d]))
        if not low[d] < at < high[d]:
            raise ValueError(f"a split of dimension {d} at {at!r} does not halve its cell")
        l_hi, r_lo = high.copy(), low.copy()
        l_hi[d], r_lo[d] = at, at
        stack.extend([(r_lo, high), (low, l_hi)])
    if stack:
        raise ValueError("the tree ends before every cell has a leaf")
    return boxes


def _leaves(doc: dict[str, Any]) -> list[Leaf]:
    """The file's leaves (a malformed one is a one-line error naming it)."""
    out = []
    for k, e in enumerate(doc["leaves"]):
        try:
            lo, hi = (list(map(float, b)) for b in e["box"])
            leaf = Leaf(lo, hi, _NAMES[e["verdict"]], e.get("witness"), e.get("counterexample"))
        except (KeyError, TypeError, ValueError):
            raise ConfigurationError(
                f"--check: leaf {k} is malformed ({str(e)[:80]}); allowed: a leaf with a box "
                f"[lo, hi] and a verdict in {sorted(_NAMES)}"
            ) from None
        out.append(leaf)
    return out


def _spec_of(doc: dict[str, Any]) -> SafetySpec:
    from wrappers.prove.specs import env_spec

    if not doc.get("env"):
        raise ConfigurationError(
            "--check: the proof names no env; allowed: a proof of an env's spec, or "
            "check_proof(path, spec=...) with the user's spec"
        )
    return env_spec(doc["env"], doc.get("env_kwargs", {}), bool(doc.get("parameters")))


def check_proof(path: str | Path, spec: SafetySpec | None = None) -> CheckResult:
    """Re-verify the proof at ``path`` (module docstring), for ``spec`` or its env's.

    Raises:
        ConfigurationError: no such file, not a proof, or a spec without enclosures.
        SpecificationError: the spec's enclosures do not hold its own terms.
    """
    doc = read_proof(path)
    spec = spec if spec is not None else _spec_of(doc)
    if spec.enclosures is None:
        raise ConfigurationError("spec.enclosures is None: the checker needs the enclosures")
    out = CheckResult()
    record = spec_record(spec)
    for key, want in doc["spec"].items():
        if record.get(key) != want:
            out.problems.append(f"the spec's {key} is {record.get(key)}, the proof's {want}")
    leaves = _leaves(doc)
    out.leaves = len(leaves)
    try:
        boxes = _walk(doc["tree"], *doc["spec"]["state_box"])
    except (ValueError, IndexError) as error:
        out.problems.append(f"cover: {error}")
        return out
    if len(boxes) != len(leaves):
        out.problems.append(f"cover: the tree has {len(boxes)} leaves, the file {len(leaves)}")
        return out
    for k, (box, leaf) in enumerate(zip(boxes, leaves, strict=True)):
        if box != (leaf.lo, leaf.hi):
            out.problems.append(f"cover: leaf {k} records {leaf.lo, leaf.hi}, the tree gives {box}")
    centres = np.array([np.clip(0.5 * (np.array(f.lo) + np.array(f.hi)), f.lo, f.hi)
                        for f in leaves[:: max(1, len(leaves) // 64)]])  # fmt: skip
    check_enclosures(spec, centres)
    _verify_leaves(spec, leaves, out)
    return out


def _verify_leaves(spec: SafetySpec, leaves: list[Leaf], out: CheckResult) -> None:
    """Re-verify every proved and empty leaf in one batch (no splitting)."""
    claimed = [f for f in leaves if f.verdict in "PE"]
    out.open = len(leaves) - len(claimed)
    if not claimed:
        return
    m = spec.action_dim
    witness = np.array(
        [f.witness if f.witness is not None else [math.nan] * m for f in claimed], dtype=float
    ).reshape(len(claimed), m)
    cells = Interval(np.array([f.lo for f in claimed]), np.array([f.hi for f in claimed]))
    enc = spec.enclosures
    assert enc is not None
    a, _ = assess(spec, enc, row_setting(spec), cells, witness)
    in_box = np.all((spec.action_low <= witness) & (witness <= spec.action_high), axis=1)
    for k, f in enumerate(claimed):
        if f.verdict == "E" and not a.empty[k]:
            out.problems.append(f"leaf {f.lo, f.hi}: recorded empty, no barrier provably < 0")
        elif f.verdict == "P" and not (a.proved[k] and in_box[k]):
            out.problems.append(
                f"leaf {f.lo, f.hi}: witness {f.witness} not proved (rows {a.rows[k]:.3g}, "
                f"rates {a.rates[k]:.3g}, in the action box: {bool(in_box[k])})"
            )
    out.proved = sum(f.verdict == "P" for f in claimed)
    out.empty = len(claimed) - out.proved
