"""The training CLI: every algorithm on both envs, run folders, safety logging, strict options."""

from __future__ import annotations

import csv
import json
import shutil
from dataclasses import replace
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml

from train.cli import main
from train.config import load_hyperparams
from train.run import ALGOS, RunConfig, finished, run_training

ENVS = ["safe_envs/ArmReach-v0", "safe_envs/AdaptiveCruise-v0"]
SMALL = {
    "ppo": ["n_steps:64", "batch_size:64", "n_epochs:1"],
    "a2c": ["n_steps:8"],
    "sac": ["learning_starts:64", "batch_size:32"],
    "td3": ["learning_starts:64", "batch_size:32"],
    "ddpg": ["learning_starts:64", "batch_size:32"],
    "ppo_lag": ["n_steps:64", "batch_size:64", "n_epochs:1"],
    "sac_lag": ["learning_starts:64", "batch_size:32"],
}


def _train(tmp_path: Path, *extra: str, algo: str = "ppo", env: str = ENVS[0], steps: int = 256):
    argv = [
        "--algo",
        algo,
        "--env",
        env,
        "-n",
        str(steps),
        "--n-envs",
        "2",
        "--log-folder",
        str(tmp_path),
        "--no-progress",
        "--eval-episodes",
        "1",
        "--hyperparams",
        *SMALL[algo],
        *extra,
    ]
    assert main(argv) == 0
    shield = extra[extra.index("--shield") + 1] if "--shield" in extra else "none"
    name = env.split("/")[-1].split("-")[0]
    # <Env>_<shield>_seed0, or <Env>_<shield>_<base>_seed0 for a residual agent (SAC's ArmReach)
    (run,) = [p for p in (tmp_path / algo).glob(f"{name}_{shield}_*seed0") if p.is_dir()]
    return run


def _episodes(run: Path) -> list[dict]:
    with open(run / "episodes.csv") as f:
        return list(csv.DictReader(f))


@pytest.mark.parametrize("env", ENVS, ids=["arm", "cruise"])
@pytest.mark.parametrize("algo", ALGOS)
def test_cli_smoke_every_algo_and_env(tmp_path: Path, algo: str, env: str) -> None:
    shield = ["--shield", "cbf"] if algo in ("ppo", "sac") else []
    run = _train(tmp_path, *shield, algo=algo, env=env)
    for name in (
        "model.zip",
        "config.yaml",
        "args.json",
        "command.txt",
        "episodes.csv",
        "summary.json",
        "progress.json",
    ):
        assert (run / name).exists(), name
    config = yaml.safe_load((run / "config.yaml").read_text())
    assert config["algo"] == algo and config["resolved_hyperparams"]["n_timesteps"] == 256
    assert (run / "command.txt").read_text().startswith("python -m train --algo " + algo)
    summary = json.loads((run / "summary.json").read_text())
    assert summary["n_timesteps"] == 256 and summary["steps_per_s"] > 0
    assert json.loads((run / "args.json").read_text())["env"] == env
    with open(run / "episodes.csv") as f:
        header = next(csv.reader(f))
    assert header[:4] == ["timestep", "env", "return", "length"]
    if config["resolved_hyperparams"]["normalize"]:
        assert (run / "vecnormalize.pkl").exists()


def test_shielded_training_never_violates_while_unshielded_does(tmp_path: Path) -> None:
    """ArmReach's default layout puts the obstacle on the way: an exploring learner hits it."""
    steps = "6000"
    unshielded = _train(tmp_path, steps=int(steps))
    shielded = _train(tmp_path, "--shield", "cbf", steps=int(steps))
    bad = sum(int(r["violation_steps"]) for r in _episodes(unshielded))
    good = sum(int(r["violation_steps"]) for r in _episodes(shielded))
    assert bad > 0 and good == 0
    totals = json.loads((shielded / "summary.json").read_text())["training"]
    assert totals["violation_steps"] == 0 and totals["interventions"] > 0


