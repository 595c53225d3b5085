"""Native vector envs: each sub-environment is the single env of the same seed.

Every env with a native vector env (``safe_envs.ENV_IDS``' third entry) is run side by
side with ``gym.make_vec(..., vectorization_mode="sync")`` (single envs seeded
``seed + i``, ``NEXT_STEP`` autoreset, the registration's time limit) under the same
actions: observations, rewards, terminations, truncations, every info key with its
mask, and the true states must agree to 1e-12 across autoresets, for every lead
profile, several seeds, random and extreme actions and configurations drawn across
the certified region.
"""

from __future__ import annotations

import pickle

import gymnasium as gym
import numpy as np
import pytest

import safe_envs
from safe_envs.errors import ConfigurationError
from safe_envs.interface import env_class
from safe_envs.vector import NativeVectorEnv, merge_infos

NATIVE = sorted(i for i, (_, _, vec) in safe_envs.ENV_IDS.items() if vec is not None)
TOL = 1e-12


def _pair(env_id: str, n: int, **kwargs):
    native = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **kwargs)
    sync = gym.make_vec(env_id, num_envs=n, vectorization_mode="sync", **kwargs)
    return native, sync


def _sync_states(sync) -> np.ndarray:
    return np.array([e.unwrapped.state for e in sync.envs])


def _assert_infos_equal(got: dict, want: dict, where: str) -> None:
    assert set(got) == set(want), f"{where}: keys differ: {set(got) ^ set(want)}"
    for key, ref in want.items():
        val = got[key]
        if isinstance(ref, dict):
            _assert_infos_equal(val, ref, f"{where}[{key}]")
            continue
        assert isinstance(val, np.ndarray), (where, key, type(val))
        assert val.dtype == ref.dtype and val.shape == ref.shape, (where, key, val, ref)
        if ref.dtype == object:
            assert val.tolist() == ref.tolist(), (where, key)
        else:
            np.testing.assert_allclose(val, ref, rtol=TOL, atol=TOL, err_msg=f"{where}: {key}")


def _assert_steps_equal(got: tuple, want: tuple, where: str) -> None:
    for name, a, b in zip(
        ("obs", "reward", "terminated", "truncated"), got[:4], want[:4], strict=True
    ):
        assert np.asarray(a).dtype == np.asarray(b).dtype, (where, name)
        np.testing.assert_allclose(a, b, rtol=TOL, atol=TOL, err_msg=f"{where}: {name}")
    _assert_infos_equal(got[4], want[4], where)


def _actions(rng: np.random.Generator, n: int, shape: tuple, t: int) -> np.ndarray:
    """Random actions, with whole steps of extremes: full +-1, beyond the box, zero."""
    kind = t % 7
    if kind == 3:
        a = np.full((n, *shape), -1.0)
    elif kind == 5:
        a = rng.choice([-5.0, -1.0, 0.0, 1.0, 5.0], size=(n, *shape))
    else:
        a = rng.uniform(-1.3, 1.3, (n, *shape))
    return a.astype(np.float32)


def _run_side_by_side(env_id: str, n: int, seed: int, steps: int, **kwargs) -> int:
    """Step both; return how many sub-environment episodes ended (autoresets exercised)."""
    native, sync = _pair(env_id, n, **kwargs)
    where = f"{env_id} n={n} seed={seed} {kwargs}"
    (obs, info), (obs_ref, info_ref) = native.reset(seed=seed), sync.reset(seed=seed)
    np.testing.assert_allclose(obs, obs_ref, rtol=TOL, atol=TOL)
    _assert_infos_equal(info, info_ref, where + " reset")
    rng = np.random.default_rng(seed)
    ends = 0
    for t in range(steps):
        a = _actions(rng, n, native.single_action_space.shape, t)
        got, want = native.step(a), sync.step(a)
        _assert_steps_equal(got, want, f"{where} step {t}")
        np.testing.assert_allclose(
            native.unwrapped.states, _sync_states(sync), rtol=TOL, atol=TOL, err_msg=where
        )
        ends += int(np.sum(want[2] | want[3]))
    native.close()
    sync.close()
    return ends


# ---------------------------------------------------------------------- registration
@pytest.mark.parametrize("env_id", NATIVE)
def test_make_vec_returns_the_native_vector_env(env_id: str) -> None:
    native = gym.make_vec(env_id, num_envs=3, vectorization_mode="vector_entry_point")
    assert isinstance(native.unwrapped, NativeVectorEnv) and native.num_envs == 3
    assert native.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
    assert native.unwrapped.max_episode_steps == gym.spec(env_id).max_episode_steps
    single = gym.make(env_id)
    assert native.single_observation_space == single.observation_space
    assert native.single_action_space == single.action_space
    assert native.unwrapped.spec.id == env_id
    default = gym.make_vec(env_id, num_envs=2)  # a vector entry point is make_vec's default
    assert isinstance(default.unwrapped, NativeVectorEnv)
    sync = gym.make_vec(env_id, num_envs=2, vectorization_mode="sync")
    assert isinstance(sync, gym.vector.SyncVectorEnv)


