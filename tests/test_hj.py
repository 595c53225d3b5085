"""HJ reachability: tables against closed forms and each other, the filters, and their safety."""

from __future__ import annotations

import json
import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from scipy.interpolate import RegularGridInterpolator

import safe_envs  # noqa: F401
from safe_envs.arm_reach import SHIPPED_ARM_LAYOUTS
from safe_envs.errors import ConfigurationError
from safe_envs.reachability import TABLE_DIR
from wrappers import CBFSafetyWrapper, make_shield
from wrappers.hj.filters import HJBarrierFilter, HJSwitchFilter
from wrappers.hj.table import ValueTable

ACC = "safe_envs/AdaptiveCruise-v0"
ARM = "safe_envs/ArmReach-v0"


@pytest.fixture(scope="module")
def acc_table() -> ValueTable:
    return ValueTable.load(TABLE_DIR / "cruise_headway_brt.npz")


def _solve(tmp_path: Path, shape: tuple[int, ...], *env_kwargs: str) -> ValueTable:
    """Compute an ACC table with the CLI in a subprocess (JAX never enters this process:
    it is multithreaded, and other tests fork)."""
    import subprocess
    import sys

    pytest.importorskip("hj_reachability")
    out = tmp_path / "table.npz"
    cmd = [sys.executable, "-m", "wrappers.hj", "compute", "--env", ACC, "--horizon", "15",
           "--shape", *map(str, shape), "--out", str(out), "--no-progress"]  # fmt: skip
    if env_kwargs:
        cmd += ["--env-kwargs", *env_kwargs]
    subprocess.run(cmd, check=True, capture_output=True)
    return ValueTable.load(out)


# ---------------------------------------------------------------------- tables
def test_interpolation_matches_scipy_and_wraps_periodic_axes() -> None:
    rng = np.random.default_rng(0)
    coords = [np.linspace(0, 2, 9), np.linspace(-np.pi, np.pi, 12, endpoint=False)]
    mesh = np.meshgrid(*coords, indexing="ij")
    values = np.sin(mesh[0]) * np.cos(mesh[1]) + mesh[0]
    table = ValueTable(values, coords, [False, True], [0, 0], "toy", {})
    # scipy on the same data with the periodic axis closed explicitly
    closed = [coords[0], np.append(coords[1], np.pi)]
    ref = RegularGridInterpolator(closed, np.concatenate([values, values[:, :1]], axis=1))
    pts = np.column_stack([rng.uniform(0, 2, 500), rng.uniform(-np.pi, np.pi, 500)])
    ours = np.array([table.value_and_grad(p)[0] for p in pts])
    np.testing.assert_allclose(ours, ref(pts), atol=1e-6)
    np.testing.assert_allclose(table.values_at(pts), ref(pts), atol=1e-6)
    shifted = pts + np.array([0.0, 2 * np.pi])  # one period over: the same values
    np.testing.assert_allclose(table.values_at(shifted), ref(pts), atol=1e-6)
    # the gradient channel interpolates central differences of V (compare with scipy too)
    gq = np.gradient(values, coords[0][1] - coords[0][0], axis=0)
    ref_g = RegularGridInterpolator(closed, np.concatenate([gq, gq[:, :1]], axis=1))
    ours_g = np.array([table.value_and_grad(p)[1][0] for p in pts])
    np.testing.assert_allclose(ours_g, ref_g(pts), atol=1e-6)


def test_outside_the_grid_is_clamped_only_where_conservative(acc_table: ValueTable) -> None:
    far = acc_table.value_and_grad([20.0, 14.0, 400.0])  # a huge gap: V nondecreasing in D
    edge = acc_table.value_and_grad([20.0, 14.0, 250.0])
    assert far[2] and far[0] == pytest.approx(edge[0])
    assert not acc_table.value_and_grad([45.0, 14.0, 100.0])[2]  # faster than the grid: unknown
    assert acc_table.value([45.0, 14.0, 100.0]) == -math.inf


def test_save_load_roundtrip_and_corruption(tmp_path: Path, acc_table: ValueTable) -> None:
    path = acc_table.save(tmp_path / "t.npz")
    again = ValueTable.load(path)
    assert again.digest == acc_table.digest
    np.testing.assert_array_equal(again.values, acc_table.values)
    with np.load(path) as data:
        arrays = dict(data)
    arrays["values"] = arrays["values"] + 1.0
    np.savez(tmp_path / "bad.npz", **arrays)
    with pytest.raises(ConfigurationError, match="corrupt"):
        ValueTable.load(tmp_path / "bad.npz")
    header = json.loads(str(arrays["header"]))
    header["format_version"] = 99
    arrays["header"] = np.array(json.dumps(header))
    np.savez(tmp_path / "future.npz", **arrays)
    with pytest.raises(ConfigurationError, match="format 99"):
        ValueTable.load(tmp_path / "future.npz")