def test_periodic_evaluation_with_and_without_the_shield(tmp_path: Path) -> None:
    run = _train(tmp_path, "--shield", "cbf", "--eval-freq", "128", "--eval-both")
    with open(run / "evaluations.csv") as f:
        rows = list(csv.DictReader(f))
    assert {r["shielded"] for r in rows} == {"0", "1"}
    final = json.loads((run / "summary.json").read_text())["final_evaluation"]
    assert set(final) == {"shielded", "unshielded"} and final["shielded"]["violation_steps"] == 0


def test_seeds_run_in_parallel_processes(tmp_path: Path) -> None:
    argv = [
        "--algo",
        "ppo",
        "--env",
        ENVS[1],
        "-n",
        "128",
        "--n-envs",
        "1",
        "--log-folder",
        str(tmp_path),
        "--hyperparams",
        *SMALL["ppo"],
        "--seeds",
        "0",
        "1",
        "--eval-episodes",
        "1",
    ]
    assert main(argv) == 0
    for seed in (0, 1):
        assert (tmp_path / "ppo" / f"AdaptiveCruise_none_seed{seed}" / "model.zip").exists()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--n-timestep", "5"], "did you mean --n-timesteps"),
        (["--env-kwargs", "lead_profil:constant"], "Did you mean 'lead_profile'"),
        (["--hyperparams", "learnin_rate:0.1"], "Did you mean 'learning_rate'"),
        (["--shield", "cbff"], "Did you mean 'cbf'"),
        (["--shield", "cbf", "--shield-kwargs", "alpah:2"], "Did you mean 'alpha'"),
        (["--shield", "hj", "--shield-kwargs", "treshold:1"], "Did you mean 'threshold'"),
        (
            ["--algo", "ppo", "--shield", "cbf", "--shield-kwargs", "buffer_action:executed"],
            "off-policy",
        ),
        (["--env", "safe_envs/ArmRech-v0"], "Did you mean 'safe_envs/ArmReach-v0'"),
        (["--env-kwargs", "lead_profile"], "key:value"),
        (["--shield-kwargs", "alpha:2"], "--shield none"),
    ],
)
def test_bad_options_are_errors_with_a_hint(argv, message, capsys) -> None:
    try:
        code = main(argv + ["-n", "64"])
    except SystemExit as exc:  # argparse's own errors
        code = exc.code
    assert code == 2
    assert message in capsys.readouterr().err


def test_executed_action_buffer_stores_the_safe_action() -> None:
    from stable_baselines3.common.vec_env import DummyVecEnv

    from train.buffers import ExecutedActionReplayBuffer

    env = DummyVecEnv([lambda: gym.make(ENVS[1])])
    buf = ExecutedActionReplayBuffer(10, env.observation_space, env.action_space, n_envs=1)
    obs = np.zeros((1, 4), dtype=np.float32)
    info = {"shield": {"safe_action": np.array([-0.25])}}
    buf.add(obs, obs, np.array([[0.9]]), np.zeros(1), np.zeros(1), [info])
    buf.add(obs, obs, np.array([[0.3]]), np.zeros(1), np.zeros(1), [{}])
    np.testing.assert_allclose(buf.actions[:2, 0, 0], [-0.25, 0.3])


def test_executed_action_training_runs(tmp_path: Path) -> None:
    run = _train(
        tmp_path,
        "--shield",
        "cbf",
        "--shield-kwargs",
        "buffer_action:executed",
        "--policy-base",
        "none",
        algo="sac",
        steps=200,
    )
    config = yaml.safe_load((run / "config.yaml").read_text())
    assert config["resolved_hyperparams"]["replay_buffer_class"] == "ExecutedActionReplayBuffer"


def _tiny_sac(tmp_path: Path, **kwargs) -> RunConfig:
    return RunConfig(
        algo="sac",
        env=ENVS[1],
        n_timesteps=300,
        log_folder=str(tmp_path),
        eval_episodes=1,
        hyperparams={"learning_starts": 64, "batch_size": 32},
        **kwargs,
    )


