"""The Gymnasium, vector-env and policy adapters of the shield."""

from __future__ import annotations

import doctest

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env

import safe_envs
import wrappers.filter.scalar
import wrappers.gym_wrapper
import wrappers.policy
from tests.toy import EchoEnv
from wrappers import CBFSafetyWrapper, SafePolicy, VectorCBFSafetyWrapper
from wrappers.qp import QPResult

IDS = sorted(safe_envs.ENV_IDS)


@pytest.mark.parametrize("env_id", IDS)
def test_wrapped_env_passes_both_checkers(env_id: str) -> None:
    from stable_baselines3.common.env_checker import check_env

    # wall-clock solve time is the one info entry a seed cannot fix; the checker compares infos
    env = CBFSafetyWrapper(gym.make(env_id), report_solve_time=False)
    gym_check_env(env, skip_render_check=True)
    check_env(CBFSafetyWrapper(gym.make(env_id)), warn=True)


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("mode", ["sync", "async"])
def test_inside_make_vec(env_id: str, mode: str) -> None:
    envs = gym.make_vec(env_id, num_envs=2, vectorization_mode=mode, wrappers=[CBFSafetyWrapper])
    try:
        envs.reset(seed=0)
        for _ in range(5):
            *_, infos = envs.step(envs.action_space.sample())
        assert infos["shield"]["intervened"].shape == (2,)
        assert np.all(np.isfinite(infos["shield"]["solve_time_us"]))
    finally:
        envs.close()


@pytest.mark.parametrize("env_id", IDS)
def test_inside_sb3_make_vec_env(env_id: str) -> None:
    from stable_baselines3.common.env_util import make_vec_env

    venv = make_vec_env(
        env_id, n_envs=2, seed=0, wrapper_class=CBFSafetyWrapper, wrapper_kwargs={"alpha": 12.0}
    )
    venv.reset()
    for _ in range(5):
        _, _, _, infos = venv.step(np.array([venv.action_space.sample() for _ in range(2)]))
    assert all("shield" in info for info in infos)
    venv.close()


def test_info_reports_the_decision_and_the_plant_gets_the_safe_action() -> None:
    env = CBFSafetyWrapper(gym.make("safe_envs/AdaptiveCruise-v0"))
    env.reset(seed=0, options={"state": (20.0, 14.0, 80.0)})
    _, _, _, _, info = env.step(np.array([1.0], dtype=np.float32))
    s = info["shield"]
    assert s["intervened"] and s["feasible"] and not s["fallback_used"] and s["fallback"] == ""
    assert s["correction_norm"] == pytest.approx(abs(1.0 - s["safe_action"][0]))
    np.testing.assert_array_equal(s["proposed_action"], [1.0])
    assert s["backend"].startswith("exact") and s["solve_time_us"] > 0
    assert env.last_result is not None and env.last_result.satisfied()


def test_non_finite_actions_never_reach_the_plant() -> None:
    plant = EchoEnv()
    env = CBFSafetyWrapper(plant)
    env.reset(seed=0)
    for bad in ([np.nan], [np.inf], [-np.inf], [1.0]):
        _, _, _, _, info = env.step(np.array(bad, dtype=np.float32))
        if not np.isfinite(bad[0]):
            assert info["shield"]["fallback"] == "non_finite_reference"
    assert all(np.all(np.isfinite(a)) for a in plant.received)


def test_a_user_spec_is_kept_safe_under_its_worst_disturbance() -> None:
    plant = EchoEnv(noise=0.2)
    env = CBFSafetyWrapper(plant)
    for seed in range(20):
        env.reset(seed=seed)
        for _ in range(100):
            _, _, _, _, info = env.step(np.array([1.0], dtype=np.float32))
            assert info["cost"] == 0.0 and plant.state[0] <= 1.0
    unshielded = EchoEnv(noise=0.2)
    unshielded.reset(seed=0)
    costs = [unshielded.step(np.array([1.0]))[4]["cost"] for _ in range(100)]
    assert max(costs) == 1.0


def test_correction_penalty_is_subtracted() -> None:
    kwargs = {"options": {"state": (20.0, 14.0, 80.0)}, "seed": 0}
    plain = CBFSafetyWrapper(gym.make("safe_envs/AdaptiveCruise-v0"))
    taxed = CBFSafetyWrapper(gym.make("safe_envs/AdaptiveCruise-v0"), correction_penalty=2.0)
    plain.reset(**kwargs)
    taxed.reset(**kwargs)
    a = np.array([1.0], dtype=np.float32)
    _, r0, _, _, info = plain.step(a)
    _, r1, _, _, _ = taxed.step(a)
    assert r1 == pytest.approx(r0 - 2.0 * info["shield"]["correction_norm"] ** 2)
    _, r2, _, _, _ = taxed.step(np.array([np.nan], dtype=np.float32))
    assert np.isfinite(r2)


def test_training_keeps_running_when_the_backend_breaks() -> None:
    from safe_envs.arm_reach import ArmReachReaching

    env = CBFSafetyWrapper(gym.make("safe_envs/ArmReach-v0"))
    obs, _ = env.reset(seed=0)
    greedy = ArmReachReaching(env.unwrapped)  # drives into the obstacle: the QP is needed

    class Broken:
        name = "broken"

        def __call__(self, *args):
            raise RuntimeError("backend exploded")

    fallbacks = 0
    for t in range(600):
        env.filter._backends = (Broken(),)  # type: ignore[union-attr]  # re-inject after rebuilds
        obs, _, terminated, truncated, info = env.step(greedy(obs))
        fallbacks += info["shield"]["fallback"] == "solver_failure"
        assert env.unwrapped.safety.is_safe(env.unwrapped.state)  # the backup holds
        if terminated or truncated:
            obs, _ = env.reset(seed=t)
    assert fallbacks > 0


