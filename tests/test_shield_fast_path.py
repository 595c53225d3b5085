"""The shield's per-step fast path equals the plain forms it replaced.

The compiled barrier terms of ArmReach and AdaptiveCruise are checked bit for bit
against their plain-float references (``_fused_terms_python``) and to 1e-12 against
the generic per-row composition; the filter's one-pass row assembly against the
former three-pass form (kept here as the reference); the wrapper's ``info["shield"]``
against the former construction from the result's properties.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numba
import numpy as np
import pytest

import safe_envs  # noqa: F401 - registers the envs
from safe_envs.cruise import LEAD_PROFILES
from wrappers import CBFSafetyWrapper, SafetyFilter
from wrappers.gym_wrapper import shield_info

ARM = "safe_envs/ArmReach-v0"
ACC = "safe_envs/AdaptiveCruise-v0"


def _assert_close_terms(a: tuple, b: tuple) -> None:
    for x, y in zip(a, b, strict=True):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-12, atol=1e-12)


def _arm_states(env: object, rng: np.random.Generator) -> list[np.ndarray]:
    n = env.n_links  # type: ignore[attr-defined]
    edges = [np.zeros(n), np.full(n, math.pi), np.full(n, -math.pi), np.full(n, 1e3),
             np.array([math.pi / 2, -math.pi] + [0.0] * (n - 2))]  # fmt: skip
    return edges + [rng.uniform(-2 * math.pi, 2 * math.pi, n) for _ in range(60)]


ARM_CONFIGS = [
    {},
    {"n_links": 2},
    {"n_links": 2, "n_obstacles": 3, "joint_speed_noise": 0.05},
    {"n_obstacles": 2, "joint_speed_noise": 0.1},
    {"n_links": 4, "n_obstacles": 2},
    {"n_links": 4, "n_obstacles": 3, "joint_speed_noise": 0.02},
    {"collision": "links", "n_obstacles": 2},
    {"collision": "links", "n_links": 2, "joint_speed_noise": 0.05},
]


@pytest.mark.parametrize("kwargs", ARM_CONFIGS)
def test_arm_compiled_terms_equal_the_plain_form_and_the_generic_composition(
    kwargs: dict,
) -> None:
    env = gym.make(ARM, **kwargs).unwrapped
    rng = np.random.default_rng(len(kwargs))
    for seed in range(3):  # a new layout each reset
        env.reset(seed=seed)
        spec = env.safety
        for q in _arm_states(env, rng):
            fused = spec.fused_terms(q)
            if not env._links:
                assert fused == env._fused_terms_python(q, env._obstacle_terms)  # bit for bit
            _assert_close_terms(fused, spec.barrier_terms(q, generic=True))
    on_centre = gym.make(ARM, **kwargs).unwrapped  # d^2 = 0 exactly: the end effector at a centre
    on_centre.reset(seed=0)
    if not on_centre._links:
        obstacles = on_centre._obstacle_array.copy()
        q = on_centre.state
        p = on_centre.end_effector
        obstacles[0, :2] = p
        terms = on_centre._fused_terms_with(q, obstacles)
        plain = on_centre._fused_terms_python(q, [tuple(r) for r in obstacles.tolist()])
        assert terms == plain and terms.values[0] == -obstacles[0, 2]


def test_arm_vector_layout_terms_equal_the_single_env() -> None:
    envs = gym.make_vec(ARM, num_envs=8, n_obstacles=3, joint_speed_noise=0.05)
    envs.reset(seed=7)
    base = envs.unwrapped
    spec, X = base.batched_safety()
    rng = np.random.default_rng(1)
    X[:, :3] += rng.normal(0.0, 1.0, (8, 3))
    for i in range(8):
        own = base.sub_safety(i)
        assert spec.barrier_terms(X[i]) == own.barrier_terms(X[i, :3])  # bit for bit


def _acc_states(rng: np.random.Generator) -> list[np.ndarray]:
    edges = [np.zeros(3), np.array([0.0, 0.0, -5.0]), np.array([40.0, 0.0, 0.0]),
             np.array([-1.0, 35.0, 1e4]), np.array([1e6, -1e6, 1e-300])]  # fmt: skip
    return edges + [rng.uniform([-5.0, -5.0, -20.0], [60.0, 60.0, 400.0]) for _ in range(200)]


@pytest.mark.parametrize("profile", LEAD_PROFILES)
def test_cruise_compiled_terms_equal_the_plain_form_and_the_generic_composition(
    profile: str,
) -> None:
    rng = np.random.default_rng(3)
    for kwargs in ({}, {"headway": 2.5, "mass": 1800.0, "lead_max_brake": 6.0}):
        env = gym.make(ACC, lead_profile=profile, **kwargs).unwrapped
        env.reset(seed=0)
        spec = env.safety
        states = _acc_states(rng)
        for _ in range(30):  # and states along an episode
            env.step(env.action_space.sample())
            states.append(env.state)
        for x in states:
            fused = spec.fused_terms(x)
            assert fused == env._fused_terms_python(x)  # bit for bit
            _assert_close_terms(fused, spec.barrier_terms(x, generic=True))


def test_cruise_vector_env_shares_the_compiled_terms() -> None:
    envs = gym.make_vec(ACC, num_envs=4, lead_profile="stop_and_go")
    envs.reset(seed=2)
    spec = envs.unwrapped.safety
    single = gym.make(ACC, lead_profile="stop_and_go").unwrapped
    single.reset(seed=2)
    for x in envs.unwrapped.states:
        assert spec.barrier_terms(x) == single.safety.barrier_terms(x)


def _rows_reference(shield: SafetyFilter, x: np.ndarray) -> tuple[list, list, list]:
    """The filter's row assembly as it was before the one-pass form (three passes)."""
    values, drift, inputs, worst, rates = shield._terms(x)
    if type(values) is not list:
        values = list(values)
    robust, half_dt = shield._use_worst, shield._half_dt
    rows = [[-g for g in row] for row in inputs]
    if shield._linear_cap is not None:
        cap, gain = shield._linear_cap, float(shield._alpha_gain)  # type: ignore[arg-type]
        gains = [cap * h if h >= 0.0 else gain * h for h in values]
    else:
        gains = shield._gains(values)
    rhs = []
    for d, a, w, r in zip(drift, gains, worst, rates, strict=True):
        bj = d + a
        if robust:
            bj += w
        if half_dt:
            bj -= half_dt * r
        rhs.append(bj)
    return values, rows, rhs


