"""SteppingStones: bad parameters, uncertified configurations and fixed layouts are refused."""

from __future__ import annotations

import pytest

from safe_envs.errors import ConfigurationError, UncertifiedConfigurationError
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
        ({"dt": 0.03}, ["circles' rows", "dt=0.03"]),
        ({"leg_reach": 1.0}, ["leg_reach=1.0", "b_max + xi_hi"]),
        ({"stone_height": 0.1}, ["stone_height=0.1", "lower stone_height"]),
        ({"swing_speed": 2.0}, ["xi_hi", "swing_speed=2.0"]),
        ({"gap": (0.15, 1.5), "leg_reach": 4.0}, ["timing interval closes", "gap=(0.15, 1.5)"]),
        ({"stones": [(-1.0, 0.0, 0.0), (0.6, 0.8, 0.0)]}, ["gap before stones[1]", "0.6"]),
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