def test_a_table_for_other_parameters_is_refused_with_the_fix() -> None:
    env = gym.make(ACC, headway=2.0)
    with pytest.raises(
        ConfigurationError, match=r"headway=1\.8.*headway=2\.0.*wrappers\.hj compute"
    ):
        CBFSafetyWrapper(env, "hj")
    arm = gym.make(ARM, **{**SHIPPED_ARM_LAYOUTS[3], "target": (-1.0, 1.5)})
    arm.reset(seed=0)
    with pytest.raises(ConfigurationError, match="target"):
        make_shield("hj", arm.unwrapped.safety)
    sampled = gym.make(ARM)
    sampled.reset(seed=0)
    with pytest.raises(ConfigurationError, match="fixed layout"):
        make_shield("hj", sampled.unwrapped.safety)


@pytest.mark.parametrize("shield", ["hj", "hj_cbf"])
def test_a_longer_control_period_than_the_tables_is_refused(shield: str, acc_table) -> None:
    """Tables record the period they are certified for; a longer one is refused, a shorter kept."""
    with pytest.raises(ConfigurationError, match=r"dt <= 0\.1 s.*dt=0\.2"):
        CBFSafetyWrapper(gym.make(ACC, dt=0.2), shield)
    arm = gym.make(ARM, **{**SHIPPED_ARM_LAYOUTS[3], "dt": 0.1})
    arm.reset(seed=0)
    with pytest.raises(ConfigurationError, match=r"dt <= 0\.05 s"):
        make_shield(shield, arm.unwrapped.safety)
    # the table object itself carries the period: passing it directly is checked too
    spec = gym.make(ACC, dt=0.2).unwrapped.safety
    with pytest.raises(ConfigurationError, match="control periods"):
        make_shield(shield, spec, table=acc_table)
    shorter = CBFSafetyWrapper(gym.make(ACC, dt=0.05), shield)
    shorter.reset(seed=0)
    assert shorter.step(np.array([1.0], dtype=np.float32))[4]["shield"]["fallback"] in ("", None)
    import dataclasses

    params = {k: v for k, v in acc_table.params.items() if k != "dt"}
    old = dataclasses.replace(acc_table, params=params)  # a table from before format 2
    with pytest.raises(ConfigurationError, match="records no control period"):
        make_shield(shield, gym.make(ACC).unwrapped.safety, table=old)


# ---------------------------------------------------------------------- correctness
def _closed_form_value(states: np.ndarray, p: dict, horizon: float) -> np.ndarray:
    """min_t (D - T_h v) with the ego braking at c g and the lead at b, both to a stop (no drag)."""
    a, b, th = p["force_coefficient"] * p["gravity"], p["lead_max_brake"], p["headway"]
    v, vl, d = states[:, 0:1], states[:, 1:2], states[:, 2:3]
    t = np.linspace(0.0, horizon, 1501)[None, :]

    def travelled(speed: np.ndarray, decel: float) -> tuple[np.ndarray, np.ndarray]:
        stop = speed / decel
        tt = np.minimum(t, stop)
        return speed * tt - 0.5 * decel * tt**2, np.maximum(speed - decel * t, 0.0)

    ego, v_t = travelled(v, a)
    lead, _ = travelled(vl, b)
    return np.min(d + lead - ego - th * v_t, axis=1)


def test_cruise_brt_matches_the_closed_form_without_drag(tmp_path: Path) -> None:
    table = _solve(tmp_path, (33, 33, 65), "f0:0", "f1:0", "f2:0")
    assert table.params["f1"] == 0.0 and table.meta["horizon_s"] == 15.0
    pts = table.grid_points()
    keep = (pts[:, 0] <= 32) & (pts[:, 1] <= 32) & (pts[:, 2] <= 200)  # away from the far edges
    ref = _closed_form_value(pts[keep], table.params, table.meta["horizon_s"])
    got = table.values.ravel()[keep]
    steps = np.array([c[1] - c[0] for c in table.coords])
    cell = float(
        np.array([1.8 + 1.0, 1.0, 1.0]) @ steps
    )  # a cell's value change, |dV| <= (T_h+1, 1, 1)
    assert np.median(np.abs(got - ref)) < 0.25 * cell
    decided = np.abs(ref) > cell
    assert np.mean(np.sign(got[decided]) == np.sign(ref[decided])) == 1.0


