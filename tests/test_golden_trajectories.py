"""Seeded trajectories match the ones recorded in ``tests/golden/trajectories.npz``.

Restructuring the code must not change what any env or shield does: every
case of :mod:`tests.golden.trajectories` (each env unshielded and shielded,
random and nominal actions, certified and edge configurations, native vector
envs) is rolled out again and compared with the recording, bit for bit on the
processor that recorded it. numpy's vectorised ``sin``/``exp`` differ in the
last bit between instruction sets, so on another processor the numbers must
agree to 1e-9 (relative) instead, and every text (info strings, shapes, frame
digests but for the rendered frames) exactly; the cases of
:data:`~tests.golden.trajectories.PROCESSOR_SENSITIVE` compare only their texts
there.

A deliberate change of behaviour re-records the file:
``python -m tests.golden.trajectories``.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from tests.golden import trajectories as golden

_RECORDED = np.load(golden.GOLDEN)
_SAME_MACHINE = json.loads(str(_RECORDED["machine"])) == json.loads(golden.machine())
_CASES = dict(golden.cases())


def test_every_recorded_case_is_still_a_case() -> None:
    recorded = {k.rsplit("/", 1)[0] for k in _RECORDED.files if k != "machine"}
    assert recorded == set(_CASES)


@pytest.mark.parametrize("name", sorted(_CASES))
def test_trajectory_matches_the_recording(name: str) -> None:
    numbers, texts = _CASES[name]()
    want_numbers = _RECORDED[f"{name}/numbers"]
    want_texts = str(_RECORDED[f"{name}/texts"]).split("\n")
    got_texts = texts.split("\n")
    if not _SAME_MACHINE:
        want_texts = [t for t in want_texts if not t.startswith("frame=")]
        got_texts = [t for t in got_texts if not t.startswith("frame=")]
    assert got_texts == want_texts, "the recorded keys, shapes or strings changed"
    assert numbers.shape == want_numbers.shape
    if _SAME_MACHINE:  # bit for bit
        differ = np.flatnonzero(
            (numbers != want_numbers) & ~(np.isnan(numbers) & np.isnan(want_numbers))
        )
        assert differ.size == 0, (
            f"{differ.size} numbers differ, the first at {differ[0]}: "
            f"{numbers[differ[0]]!r} != {want_numbers[differ[0]]!r}"
        )
    elif not name.startswith(golden.PROCESSOR_SENSITIVE):
        np.testing.assert_allclose(numbers, want_numbers, rtol=1e-9, atol=1e-12)