FILTER_OPTIONS = [
    {},
    {"robust": False},
    {"sampled_data": False},
    {"alpha": 3.0},
    {"alpha": lambda h: 2.0 * h + h**3},
    {"form": "reciprocal"},
    {"form": "reciprocal", "reciprocal_barrier": "log", "sampled_data": False},
]


@pytest.mark.parametrize("options", FILTER_OPTIONS)
@pytest.mark.parametrize(
    ("env_id", "kwargs"),
    [(ACC, {}), (ARM, {}), (ARM, {"n_links": 2, "n_obstacles": 3, "joint_speed_noise": 0.05})],
)
def test_one_pass_rows_equal_the_three_pass_reference(
    env_id: str, kwargs: dict, options: dict
) -> None:
    env = gym.make(env_id, **kwargs).unwrapped
    env.reset(seed=1)
    shield = SafetyFilter(env.safety, **options)
    rng = np.random.default_rng(0)
    states = _acc_states(rng) if env_id == ACC else _arm_states(env, rng)
    for x in states:
        with np.errstate(all="ignore"):
            assert shield._rows(x) == _rows_reference(shield, x)


def _shield_info_reference(result: object, solve_time: bool, uncertified: tuple) -> dict:
    """``info["shield"]`` as it was built from the result's properties."""
    info = {
        "intervened": result.intervened,  # type: ignore[attr-defined]
        "feasible": result.feasible,  # type: ignore[attr-defined]
        "correction_norm": result.correction_norm,  # type: ignore[attr-defined]
        "min_barrier": result.min_barrier,  # type: ignore[attr-defined]
        "fallback": result.fallback or "",  # type: ignore[attr-defined]
        "fallback_used": result.fallback is not None,  # type: ignore[attr-defined]
        "backend": result.backend,  # type: ignore[attr-defined]
        "proposed_action": result.proposed,  # type: ignore[attr-defined]
        "safe_action": result.action,  # type: ignore[attr-defined]
        "max_slack": max(result.slack) if result.slack else 0.0,  # type: ignore[attr-defined]
        "uncertified": "; ".join(uncertified),
    }
    if solve_time:
        info["solve_time_us"] = 1e6 * result.solve_time  # type: ignore[attr-defined]
    return info