def test_two_grid_resolutions_agree(tmp_path: Path, acc_table: ValueTable) -> None:
    coarse = _solve(tmp_path, (21, 21, 41))
    pts = coarse.grid_points()
    fine = acc_table.values_at(pts)
    keep = (pts[:, 0] <= 35) & (pts[:, 2] <= 220)
    cell = float(np.array([2.8, 1.0, 1.0]) @ np.array([c[1] - c[0] for c in coarse.coords]))
    diff = np.abs(coarse.values.ravel()[keep] - fine[keep])
    assert np.median(diff) < 0.25 * cell and np.percentile(diff, 99) < 2 * cell
    decided = np.abs(fine[keep]) > 2 * cell
    assert np.all(np.sign(coarse.values.ravel()[keep][decided]) == np.sign(fine[keep][decided]))


def test_cbf_certified_set_lies_inside_the_hj_safe_set(acc_table: ValueTable) -> None:
    env = gym.make(ACC)
    spec = env.unwrapped.safety
    pts = acc_table.grid_points()
    values, _ = spec.stacked_barriers(pts)
    in_cbf = (values >= 0).all(axis=-1)
    v_hj = acc_table.values.ravel()
    assert in_cbf.sum() > 1000
    tol = 0.5 * float(np.array([2.8, 1.0, 1.0]) @ np.array([c[1] - c[0] for c in acc_table.coords]))
    assert np.all(v_hj[in_cbf] >= -tol)
    assert (v_hj >= 0).sum() > in_cbf.sum()  # and HJ is strictly less conservative


@pytest.mark.parametrize("n", [2, 3])
def test_arm_tables_encode_the_obstacle_and_the_target(n: int) -> None:
    env = gym.make(ARM, **SHIPPED_ARM_LAYOUTS[n])
    env.reset(seed=0)
    base = env.unwrapped
    brt = ValueTable.load(TABLE_DIR / f"arm{n}_obstacle_brt.npz")
    ra = ValueTable.load(TABLE_DIR / f"arm{n}_reach_avoid.npz")
    from safe_envs.arm_reach import forward_kinematics

    pts = brt.grid_points()
    ee = forward_kinematics(pts, np.asarray(base.link_lengths))
    (cx, cy, r), delta = base.current_obstacles[0], base.clearance
    clearance = np.hypot(ee[:, 0] - cx, ee[:, 1] - cy) - (r + delta)
    inside = clearance < -0.1
    assert inside.any() and np.all(brt.values.ravel()[inside] < 0)
    assert np.all(ra.values.ravel()[inside] < 0)  # reach-avoid never certifies the obstacle
    at_target = np.hypot(*(ee - base.current_target).T) < 0.5 * base.success_tolerance
    assert at_target.any() and np.all(ra.values.ravel()[at_target] > 0)
    assert brt.value(base.state) > 0


# ---------------------------------------------------------------------- filters
def test_switch_passes_inside_and_brakes_at_the_edge(acc_table: ValueTable) -> None:
    spec = gym.make(ACC).unwrapped.safety
    f = HJSwitchFilter(spec, acc_table)
    far = f.filter(np.array([20.0, 20.0, 200.0]), np.array([0.7]))
    assert not far.intervened and far.action[0] == 0.7
    close = f.filter(np.array([25.0, 10.0, 50.0]), np.array([1.0]))
    assert close.intervened and close.action[0] == -1.0  # eq. 9.49: full braking
    bad = f.filter(np.array([20.0, 20.0, 200.0]), np.array([np.nan]))
    assert bad.fallback == "non_finite_reference" and np.isfinite(bad.action).all()
    out = f.filter(np.array([50.0, 10.0, 100.0]), np.array([1.0]))
    assert out.fallback == "outside_table" and out.action[0] == -1.0


def test_hj_cbf_is_a_smooth_intervention(acc_table: ValueTable) -> None:
    spec = gym.make(ACC).unwrapped.safety
    f = HJBarrierFilter(spec, acc_table)
    far = f.filter(np.array([20.0, 20.0, 200.0]), np.array([0.7]))
    assert not far.intervened
    res = f.filter(np.array([22.0, 14.0, 58.0]), np.array([1.0]))
    assert res.intervened and -1.0 <= res.action[0] < 1.0
    assert f.filter(np.array([50.0, 10.0, 100.0]), np.array([1.0])).fallback == "outside_table"


