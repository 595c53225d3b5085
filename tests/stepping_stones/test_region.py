"""SteppingStones: bad parameters, uncertified configurations and fixed layouts are refused."""

from __future__ import annotations

import functools
import re
import warnings

import pytest

from safe_envs.errors import ConfigurationError, UncertifiedConfigurationError, refusal_kind
from tests.stepping_stones.common import LAYOUT, make_env
from wrappers import CBFSafetyWrapper


@pytest.mark.parametrize(
    ("kwargs", "words"),
    [
        ({"dt": 0.2}, ["dt=0.2", "[0.002, 0.05]"]),
        ({"swing_speed": -1.0}, ["swing_speed=-1.0", "[0.5, 30.0]"]),
        ({"gap": (0.3, 0.1)}, ["gap=(0.3, 0.1)", "low <= high"]),
        ({"gap": (0.1, 3.0)}, ["gap[1]=3.0", "[0.0, 2.0]"]),
        ({"stone_width": 0.2}, ["stone_width=0.2", "(low, high)"]),
        ({"num_stones": 1}, ["num_stones=1", "[2, 10000]"]),
        ({"num_stones": 2.5}, ["num_stones=2.5", "integer"]),
        ({"stones": [(0.0, 1.0, 0.0), (0.5, 0.8, 0.0)]}, ["stones[1]", "gaps"]),
    ],
)
def test_bad_parameters_are_refused_naming_the_value_and_the_range(kwargs, words) -> None:
    with pytest.raises(ConfigurationError) as err:
        make_env(**kwargs)
    for word in words:
        assert word in str(err.value), (word, str(err.value))


@pytest.mark.parametrize(
    ("kwargs", "words"),
    [
        ({"dt": 0.05}, ["method: ", "circles' rows", "dt=0.05", "no construction of the"]),
        ({"leg_reach": 0.3}, ["physics: ", "leg_reach=0.3", "stone 1 starts 0.3 m"]),
        ({"stone_height": 0.3}, ["method: ", "stone_height=0.3", "lower stone_height"]),
        ({"swing_speed": 0.7}, ["physics: ", "swing_speed=0.7", "a swing carries"]),
        ({"foot_margin": 0.1}, ["physics: ", "foot_margin=0.1", "no such stretch"]),
        ({"gap": (0.15, 1.5), "leg_reach": 4.0}, ["timing interval closes", "gap=(0.15, 1.5)"]),
        ({"first_stone_width": 0.3, "gap": (0.3, 0.3)}, ["method: ", "stone 0", "both feet"]),
        ({"stones": [(-1.0, 0.0, 0.0), (0.6, 0.8, 0.0)]}, ["method: ", "gap before stones[1]"]),
        ({"stones": [(-1.0, 0.0, 0.0), (0.2, 0.3, 0.05)]}, ["stones[1] is 0.1 m", "top at 0.05"]),
    ],
)  # fmt: skip
def test_uncertified_configurations_build_and_the_shield_refuses_them(kwargs, words) -> None:
    env = make_env(**kwargs)  # the env builds; the shield decides
    env.reset(seed=0)
    assert env.safety.uncertified and not env.safety.certified
    with pytest.raises(UncertifiedConfigurationError) as err:
        CBFSafetyWrapper(make_env(**kwargs))
    for word in words:
        assert word in str(err.value), (word, str(err.value))


def test_a_fixed_layout_is_used_and_a_reset_layout_is_checked() -> None:
    env = make_env(stones=LAYOUT)
    assert env.stones == LAYOUT and env.num_stones == 4
    env.reset(seed=0)
    assert env.report_layout()["stones"] == LAYOUT
    env.reset(seed=5)
    assert env.report_layout()["stones"] == LAYOUT
    other = [(-1.0, 0.0, 0.0), (0.2, 0.45, 0.0)]
    env.reset(seed=0, options={"stones": other})
    assert env.report_layout()["stones"] == other
    env.reset(seed=0, options={"stones": [(-1.0, 0.0, 0.0), (0.9, 1.1, 0.0)]})
    assert any("gap before stones" in r for r in env.safety.uncertified)
    with pytest.raises(ConfigurationError, match="unknown reset option"):
        env.reset(seed=0, options={"terrain": LAYOUT})
    with pytest.raises(ConfigurationError, match="stance="):
        env.reset(seed=0, options={"stance": 0.5})
    with pytest.raises(ConfigurationError, match="outside the certified set"):
        env.reset(seed=0, options={"state": (0.0, 5.0, -0.3, 0.0)})  # xi far beyond E(sx)


def test_the_single_parameter_grid_varies_each_parameter_across_its_range() -> None:
    from safe_envs.stepping_stones import PARAMETER_RANGES
    from safe_envs.stepping_stones.params import NUM_STONES_RANGE
    from safe_envs.stepping_stones.region import single_parameter_grid

    grid = single_parameter_grid()
    names = [next(iter(kw)) for kw in grid]
    assert all(len(kw) == 1 for kw in grid) and len(grid) == 7 * (len(PARAMETER_RANGES) + 1)
    assert names == [n for n in [*PARAMETER_RANGES, "num_stones"] for _ in range(7)]
    ranges = {**{n: r[:2] for n, r in PARAMETER_RANGES.items()}, "num_stones": NUM_STONES_RANGE}
    for name in ranges:
        values = [kw[name] for kw in grid if name in kw]
        low, high = ranges[name]
        ends = [v for pair in values for v in pair] if name in ("gap", "stone_width") else values
        assert min(ends) == low and max(ends) == high, name
        assert all(low <= v <= high for v in ends), name