def _same_info(a: dict, b: dict) -> None:
    assert list(a) == list(b)
    for key in a:
        if isinstance(a[key], np.ndarray):
            assert a[key] is b[key]
        elif isinstance(a[key], float) and math.isnan(a[key]):
            assert math.isnan(b[key])
        else:
            assert a[key] == b[key] and type(a[key]) is type(b[key]), key


def test_shield_info_equals_the_reference_on_every_kind_of_decision() -> None:
    env = gym.make(ACC).unwrapped
    env.reset(seed=0, options={"state": (20.0, 14.0, 30.0)})
    x = env.state
    results = [
        SafetyFilter(env.safety).filter(np.array([20.0, 14.0, 150.0]), np.array([-0.5])),  # passes
        SafetyFilter(env.safety).filter(x, np.array([1.0])),  # a QP answer
        SafetyFilter(env.safety).filter(x, np.array([np.nan])),  # backup
        SafetyFilter(env.safety).filter(np.array([np.nan, 1.0, 2.0]), np.array([0.0])),
        SafetyFilter(env.safety, relax="slack").filter(np.array([30.0, 0.0, 0.5]), np.array([1.0])),
    ]
    assert {r.backend for r in results} >= {"none", "backup"}
    assert any(r.fallback == "infeasible" for r in results)
    for r in results:
        for solve_time in (True, False):
            for reasons in ((), ("a",), ("a", "b")):
                _same_info(
                    shield_info(r, solve_time, reasons),
                    _shield_info_reference(r, solve_time, reasons),
                )


@pytest.mark.parametrize(("env_id", "kwargs"), [(ARM, {}), (ACC, {"dt": 0.5})])
def test_the_wrapper_reports_the_reference_info_and_the_spec_reasons(
    env_id: str, kwargs: dict
) -> None:
    env = CBFSafetyWrapper(gym.make(env_id, **kwargs))
    for episode in range(2):
        env.reset(seed=episode)
        for _ in range(40):
            _, _, terminated, truncated, info = env.step(env.action_space.sample())
            spec = env.unwrapped.safety
            expected = _shield_info_reference(env.last_result, True, spec.uncertified)
            _same_info(info["shield"], expected)
            if terminated or truncated:
                break


def _decision(result: object) -> tuple:
    """Everything a FilterResult says but its timing, comparable with ``==`` (nan as a str)."""
    fields = ("intervened", "feasible", "values", "slack", "backend", "rows", "rhs",
              "fallback", "message")  # fmt: skip
    out = tuple(repr(getattr(result, f)) for f in fields)
    action = np.asarray(result.action)  # type: ignore[attr-defined]
    return (*out, action.tobytes(), action.dtype, repr(result.correction_norm))  # type: ignore[attr-defined]