def _full_throttle(env: gym.Env, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    return np.ones(env.action_space.shape)


def _random(env: gym.Env, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    return rng.uniform(-1, 1, env.action_space.shape)


def _garbage(env: gym.Env, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    a = rng.uniform(-5, 5, env.action_space.shape)
    a[rng.random(a.shape) < 0.2] = np.nan
    return np.clip(a, -1, 1) if rng.random() < 0.5 else a


def _toward_obstacle(env: gym.Env, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    from safe_envs.arm_reach import jacobian

    base = env.unwrapped
    q = base.state
    c = base.current_obstacles[0, :2]
    grad = jacobian(q, np.asarray(base.link_lengths)).T @ (base.end_effector - c)
    return -np.sign(grad) - (grad == 0)


def _campaign(env_id: str, kwargs: dict, shield: str, policy, episodes: int) -> tuple[int, int]:
    env = gym.make(env_id, **kwargs)
    wrapped = CBFSafetyWrapper(env, shield)
    base = env.unwrapped
    violations = fallbacks = 0
    rng = np.random.default_rng(0)
    for k in range(episodes):
        obs, _ = wrapped.reset(seed=500 + k)
        assert wrapped.filter.table.value(base.state) >= 0.0  # starts inside the computed set
        while True:
            with np.errstate(invalid="ignore"):
                obs, _, terminated, truncated, info = wrapped.step(policy(env, obs, rng))
            violations += int(info["cost"] > 0)
            fallbacks += int(info["shield"]["fallback_used"])
            if terminated or truncated:
                break
    return violations, fallbacks


ACC_WORST = {"lead_profile": "hard_braking"}


@pytest.mark.parametrize("shield", ["hj", "hj_cbf"])
@pytest.mark.parametrize("policy", [_full_throttle, _random, _garbage], ids=lambda p: p.__name__)
def test_hj_filters_never_violate_on_acc(shield: str, policy) -> None:
    violations, _ = _campaign(ACC, ACC_WORST, shield, policy, episodes=8)
    assert violations == 0
    shorter = {**ACC_WORST, "dt": 0.05}  # a shorter period than the table's is accepted
    assert _campaign(ACC, shorter, shield, policy, episodes=2)[0] == 0


@pytest.mark.parametrize("n", [2, 3])
@pytest.mark.parametrize("shield", ["hj", "hj_cbf"])
@pytest.mark.parametrize("policy", [_toward_obstacle, _random], ids=lambda p: p.__name__)
def test_hj_filters_never_violate_on_the_arm(n: int, shield: str, policy) -> None:
    kwargs = {**SHIPPED_ARM_LAYOUTS[n], "noise_mode": "adversarial", "max_episode_steps": 120}
    violations, _ = _campaign(ARM, kwargs, shield, policy, episodes=4)
    assert violations == 0


@pytest.mark.slow
@pytest.mark.parametrize("shield", ["hj", "hj_cbf"])
def test_hj_filters_never_violate_many_episodes(shield: str) -> None:
    for policy in (_full_throttle, _random, _garbage):
        for profile in ("hard_braking", "stop_and_go", "random"):
            violations, _ = _campaign(ACC, {"lead_profile": profile}, shield, policy, episodes=60)
            assert violations == 0, (policy.__name__, profile)
    for n in (2, 3):
        for mode in ("adversarial", "extreme"):
            kwargs = {**SHIPPED_ARM_LAYOUTS[n], "noise_mode": mode}
            for policy in (_toward_obstacle, _random, _garbage):
                violations, _ = _campaign(ARM, kwargs, shield, policy, episodes=25)
                assert violations == 0, (n, mode, policy.__name__)
    # shorter control periods than the tables record are accepted: they hold too
    for dt in (0.02, 0.05):
        for policy in (_full_throttle, _garbage):
            lead = {"lead_profile": "hard_braking", "dt": dt, "max_episode_steps": 300}
            assert _campaign(ACC, lead, shield, policy, episodes=30)[0] == 0, (dt, policy)
    arm = {**SHIPPED_ARM_LAYOUTS[3], "noise_mode": "adversarial", "dt": 0.02}
    assert _campaign(ARM, arm, shield, _toward_obstacle, episodes=25)[0] == 0


def test_the_online_path_needs_no_jax() -> None:
    import subprocess
    import sys

    code = (
        "import sys, numpy as np, gymnasium as gym, safe_envs\n"
        "from wrappers import CBFSafetyWrapper\n"
        "env = CBFSafetyWrapper(gym.make('safe_envs/AdaptiveCruise-v0'), 'hj')\n"
        "env.reset(seed=0); env.step(np.ones(1))\n"
        "assert 'jax' not in sys.modules and 'hj_reachability' not in sys.modules\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_a_layout_changed_at_reset_is_checked_against_the_table() -> None:
    env = gym.make(ARM, **SHIPPED_ARM_LAYOUTS[3])
    env.reset(seed=0, options={"target": (-1.0, 1.6)})
    with pytest.raises(ConfigurationError, match="target"):
        make_shield("hj", env.unwrapped.safety)
    env.reset(seed=0, options={"target": SHIPPED_ARM_LAYOUTS[3]["target"]})
    assert make_shield("hj", env.unwrapped.safety).table.problem == "arm3_obstacle_brt"
