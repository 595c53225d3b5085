"""Residual agents on a base controller, and potential-based shaping.

The residual wrapper composes ``u = clip(u_base + s half a)`` and sits outside
the shield, so the plant only ever receives the shield's action; a run folder
trained with a base is evaluated through the same composition; the shaping is
exactly ``gamma Phi(x') - Phi(x)`` with ``Phi = -w V``.
"""

from __future__ import annotations

import copy
import doctest
import json
import pickle
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import safe_envs  # noqa: F401 -- registers the envs
import wrappers.residual
import wrappers.shaping
from safe_envs.errors import ConfigurationError
from tests.toy import EchoEnv
from train.cli import main as train_main
from wrappers import CBFSafetyWrapper
from wrappers.residual import (
    ResidualPolicy,
    ResidualPolicyWrapper,
    make_policy_base,
    residual_action,
)
from wrappers.shaping import PotentialShapingWrapper

ARM = "safe_envs/ArmReach-v0"
ACC = "safe_envs/AdaptiveCruise-v0"


# ---------------------------------------------------------------------- the composition
def test_residual_action_is_the_base_plus_the_scaled_residual_clipped_to_the_box() -> None:
    low, high = np.array([-1.0, 0.0]), np.array([1.0, 4.0])  # half-widths 1 and 2
    base = np.array([0.2, 1.0])
    np.testing.assert_array_equal(residual_action(base, np.zeros(2), 0.5, low, high), base)
    np.testing.assert_allclose(
        residual_action(base, np.array([0.5, -0.5]), 0.5, low, high), [0.45, 0.5]
    )
    np.testing.assert_array_equal(
        residual_action(base, np.array([1.0, -1.0]), 2.0, low, high), [1.0, 0.0]
    )
    assert np.isnan(residual_action(base, np.array([np.nan, 0.0]), 0.5, low, high)[0])


def _echo(base, scale: float = 1.0, shield: bool = True) -> ResidualPolicyWrapper:
    env: gym.Env = EchoEnv(noise=0.2)
    if shield:
        env = CBFSafetyWrapper(env, report_solve_time=False)
    return ResidualPolicyWrapper(env, base, scale)


def test_the_plant_receives_only_the_shields_actions() -> None:
    """A base that drives into the wall and random residuals: every received action is the
    shield's, none crosses the wall, and the shield corrected some."""
    env = _echo(lambda obs: np.ones(1), scale=2.0)
    plant: EchoEnv = env.unwrapped  # type: ignore[assignment]
    rng = np.random.default_rng(0)
    safe, intervened = [], 0
    for episode in range(5):
        env.reset(seed=episode)
        for _ in range(40):
            a = rng.uniform(-1, 1, 1)
            _, _, _, _, info = env.step(a)
            np.testing.assert_array_equal(
                info["residual"]["action"], np.clip(1.0 + 2.0 * a, -1.0, 1.0)
            )
            assert info["shield"]["proposed_action"] == pytest.approx(info["residual"]["action"])
            safe.append(info["shield"]["safe_action"])
            intervened += info["shield"]["intervened"]
            assert info["cost"] == 0.0
    assert len(plant.received) == len(safe)
    for got, want in zip(plant.received, safe, strict=True):
        np.testing.assert_array_equal(got, want)
    assert intervened > 0


def test_the_residual_penalty_charges_c_times_the_squared_residual() -> None:
    plain = _echo(lambda obs: np.full(1, 0.3), scale=0.5)
    charged = ResidualPolicyWrapper(
        CBFSafetyWrapper(EchoEnv(noise=0.2), report_solve_time=False),
        lambda obs: np.full(1, 0.3),
        0.5,
        residual_penalty=0.25,
    )
    plain.reset(seed=1)
    charged.reset(seed=1)
    for a in (0.9, -0.4, 0.0, 1.0):
        r = plain.step(np.array([a]))[1]
        assert charged.step(np.array([a]))[1] == pytest.approx(r - 0.25 * a * a, abs=1e-15)
    with pytest.raises(ConfigurationError, match=r"residual_penalty=-1 is out of range"):
        ResidualPolicyWrapper(gym.make(ACC), residual_penalty=-1)