def _fast_plain_and_no_kernel(spec, options: dict) -> tuple:
    """The filter on ``spec``, on it without its flat terms (the general path), and on
    it without its compiled kernel (the flat terms from ``fused_terms_flat``)."""
    import dataclasses

    return (
        SafetyFilter(spec, **options),
        SafetyFilter(dataclasses.replace(spec, fused_terms_flat=None), **options),
        SafetyFilter(dataclasses.replace(spec, fused_terms_kernel=None), **options),
    )


PROPOSALS = [0.0, 1.0, -1.0, 0.5, -0.3, 1.0 + 1e-12, -1.0 - 1e-12, 2.0, -7.0, 1e300, -1e300,
             math.inf, -math.inf, math.nan, 5e-324, -0.0]  # fmt: skip


@pytest.mark.parametrize("options", [*FILTER_OPTIONS, {"relax": "slack"}])
def test_one_input_compiled_decision_equals_the_general_path(options: dict) -> None:
    """``SafetySpec.fused_terms_flat``'s one-pass filter decides as the general path does.

    The same filter with the flat terms removed from its spec is the reference: every
    field of the result (the action to the bit, the rows, the backend, the fallback)
    agrees, over states across the cruise region (certified draws, extreme and
    non-finite states, states along episodes) and proposals at every extreme.
    """

    rng = np.random.default_rng(11)
    from safe_envs.cruise import AdaptiveCruiseEnv

    configs = [{}, {"lead_profile": "stop_and_go"}]
    configs += [AdaptiveCruiseEnv.sample_certified_kwargs(rng) for _ in range(4)]
    engaged = {0: 0, 1: 0}
    for kwargs in configs:
        env = gym.make(ACC, **kwargs).unwrapped
        env.reset(seed=int(rng.integers(1000)))
        fast, plain, no_kernel = _fast_plain_and_no_kernel(env.safety, options)
        assert plain._flat_terms is None and no_kernel._terms_kernel is None
        assert fast._terms_kernel is not None
        linear = not callable(options.get("alpha")) and options.get("form") != "reciprocal"
        assert (fast._flat_terms is not None) == linear
        if not linear:
            return  # the general path alone decides: nothing to compare
        states = _acc_states(rng)[:70]
        for _ in range(20):
            env.step(env.action_space.sample())
            states.append(env.state)
        states += [np.array([v, vl, d]) for v, vl, d in rng.uniform(-5, 40, (20, 3))]
        for x in states:
            for u in [*PROPOSALS, *rng.uniform(-1.5, 1.5, 2)]:
                proposal = np.array([u])
                with np.errstate(all="ignore"):
                    a, b = fast.filter(x, proposal), plain.filter(x, proposal)
                    c = no_kernel.filter(x, proposal)
                    d = fast.filter(x.tolist(), [u])  # (converted on the way in)
                assert _decision(a) == _decision(b) == _decision(c) == _decision(d), (x, u)
                if a.backend == "none":
                    engaged[0] += 1
                elif a.backend == "exact:interval":
                    engaged[1] += 1
    assert engaged[0] > 100 and engaged[1] > 100  # both outcomes were drawn