def test_the_filter_follows_the_episode_spec() -> None:
    arm = CBFSafetyWrapper(gym.make("safe_envs/ArmReach-v0"))
    arm.reset(seed=0)
    first = arm.filter
    arm.reset(seed=1)
    assert arm.filter is not first and arm.filter.spec is arm.unwrapped.safety  # type: ignore[union-attr]
    acc = CBFSafetyWrapper(gym.make("safe_envs/AdaptiveCruise-v0"))
    acc.reset(seed=0)
    first = acc.filter
    acc.reset(seed=1)
    assert acc.filter is first


def test_bad_environments_are_rejected_with_a_reason() -> None:
    with pytest.raises(ValueError, match="RescaleAction sits between the shield and the plant"):
        CBFSafetyWrapper(gym.wrappers.RescaleAction(gym.make("safe_envs/ArmReach-v0"), -2, 2))
    with pytest.raises(ValueError, match="Box action space"):
        CBFSafetyWrapper(gym.make("CartPole-v1"))
    with pytest.raises(ValueError, match="no `state` attribute"):
        CBFSafetyWrapper(gym.make("Pendulum-v1"))
    with pytest.raises(ValueError, match="Did you mean 'cbf'"):
        CBFSafetyWrapper(gym.make("safe_envs/AdaptiveCruise-v0"), shield="cbff")
    with pytest.raises(ValueError, match="correction_penalty"):
        CBFSafetyWrapper(gym.make("safe_envs/AdaptiveCruise-v0"), correction_penalty=-1.0)


def test_vector_wrapper_on_a_sync_vector_env() -> None:
    envs = gym.make_vec("safe_envs/ArmReach-v0", num_envs=3, vectorization_mode="sync")
    shielded = VectorCBFSafetyWrapper(envs, alpha=12.0)
    shielded.reset(seed=0)
    for _ in range(250):  # crosses an autoreset with a new layout
        *_, infos = shielded.step(np.ones((3, 3)))
        for sub in envs.envs:
            assert sub.unwrapped.safety.is_safe(sub.unwrapped.state)
    assert infos["shield"]["intervened"].shape == (3,)
    shielded.close()
    async_envs = gym.make_vec("safe_envs/ArmReach-v0", num_envs=2, vectorization_mode="async")
    with pytest.raises(ValueError, match="wrappers=\\[CBFSafetyWrapper\\]"):
        VectorCBFSafetyWrapper(async_envs)
    async_envs.close()


def test_safe_policy_with_a_callable_and_with_an_sb3_model() -> None:
    from stable_baselines3 import PPO

    env = gym.make("safe_envs/AdaptiveCruise-v0")
    obs, _ = env.reset(seed=0, options={"state": (20.0, 14.0, 80.0)})
    pi = SafePolicy.for_env(lambda o: np.array([1.0]), env)
    action, state = pi.predict(obs)
    assert state is None and action[0] < 1.0 and pi.last_result.intervened  # type: ignore[union-attr]
    assert pi(obs).shape == (1,)
    model = PPO("MlpPolicy", env, n_steps=64, batch_size=32, seed=0, device="cpu")
    safe_model = SafePolicy.for_env(model, env)
    spec = env.unwrapped.safety
    for _ in range(50):
        action, _ = safe_model.predict(obs, deterministic=True)
        proposed, _ = safe_model.proposed_action(obs, deterministic=True)
        assert safe_model.last_result.satisfied()  # type: ignore[union-attr]
        obs, _, terminated, truncated, _ = env.step(action)
        assert spec.is_safe(env.unwrapped.state)
        if terminated or truncated:
            break
    with pytest.raises(TypeError, match="callable or have a predict"):
        SafePolicy(42, lambda: None, lambda: spec)


@pytest.mark.parametrize("module", [wrappers.filter.scalar, wrappers.gym_wrapper, wrappers.policy])
def test_docstring_examples_run(module) -> None:
    failures, tested = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
    assert tested > 0 and failures == 0


def test_qp_result_is_a_plain_record() -> None:
    r = QPResult(None, "failed", "x")
    assert r.x is None and r.message == ""


@pytest.mark.parametrize(
    ("env_id", "shield"),
    [("safe_envs/AdaptiveCruise-v0", s) for s in ("cbf", "clf_cbf", "hj", "hj_cbf")]
    + [("safe_envs/ArmReach-v0", s) for s in ("cbf", "clf_cbf")],
)
def test_every_shielded_env_pickles_and_continues_identically(env_id: str, shield: str) -> None:
    """Stdlib pickle of a shielded env (subprocess vector envs, checkpoints) round-trips."""
    import pickle

    env = CBFSafetyWrapper(gym.make(env_id), shield, report_solve_time=False)
    env.reset(seed=3)
    for _ in range(5):
        env.step(env.action_space.high)
    clone = pickle.loads(pickle.dumps(env))
    rng = np.random.default_rng(0)
    for _ in range(20):
        a = rng.uniform(-1.5, 1.5, env.action_space.shape)
        o1, r1, *_, i1 = env.step(a)
        o2, r2, *_, i2 = clone.step(a)
        np.testing.assert_array_equal(o1, o2)
        assert (
            r1 == r2
            and i1["shield"]["safe_action"].tolist() == i2["shield"]["safe_action"].tolist()
        )
    spec = pickle.loads(pickle.dumps(env.unwrapped.safety))  # the spec alone pickles too
    x = env.unwrapped.state
    np.testing.assert_array_equal(spec.barrier_values_and_grads(x)[0],
                                  env.unwrapped.safety.barrier_values_and_grads(x)[0])  # fmt: skip