def test_a_non_finite_residual_reaches_the_plant_as_the_backup() -> None:
    env = _echo(lambda obs: np.zeros(1))
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([np.nan]))
    assert info["shield"]["fallback_used"]
    np.testing.assert_array_equal(env.unwrapped.received[-1], [-1.0])  # type: ignore[attr-defined]


def test_the_shield_refuses_a_residual_wrapper_between_it_and_the_plant() -> None:
    inner = ResidualPolicyWrapper(gym.make(ARM), "nominal")
    with pytest.raises(ConfigurationError, match="ResidualPolicyWrapper sits between"):
        CBFSafetyWrapper(inner)


def test_zero_residual_is_the_nominal_controller_behind_the_shield() -> None:
    env = ResidualPolicyWrapper(CBFSafetyWrapper(gym.make(ARM), report_solve_time=False))
    ref = CBFSafetyWrapper(gym.make(ARM), report_solve_time=False)
    nominal = ref.unwrapped.nominal_policy()  # type: ignore[attr-defined]
    obs, _ = env.reset(seed=3)
    ref_obs, _ = ref.reset(seed=3)
    for _ in range(50):
        obs, r, *_ = env.step(np.zeros(3))
        ref_obs, ref_r, *_ = ref.step(nominal(ref_obs))
        np.testing.assert_array_equal(obs, ref_obs)
        assert r == ref_r


def test_the_clf_cbf_base_is_the_evaluators_clf_cbf_policy() -> None:
    from eval.policies import resolve_policy

    env = gym.make(ARM)
    base = make_policy_base(env, "clf_cbf")
    builtin = resolve_policy("clf_cbf").bind(env)
    obs, _ = env.reset(seed=1)
    for _ in range(10):
        u = base(obs)
        np.testing.assert_array_equal(u, builtin(obs))
        obs, *_ = env.step(u)


def test_pickling_keeps_the_trajectory() -> None:
    env = ResidualPolicyWrapper(
        CBFSafetyWrapper(gym.make(ARM), report_solve_time=False), "clf_cbf", 0.3
    )
    env.reset(seed=5)
    env.step(np.full(3, 0.2))
    clone = pickle.loads(pickle.dumps(env))
    twin = copy.deepcopy(env)
    for _ in range(5):
        a = np.array([0.5, -0.5, 0.1])
        out = env.step(a)
        for other in (clone, twin):
            got = other.step(a)
            np.testing.assert_array_equal(got[0], out[0])
            assert got[1] == out[1]


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"residual_scale": 0.0}, r"residual_scale=0.0 is out of range; allowed: \(0.0, 2.0\]"),
        ({"residual_scale": 2.5}, r"residual_scale=2.5 is out of range"),
        ({"residual_scale": float("nan")}, "residual_scale"),
        ({"base": "nominl"}, "Did you mean 'nominal'"),
        ({"base": 3}, "callable obs -> action"),
    ],
)
def test_bad_arguments_are_clear_errors(kwargs, message) -> None:
    with pytest.raises(ConfigurationError, match=message):
        ResidualPolicyWrapper(gym.make(ACC), **kwargs)


def test_an_env_without_a_nominal_controller_or_a_box_is_refused() -> None:
    with pytest.raises(ConfigurationError, match="nominal controller"):
        ResidualPolicyWrapper(EchoEnv(), "nominal")
    with pytest.raises(ConfigurationError, match="Box action space, got Discrete"):
        ResidualPolicyWrapper(gym.make("CartPole-v1"), lambda obs: 0)