@pytest.mark.parametrize("options", [*FILTER_OPTIONS, {"relax": "slack"}, {"solver": "clarabel"}])
def test_the_compiled_proposal_check_answers_as_the_general_path(options: dict) -> None:
    """Specs with flat terms outside the one-input decision (ArmReach's several inputs;
    a one-input spec on another solver): the compiled pass (:func:`_rows_met`) answers
    the proposals that meet every row and the box, and every call, passing or not,
    agrees field for field with the same filter without the flat terms, along the same
    sequence of calls (warm starts included): certified ArmReach draws (links, obstacles,
    noise, periods), states along episodes and at random, extreme and non-finite states,
    proposals at every extreme in each coordinate."""

    from safe_envs.arm_reach import ArmReachEnv

    rng = np.random.default_rng(41)
    linear = not callable(options.get("alpha")) and options.get("form") != "reciprocal"
    configs = [(ARM, {}), (ARM, {"n_obstacles": 3}), (ACC, {})]
    configs += [(ARM, ArmReachEnv.sample_certified_kwargs(rng)) for _ in range(3)]
    answered = 0
    for env_id, kwargs in configs:
        env = gym.make(env_id, **kwargs).unwrapped
        env.reset(seed=int(rng.integers(1000)))
        fast, plain, no_kernel = _fast_plain_and_no_kernel(env.safety, options)
        if env_id == ACC and fast._flat_terms is not None:
            continue  # the one-input decision answers there (its own test)
        assert (fast._flat_check is not None) == (linear and not fast._screen), options
        if fast._flat_check is None:
            continue  # the general path alone decides: nothing to compare
        m = env.action_space.shape[0]
        states = []
        for _ in range(20):
            env.step(env.action_space.sample())
            states.append(env.state)
        states += list(rng.uniform(-4, 4, (12, env.state.shape[0])))
        states += [np.full(env.state.shape, v) for v in (math.nan, math.inf, 1e300)]
        for x in states:
            proposals = list(rng.uniform(-1.2, 1.2, (4, m)))
            for v in PROPOSALS:
                u = rng.uniform(-1, 1, m)
                u[int(rng.integers(m))] = v
                proposals.append(u)
            for u in proposals:
                with np.errstate(all="ignore"):
                    a, b, c = fast.filter(x, u), plain.filter(x, u), no_kernel.filter(x, u)
                assert _decision(a) == _decision(b) == _decision(c), (env_id, kwargs, x, u)
                answered += a.backend == "none"
    assert answered > (200 if linear else -1)


def test_the_cruise_flat_terms_are_the_fused_terms() -> None:
    rng = np.random.default_rng(5)
    env = gym.make(ACC, lead_profile="stop_and_go").unwrapped
    env.reset(seed=3)
    spec = env.safety
    for x in _acc_states(rng):
        t = spec.fused_terms_flat(x).tolist()
        values, drift, inputs, worst, rates = spec.fused_terms(x)
        assert t == [*values, *drift, *(g for row in inputs for g in row), *worst, *rates]


TORQUE = "safe_envs/TorqueArmReach-v0"


@pytest.mark.parametrize("options", [*FILTER_OPTIONS, {"relax": "slack"}])
def test_many_row_flat_terms_are_screened_as_the_general_path_screens_them(options: dict) -> None:
    """``fused_terms_flat`` of a spec with many rows (TorqueArmReach): the filter assembles
    and screens the flat array in place, and decides every call as it does from
    ``fused_terms`` (the spec without the flat terms is the reference): actions to the
    bit, rows, backends, fallbacks, warm starts along the same sequence of calls, over
    certified draws, states along episodes, extreme and non-finite states, and
    proposals at every extreme."""
    import dataclasses

    from safe_envs.torque_arm import TorqueArmReachEnv

    rng = np.random.default_rng(23)
    draws = [TorqueArmReachEnv.sample_certified_kwargs(rng) for _ in range(2)]
    configs = [{"n_obstacles": 3}, *draws]
    backends: set[str] = set()
    screened = 0
    for kwargs in configs:
        env = gym.make(TORQUE, **kwargs).unwrapped
        env.reset(seed=int(rng.integers(1000)))
        n = env.n_links
        fast = SafetyFilter(env.safety, **options)
        plain = SafetyFilter(dataclasses.replace(env.safety, fused_terms_flat=None), **options)
        assert plain._flat_screen is None
        assert (fast._flat_screen is not None) == fast._screen  # many rows: screened, flat
        screened += fast._screen
        states, driver = [], SafetyFilter(env.safety)
        for _ in range(25):
            env.step(driver.filter(env.state, rng.uniform(-1.5, 1.5, n)).action)
            states.append(env.state.copy())
        for scale in (1e3, 1e8, 1e300):
            states.append(states[-1] * scale)
        for bad in (math.nan, math.inf):
            x = states[0].copy()
            x[n] = bad
            states.append(x)
        extremes = [np.full(n, v) for v in (0.0, 1.0, -1.0, 1e300, -1e300, math.nan, 5e-324)]
        mixed = np.ones(n)
        mixed[0] = math.inf
        for x in states:
            for u in [*extremes, mixed, *rng.uniform(-3, 3, (3, n))]:
                with np.errstate(all="ignore"):
                    a, b = fast.filter(x, u), plain.filter(x, u)
                assert _decision(a) == _decision(b), (kwargs, x, u)
                backends.add(a.backend)
    assert screened >= 2 and len(backends) >= 3, backends
    # a proposal kept as it is, too (with a gain far below 1 / dt every draw's rows bind)
    assert "none" in backends or "alpha" in options, backends


