"""SteppingStones: bad parameters, uncertified configurations and fixed layouts are refused."""

from __future__ import annotations

import pytest

from safe_envs.errors import ConfigurationError, UncertifiedConfigurationError
from tests.stepping_stones.common import LAYOUT, make_env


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
        ({"dt": 0.03}, ["circles' rows", "dt=0.03"]),
        ({"leg_reach": 1.0}, ["leg_reach=1.0", "b_max + xi_hi"]),
        ({"stone_height": 0.1}, ["stone_height=0.1", "lower stone_height"]),
        ({"swing_speed": 2.0}, ["xi_hi", "swing_speed=2.0"]),
        ({"gap": (0.15, 1.5), "leg_reach": 4.0}, ["timing interval closes", "gap=(0.15, 1.5)"]),
        ({"stones": [(-1.0, 0.0, 0.0), (0.6, 0.8, 0.0)]}, ["gap before stones[1]", "0.6"]),
        ({"stones": [(-1.0, 0.0, 0.0), (0.2, 0.3, 0.05)]}, ["stones[1] is 0.1 m", "top at 0.05"]),
    ],
)  # fmt: skip
def test_uncertified_configurations_are_refused_with_the_reason(kwargs, words) -> None:
    with pytest.raises(UncertifiedConfigurationError) as err:
        make_env(**kwargs)
    for word in words:
        assert word in str(err.value), (word, str(err.value))
    with pytest.warns(UserWarning, match="uncertified"):
        env = make_env(**kwargs, allow_uncertified=True)
    env.reset(seed=0)
    assert env.safety.uncertified and not env.safety.certified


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
    with pytest.raises(UncertifiedConfigurationError, match="gap before stones"):
        env.reset(seed=0, options={"stones": [(-1.0, 0.0, 0.0), (0.9, 1.1, 0.0)]})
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