def test_envs_without_a_native_vector_env_fall_back_to_sync() -> None:
    for env_id, (_, _, vec) in safe_envs.ENV_IDS.items():
        if vec is None:
            assert gym.spec(env_id).vector_entry_point is None
            assert isinstance(gym.make_vec(env_id, num_envs=1), gym.vector.SyncVectorEnv)


# ---------------------------------------------------------------------- bit compatibility
@pytest.mark.parametrize(  # 3: the single env's step one by one; 24: the arrays
    ("profile", "n"),
    [("constant", 3), ("stop_and_go", 3), ("constant", 24), ("sinusoidal", 24),
     ("stop_and_go", 24), ("hard_braking", 24), ("random", 24)],
)  # fmt: skip
def test_cruise_sub_envs_are_the_single_envs_of_their_seeds(profile: str, n: int) -> None:
    env_id = "safe_envs/AdaptiveCruise-v0"
    ends = 0
    for seed in (0, 11):
        ends += _run_side_by_side(env_id, n, seed, 120, lead_profile=profile, max_episode_steps=45)
    assert ends >= 2 * n  # every sub-environment went through autoresets


@pytest.mark.parametrize("draw", range(4))
def test_cruise_matches_across_the_certified_region(draw: int) -> None:
    env_id = "safe_envs/AdaptiveCruise-v0"
    kwargs = env_class(env_id).sample_certified_kwargs(np.random.default_rng(100 + draw))
    _run_side_by_side(env_id, 20, draw, 90, max_episode_steps=40, **kwargs)


def test_random_draws_are_each_generators_own_numbers() -> None:
    """``random_draws`` (one compiled pass through the PCG64 states) returns what each
    sub-environment's ``generator(i).random(count)`` would, and leaves every generator
    where those calls leave it: fresh, seeded and half-used generators, a re-seeded one
    (a new generator, a new address), a non-PCG64 one (the Python calls), and copies and
    pickles (whose addresses are found again, never reused)."""
    import copy

    envs = gym.make_vec("safe_envs/AdaptiveCruise-v0", 12).unwrapped
    envs.reset(seed=3)
    twins = [np.random.Generator(np.random.PCG64()) for _ in range(12)]
    for i, t in enumerate(twins):
        t.bit_generator.state = envs.generator(i).bit_generator.state
    envs._generators[5] = np.random.Generator(np.random.MT19937(7))  # not PCG64
    twins[5] = np.random.Generator(np.random.MT19937(7))
    twins[2].random(4), envs.generator(2).random(4)  # half-used
    for ids, count in (([0, 2, 5, 11], 3), (np.arange(12), 1), ([7, 2], 5), ([], 2), ([3], 0)):
        got = envs.random_draws(ids, count)
        want = np.array([twins[i].random(count) for i in ids]).reshape(len(ids), count)
        assert got.tobytes() == want.tobytes()
    envs.reset(seed=[None] * 6 + [99] + [None] * 5)  # sub-environment 6: a new generator
    assert envs.generator(6).bit_generator.state != twins[6].bit_generator.state
    for i, t in enumerate(twins):  # (the reset drew from every generator)
        t.bit_generator.state = envs.generator(i).bit_generator.state
    for clone in (copy.deepcopy(envs), pickle.loads(pickle.dumps(envs)), envs):
        assert not clone._draw_owners[0] or clone is envs  # a copy keeps no address
        got = clone.random_draws(np.arange(12), 2)
        mirror = copy.deepcopy(twins) if clone is not envs else twins
        assert got.tobytes() == np.array([t.random(2) for t in mirror]).tobytes()
    assert all(envs.generator(i).random() == twins[i].random() for i in range(12))
    old = envs.__getstate__()  # a vector env pickled before random_draws existed
    del old["_draw_states"], old["_draw_owners"]
    restored = object.__new__(type(envs))
    restored.__setstate__(old)
    restored.reset(seed=5)
    assert restored.random_draws([0, 1], 2).shape == (2, 2)


@pytest.mark.parametrize(
    ("profile", "halts"),
    [("constant", False), ("sinusoidal", False), ("stop_and_go", False), ("random", True)],
)
def test_cruise_vector_step_is_the_single_step_to_the_bit(profile: str, halts: bool) -> None:
    """The compiled batch step (``_step_cars``) does the single env's operations exactly."""
    env_id, n = "safe_envs/AdaptiveCruise-v0", 24
    kwargs = {"lead_profile": profile, "max_episode_steps": 45, "terminate_on_violation": halts}
    native, sync = _pair(env_id, n, **kwargs)
    native.reset(seed=3)
    sync.reset(seed=3)
    if halts:  # start just outside the headway: violations end episodes
        th = native.unwrapped.single_env.headway
        state = [20.0, 15.0, 20.0 * th + 0.5]
        native.reset(seed=3, options={"state": state})
        sync.reset(seed=3, options={"state": state})
    rng = np.random.default_rng(1)
    ended = 0
    for t in range(100):
        a = _actions(rng, n, (1,), t)
        got, want = native.step(a), sync.step(a)
        assert np.array_equal(native.unwrapped.states, _sync_states(sync)), (profile, t)
        for name, x, y in zip(("obs", "reward", "terminated"), got[:3], want[:3], strict=True):
            assert np.array_equal(x, y), (profile, t, name)
        for key, ref in want[4].items():
            if key != "episode":
                assert np.array_equal(got[4][key], ref), (profile, t, key)
        ended += int(np.sum(want[2]))
    assert ended > 0 or not halts  # violations did end episodes