def test_the_torque_arm_flat_terms_are_the_fused_terms() -> None:
    from safe_envs.torque_arm import TorqueArmReachEnv

    rng = np.random.default_rng(4)
    for kwargs in ({"n_obstacles": 3}, TorqueArmReachEnv.sample_certified_kwargs(rng)):
        env = gym.make(TORQUE, **kwargs).unwrapped
        env.reset(seed=1)
        spec = env.safety
        states = rng.uniform(-2, 2, (20, 2 * env.n_links))
        batch = spec.fused_terms_flat(states)  # a batch: each row the single state's numbers
        for x, row in zip(states, batch, strict=True):
            assert row.tolist() == spec.fused_terms_flat(x).tolist()
        for x in states:
            t = spec.fused_terms_flat(x).tolist()
            values, drift, inputs, worst, rates = (np.asarray(a) for a in spec.fused_terms(x))
            assert len(t) == values.size * (4 + env.n_links)
            flat = [*values, *drift, *inputs.reshape(-1), *worst, *rates]
            assert t == [float(v) for v in flat]


BATCH_OPTIONS = [{}, {"robust": False}, {"sampled_data": False}, {"alpha": 3.0}, {"relax": "slack"}]


@pytest.mark.parametrize("options", BATCH_OPTIONS)
def test_the_one_input_batch_decides_every_state_as_the_single_filter(options: dict) -> None:
    """``filter_batch`` on flat terms (AdaptiveCruise): each state's action, flags,
    correction and barrier values equal the single call's to the bit, over certified
    draws of the cruise region, extreme and non-finite states and extreme proposals."""
    from safe_envs.cruise import AdaptiveCruiseEnv
    from wrappers.filter import BATCH_LOOP_MAX

    rng = np.random.default_rng(31)
    configs = [{}, *(AdaptiveCruiseEnv.sample_certified_kwargs(rng) for _ in range(3))]
    undecided = 0
    for kwargs in configs:
        env = gym.make(ACC, **kwargs).unwrapped
        env.reset(seed=int(rng.integers(1000)))
        f = SafetyFilter(env.safety, **options)
        assert f._flat_terms is not None
        X = np.array(_acc_states(rng) + [list(v) for v in rng.uniform(-5, 40, (60, 3))])
        X[::29, 1] = math.nan
        X[5::31, 2] = math.inf
        U = rng.uniform(-1.5, 1.5, (len(X), 1))
        U[::7, 0] = rng.choice(PROPOSALS, len(U[::7]))
        assert len(X) > BATCH_LOOP_MAX
        with np.errstate(all="ignore"):
            batch = f.filter_batch(X, U)
            for i, (x, u) in enumerate(zip(X, U, strict=True)):
                single = f.filter(x, u)
                assert batch.actions[i].tobytes() == single.action.tobytes(), (x, u)
                assert batch.intervened[i] == single.intervened
                assert batch.feasible[i] == (single.feasible and single.fallback is None)
                assert batch.fallback[i] == (single.fallback is not None)
                assert repr(float(batch.correction_norm[i])) == repr(single.correction_norm)
                assert repr(batch.barrier_values[i].tolist()) == repr(list(single.values))
        undecided += len(batch.details)
    assert undecided > 0  # the non-finite states reached filter()


