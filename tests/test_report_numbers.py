"""Every number of a report is explained where it is printed.

The report and the console summary say what success means (the env's own words), why a
shielded return differs from the unshielded one where it does (the env's note), and what
an intervention is: a correction above a threshold relative to the action box, with the
size of the corrections beside the rate; a configuration without a shield prints ``-``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest

from eval import report
from eval.cli import print_summary
from eval.metrics import INTERVENTION_FACTOR, Episode, intervention_threshold, summarize
from eval.policies import resolve_policy
from eval.runner import Configuration, run_configuration
from eval.tables import return_notes, tables

ACC = "safe_envs/AdaptiveCruise-v0"


def _step(proposed: list[float], safe: list[float], changed: bool = True) -> dict:
    shield = {
        "intervened": changed,
        "correction_norm": float(np.linalg.norm(np.subtract(safe, proposed))),
        "feasible": True,
        "fallback_used": False,
        "proposed_action": np.array(proposed),
        "safe_action": np.array(safe),
    }
    return {"cost": 0.0, "min_constraint": 1.0, "shield": shield}


def test_an_intervention_is_a_correction_above_the_threshold_of_the_box() -> None:
    """The issue: AdaptiveCruise's shield 'intervened' on 97 % of steps, and nothing said
    whether those were real corrections or rounding-level trims."""
    from wrappers.qp import ROW_TOL

    assert intervention_threshold() == INTERVENTION_FACTOR * ROW_TOL == pytest.approx(1e-6)
    ep = Episode(run_seed=0, episode_seed=0, action_width=np.array([2.0, 20.0]))
    for proposed, safe, changed in (
        ([0.5, 1.0], [0.5, 1.0], False),  # untouched
        ([0.5, 1.0], [0.5 + 1e-9, 1.0], True),  # a trim: 5e-10 of the width, below 1e-6
        ([0.5, 1.0], [0.3, 1.0], True),  # 10 % of the first side
        ([0.5, 1.0], [0.5, -3.0], True),  # 20 % of the second
        ([math.nan, 1.0], [0.0, 1.0], True),  # a non-finite proposal replaced: no size
    ):
        ep.record(1.0, _step(proposed, safe, changed))
    assert ep.interventions == 3 and ep.changed_steps == 4
    assert ep.corrections == pytest.approx([0.1, 0.2])
    s = summarize([ep])
    assert s["shielded"] and s["intervention_rate"] == 3 / 5 and s["changed_rate"] == 4 / 5
    assert s["correction_p50"] == pytest.approx(0.15)
    assert s["correction_p95"] == pytest.approx(0.195)
    row = [line for line in tables({"x": s}) if line.startswith("| x |")][1]  # the shield table
    assert "| 60.0% | 15.0% / 19.5% | 80.0% |" in row


def test_a_configuration_without_a_shield_prints_a_dash() -> None:
    """The issue: the CLF-CBF QP rows printed 'interv. 0.0%' although they run no shield."""
    ep = Episode(run_seed=0, episode_seed=0)
    ep.record(1.0, {"cost": 0.0, "min_constraint": 1.0})
    s = summarize([ep])
    assert not s["shielded"]
    rows = [line for line in tables({"CLF-CBF QP": s}) if line.startswith("| CLF-CBF QP |")]
    assert rows[1].startswith("| CLF-CBF QP | - | - | - | - | - | - |")


def _result(label: str, shield: str, note: str | None = "why") -> SimpleNamespace:
    policy = SimpleNamespace(name="nominal", path=None, seed=None)
    config = SimpleNamespace(label=label, shield=shield, policies=[policy])
    return SimpleNamespace(config=config, return_note=note, success_definition=None)


def _summary(mean: float, std: float, episodes: int = 4) -> dict:
    nan = math.nan
    return {"return_mean": mean, "return_std": std, "episodes": episodes, "seeds": [0],
            "return_iqm": mean, "return_iqm_ci95": [nan, nan]}  # fmt: skip


def test_a_return_note_is_printed_only_where_the_intervals_part() -> None:
    results = [_result("plain", "none"), _result("shielded", "cbf")]
    apart = {"plain": _summary(-570.0, 10.0), "shielded": _summary(-1704.0, 10.0)}
    (line,) = return_notes(results, apart)
    assert line.startswith("shielded: return -1704.00 [") and "for plain" in line
    assert line.endswith(": why")
    overlapping = {"plain": _summary(-570.0, 400.0), "shielded": _summary(-900.0, 400.0)}
    assert return_notes(results, overlapping) == []
    results[1].return_note = None
    assert "declares no note" in return_notes(results, apart)[0]


@pytest.fixture(scope="module")
def cruise() -> list:
    """Two episodes of the nominal controller alone and shielded, and of the CLF-CBF QP."""
    nominal, qp = resolve_policy("nominal"), resolve_policy("clf_cbf")
    configs = [
        Configuration("nominal + no shield", ACC, [nominal], "none"),
        Configuration("nominal + CBF shield", ACC, [nominal], "cbf"),
        Configuration("CLF-CBF QP", ACC, [qp], "none"),
    ]
    return [run_configuration(c, [0], 2) for c in configs]


def _declared(name: str, *args: str) -> str:
    env = gym.make(ACC)
    env.reset(seed=0)
    text = getattr(env.unwrapped, name)(*args)
    env.close()
    return text


def test_the_report_explains_success_the_return_and_the_interventions(
    cruise, tmp_path: Path
) -> None:
    """The issue: AdaptiveCruise's best-return agents showed 0 % success, the definition only in
    the env's docstring; the shielded returns differed without a word."""
    metrics = report.write_report(cruise, tmp_path, "test", [0], 2, animate=False)
    text = (tmp_path / "report.md").read_text()
    success, note = _declared("success_definition"), _declared("shield_return_note", "nominal")
    assert f"**Success**: {success}." in text
    assert "**Why the shield changes the return**" in text
    assert "- nominal + CBF shield: return " in text and f"{note}." in text
    assert "1e-06 of the action box's width" in text and "any change" in text
    assert "| CLF-CBF QP | - | - | - | - | - |" in text
    entry = json.loads((tmp_path / "metrics.json").read_text())["environments"][ACC]
    assert entry["success_definition"] == success
    assert len(entry["return_notes"]) == 1 and note in entry["return_notes"][0]
    shielded = metrics["environments"][ACC]["configurations"]["nominal + CBF shield"]
    assert shielded["intervention_rate"] > 0.5 and shielded["correction_p50"] > 0.01


def test_the_console_summary_explains_its_numbers(cruise, capsys) -> None:
    print_summary(cruise)
    out = capsys.readouterr().out
    qp = next(line for line in out.splitlines() if "CLF-CBF QP" in line)
    assert qp.split()[-2:] == ["-", "m"] and " - " in qp  # no shield: no interventions
    assert f"success, AdaptiveCruise-v0: {_declared('success_definition')}" in out
    assert "return, AdaptiveCruise-v0, nominal + CBF shield: return" in out
    assert "interv.: An intervention is a step" in out