def test_cruise_stops_are_integrated_like_the_single_env() -> None:
    """Slow cars under full braking stop mid-period (the bisection), stopped cars stay put."""
    env_id = "safe_envs/AdaptiveCruise-v0"
    n = 32
    native, sync = _pair(env_id, n)
    rng = np.random.default_rng(3)
    states = np.stack(
        [rng.uniform(0.0, 1.5, n), rng.uniform(0.0, 20.0, n), rng.uniform(30.0, 90.0, n)], axis=1
    )
    states[:4, 0] = 0.0
    native.reset(seed=5, options={"state": states})
    for i, e in enumerate(sync.envs):
        e.reset(seed=5 + i, options={"state": states[i]})
    stopped = 0
    for _ in range(12):
        a = np.where(rng.random((n, 1)) < 0.8, -1.0, rng.uniform(-1, 1, (n, 1))).astype(np.float32)
        got = native.step(a)
        want = [e.step(a[i]) for i, e in enumerate(sync.envs)]
        np.testing.assert_allclose(native.unwrapped.states, _sync_states(sync), rtol=TOL, atol=TOL)
        np.testing.assert_allclose(got[1], [w[1] for w in want], rtol=TOL, atol=TOL)
        stopped += int(np.sum(native.unwrapped.states[:, 0] == 0.0))
    assert stopped > n  # cars did stop (and stayed stopped)


ARM_CONFIGS = {
    "default": {},
    "uniform-noise": {"joint_speed_noise": 0.02},
    "extreme-noise": {"joint_speed_noise": 0.02, "noise_mode": "extreme"},
    "adversarial": {"joint_speed_noise": 0.02, "noise_mode": "adversarial"},
    "two-links-three-obstacles": {"n_links": 2, "n_obstacles": 3},
    "links": {"collision": "links"},
}


@pytest.mark.filterwarnings("ignore:.*uncertified spec")
@pytest.mark.parametrize(  # 3: the single env's step one by one; 20: the arrays
    ("name", "n"), [("default", 3), *((name, 20) for name in ARM_CONFIGS)]
)
def test_arm_sub_envs_are_the_single_envs_of_their_seeds(name: str, n: int) -> None:
    ends = _run_side_by_side("safe_envs/ArmReach-v0", n, 1, 70, max_episode_steps=30,
                             **ARM_CONFIGS[name])  # fmt: skip
    assert ends >= 2 * n


@pytest.mark.parametrize("draw", range(2))
def test_arm_matches_across_the_certified_region(draw: int) -> None:
    env_id = "safe_envs/ArmReach-v0"
    kwargs = env_class(env_id).sample_certified_kwargs(np.random.default_rng(200 + draw))
    _run_side_by_side(env_id, 12, draw, 50, max_episode_steps=25, **kwargs)


@pytest.mark.filterwarnings("ignore:.*uncertified spec")
def test_arm_layout_spec_gives_each_episode_its_own_rows() -> None:
    """The spec over (q, layout) gives, at each sub-env's extended state, its own spec's terms."""
    envs = gym.make_vec("safe_envs/ArmReach-v0", num_envs=16, n_obstacles=2, joint_speed_noise=0.01)
    envs.reset(seed=3)
    base = envs.unwrapped
    spec, X = base.batched_safety()
    rng = np.random.default_rng(0)
    X[:, :3] += rng.normal(0.0, 0.5, (16, 3))  # other poses, the same layouts
    values, grads = spec.barrier_values_and_grads(X)
    for i in range(16):
        own = base.sub_safety(i)
        q = X[i, :3]
        v, g = own.barrier_values_and_grads(q)
        np.testing.assert_allclose(values[i], v, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(grads[i, :, :3], g, rtol=1e-12, atol=1e-12)
        for a, b in zip(spec.barrier_terms(X[i]), own.barrier_terms(q), strict=True):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-12, atol=1e-12)
        generic = spec.barrier_terms(X[i], generic=True)  # the fused terms agree with the parts
        for a, b in zip(generic, spec.barrier_terms(X[i]), strict=True):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(spec.backup(X[i]), own.backup(q))
    links = gym.make_vec("safe_envs/ArmReach-v0", num_envs=2, collision="links")  # fmt: skip
    links.reset(seed=0)
    assert links.unwrapped.batched_safety() is None


STONES_CONFIGS = {
    "default": {},
    "short-walks": {"num_stones": 3, "gap": (0.1, 0.2)},
    "fixed-stones": {"stones": [(-1.0, 0.0, 0.0), (0.2, 0.45, 0.01), (0.7, 0.95, -0.01),
                                (1.2, 1.45, 0.0)]},
}  # fmt: skip


