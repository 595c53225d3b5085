"""Seeded trajectories of every env, unshielded and shielded, recorded to compare bit for bit.

A restructuring of the code must not change what the envs do. This module
rolls out a fixed set of cases (every registered env: random and nominal
actions, with and without the CBF shield, at its defaults, at configurations
drawn from its certified region and at the region's edges, and its native
vector env with and without the vector shield) and flattens everything a run
observes into arrays: observations, rewards, costs, terminations, the true
state, every numeric entry of ``info`` (``info["shield"]`` included, wall-clock
timings excluded), the strings of ``info``, the spec's barrier values and
gradients and the model ``f``, ``g`` at each state, the trace signals and a
digest of a rendered frame.

``python -m tests.golden.trajectories`` writes ``tests/golden/trajectories.npz``;
``tests/test_golden_trajectories.py`` rolls the cases out again and compares.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

import gymnasium as gym
import numpy as np

import safe_envs
from safe_envs.interface import env_class
from wrappers import CBFSafetyWrapper, VectorCBFSafetyWrapper

GOLDEN = Path(__file__).with_name("trajectories.npz")

#: steps per episode (episodes end earlier when the env says so)
STEPS = 40
#: cases compared only by their texts off the recording processor: the damped
#: least-squares controller solves with LAPACK, whose kernels OpenBLAS picks per
#: processor, and a last-bit difference that flips the float32 action by an ulp grows
#: along the episode (measured: 1e-5 relative after 30 steps from Zen 2 to Zen 3)
PROCESSOR_SENSITIVE = ("ArmReach-v0/default/nominal/",)
#: wall-clock entries of ``info`` (not deterministic)
_TIMING_KEYS = ("solve_time", "time_us", "wall")


def _is_timing(key: str) -> bool:
    return any(t in key for t in _TIMING_KEYS)


def _flatten(value: Any, prefix: str, numbers: list[float], texts: list[str]) -> None:
    """Numeric leaves of ``value`` into ``numbers``, the rest as ``key=repr`` into ``texts``."""
    if isinstance(value, Mapping):
        for key in sorted(value, key=str):
            if _is_timing(str(key)):
                continue
            _flatten(value[key], f"{prefix}.{key}", numbers, texts)
        return
    if isinstance(value, (list, tuple)) and not all(
        isinstance(v, (int, float, bool, np.number, np.bool_)) for v in value
    ):
        for i, v in enumerate(value):
            _flatten(v, f"{prefix}[{i}]", numbers, texts)
        return
    arr = np.asarray(value) if not isinstance(value, str) else None
    if arr is not None and arr.dtype.kind in "biuf":
        texts.append(f"{prefix}:{arr.dtype.kind}{arr.shape}")
        numbers.extend(arr.astype(np.float64).ravel().tolist())
    elif arr is not None and arr.dtype == object:
        for i, v in enumerate(arr.ravel()):
            _flatten(v, f"{prefix}[{i}]", numbers, texts)
    else:
        texts.append(f"{prefix}={value!r}")


class _Recorder:
    """Numbers and texts of one case, appended step by step."""

    def __init__(self) -> None:
        self.numbers: list[float] = []
        self.texts: list[str] = []

    def add(self, prefix: str, value: Any) -> None:
        _flatten(value, prefix, self.numbers, self.texts)

    def model(self, env: gym.Env) -> None:
        """The spec's barrier terms and model at the true state."""
        base = env.unwrapped
        spec = base.safety
        x = np.asarray(base.state, dtype=np.float64)
        self.add("f", spec.f(x))
        self.add("g", spec.g(x))
        for j, barrier in enumerate(spec.barriers):
            self.add(f"barrier{j}.{barrier.name}.h", barrier.h(x))
            self.add(f"barrier{j}.{barrier.name}.grad", barrier.grad(x))
        for j, c in enumerate(spec.constraints):
            self.add(f"constraint{j}.{c.name}.h", c.h(x))
        self.add("backup", spec.backup(x))
        self.add("uncertified", tuple(spec.uncertified))

    def frame(self, env: gym.Env) -> None:
        frame = env.render()
        if frame is not None:
            self.texts.append("frame=" + hashlib.sha256(np.ascontiguousarray(frame)).hexdigest())

    def arrays(self) -> tuple[np.ndarray, str]:
        return np.asarray(self.numbers, dtype=np.float64), "\n".join(self.texts)


Policy = Callable[[gym.Env, Any, np.random.Generator], np.ndarray]


def _random(env: gym.Env, obs: Any, rng: np.random.Generator) -> np.ndarray:
    """Uniform over 1.5x the action box: the shield corrects, the env clips."""
    space = env.action_space
    return rng.uniform(1.5 * space.low, 1.5 * space.high).astype(space.dtype)


def _nominal(env: gym.Env, obs: Any, rng: np.random.Generator) -> np.ndarray:
    return np.asarray(env.unwrapped.nominal_policy()(obs))