@pytest.mark.parametrize("k", [1, 2, 3])
def test_the_batch_decision_kernel_is_the_single_decision_row_by_row(k: int) -> None:
    """The vectorised :func:`_one_input_batch_decisions` (rows outer, states inner) gives
    each state's action and verdict of :func:`_one_input_decision` to the bit, on terms
    drawn to hit every branch: zero rows (of both signs) with negative and positive
    bounds, signed zero bounds, huge, tiny and non-finite numbers, every option, both
    memory layouts of the terms."""
    from wrappers.filter import (
        ROW_TOL,
        _decision_constants,
        _one_input_batch_decisions,
        _one_input_decision,
    )

    rng = np.random.default_rng(k)
    n = 3000
    special = np.array([0.0, -0.0, 1.0, -1.0, 1e300, -1e300, 5e-324, math.inf, -math.inf,
                        math.nan, 1e-9, -1e-9, 3.0])  # fmt: skip
    T = rng.normal(0, 2, (n, 5 * k))
    mask = rng.random(T.shape) < 0.15
    T[mask] = rng.choice(special, mask.sum())
    u = rng.uniform(-1.5, 1.5, n)
    u[::5] = rng.choice(np.array(PROPOSALS), len(u[::5]))
    seen = set()
    for lo, hi in ((-1.0, 1.0), (-3.0, 0.5), (-math.inf, math.inf)):
        for cap, gain, robust, half_dt in ((2.0, 2.0, True, 0.05), (0.7, 5.0, False, 0.0)):
            for layout in (np.ascontiguousarray(T), np.asfortranarray(T)):
                args = (lo, hi, cap, gain, robust, half_dt, ROW_TOL)
                with np.errstate(all="ignore"):
                    act, decided = _one_input_batch_decisions(layout, u, *args)
                rhs, g = np.empty(k), np.empty(k)
                p = _decision_constants(lo, hi, cap, gain, robust, half_dt)
                for i in range(n):
                    code, v = _one_input_decision(T[i], u[i : i + 1], p, rhs, g)
                    assert np.float64(v).tobytes() == act[i].tobytes(), (i, T[i], u[i], args)
                    assert decided[i] == (code != 2)
                    seen.add(code)
    assert seen == {0, 1, 2}


def test_a_terms_kernel_must_write_the_flat_terms() -> None:
    """``SafetySpec.fused_terms_kernel`` is checked against ``fused_terms_flat`` to the
    bit at the probe state: a kernel that writes other numbers (here the right ones
    but one, in the last bit), or a declaration that is not ``(kernel, args)``, is
    refused at construction, naming the field."""
    import dataclasses

    from safe_envs.errors import SpecificationError

    env = gym.make(ACC).unwrapped
    env.reset(seed=0)
    spec = env.safety
    kernel, args = spec.fused_terms_kernel
    assert spec.fused_terms_flat is not None

    def off_by_one_ulp(x, *a):
        kernel(x, *a)
        a[-1][0] = np.nextafter(a[-1][0], np.inf)

    with pytest.raises(SpecificationError, match="fused_terms_kernel disagrees"):
        dataclasses.replace(spec, fused_terms_kernel=(off_by_one_ulp, args))
    with pytest.raises(SpecificationError, match="fused_terms_kernel must be a pair"):
        dataclasses.replace(spec, fused_terms_kernel=kernel)
    with pytest.raises(SpecificationError, match="not callable"):
        dataclasses.replace(spec, fused_terms_kernel=(None, args))

    def raises(x, *a):
        raise FloatingPointError("boom")

    with pytest.raises(SpecificationError, match="failed at the probe state.*boom"):
        dataclasses.replace(spec, fused_terms_kernel=(raises, args))
    with pytest.raises(SpecificationError, match="failed at the probe state"):
        dataclasses.replace(spec, fused_terms_kernel=(kernel, ()))  # an argument short

    @numba.njit
    def past_the_end(x, consts, out):  # the right numbers, and one more (no bounds checks)
        kernel(x, consts, out)
        out[out.shape[0]] = 1.0

    with pytest.raises(SpecificationError, match="wrote past the end"):
        dataclasses.replace(spec, fused_terms_kernel=(past_the_end, args))
    # the arguments are read once: an iterator is kept as the tuple it gave
    once = dataclasses.replace(spec, fused_terms_kernel=(kernel, iter(args)))
    x, u = env.state, np.array([0.3])
    assert _decision(SafetyFilter(once).filter(x, u)) == _decision(SafetyFilter(spec).filter(x, u))
    # without fused_terms_flat the kernel is not used, so not checked
    inert = dataclasses.replace(spec, fused_terms_flat=None, fused_terms_kernel=(None, ()))
    assert SafetyFilter(inert)._terms_kernel is None