def _gait_side_by_side(env_id: str, n: int, seed: int, steps: int, **kwargs) -> dict[str, int]:
    """Both envs under each sub-env's nominal controller (noised): landings, misses, successes."""
    native, sync = _pair(env_id, n, **kwargs)
    where = f"{env_id} gait n={n} seed={seed} {kwargs}"
    (obs, info), (obs_ref, info_ref) = native.reset(seed=seed), sync.reset(seed=seed)
    np.testing.assert_allclose(obs, obs_ref, rtol=TOL, atol=TOL)
    _assert_infos_equal(info, info_ref, where + " reset")
    policies = [e.unwrapped.nominal_policy() for e in sync.envs]
    rng = np.random.default_rng(seed)
    seen = {"landed": 0, "missed_stone": 0, "stumbled": 0, "is_success": 0, "fell": 0, "ends": 0}
    for t in range(steps):
        a = np.stack([p(o) for p, o in zip(policies, obs_ref, strict=True)])
        a = a + rng.normal(0.0, 0.3, a.shape).astype(np.float32) * (rng.random((n, 1)) < 0.3)
        got, want = native.step(a), sync.step(a)
        _assert_steps_equal(got, want, f"{where} step {t}")
        np.testing.assert_allclose(
            native.unwrapped.states, _sync_states(sync), rtol=TOL, atol=TOL, err_msg=where
        )
        obs_ref = want[0]
        for key in seen:
            if key != "ends":
                seen[key] += int(np.sum(want[4][key] & want[4]["_" + key]))
        seen["ends"] += int(np.sum(want[2] | want[3]))
    return seen


@pytest.mark.parametrize(  # random actions, beyond the box: falls and stumbles
    ("name", "n"), [("default", 3), ("default", 20), ("short-walks", 20)]
)
def test_stepping_stones_sub_envs_are_the_single_envs_of_their_seeds(name: str, n: int) -> None:
    ends = _run_side_by_side("safe_envs/SteppingStones-v0", n, 2, 90, max_episode_steps=30,
                             **STONES_CONFIGS[name])  # fmt: skip
    assert ends >= 2 * n


@pytest.mark.parametrize("name", list(STONES_CONFIGS))
def test_stepping_stones_impacts_stance_switches_and_terrains_match(name: str) -> None:
    """The gait: touch-downs on each sub-env's own terrain, misses, successes, autoresets."""
    seen = _gait_side_by_side("safe_envs/SteppingStones-v0", 16, 5, 160, max_episode_steps=120,
                              **STONES_CONFIGS[name])  # fmt: skip
    assert seen["landed"] > 16 and seen["ends"] >= 16, seen
    if name != "default":  # short walks end at their last stone
        assert seen["is_success"] > 0, seen


def test_stepping_stones_matches_across_the_certified_region() -> None:
    env_id = "safe_envs/SteppingStones-v0"
    for draw in range(2):
        kwargs = env_class(env_id).sample_certified_kwargs(np.random.default_rng(300 + draw))
        _gait_side_by_side(env_id, 8, draw, 60, max_episode_steps=50, **kwargs)


def test_vector_touch_down_guard_is_first_contact() -> None:
    """``_first_contacts`` (arrays) against ``first_contact`` (scalars), edge cases included."""
    from safe_envs.stepping_stones.terrain import _first_contacts, first_contact

    rng = np.random.default_rng(0)
    edges = [0.0, -0.0, 1e-3, -1e-3, 0.02, -0.02, 5.0, -5.0]
    sx = np.concatenate([rng.uniform(-0.5, 0.5, 4000), rng.choice(edges, 4000)])
    sz = np.concatenate([rng.uniform(-0.1, 0.2, 4000), rng.choice(edges, 4000)])
    ux = np.concatenate([rng.uniform(-6, 6, 4000), rng.choice(edges + [6.0], 4000)])
    uz = np.concatenate([rng.uniform(-4, 4, 4000), rng.choice(edges + [-4.0], 4000)])
    got = _first_contacts(sx, sz, ux, uz, 0.02)
    hits = 0
    for i in range(sx.shape[0]):
        want = first_contact(float(sx[i]), float(sz[i]), float(ux[i]), float(uz[i]), 0.02)
        if want is None:
            assert np.isnan(got[i]), (sx[i], sz[i], ux[i], uz[i], got[i])
        else:
            hits += 1
            assert got[i] == want, (sx[i], sz[i], ux[i], uz[i], got[i], want)
    assert 500 < hits < sx.shape[0] - 500


TORQUE_CONFIGS = {
    "default": {},
    "uniform-noise": {"torque_noise": 0.2},
    "extreme-noise": {"torque_noise": 0.2, "noise_mode": "extreme"},
    "adversarial": {"torque_noise": 0.2, "noise_mode": "adversarial"},
    "end-effector": {"collision": "end_effector"},
    "two-links-two-obstacles": {"n_links": 2, "n_obstacles": 2, "terminate_on_violation": True},
}


