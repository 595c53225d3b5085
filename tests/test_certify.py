"""``python -m wrappers.certify`` passes on the package's specs and fails where it must."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest

import safe_envs  # noqa: F401
from safe_envs import Barrier, SafetySpec
from safe_envs.errors import ConfigurationError
from tests.toy import toy_spec
from wrappers import SafetyFilter
from wrappers.certify import certify, certify_env, main, region_kwargs

ACC = "safe_envs/AdaptiveCruise-v0"
ARM = "safe_envs/ArmReach-v0"


def cart_spec() -> SafetySpec:
    """A cart with force input and a wall: ``h = 1 - x`` has relative degree two."""
    wall = Barrier(
        "wall",
        h=lambda x: 1.0 - x[..., 0],
        grad=lambda x: np.stack([-np.ones_like(x[..., 0]), np.zeros_like(x[..., 0])], -1),
        rate_bound=lambda x, dt: np.zeros(np.shape(x)[:-1]),
    )
    return SafetySpec(
        f=lambda x: np.stack([x[..., 1], np.zeros_like(x[..., 1])], -1),
        g=lambda x: np.broadcast_to(np.array([[0.0], [1.0]]), np.shape(x)[:-1] + (2, 1)).copy(),
        dt=0.05,
        action_low=[-1.0],
        action_high=[1.0],
        constraints=(wall,),
        barriers=(wall,),
        backup=lambda x: -np.ones(np.shape(x)[:-1] + (1,)),
        vectorized=True,
        state_box=([-2.0, -2.0], [1.0, 2.0]),
    )


@pytest.mark.parametrize(("env_id", "kwargs"), [(ACC, {}), (ARM, {}), (ARM, {"n_obstacles": 2})])
def test_the_package_specs_pass_at_defaults(env_id: str, kwargs: dict) -> None:
    results = certify_env(env_id, kwargs, samples=20_000, layouts=3)
    for _, report in results:
        assert report.passed, report.problems
        assert report.in_set > 5_000 and report.rate_checks > 0
        assert all(b.worst_margin >= 0 and b.rate_ratio <= 1.0 for b in report.barriers)


def test_a_user_spec_passes_with_an_explicit_box() -> None:
    report = certify(toy_spec(), 20_000, box=([-3.0], [1.0]))
    assert report.passed and report.barriers[0].worst_margin == pytest.approx(0.8)
    with pytest.raises(ConfigurationError, match="state_box"):
        certify(toy_spec(), 100)


def test_relative_degree_two_is_refused_with_a_pointer() -> None:
    report = certify(cart_spec(), 10_000)
    assert not report.passed and report.barriers[0].relative_degree_two
    assert any("relative degree two" in p and "high-order CBF" in p for p in report.problems)
    with pytest.raises(ConfigurationError, match="relative degree two"):
        SafetyFilter(dataclasses.replace(cart_spec(), probe_state=np.array([0.0, 0.5])))


def test_a_false_rate_bound_is_caught() -> None:
    env = gym.make(ARM).unwrapped
    env.reset(seed=0)
    spec = env.safety
    zero = [dataclasses.replace(b, rate_bound=lambda x, dt: np.zeros(np.shape(x)[:-1]))
            for b in spec.barriers]  # fmt: skip
    bad = dataclasses.replace(spec, barriers=tuple(zero), constraints=tuple(zero),
                              fused_terms=None, fused_terms_flat=None)  # fmt: skip
    report = certify(bad, 10_000)
    assert not report.passed
    assert any("rate_bound is false" in p for p in report.problems)


def test_an_uncertifiable_configuration_fails_the_check() -> None:
    """The dense check sees what the construction-time region refuses."""
    env = gym.make(ARM, max_joint_speed=2.0, joint_speed_noise=0.4, dt=0.2).unwrapped
    env.reset(seed=0)
    report = certify(env.safety, 2_000, rate_samples=200)
    assert not report.passed and report.uncertified
    assert report.infeasible > 0 or min(b.worst_margin for b in report.barriers) < 0


def test_the_command_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--env", ACC, "--samples", "5000", "--layouts", "1"]) == 0
    out = capsys.readouterr().out
    assert "headway" in out and "braking" in out and "all specs passed" in out
    assert main(["--env", ACC, "--env-kwargs", "dt:5.0", "--samples", "100"]) == 2
    assert "dt" in capsys.readouterr().err


@pytest.mark.parametrize("env_id", [ACC, ARM])
def test_the_region_interface_gives_constructible_configurations(env_id: str) -> None:
    configs = region_kwargs(env_id, 6, seed=3)
    assert len(configs) >= 6
    for kwargs in configs:
        env = gym.make(env_id, **kwargs).unwrapped
        env.reset(seed=0)
        assert env.safety.certified, (kwargs, env.safety.uncertified)


@pytest.mark.slow
@pytest.mark.parametrize("env_id", [ACC, ARM])
def test_certified_across_the_accepted_region(env_id: str) -> None:
    """Every edge of the certified region and 40 random draws across it pass the dense check."""
    configs = region_kwargs(env_id, 40, seed=11)
    for kwargs in configs:
        for _, report in certify_env(env_id, kwargs, samples=40_000, layouts=3, seed=1):
            assert report.passed, (kwargs, report.problems)