@pytest.mark.parametrize("env_id", [ACC, ARM])
def test_a_copied_filter_answers_as_the_original(env_id: str) -> None:
    """Pickled, deep-copied: the same answers field for field (the one-input path reads
    its rows through a view of the compiled decision's buffer, which a copy rebuilds)."""
    import copy
    import pickle

    env = gym.make(env_id).unwrapped
    env.reset(seed=3)
    rng = np.random.default_rng(3)
    original = SafetyFilter(env.safety)
    copies = [pickle.loads(pickle.dumps(original)), copy.deepcopy(original)]
    # as pickled before the spec's kernel and the packed constants existed
    older = copy.deepcopy(original)
    state = dict(vars(older))
    for name in ("_terms_kernel", "_terms_kernel_args", "_terms_out", "_constants"):
        del state[name]
    older.__dict__.clear()
    older.__setstate__(state)
    copies.append(older)
    for _ in range(40):
        env.step(env.action_space.sample())
        x, u = env.state, rng.uniform(-1.3, 1.3, env.action_space.shape)
        want = _decision(original.filter(x, u))
        for other in copies:
            assert _decision(other.filter(x, u)) == want, (x, u)


def test_a_fast_path_left_over_from_other_barriers_is_refused() -> None:
    """Replacing the barriers but keeping a fast path would filter with rows nobody
    declared: the spec refuses it at construction, naming the fast path."""
    import dataclasses

    from safe_envs.errors import SpecificationError

    env = gym.make(ACC).unwrapped
    env.reset(seed=0)
    spec = env.safety

    def tenfold(rate):
        return lambda x, dt: 10.0 * np.asarray(rate(x, dt))

    tight = tuple(dataclasses.replace(b, rate_bound=tenfold(b.rate_bound)) for b in spec.barriers)
    with pytest.raises(SpecificationError, match="fused_terms_flat.*rate bounds"):
        dataclasses.replace(spec, barriers=tight, fused_terms=None, stacked_barriers=None)
    with pytest.raises(SpecificationError, match="stacked_barriers.*values"):
        dataclasses.replace(spec, barriers=spec.barriers[::-1])
    cleared = dataclasses.replace(
        spec, barriers=tight, fused_terms=None, fused_terms_flat=None, stacked_barriers=None
    )
    x, u = env.state, np.ones(1)
    reference = SafetyFilter(cleared).filter(x, u)
    batch = SafetyFilter(cleared).filter_batch(np.repeat(x[None], 12, 0), np.ones((12, 1)))
    assert batch.actions[0].tolist() == reference.action.tolist()
    assert reference.action[0] < SafetyFilter(spec).filter(x, u).action[0]  # the tighter rows act