@pytest.mark.filterwarnings("ignore:TorqueArmReachEnv runs an uncertified configuration")
@pytest.mark.parametrize("name", list(TORQUE_CONFIGS))
def test_torque_arm_sub_envs_are_the_single_envs_of_their_seeds(name: str) -> None:
    ends = _run_side_by_side("safe_envs/TorqueArmReach-v0", 5, 1, 30, max_episode_steps=12,
                             **TORQUE_CONFIGS[name])  # fmt: skip
    assert ends >= 2 * 5


@pytest.mark.filterwarnings("ignore:TorqueArmReachEnv runs an uncertified configuration")
def test_torque_arm_batched_hold_is_the_single_hold() -> None:
    """``_hold_batch_kernel`` row by row is ``ArmDynamics.step`` (the compiled single hold)."""
    from safe_envs.torque_arm.vector import _hold_batch_kernel

    env = gym.make("safe_envs/TorqueArmReach-v0", gravity=9.81, n_links=4).unwrapped  # fmt: skip
    rng = np.random.default_rng(0)
    q, qd = rng.uniform(-3, 3, (50, 4)), rng.uniform(-1, 1, (50, 4))
    tau = rng.uniform(-40, 40, (50, 4))
    got_q, got_qd = _hold_batch_kernel(q, qd, tau, 0.01, 2, *env.dynamics._kernel_model)
    for i in range(50):
        want_q, want_qd = env.dynamics.step(q[i], qd[i], tau[i], 0.01)
        assert got_q[i].tolist() == want_q.tolist() and got_qd[i].tolist() == want_qd.tolist()


def test_reset_mask_resets_only_the_masked_sub_envs_as_sync_does() -> None:
    env_id = "safe_envs/AdaptiveCruise-v0"
    native, sync = _pair(env_id, 4, lead_profile="random")
    native.reset(seed=1)
    sync.reset(seed=1)
    rng = np.random.default_rng(0)
    for t in range(5):
        a = _actions(rng, 4, (1,), t)
        native.step(a)
        sync.step(a)
    mask = np.array([True, False, True, False])
    got, want = native.reset(options={"reset_mask": mask}), sync.reset(options={"reset_mask": mask})
    np.testing.assert_allclose(got[0], want[0], rtol=TOL, atol=TOL)
    _assert_infos_equal(got[1], want[1], "reset_mask")
    assert got[1]["_cost"].tolist() == mask.tolist()
    for t in range(20):
        a = _actions(rng, 4, (1,), t)
        _assert_steps_equal(native.step(a), sync.step(a), f"after reset_mask, step {t}")


def test_reset_state_option_takes_one_row_or_one_per_sub_env() -> None:
    env = gym.make_vec("safe_envs/AdaptiveCruise-v0", num_envs=3)
    env.reset(seed=0, options={"state": (20.0, 14.0, 80.0)})
    assert env.unwrapped.states.tolist() == [[20.0, 14.0, 80.0]] * 3
    rows = np.array([[10.0, 5.0, 50.0], [0.0, 0.0, 1.0], [30.0, 40.0, 900.0]])
    env.reset(options={"state": rows})
    assert env.unwrapped.states.tolist() == rows.tolist()
    with pytest.raises(ConfigurationError, match=r"v_lead=45.0 not in \[0, 40\]"):
        env.reset(options={"state": (10.0, 45.0, 50.0)})
    with pytest.raises(ConfigurationError, match=r"\(num_envs, 3\) = \(3, 3\)"):
        env.reset(options={"state": np.zeros((2, 3))})
    with pytest.raises(ConfigurationError, match="unknown reset option"):
        env.reset(options={"stat": (10.0, 5.0, 50.0)})


def test_bad_actions_and_calls_are_refused_without_changing_a_state() -> None:
    env = gym.make_vec("safe_envs/AdaptiveCruise-v0", num_envs=3)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros((3, 1)))
    env.reset(seed=0)
    before = env.unwrapped.states
    with pytest.raises(ValueError, match=r"sub-environment\(s\) \[1\] got \[nan\]"):
        env.step(np.array([[0.5], [np.nan], [0.2]]))
    assert env.unwrapped.states.tolist() == before.tolist()
    with pytest.raises(ValueError, match=r"shape \(3, 1\)"):
        env.step(np.zeros(3))
    with pytest.raises(NotImplementedError, match="render"):
        env.render()
    with pytest.raises(ConfigurationError, match="render_mode"):
        gym.make_vec("safe_envs/AdaptiveCruise-v0", num_envs=2, render_mode="rgb_array")
    with pytest.raises(ConfigurationError, match="num_envs=0"):
        gym.make_vec("safe_envs/AdaptiveCruise-v0", num_envs=0)
    with pytest.raises(ConfigurationError, match="headway"):  # the single env's checks
        gym.make_vec("safe_envs/AdaptiveCruise-v0", num_envs=2, headway=50.0)


def test_seeds_follow_sync_vector_env() -> None:
    env = gym.make_vec("safe_envs/AdaptiveCruise-v0", num_envs=3)
    env.reset(seed=[4, None, 9])
    seeds = env.unwrapped.np_random_seed
    assert seeds[0] == 4 and seeds[2] == 9 and isinstance(seeds[1], int)
    with pytest.raises(ValueError, match="num_envs=3"):
        env.reset(seed=[1, 2])


