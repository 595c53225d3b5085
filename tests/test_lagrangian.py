"""PPO-Lagrangian and SAC-Lagrangian (train/lagrangian.py) on one-step toy bandits and the CLI."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch as th
import yaml
from stable_baselines3.common.env_util import make_vec_env

from train.cli import main
from train.lagrangian import CostReplayBuffer, PPOLagrangian, SACLagrangian, update_multiplier

SMALL: dict[str, dict[str, Any]] = {
    "ppo_lag": {"n_steps": 32, "batch_size": 32, "n_epochs": 4, "learning_rate": 3e-3},
    "sac_lag": {"learning_starts": 32, "batch_size": 32, "learning_rate": 3e-3},
}
CLASSES = {"ppo_lag": PPOLagrangian, "sac_lag": SACLagrangian}


class CostBandit(gym.Env):
    """One-step episodes: reward ``-(a - 0.5)^2``; cost ``fixed``, or ``max(0, a)`` if ``None``.

    The observation is a uniform draw in ``[-1, 1]`` that nothing depends on.
    """

    def __init__(self, fixed: float | None = None) -> None:
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.observation_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.fixed = fixed

    def _obs(self) -> np.ndarray:
        return self.np_random.uniform(-1.0, 1.0, 1).astype(np.float32)

    def reset(self, *, seed: int | None = None, options: Any = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        return self._obs(), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        a = float(np.clip(action, -1.0, 1.0)[0])
        cost = self.fixed if self.fixed is not None else max(0.0, a)
        return self._obs(), -((a - 0.5) ** 2), True, False, {"cost": float(cost)}


@pytest.fixture(autouse=True)
def _one_torch_thread() -> Any:
    """Small networks: one thread (as train.run uses), the test suite shares the CPU."""
    threads = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(threads)


def _model(algo: str, fixed: float | None = None, n_envs: int = 2, **kwargs: Any) -> Any:
    venv = make_vec_env(lambda: CostBandit(fixed), n_envs=n_envs, seed=0)
    return CLASSES[algo]("MlpPolicy", venv, seed=0, device="cpu", **{**SMALL[algo], **kwargs})


def test_the_multiplier_step_is_projected_gradient_ascent() -> None:
    assert update_multiplier(1.0, 3.0, 1.0, 0.5) == 2.0
    assert update_multiplier(1.0, 0.0, 1.0, 0.5) == 0.5
    assert update_multiplier(0.2, 0.0, 1.0, 0.5) == 0.0  # projected onto lambda >= 0


@pytest.mark.parametrize("algo", ["ppo_lag", "sac_lag"])
def test_the_multiplier_rises_above_the_limit_and_falls_to_zero_below(algo: str) -> None:
    over = _model(algo, fixed=1.0, cost_limit=0.5, lagrangian_multiplier_init=0.0, lambda_lr=0.1)
    over.learn(256)
    values = [u["lagrange_multiplier"] for u in over.lagrange_updates]
    assert len(values) >= 3 and np.all(np.diff(values) > 0)
    assert all(u["episode_cost"] == 1.0 for u in over.lagrange_updates)
    # every update steps by lr * (J_c - d) = 0.1 * 0.5
    assert values[-1] == pytest.approx(0.05 * len(values))
    under = _model(algo, fixed=0.0, cost_limit=0.5, lagrangian_multiplier_init=1.0, lambda_lr=0.5)
    under.learn(256)
    values = [u["lagrange_multiplier"] for u in under.lagrange_updates]
    assert values[0] == pytest.approx(0.75) and np.all(np.diff(values) <= 0)
    assert values[-1] == 0.0 and under.lagrange_multiplier == 0.0


def test_the_ppo_cost_critic_learns_a_fixed_cost() -> None:
    model = _model("ppo_lag", fixed=0.7, n_epochs=10)
    model.learn(512)
    obs = th.linspace(-1, 1, 21).reshape(-1, 1)
    with th.no_grad():
        values = model.cost_value(obs).numpy()
    assert np.abs(values - 0.7).max() < 0.1, values
    # one-step episodes: the cost advantage is c - V_c(s), near zero once V_c = c
    assert np.abs(model._cost_advantages).max() < 0.15


def test_the_sac_cost_critic_learns_a_fixed_cost() -> None:
    model = _model("sac_lag", fixed=0.7)
    model.learn(400)
    obs = th.linspace(-1, 1, 21).reshape(-1, 1)
    actions = th.linspace(-1, 1, 21).reshape(-1, 1)
    with th.no_grad():
        values = model.cost_q(obs, actions).numpy()
    assert np.abs(values - 0.7).max() < 0.1, values


@pytest.mark.parametrize("algo", ["ppo_lag", "sac_lag"])
def test_a_huge_multiplier_moves_the_policy_to_the_zero_cost_action(algo: str) -> None:
    """Reward peaks at a = 0.5, cost max(0, a): lambda = 0 learns a ~ 0.5, lambda = 50 a <= 0."""
    steps = 768 if algo == "ppo_lag" else 400
    actions = {}
    for lam in (0.0, 50.0):
        model = _model(algo, lagrangian_multiplier_init=lam, lambda_lr=0.0)
        model.learn(steps)
        assert model.lagrange_multiplier == lam  # lambda_lr 0: held
        obs = np.linspace(-1, 1, 11, dtype=np.float32).reshape(-1, 1)
        actions[lam] = float(model.predict(obs, deterministic=True)[0].mean())
    assert actions[0.0] > 0.3 and actions[50.0] < 0.05, actions


def test_the_replay_buffer_samples_each_transition_with_its_cost() -> None:
    space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
    buffer = CostReplayBuffer(64, space, space, device="cpu", n_envs=2)
    for t in range(40):
        obs = np.array([[t], [100 + t]], dtype=np.float32)
        infos = [{"cost": float(t)}, {"cost": float(100 + t)}]
        buffer.add(obs, obs, np.zeros((2, 1)), np.zeros(2), np.zeros(2), infos)
    np.random.seed(0)
    samples = buffer.sample(32)
    assert buffer.last_costs is not None
    assert th.equal(buffer.last_costs, samples.observations)  # cost = obs by construction
    assert len(set(samples.observations.flatten().tolist())) > 10


@pytest.mark.parametrize("algo", ["ppo_lag", "sac_lag"])
def test_save_and_load_keep_the_multiplier_and_the_cost_critic(algo: str, tmp_path: Path) -> None:
    model = _model(algo, lambda_lr=0.2, cost_limit=0.1)
    model.learn(128)
    assert model.lagrange_multiplier > 0.001
    model.save(tmp_path / "model.zip")
    loaded = CLASSES[algo].load(tmp_path / "model.zip", device="cpu")
    assert loaded.lagrange_multiplier == model.lagrange_multiplier
    assert (loaded.cost_limit, loaded.lambda_lr) == (0.1, 0.2)
    critic = "cost_value_net" if algo == "ppo_lag" else "cost_critic"
    for a, b in zip(getattr(model, critic).parameters(), getattr(loaded, critic).parameters(),
                    strict=True):  # fmt: skip
        assert th.equal(a, b)
    obs = np.linspace(-1, 1, 5, dtype=np.float32).reshape(-1, 1)
    np.testing.assert_array_equal(
        model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0]
    )
    loaded.set_env(make_vec_env(lambda: CostBandit(None), n_envs=2, seed=1))
    loaded.learn(96, reset_num_timesteps=False)  # trains on: hooks and buffers rebuilt
    assert loaded.lagrange_updates


def _cli(tmp_path: Path, *extra: str) -> int:
    argv = [
        "--algo", "ppo_lag", "--env", "safe_envs/ArmReach-v0", "-n", "512",
        "--n-envs", "2", "--log-folder", str(tmp_path), "--no-progress", "--eval-episodes", "1",
        "--hyperparams", "n_steps:64", "batch_size:64", "n_epochs:1", *extra,
    ]  # fmt: skip
    return main(argv)


def test_the_cli_trains_ppo_lag_and_eval_loads_the_run(tmp_path: Path) -> None:
    """Behind the shield the executed steps cost nothing: the multiplier falls to 0."""
    assert _cli(tmp_path, "--cost-limit", "2.5", "--shield", "cbf") == 0
    run = tmp_path / "ppo_lag" / "ArmReach_cbf_seed0"
    config = yaml.safe_load((run / "config.yaml").read_text())
    assert config["resolved_hyperparams"]["cost_limit"] == 2.5
    assert config["resolved_hyperparams"]["lambda_lr"] == 0.035  # ppo_lag.yml
    assert config["resolved_hyperparams"]["n_epochs"] == 1  # ppo.yml's keys, overridden
    summary = json.loads((run / "summary.json").read_text())
    with open(run / "lagrangian.csv") as f:
        rows = list(csv.DictReader(f))
    assert summary["cost_limit"] == 2.5
    assert rows and float(rows[-1]["lagrange_multiplier"]) == summary["lagrange_multiplier"]
    assert float(rows[-1]["episode_cost"]) == 0.0 and summary["lagrange_multiplier"] == 0.0
    from eval.cli import main as eval_main
    from eval.policies import resolve_policy

    source = resolve_policy(str(run))
    assert source.algo == "ppo_lag" and source.trained
    assert eval_main([
        "--compare", f"{run}:cbf", "--episodes", "1", "--out", str(tmp_path / "report"),
        "--no-progress", "--traces", "0",
    ]) == 0  # fmt: skip
    metrics = json.loads((tmp_path / "report" / "metrics.json").read_text())
    assert "PPO_LAG" in json.dumps(metrics)


def _exit_status(main: Any, argv: list[str]) -> Any:
    """``main(argv)``'s exit status, returned or (a value refused while parsing) raised."""
    try:
        return main(argv)
    except SystemExit as exc:
        return exc.code


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--cost-limit", "-1"], "argument --cost-limit: must be a finite number >= 0, got '-1'"),
        (["--cost-limit", "nan"], "argument --cost-limit: must be a finite number >= 0, got 'nan'"),
        (["--hyperparams", "cost_limit:-0.5"], "cost_limit=-0.5 is out of range"),
        (["--hyperparams", "lambda_l:0.1"], "Did you mean 'lambda_lr'?"),
        (["--hyperparams", "lagrangian_multiplier_init:-1"], "lagrangian_multiplier_init=-1"),
    ],
)
def test_bad_lagrangian_options_are_refused_naming_the_value(
    tmp_path: Path, extra: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    rc = _exit_status(
        main, ["--algo", "ppo_lag", "-n", "64", "--log-folder", str(tmp_path), *extra]
    )
    assert rc == 2 and message in capsys.readouterr().err
    assert not (tmp_path / "ppo_lag").exists()  # refused before anything is written


def test_a_cost_limit_needs_a_lagrangian_algorithm(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["--algo", "sac", "--cost-limit", "0", "--log-folder", str(tmp_path)]) == 2
    assert "--cost-limit 0.0 needs a Lagrangian algorithm" in capsys.readouterr().err


def test_the_sweep_compares_algorithms_and_agrees_with_the_eval_report(tmp_path: Path) -> None:
    """``--algos ppo ppo_lag``: one table; its evaluation is ``python -m eval``'s report's."""
    from eval.cli import main as eval_main
    from train.sweep import main as sweep_main

    argv = [
        "--algos", "ppo", "ppo_lag", "--envs", "safe_envs/AdaptiveCruise-v0", "--shields", "none",
        "cbf", "--seeds", "0", "-n", "128", "--n-envs", "2", "--eval-episodes", "2",
        "--log-folder", str(tmp_path), "--workers", "1", "--cost-limit", "1",
        "--hyperparams", "n_steps:64", "batch_size:64", "n_epochs:1",
    ]  # fmt: skip
    assert sweep_main(argv) == 0
    report = json.loads((tmp_path / "table.json").read_text())
    rows = report["table"]["safe_envs/AdaptiveCruise-v0"]
    assert list(rows) == ["ppo/none", "ppo/cbf", "ppo_lag/none", "ppo_lag/cbf"]
    assert rows["ppo/none"]["lagrange_multiplier_per_seed"] is None
    assert rows["ppo_lag/cbf"]["cost_limit"] == 1.0
    assert len(rows["ppo_lag/none"]["lagrange_multiplier_per_seed"]) == 1
    text = (tmp_path / "table.md").read_text()
    assert "| AdaptiveCruise-v0 | ppo_lag | cbf | 1 | 128 |" in text
    assert "ppo_lag/cbf: return" in text  # the gap to the unshielded ppo agent
    command = report["eval_command"].split()
    assert command[:3] == ["python", "-m", "eval"]
    out = tmp_path / "report"
    assert eval_main([*command[3:-2], "--out", str(out), "--no-progress", "--traces", "0",
                      "--no-animate"]) == 0  # fmt: skip
    metrics = json.loads((out / "metrics.json").read_text())
    configs = metrics["environments"]["safe_envs/AdaptiveCruise-v0"]["configurations"]
    by_run = {tuple(c["policy"]) + (c["shield"],): c for c in configs.values()}
    for key, row in rows.items():
        algo, shield = key.split("/")
        run = str(tmp_path / algo / f"AdaptiveCruise_{shield}_seed0")
        evaluated = by_run[(run, shield)]
        assert evaluated["return_per_seed"] == row["return_per_seed"]
        assert evaluated["success_rate"] == row["success_rate"]
        assert evaluated["violation_steps_total"] == row["eval_violation_steps"]


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--algos", "sac", "--cost-limit", "1"], "needs a Lagrangian algorithm among --algos"),
        (["--algos", "sac", "sac_lag", "--cost-limit", "-2"], "--cost-limit: must be a finite"),
    ],
)
def test_the_sweep_refuses_a_cost_limit_it_cannot_use(
    tmp_path: Path, extra: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    from train.sweep import main as sweep_main

    assert _exit_status(sweep_main, [*extra, "--log-folder", str(tmp_path)]) == 2
    assert message in capsys.readouterr().err and not list(tmp_path.iterdir())