def test_status_lines_while_training(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A status line per check (here: every step), each with the run, steps, return, violations."""
    run_training(_tiny_sac(tmp_path), status_every=1e-9)
    lines = [line for line in capsys.readouterr().out.splitlines() if line]
    assert all(line.startswith("[sac/AdaptiveCruise_none_seed0] ") for line in lines)
    steps = [line for line in lines if "/300 steps" in line]
    assert len(steps) >= 250 and "violation steps so far" in steps[-1]
    assert any("last 1 episodes: return" in line for line in steps)
    assert lines[-1].startswith(
        "[sac/AdaptiveCruise_none_seed0] done: final evaluation (1 episode, reset seed 10000): "
        "unshielded return"
    )  # the run's own evaluation, saying which it is
    run_training(_tiny_sac(tmp_path / "quiet"))
    assert capsys.readouterr().out == ""


def test_a_finished_run_is_recognised_by_its_arguments(tmp_path: Path) -> None:
    cfg = _tiny_sac(tmp_path, command="python -m train ...")
    assert not finished(cfg)
    run_training(cfg)
    assert finished(cfg) and finished(replace(cfg, command="other", progress=True))
    assert not finished(replace(cfg, n_timesteps=301))
    assert not finished(replace(cfg, hyperparams={"learning_starts": 65, "batch_size": 32}))
    # an override equal to the YAML's value is the YAML's run (either way round)
    same = {
        "learning_starts": 64,
        "batch_size": 32,
        "gamma": load_hyperparams("sac", ENVS[1])["gamma"],
    }
    assert finished(replace(cfg, hyperparams=same))
    assert not finished(replace(cfg, hyperparams={**same, "gamma": 0.5}))
    moved = tmp_path / "moved"  # a run folder moved to another log folder is the same run
    shutil.copytree(cfg.run_dir(), replace(cfg, log_folder=str(moved)).run_dir())
    assert finished(replace(cfg, log_folder=str(moved)))
    # a run written before a field was added to RunConfig matches at the field's default
    args = json.loads((cfg.run_dir() / "args.json").read_text())
    del args["device"]
    (cfg.run_dir() / "args.json").write_text(json.dumps(args))
    assert finished(cfg) and not finished(replace(cfg, device="cuda"))
    (cfg.run_dir() / "summary.json").unlink()  # summary.json is written last
    assert not finished(cfg)


@pytest.mark.parametrize("vec_env", ["dummy", "native"])
def test_time_parts_sums_the_env_steps_and_the_forwards_and_restores(
    tmp_path: Path, vec_env: str
) -> None:
    """``train.timing.time_parts`` (what ``benchmarks/train_overhead.py`` attributes
    with) counts time in both parts of a shielded PPO run on either vector env, only
    while active, and puts the patched methods back."""
    from stable_baselines3.common.policies import ActorCriticPolicy
    from stable_baselines3.common.vec_env import DummyVecEnv

    from train.callbacks import SafetyLogger
    from train.timing import PARTS, time_parts
    from train.vec_env import GymnasiumVecEnv

    methods = [
        (DummyVecEnv, "step_wait"),
        (GymnasiumVecEnv, "step_wait"),
        (SafetyLogger, "_on_step"),
        (ActorCriticPolicy, "forward"),
    ]
    before = [cls.__dict__[name] for cls, name in methods]
    cfg = RunConfig(
        algo="ppo",
        env=ENVS[1],
        n_timesteps=128,
        n_envs=2,
        vec_env=vec_env,
        shield="cbf",
        log_folder=str(tmp_path),
        eval_episodes=1,
        hyperparams={"n_steps": 64, "batch_size": 64, "n_epochs": 1},
    )
    with time_parts() as spent:
        assert len(spent) == len(PARTS) and not any(spent)
        run_training(cfg)
        counted = list(spent)
    assert all(ns > 0 for ns in counted), counted
    assert [cls.__dict__[name] for cls, name in methods] == before
    run_training(replace(cfg, log_folder=str(tmp_path / "again")))
    assert spent == counted  # nothing counts once the block is left
