"""Proofs of a spec's certificate by interval branch-and-bound, and their checker.

``python -m wrappers.certify --prove`` runs :func:`prove` over the spec's ``state_box``
(the spec must declare :attr:`~safe_envs.spec.SafetySpec.enclosures`);
``--prove --out FILE.json`` writes the proof (:func:`write_proof`) and
``--check FILE.json`` re-verifies it without the search (:func:`check_proof`).
The modules, one concept each: :mod:`~wrappers.prove.rows` (the filter's rows over a
box), :mod:`~wrappers.prove.reach` (the rate bounds over a period),
:mod:`~wrappers.prove.assess` (one cell's verdict), :mod:`~wrappers.prove.search`
(branch-and-bound), :mod:`~wrappers.prove.counterexample` (concrete states where it
fails), :mod:`~wrappers.prove.artifact` (the file and the checker). The interval type
itself is :mod:`safe_envs.intervals` (numpy only: the specs' enclosures use it).
"""

from __future__ import annotations

from wrappers.prove.search import Leaf, ProofResult, prove

__all__ = ["Leaf", "ProofResult", "prove"]