def test_step_before_reset_is_an_error() -> None:
    with pytest.raises(RuntimeError, match="reset"):
        _echo(lambda obs: np.zeros(1)).step(np.zeros(1))


def test_the_residual_policy_gives_the_wrappers_actions() -> None:
    """Deployment (ResidualPolicy) and training (the wrapper) compose identically."""

    def agent(obs: np.ndarray) -> np.ndarray:
        return np.tanh(obs[:3] * 2.0 - obs[3:6])

    wrapped = ResidualPolicyWrapper(CBFSafetyWrapper(gym.make(ARM)), "nominal", 0.7)
    plain = CBFSafetyWrapper(gym.make(ARM))
    policy = ResidualPolicy(agent, make_policy_base(plain, "nominal"), 0.7, plain.action_space)
    obs, _ = wrapped.reset(seed=2)
    plain_obs, _ = plain.reset(seed=2)
    for _ in range(30):
        obs, *_, info = wrapped.step(agent(obs))
        plain_obs, *_, plain_info = plain.step(policy(plain_obs))
        np.testing.assert_array_equal(obs, plain_obs)
        np.testing.assert_array_equal(
            info["shield"]["safe_action"], plain_info["shield"]["safe_action"]
        )


# ---------------------------------------------------------------------- training and evaluation
def _train(tmp_path: Path, *extra: str, env: str = ARM) -> Path:
    argv = ["--env", env, "--shield", "cbf", "-n", "300", "--log-folder", str(tmp_path),
            "--no-progress", "--eval-episodes", "1",
            "--hyperparams", "learning_starts:100", "batch_size:32", *extra]  # fmt: skip
    assert train_main(argv) == 0
    base = extra[extra.index("--policy-base") + 1] if "--policy-base" in extra else "none"
    tag = f"_{base}" if base != "none" else ""
    return tmp_path / "sac" / f"{env.split('/')[-1].split('-')[0]}_cbf{tag}_seed0"


def test_a_trained_residual_agent_is_evaluated_as_trained(tmp_path: Path) -> None:
    from eval.cli import main as eval_main
    from eval.policies import resolve_policy
    from train.run import wrap_env

    run = _train(tmp_path, "--policy-base", "nominal", "--residual-scale", "0.8")
    args = json.loads((run / "args.json").read_text())
    assert (args["policy_base"], args["residual_scale"]) == ("nominal", 0.8)
    source = resolve_policy(str(run))
    assert source.label == "SAC (trained with cbf, residual on nominal)"
    # the training env (the run's wrappers) and the evaluator's bound policy, same episode
    train_env = wrap_env(gym.make(ARM), "cbf", policy_base="nominal", residual_scale=0.8)
    eval_env = CBFSafetyWrapper(gym.make(ARM))
    act = source.bind(eval_env)
    obs, _ = train_env.reset(seed=7)
    eval_obs, _ = eval_env.reset(seed=7)
    model = source.agent.model
    residuals = []
    for _ in range(20):
        residuals.append(model.predict(obs, deterministic=True)[0])
        obs, *_, info = train_env.step(residuals[-1])
        eval_obs, *_, eval_info = eval_env.step(act(eval_obs))
        np.testing.assert_array_equal(
            info["shield"]["safe_action"], eval_info["shield"]["safe_action"]
        )
    assert np.abs(residuals).max() > 1e-3  # the agent moved off its base: the check has teeth
    out = tmp_path / "report"
    argv = ["--policy", str(run), "--shield", "cbf", "--episodes", "2", "--out", str(out),
            "--no-progress", "--no-animate"]  # fmt: skip
    assert eval_main(argv) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    configs = metrics["environments"][ARM]["configurations"]
    assert list(configs) == ["SAC (trained with cbf, residual on nominal) + CBF shield"]