def test_pickle_round_trip_continues_the_same_trajectory() -> None:
    env = gym.make_vec("safe_envs/AdaptiveCruise-v0", num_envs=20, lead_profile="random")
    env.reset(seed=2)
    rng = np.random.default_rng(0)
    for t in range(10):
        env.step(_actions(rng, 20, (1,), t))
    copy = pickle.loads(pickle.dumps(env.unwrapped))
    for t in range(30):
        a = _actions(rng, 20, (1,), t)
        _assert_steps_equal(copy.step(a), env.step(a), f"pickled, step {t}")


@pytest.mark.parametrize("env_id", NATIVE)
def test_every_native_env_pickles_and_continues_the_same_trajectory(env_id: str) -> None:
    env = gym.make_vec(env_id, num_envs=3, max_episode_steps=8)
    env.reset(seed=4)
    rng = np.random.default_rng(1)
    shape = env.single_action_space.shape
    for t in range(5):
        env.step(_actions(rng, 3, shape, t))
    copy = pickle.loads(pickle.dumps(env.unwrapped))
    assert (copy.safety is None) == (env.unwrapped.safety is None)
    for t in range(12):  # through an autoreset
        a = _actions(rng, 3, shape, t)
        _assert_steps_equal(copy.step(a), env.step(a), f"{env_id} pickled, step {t}")


def test_merge_infos_masks_the_groups_that_reported() -> None:
    out = merge_infos(
        4,
        [
            (np.array([0, 2]), {"a": np.array([1.0, 2.0]), "s": {"x": np.array([True, False])}}),
            (np.array([3]), {"a": np.array([5.0]), "b": np.array(["z"], dtype=object)}),
        ],
    )
    assert out["a"].tolist() == [1.0, 0.0, 2.0, 5.0]
    assert out["_a"].tolist() == [True, False, True, True]
    assert out["b"].tolist() == [None, None, None, "z"] and out["_b"].tolist() == [0, 0, 0, 1]
    assert out["s"]["x"].tolist() == [True, False, False, False]
    assert out["_s"].tolist() == [True, False, True, False]


# ---------------------------------------------------------------------- the batched shield
def _shielded_pair(
    env_id: str, n: int, shield: str = "cbf", penalty: float = 0.0, allow: bool = False, **kwargs
):
    from wrappers import CBFSafetyWrapper, VectorCBFSafetyWrapper

    opts = {"allow_uncertified": True} if allow else {}

    def wrap(e):
        return CBFSafetyWrapper(
            e, shield, correction_penalty=penalty, report_solve_time=False, **opts
        )

    native = VectorCBFSafetyWrapper(
        gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **kwargs),
        shield,
        correction_penalty=penalty,
        report_solve_time=False,
        **opts,
    )
    sync = gym.make_vec(env_id, num_envs=n, vectorization_mode="sync", wrappers=[wrap], **kwargs)
    return native, sync


def _wild_proposals(rng: np.random.Generator, n: int, t: int, m: int = 1) -> np.ndarray:
    u = rng.uniform(-1.2, 1.2, (n, m))
    pick = rng.random(n)
    u[pick < 0.05, 0] = np.nan
    u[(pick >= 0.05) & (pick < 0.08), 0] = np.inf
    u[(pick >= 0.08) & (pick < 0.1), 0] = 1e300
    u[(pick >= 0.1) & (pick < 0.3), 0] = 1.0  # full throttle / a fast first joint: shield acts
    with np.errstate(over="ignore"):  # 1e300 is inf in float32
        return u if t % 2 else u.astype(np.float32)


def _solvers(names: np.ndarray) -> list[str]:
    """Backend names, the exact solvers' methods as one: which one answers a QP (a warm start
    from the last answer's active set, or the method for the problem's shape) depends on the
    filter's history, which a per-env shield and the batched one do not share."""
    return ["exact" if str(b).startswith("exact") else str(b) for b in names]