def _rollout(
    env_id: str,
    kwargs: dict[str, Any],
    shielded: bool,
    policy: Policy,
    seed: int,
    render: bool,
    episodes: int = 2,
) -> tuple[np.ndarray, str]:
    rec = _Recorder()
    env = gym.make(env_id, render_mode="rgb_array" if render else None, **kwargs)
    if shielded:
        env = CBFSafetyWrapper(env, shield="cbf")
    rng = np.random.default_rng(seed)
    for episode in range(episodes):
        obs, info = env.reset(seed=seed + episode)
        rec.add("obs0", obs)
        rec.add("info0", info)
        rec.add("state0", env.unwrapped.state)
        rec.add("signals0", env.unwrapped.trace_signals(None))
        rec.add("layout", env.unwrapped.report_layout())
        rec.model(env)
        for _ in range(STEPS):
            action = policy(env, obs, rng)
            obs, reward, terminated, truncated, info = env.step(action)
            rec.add("step", (obs, reward, terminated, truncated))
            rec.add("info", info)
            rec.add("state", env.unwrapped.state)
            rec.add("signals", env.unwrapped.trace_signals(info))
            rec.model(env)
            if terminated or truncated:
                break
        if render:
            rec.frame(env)
    env.close()
    return rec.arrays()


def _vector_rollout(env_id: str, shielded: bool, seed: int) -> tuple[np.ndarray, str]:
    rec = _Recorder()
    envs = gym.make_vec(env_id, num_envs=4, vectorization_mode="vector_entry_point")
    if shielded:
        envs = VectorCBFSafetyWrapper(envs, shield="cbf")
    rng = np.random.default_rng(seed)
    space = envs.single_action_space
    obs, infos = envs.reset(seed=seed)
    rec.add("obs0", obs)
    rec.add("infos0", infos)
    for _ in range(STEPS):
        actions = rng.uniform(1.5 * space.low, 1.5 * space.high, size=(4, *space.shape))
        obs, rewards, terminated, truncated, infos = envs.step(actions.astype(space.dtype))
        rec.add("step", (obs, rewards, terminated, truncated))
        rec.add("infos", infos)
        rec.add("states", envs.unwrapped.states)
    envs.close()
    return rec.arrays()


def cases() -> Iterator[tuple[str, Callable[[], tuple[np.ndarray, str]]]]:
    """``(name, rollout)`` of every recorded case."""
    for env_id in sorted(safe_envs.ENV_IDS):
        short = env_id.split("/")[-1]
        cls = env_class(env_id)
        for shielded in (False, True):
            tag = "cbf" if shielded else "none"
            yield (
                f"{short}/default/random/{tag}",
                lambda e=env_id, s=shielded: _rollout(e, {}, s, _random, 0, True),
            )
            yield (
                f"{short}/default/nominal/{tag}",
                lambda e=env_id, s=shielded: _rollout(e, {}, s, _nominal, 1, False),
            )
            yield (
                f"{short}/vector/random/{tag}",
                lambda e=env_id, s=shielded: _vector_rollout(e, s, 2),
            )
        rng = np.random.default_rng(7)
        for i in range(3):
            kwargs = cls.sample_certified_kwargs(rng)
            yield (
                f"{short}/certified{i}/random/cbf",
                lambda e=env_id, k=kwargs, i=i: _rollout(e, k, True, _random, 10 + i, False, 1),
            )
        for i, kwargs in enumerate(cls.certified_edges()):
            yield (
                f"{short}/edge{i}/random/cbf",
                lambda e=env_id, k=kwargs, i=i: _rollout(e, k, True, _random, 20 + i, False, 1),
            )


def record() -> dict[str, np.ndarray]:
    """Every case rolled out: ``<name>/numbers`` and ``<name>/texts`` arrays."""
    out: dict[str, np.ndarray] = {}
    for name, run in cases():
        numbers, texts = run()
        out[f"{name}/numbers"] = numbers
        out[f"{name}/texts"] = np.array(texts)
    return out


def machine() -> str:
    """The recording processor and library versions (bitwise claims hold on it).

    The model name alone is not enough ("AMD EPYC" names several generations whose
    OpenBLAS kernels differ): the family, model, stepping and a digest of the feature
    flags pin the processor.
    """
    cpu: dict[str, str] = {"model name": platform.processor() or platform.machine()}
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                key, _, value = (part.strip() for part in line.partition(":"))
                if not key:  # the first processor's block ends
                    break
                if key in ("model name", "cpu family", "model", "stepping", "flags"):
                    cpu[key] = value
    except OSError:
        pass
    if "flags" in cpu:
        cpu["flags"] = hashlib.sha256(cpu["flags"].encode()).hexdigest()[:12]
    import numba

    return json.dumps({"cpu": cpu, "numpy": np.__version__, "numba": numba.__version__})


def main() -> None:
    """Write the golden file."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=GOLDEN)
    args = parser.parse_args()
    data = record()
    data["machine"] = np.array(machine())
    np.savez_compressed(args.out, **data)
    print(f"wrote {len(data) // 2} cases to {args.out}")


if __name__ == "__main__":
    main()
