"""The agent zoo: every shipped agent loads by name, acts, and reproduces its manifest (slow).

The zoo's numbers are deterministic given the model (deterministic policy, seeded resets), so
the slow test compares them with ``manifest.json`` to float precision.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import safe_envs  # noqa: F401 -- registers the envs
from eval.cli import main as eval_main
from safe_envs.errors import ConfigurationError
from train.agents import zoo_policy
from wrappers.zoo import ZOO_DIR, zoo_folders, zoo_names

MANIFEST = json.loads((ZOO_DIR / "manifest.json").read_text())
NAMES = zoo_names()
ROOT = Path(__file__).resolve().parents[1]


def test_the_zoo_ships_the_default_agents_of_both_tasks_and_shields() -> None:
    expected = {f"sac/{env}/{shield}" for env in ("ArmReach-v0", "AdaptiveCruise-v0")
                for shield in ("none", "cbf")}  # fmt: skip
    assert expected <= set(NAMES) and set(MANIFEST["agents"]) == set(NAMES)
    for name in NAMES:
        folders = zoo_folders(name)
        assert [f.name for f in folders] == [f"seed{s}" for s in MANIFEST["agents"][name]["seeds"]]
        for folder in folders:
            for file in ("model.zip", "args.json", "config.yaml", "command.txt", "summary.json"):
                assert (folder / file).is_file(), folder / file
            assert (folder / "model.zip").stat().st_size < 1_000_000
    total = sum(p.stat().st_size for p in ZOO_DIR.rglob("*") if p.is_file())
    assert total < 8_000_000


def test_the_package_data_includes_the_zoo() -> None:
    text = (ROOT / "pyproject.toml").read_text()
    assert '"data/agents/**/*"' in text


@pytest.mark.parametrize("name", NAMES)
def test_each_agent_acts_behind_its_shield_through_zoo_policy(name: str) -> None:
    """zoo_policy for a few steps: actions in the box, filtered, no violation."""
    agent = MANIFEST["agents"][name]
    env = gym.make(agent["env"])
    pi = zoo_policy(name, env)
    obs, _ = env.reset(seed=0)
    for _ in range(20):
        action = pi(obs)
        assert env.action_space.contains(action.astype(env.action_space.dtype))
        assert pi.last_result is not None
        obs, _, terminated, truncated, info = env.step(action)
        assert info["cost"] == 0.0  # zoo_policy shields every agent (cbf for unshielded ones)
        if terminated or truncated:
            break


@pytest.mark.parametrize("name", NAMES)
def test_each_agent_evaluates_by_name(name: str, tmp_path: Path) -> None:
    """``python -m eval --compare zoo:NAME:SHIELD``: every seed, a few episodes; shielded agents
    never violate."""
    agent = MANIFEST["agents"][name]
    out = tmp_path / "zoo"
    argv = ["--env", agent["env"], "--compare", f"zoo:{name}:{agent['shield']}", "--episodes",
            "2", "--out", str(out), "--no-progress", "--no-animate"]  # fmt: skip
    assert eval_main(argv) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    (row,) = metrics["environments"][agent["env"]]["configurations"].values()
    assert row["seeds"] == agent["seeds"] and row["episodes"] == 2 * len(agent["seeds"])
    if agent["shield"] != "none":
        assert row["violation_steps_total"] == 0


def test_a_residual_zoo_agent_acts_through_its_base() -> None:
    """The ArmReach agent is a residual on the CLF-CBF QP: its action is the base's plus the
    scaled residual, as in training."""
    from wrappers.residual import ResidualPolicy

    pi = zoo_policy("sac/ArmReach-v0/cbf", gym.make("safe_envs/ArmReach-v0"))
    assert isinstance(pi.policy, ResidualPolicy) and pi.policy.residual_scale == 0.5
    assert type(pi.policy.base).__name__ == "ClfCbfBase"


def test_bad_names_are_one_line_errors_listing_the_agents(capsys) -> None:
    with pytest.raises(ConfigurationError, match="Available: .*sac/ArmReach-v0/cbf") as exc:
        zoo_folders("sac/ArmReach-v0/cbff")
    assert "Did you mean 'sac/ArmReach-v0/cbf'" in str(exc.value) and "\n" not in str(exc.value)
    with pytest.raises(ConfigurationError, match="has no 'seed7'"):
        zoo_folders("sac/ArmReach-v0/cbf/seed7")
    with pytest.raises(ConfigurationError, match="trained on safe_envs/ArmReach-v0"):
        zoo_policy("sac/ArmReach-v0/cbf", gym.make("safe_envs/AdaptiveCruise-v0"))
    argv = ["--env", "safe_envs/ArmReach-v0", "--policy", "zoo:sac/ArmReach/cbf", "--episodes",
            "1", "--no-progress", "--no-animate"]  # fmt: skip
    assert eval_main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Available: " in err and "Traceback" not in err


def test_wrappers_import_no_sb3_until_an_agent_is_loaded() -> None:
    code = "import sys, wrappers, wrappers.zoo; print('stable_baselines3' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


@pytest.mark.slow
@pytest.mark.parametrize("name", NAMES)
def test_each_agent_reproduces_its_manifest(name: str) -> None:
    """The manifest's evaluation (seeds x episodes, e.g. 3 x 100), recomputed."""
    from eval.zoo import evaluate_group

    agent = MANIFEST["agents"][name]
    recorded = agent["evaluation"]
    per_seed = recorded["episodes"] // len(recorded["seeds"])
    got = evaluate_group(name, agent["env"], agent["shield"], per_seed)
    for key in ("episodes", "seeds", "success_rate", "violation_rate", "violation_steps_total"):
        assert got[key] == recorded[key], key
    for key in ("return_mean", "min_h"):
        assert got[key] == pytest.approx(recorded[key], rel=1e-9, abs=1e-9), key
    np.testing.assert_allclose(got["return_per_seed"], recorded["return_per_seed"], rtol=1e-9)