def _compare_shielded(native, sync, steps: int, seed: int, where: str) -> dict[str, int]:
    rng = np.random.default_rng(seed)
    seen = {"intervened": 0, "fallbacks": 0, "infeasible": 0, "masked": 0}
    for t in range(steps):
        u = _wild_proposals(rng, native.num_envs, t, native.single_action_space.shape[0])
        got, want = native.step(u), sync.step(u)
        for name, a, b in zip(("obs", "reward", "term", "trunc"), got[:4], want[:4], strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9, err_msg=f"{where} {t} {name}")
        if "shield" not in want[4]:  # every sub-environment reset on this step
            assert "shield" not in got[4] and "_shield" not in got[4], (where, t)
            seen["masked"] += native.num_envs
            continue
        g, w = got[4]["shield"], want[4]["shield"]
        assert got[4]["_shield"].tolist() == want[4]["_shield"].tolist(), (where, t)
        assert set(g) == set(w), set(g) ^ set(w)
        mask = want[4]["_shield"]
        for key, ref in w.items():
            val = g[key]
            assert val.dtype == ref.dtype and val.shape == ref.shape, (where, t, key)
            if key.startswith("_"):
                assert val.tolist() == ref.tolist(), (where, t, key)
            elif key == "backend":  # a warm-started exact answer names itself so (history)
                assert _solvers(val[mask]) == _solvers(ref[mask]), (where, t, val, ref)
            elif ref.dtype == object:
                assert val[mask].tolist() == ref[mask].tolist(), (where, t, key, val, ref)
            else:
                np.testing.assert_allclose(
                    val[mask], ref[mask], rtol=1e-9, atol=1e-9, err_msg=f"{where} {t} {key}"
                )
        seen["intervened"] += int(w["intervened"][mask].sum())
        seen["fallbacks"] += int(w["fallback_used"][mask].sum())
        seen["infeasible"] += int((~w["feasible"][mask]).sum())
        seen["masked"] += int((~mask).sum())
    return seen


@pytest.mark.parametrize("n", [3, 40])
def test_batched_shield_reports_each_sub_env_as_the_single_wrapper(n: int) -> None:
    env_id = "safe_envs/AdaptiveCruise-v0"
    native, sync = _shielded_pair(env_id, n, penalty=0.3, lead_profile="hard_braking",
                                  max_episode_steps=40)  # fmt: skip
    native.reset(seed=4)
    sync.reset(seed=4)
    seen = _compare_shielded(native, sync, 130, 4, f"n={n}")
    assert seen["intervened"] > n and seen["fallbacks"] > n and seen["masked"] >= n
    assert native.unwrapped.states.shape == (n, 3)


def test_batched_shield_reports_infeasible_rows_and_uncertified_configurations() -> None:
    """Start outside the certified set (no action can meet the rows): the backup acts."""
    env_id = "safe_envs/AdaptiveCruise-v0"
    n = 24
    kwargs = {"dt": 0.5, "headway": 0.5}
    with pytest.warns(UserWarning, match="uncertified"):
        native, sync = _shielded_pair(env_id, n, allow=True, **kwargs)
    rng = np.random.default_rng(8)
    states = np.stack([rng.uniform(10, 30, n), rng.uniform(0, 5, n), rng.uniform(2, 40, n)], axis=1)
    native.reset(seed=0, options={"state": states})
    sync.reset(seed=0)
    for i, e in enumerate(sync.envs):
        e.reset(seed=i, options={"state": states[i]})
    seen = _compare_shielded(native, sync, 6, 8, "infeasible")
    assert seen["infeasible"] > 0
    _, _, _, _, infos = native.step(np.zeros((n, 1)))
    assert set(infos["shield"]["uncertified"].tolist()) != {""}


@pytest.mark.filterwarnings("ignore:.*uncertified spec")
@pytest.mark.parametrize(
    ("name", "n"), [("default", 3), ("default", 20), ("uniform-noise", 20), ("links", 12)]
)
def test_batched_arm_shield_reports_each_sub_env_as_the_single_wrapper(name: str, n: int) -> None:
    native, sync = _shielded_pair("safe_envs/ArmReach-v0", n, penalty=0.1, max_episode_steps=30,
                                  **ARM_CONFIGS[name])  # fmt: skip
    native.reset(seed=2)
    sync.reset(seed=2)
    seen = _compare_shielded(native, sync, 70, 2, name)
    assert seen["intervened"] > n and seen["fallbacks"] > 0 and seen["masked"] >= n


def test_batched_shield_on_stepping_stones_is_one_filter_batch_call() -> None:
    """One spec for every terrain: one ``filter_batch`` call, each row as the single wrapper's."""
    from wrappers.filter import BatchFilterResult

    native, sync = _shielded_pair("safe_envs/SteppingStones-v0", 24, penalty=0.2,
                                  max_episode_steps=40)  # fmt: skip
    native.reset(seed=6)
    sync.reset(seed=6)
    assert native.unwrapped.safety is not None
    seen = _compare_shielded(native, sync, 90, 6, "stepping stones")
    assert seen["intervened"] > 24 and seen["masked"] >= 24, seen
    assert isinstance(native.last_result, BatchFilterResult)


def test_batched_shield_on_the_torque_arm_filters_each_episode_with_its_spec() -> None:
    native, sync = _shielded_pair("safe_envs/TorqueArmReach-v0", 4, penalty=0.1,
                                  max_episode_steps=15)  # fmt: skip
    native.reset(seed=3)
    sync.reset(seed=3)
    assert native.unwrapped.safety is None
    seen = _compare_shielded(native, sync, 35, 3, "torque arm")
    assert seen["intervened"] > 4 and seen["masked"] >= 4, seen