@pytest.mark.parametrize("algo", ["sac", "td3", "ddpg", "ppo", "a2c"])
def test_a_residual_agent_starts_as_its_base(algo: str) -> None:
    from train.run import algo_class, start_residual_at_zero

    env = ResidualPolicyWrapper(gym.make(ACC), "nominal")
    model = algo_class(algo)("MlpPolicy", env, seed=0, device="cpu")
    obs = np.random.default_rng(0).normal(size=(8, 4)).astype(np.float32)
    assert np.abs(model.predict(obs, deterministic=True)[0]).max() > 1e-3
    start_residual_at_zero(model)
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0], 0.0)
    if algo in ("td3", "ddpg"):
        target = model.policy.actor_target(model.policy.obs_to_tensor(obs)[0])
        np.testing.assert_array_equal(target.detach().numpy(), 0.0)


def test_sacs_defaults_are_a_residual_on_the_clf_cbf_qp_for_armreach() -> None:
    """sac.yml: ArmReach's default agent is the residual of README "Residual agents"; the
    cruise agent acts alone (it learns its task without a base)."""
    from train.run import RunConfig

    arm = RunConfig(algo="sac", env=ARM).learning()
    assert (arm["policy_base"], arm["residual_scale"], arm["residual_penalty"]) == (
        "clf_cbf",
        0.5,
        0.5,
    )
    assert RunConfig(algo="sac", env=ACC).learning()["policy_base"] == "none"
    assert RunConfig(algo="sac", env=ARM, policy_base="none").run_dir().name == (
        "ArmReach_none_seed0"
    )
    assert RunConfig(algo="sac", env=ARM).run_dir().name == "ArmReach_none_clf_cbf_seed0"


def test_run_folders_record_the_base_and_keep_bases_apart(tmp_path: Path) -> None:
    plain = _train(tmp_path, "--policy-base", "none")
    # the first extra joins --hyperparams
    extra = ["residual_warmup:5000", "--policy-base", "clf_cbf", "--shaping-weight", "0.1"]
    residual = _train(tmp_path, *extra, env=ACC)
    assert json.loads((plain / "args.json").read_text())["policy_base"] == "none"
    args = json.loads((residual / "args.json").read_text())
    assert (args["policy_base"], args["residual_scale"], args["shaping_weight"]) == (
        "clf_cbf",
        0.5,
        0.1,
    )
    assert args["residual_warmup"] == 5000
    assert args["residual_penalty"] == 0.5  # sac.yml's default entry
    summary = json.loads((residual / "summary.json").read_text())
    assert summary["training"]["violation_steps"] == 0
    # held at zero through the whole (shorter) run: the agent is still its base
    from eval.policies import resolve_policy

    model = resolve_policy(str(residual)).agent.model
    obs = np.random.default_rng(1).normal(size=(16, 4)).astype(np.float32)
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0], 0.0)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--residual-scale", "0.5"], "--policy-base none"),
        (
            ["--policy-base", "nominal", "--residual-scale", "3"],
            "--residual-scale: must be a number in (0, 2]",
        ),
        (["--shaping-weight", "-1"], "argument --shaping-weight: must be a finite number >= 0"),
        (
            [
                "--policy-base",
                "nominal",
                "--shield",
                "cbf",
                "--shield-kwargs",
                "buffer_action:executed",
            ],
            "buffer_action:proposed",
        ),  # fmt: skip
        (["--hyperparams", "policy_base:nomnal"], "Did you mean 'nominal'"),
        (["--hyperparams", "residual_warmup:1.5"], "residual_warmup=1.5 must be a whole number"),
        (["--hyperparams", "residual_penalty:-2"], "residual_penalty=-2 is out of range"),
        (["--vec-env", "native", "--policy-base", "nominal"], "needs --vec-env dummy or subproc"),
    ],
)
def test_bad_training_options_are_errors(argv, message, capsys) -> None:
    try:
        code = train_main([*argv, "-n", "64"])
    except SystemExit as exc:  # a value refused while the line is parsed
        code = exc.code
    assert code == 2
    assert message in capsys.readouterr().err