@functools.cache
def _grid_refusals() -> list[tuple[dict, tuple[str, ...]]]:
    """Each variation of the grid and the reasons its spec is uncertified (empty: certified)."""
    from safe_envs.stepping_stones.region import single_parameter_grid

    out = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for kwargs in single_parameter_grid():
            env = make_env(**kwargs)
            out.append((kwargs, env.safety.uncertified))
    return out


@pytest.mark.slow
def test_three_quarters_of_the_grid_are_certified_and_every_refusal_says_who_refuses() -> None:
    """``make test-slow``: the whole grid (20 s); the default suite checks a sample below."""

    results = _grid_refusals()
    certified = sum(not reasons for _, reasons in results)
    assert certified >= 0.75 * len(results), certified
    for kwargs, reasons in results:
        assert all(refusal_kind(r) in ("physics", "method") for r in reasons), (kwargs, reasons)
        kinds = {refusal_kind(r) for r in reasons}
        assert len(kinds) <= 1, (kwargs, reasons)  # a witness, or the method's failures
    physics = [kw for kw, reasons in results if reasons and refusal_kind(reasons[0]) == "physics"]
    assert len(physics) >= 15


@pytest.mark.slow
def test_no_construction_certifies_what_the_physics_forbids() -> None:
    """The method's checks never pass where a physics witness says no walker keeps the rules."""
    from safe_envs.stepping_stones.design import walker_design
    from safe_envs.stepping_stones.env import _defaults
    from safe_envs.stepping_stones.params import PARAMETER_RANGES, _check_parameters
    from safe_envs.stepping_stones.region import DESIGNS, _design_passes, _physics_reasons

    checked = 0
    for kwargs, reasons in _grid_refusals():
        if not reasons or not reasons[0].startswith("physics: "):
            continue
        merged = {**_defaults(), **kwargs}
        params = _check_parameters({k: merged[k] for k in PARAMETER_RANGES})
        assert _physics_reasons(params)
        for choice in DESIGNS:
            assert not _design_passes(walker_design(params, choice), params), (kwargs, choice)
        checked += 1
    assert checked >= 15


@pytest.mark.parametrize(
    ("kwargs", "kind"),
    [
        ({"gap": (0.0, 2 / 7)}, None),  # narrow gaps down to none: the last 5 cm of each stone
        ({"gravity": 1.0}, None),  # the overshoot cut to the leg
        ({"lift_speed": 30.0}, None),  # a quarter of the lift speed's box
        ({"stone_height": 0.25}, None),  # 0.5 m steps: a 2 cm target, half the swing speed
        ({"gap": (8 / 7, 10 / 7)}, "physics"),  # a gap longer than any footstep
        ({"swing_speed": 0.5}, "physics"),  # a swing too slow for the pendulum
        ({"foot_margin": 0.2}, "physics"),  # no landing keeps the margin
        ({"stone_height": 0.5}, "method"),  # 1 m steps: no construction passes
        ({"dt": 0.05}, "method"),
    ],
)  # fmt: skip
def test_grid_variations_are_certified_or_say_who_refuses(kwargs, kind) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reasons = make_env(**kwargs).safety.uncertified
    assert {refusal_kind(r) for r in reasons} == ({kind} if kind else set()), reasons


def test_the_docstring_counts_the_constructions_tried() -> None:
    from safe_envs.stepping_stones import SteppingStonesEnv
    from safe_envs.stepping_stones.region import DESIGNS, single_parameter_grid

    assert re.search(rf"tries the {len(DESIGNS)}\s+constructions", SteppingStonesEnv.__doc__)
    assert DESIGNS[0] == type(DESIGNS[0])()  # the default construction first
    assert SteppingStonesEnv.single_parameter_grid() == single_parameter_grid()


@pytest.mark.parametrize(
    "kwargs",
    [{"gravity": 30.0}, {"swing_speed": 30.0}, {"lift_speed": 30.0}, {"stone_height": 0.25}],
)
def test_the_backup_meets_every_row_of_the_other_constructions(kwargs) -> None:
    """Where the rows are checked state by state, the spec's backup still meets them all.

    At the positions of the check's target geometries in the set, at both ends and the middle
    of the capture point's range, in the spec's action bounds.
    """
    import numpy as np

    from safe_envs.stepping_stones.barriers import (
        _barrier_values_and_grads,
        _constraint_values_and_grads,
        _rows,
    )
    from safe_envs.stepping_stones.region import _geometry_points

    env = make_env(**kwargs)
    d, spec = env.design, env.safety
    checked = 0
    for a in np.linspace(d.a_min, d.a_max, 4):
        for w in (d.w_lo, d.w_hi):
            pts = _geometry_points(d, a, a + w)
            low, high = np.maximum(d.xi_lo, d.xi_lo + pts[:, 0]), d.deadline(pts[:, 0], a + w)
            keep = low <= high
            for share in (0.0, 0.5, 1.0):
                x = np.zeros((int(keep.sum()), 8))
                x[:, 1] = d.omega * (low + share * (high - low))[keep]
                x[:, 2:4], x[:, 4], x[:, 5], x[:, 6], x[:, 7] = pts[keep], a, w, -0.01, 0.01
                inside = np.all(_barrier_values_and_grads(d, x)[0] >= 0.0, axis=1)
                x = x[inside & np.all(_constraint_values_and_grads(d, x)[0] >= 0.0, axis=1)]
                u = spec.backup(x)
                assert np.all(np.abs(u) <= spec.action_high + 1e-12)
                lg, c = _rows(d, x)
                slack = np.einsum("nij,nj->ni", lg, u / spec.action_high) - c
                assert slack.min() >= -1e-9, (a, w, share, slack.min())
                checked += len(x)
    assert checked > 10_000