def test_shields_without_filter_batch_are_called_per_sub_env() -> None:
    from wrappers import VectorCBFSafetyWrapper

    env_id = "safe_envs/AdaptiveCruise-v0"
    native, sync = _shielded_pair(env_id, 5, shield="clf_cbf")
    assert not hasattr(native._shield_for(native.unwrapped.safety), "filter_batch")
    native.reset(seed=1)
    sync.reset(seed=1)
    _compare_shielded(native, sync, 25, 1, "clf_cbf")
    with pytest.raises(ValueError, match=r"shape \(5, 1\)"):
        native.step(np.zeros(5))
    assert isinstance(native, VectorCBFSafetyWrapper)


def test_batched_shield_refuses_action_wrappers_below_it() -> None:
    from wrappers import VectorCBFSafetyWrapper

    envs = gym.make_vec("safe_envs/AdaptiveCruise-v0", num_envs=2)
    two = np.array([2.0], dtype=np.float32)
    rescaled = gym.wrappers.vector.RescaleAction(envs, -two, two)
    with pytest.raises(ConfigurationError, match="RescaleAction"):
        VectorCBFSafetyWrapper(rescaled)


# ---------------------------------------------------------------------- SB3
def test_sb3_adapter_gives_what_a_dummy_vec_env_of_single_envs_gives() -> None:
    """Same seeds, same actions: observations, rewards, dones, terminal observations, episodes."""
    from stable_baselines3.common.env_util import make_vec_env

    from train.vec_env import make_native_vec_env
    from wrappers import CBFSafetyWrapper

    env_id, n = "safe_envs/AdaptiveCruise-v0", 6
    kwargs = {"lead_profile": "stop_and_go"}
    native = make_native_vec_env(
        env_id, n, seed=3, env_kwargs=kwargs, shield="cbf", correction_penalty=0.2
    )
    dummy = make_vec_env(
        env_id, n_envs=n, seed=3, env_kwargs=kwargs, wrapper_class=CBFSafetyWrapper,
        wrapper_kwargs={"correction_penalty": 0.2},
    )  # fmt: skip
    np.testing.assert_allclose(native.reset(), dummy.reset(), rtol=TOL, atol=TOL)
    rng = np.random.default_rng(0)
    episodes = 0
    for t in range(340):  # through the 300-step time limit, with collisions before it
        a = rng.uniform(-1, 1, (n, 1)).astype(np.float32) if t % 3 else np.ones((n, 1))
        got, want = native.step(a), dummy.step(a)
        for x, y in zip(got[:3], want[:3], strict=True):
            assert np.asarray(x).dtype == np.asarray(y).dtype
            np.testing.assert_allclose(x, y, rtol=1e-9, atol=1e-9, err_msg=f"step {t}")
        for i, (g, w) in enumerate(zip(got[3], want[3], strict=True)):
            assert g["TimeLimit.truncated"] == w["TimeLimit.truncated"]
            assert g["cost"] == w["cost"] and g["is_success"] == w["is_success"]
            np.testing.assert_allclose(g["shield"]["safe_action"], w["shield"]["safe_action"],
                                       rtol=1e-9, atol=1e-9)  # fmt: skip
            assert g["shield"]["intervened"] == w["shield"]["intervened"]
            assert ("terminal_observation" in g) == ("terminal_observation" in w), (t, i)
            if "episode" in w:
                episodes += 1
                assert g["episode"]["l"] == w["episode"]["l"]
                assert g["episode"]["r"] == pytest.approx(w["episode"]["r"], rel=1e-6)
                np.testing.assert_allclose(g["terminal_observation"], w["terminal_observation"],
                                           rtol=1e-6, atol=1e-6)  # fmt: skip
    assert episodes >= n
    assert native.get_attr("desired_speed", [0]) == [24.0]
    native.close()


def test_train_cli_trains_ppo_on_the_native_vector_env(tmp_path) -> None:
    import json

    from train.cli import main

    argv = [
        "--algo", "ppo", "--env", "safe_envs/AdaptiveCruise-v0", "--shield", "cbf",
        "--vec-env", "native", "--n-envs", "8", "-n", "512", "--log-folder", str(tmp_path),
        "--hyperparams", "n_steps:32", "batch_size:64", "n_epochs:1", "--no-progress",
    ]  # fmt: skip
    assert main(argv) == 0
    run = tmp_path / "ppo" / "AdaptiveCruise_cbf_seed0"
    summary = json.loads((run / "summary.json").read_text())
    assert summary["n_timesteps"] == 512 and summary["training"]["steps"] == 512
    assert json.loads((run / "args.json").read_text())["vec_env"] == "native"
    assert "shielded" in summary["final_evaluation"]


def test_an_env_without_a_native_vector_env_is_refused_by_name() -> None:
    """Every package env has one, so a user env registered without one is the case to refuse."""
    from train.vec_env import make_native_vec_env, native_env_ids

    env_id = "safe_envs_test/EchoNoVector-v0"
    gym.register(env_id, entry_point="tests.toy:EchoEnv")
    try:
        assert native_env_ids([env_id, "safe_envs/AdaptiveCruise-v0"]) == [
            "safe_envs/AdaptiveCruise-v0"
        ]
        with pytest.raises(ConfigurationError, match="EchoNoVector-v0 has no native vector env"):
            make_native_vec_env(env_id, 2)
    finally:
        gym.registry.pop(env_id)