def test_a_run_folder_with_a_bad_base_is_refused(tmp_path: Path) -> None:
    from eval.policies import resolve_policy

    run = _train(tmp_path, "--policy-base", "nominal", "-n", "120")
    args = json.loads((run / "args.json").read_text())
    (run / "args.json").write_text(json.dumps({**args, "policy_base": "pid"}))
    with pytest.raises(ConfigurationError, match="unknown policy_base 'pid'"):
        resolve_policy(str(run))
    (run / "args.json").write_text(json.dumps({**args, "residual_scale": None}))
    with pytest.raises(ConfigurationError, match="needs a residual_scale"):
        resolve_policy(str(run))


# ---------------------------------------------------------------------- shaping
def _phi(env: gym.Env, weight: float) -> float:
    base = env.unwrapped
    return -weight * float(base.safety.lyapunov.V(base.state))  # type: ignore[attr-defined]


@pytest.mark.parametrize("env_id", [ARM, ACC])
def test_shaping_is_exactly_potential_based(env_id: str) -> None:
    gamma, weight = 0.97, 0.3
    shaped = PotentialShapingWrapper(gym.make(env_id), gamma, weight)
    raw = gym.make(env_id)
    rng = np.random.default_rng(0)
    shaped.reset(seed=4)
    raw.reset(seed=4)
    phi = [_phi(shaped, weight)]
    total, discount = 0.0, 1.0
    for _ in range(60):
        a = rng.uniform(-1, 1, shaped.action_space.shape)
        _, r, terminated, _, info = shaped.step(a)
        _, r_raw, *_ = raw.step(a)
        phi.append(_phi(shaped, weight))
        assert info["shaping"] == pytest.approx(gamma * phi[-1] - phi[-2], abs=1e-12)
        assert r - info["shaping"] == pytest.approx(r_raw, abs=1e-12)
        total += discount * info["shaping"]
        discount *= gamma
        assert not terminated
    # the discounted shaping telescopes: independent of the actions taken
    assert total == pytest.approx(discount * phi[-1] - phi[0], abs=1e-9)


def test_a_terminal_state_has_zero_potential() -> None:
    env = PotentialShapingWrapper(
        gym.make(ARM, terminate_on_violation=True, target=(-1.2, 1.5),
                 obstacles=[(0.3, 1.65, 0.3)]),
        gamma=0.9,
    )  # fmt: skip
    nominal = env.unwrapped.nominal_policy()  # type: ignore[attr-defined]
    obs, _ = env.reset(seed=0)
    for _ in range(200):  # the nominal controller drives through the obstacle (Figure 9.8)
        before = _phi(env, 1.0)
        obs, _, terminated, truncated, info = env.step(nominal(obs))
        if terminated:
            assert info["shaping"] == pytest.approx(-before, abs=1e-12)
            return
        assert not truncated
    pytest.fail("the nominal controller never hit the obstacle")


def test_shaping_refuses_bad_arguments_and_envs_without_a_lyapunov_function() -> None:
    with pytest.raises(ConfigurationError, match=r"gamma=0.0 is out of range"):
        PotentialShapingWrapper(gym.make(ACC), gamma=0.0)
    with pytest.raises(ConfigurationError, match=r"weight=-1.0 is out of range"):
        PotentialShapingWrapper(gym.make(ACC), gamma=0.9, weight=-1.0)
    with pytest.raises(ConfigurationError, match="no task Lyapunov function"):
        PotentialShapingWrapper(EchoEnv(), gamma=0.9).reset(seed=0)
    with pytest.raises(ConfigurationError, match="has no `safety`"):
        PotentialShapingWrapper(gym.make("CartPole-v1"), gamma=0.9)


@pytest.mark.parametrize("module", [wrappers.residual, wrappers.shaping])
def test_docstring_examples_run(module) -> None:
    failures, tested = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
    assert tested > 0 and failures == 0
