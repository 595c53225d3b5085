"""Training time with the CBF shield against without it, same algorithm, seed and steps.

    python benchmarks/train_overhead.py [--steps 20000] [--repeats 3] [--env ID ...] [--shell]
    python benchmarks/train_overhead.py --profile [--steps 8192] [--env ID ...]
    ... [--vec-env native] [--n-envs N] [--hyperparams KEY:VALUE ...]

For each env, PPO (the default hyperparameters) trains ``--steps`` steps
unshielded and shielded, ``--repeats`` pairs in this one process after one
discarded warm-up pair (the first runs of a process are slower: imports, JIT
caches, page faults); each round rotates the order of the last (none first,
then cbf first; with ``--shell``'s three runs each takes each place once in
three rounds) so drift cancels. Each run records its wall time (the whole
run: its setup, the training, the one-episode evaluation and writing its
folder) and this process's CPU time (``time.process_time``: on a machine shared
with other jobs the wall time also counts the time the other jobs held the
cores, the CPU time does not). The table gives, for each, the median of each
side, the ratio of the medians and the median of the per-round ratios. PPO
runs whole rollouts, so a run takes ``--steps`` rounded up to a multiple of
``n_envs * n_steps``; the figures per env step divide by the steps it took.

A second table attributes the difference (:func:`train.timing.time_parts`):
each run also sums the time spent inside the vector env's step
(``DummyVecEnv.step_wait``: the env steps, with the shield's filter and
``info["shield"]`` when shielded, and SB3's copy of the infos) and inside the
run's logging callback (``SafetyLogger._on_step``, which reads
``info["shield"]``), per env step: part "env steps". The shielded runs' extra
time there is the shield's direct cost; divided by the unshielded run's time
per env step it is the overhead the shield itself adds, which the run's total
carries plus anything indirect and the machine's noise. On a machine whose
speed drifts between runs the attribution is the steadier of the two measures.
Part "forwards" sums PPO's forward passes while it collects rollouts
(``ActorCriticPolicy.forward``), the same computation in both runs: their extra
time in the shielded run bounds the indirect cost (the shield's code and data
evicting PPO's from the caches between one forward pass and the next), within
the run-to-run noise.

``--shell`` adds a third run to each round, shielded by :class:`Unfiltered`: the same
wrapper, ``info["shield"]`` and logging around a stand-in that returns the proposal
without computing anything (registered as ``"unfiltered"`` in this process only;
it is no safety filter). Its overhead is what the wrapper costs around any filter;
the CBF run's overhead beyond it is the filter's own (its calls and its rebuilds
at the resets that change the spec).

``--vec-env native`` trains on the env's native vector env instead
(:mod:`train.vec_env`: one batched shield call per step for all sub-environments),
``--n-envs`` and ``--hyperparams`` set the run as ``python -m train``'s flags do,
for example ``--vec-env native --n-envs 64 --hyperparams n_steps:256``. The
stand-in has no batched form, so ``--shell`` goes with the single envs only.

``--profile`` trains one unshielded and one shielded run per env under
``cProfile`` (after a warm-up pair) and prints where the shielded run's extra
time goes: the profiled seconds of the whole run, of ``CBFSafetyWrapper.step``
(the env step under it, ``SafetyFilter.filter``, ``shield_info``, and the rest:
the wrapper's own Python) and of ``copy.deepcopy`` (SB3's ``DummyVecEnv``
deep-copies every step's infos). Profiled seconds inflate Python against
compiled code; compare the columns with each other. With ``--vec-env native`` only
the whole run's column applies (the others name the single-env path's functions).
"""

from __future__ import annotations

import argparse
import cProfile
import inspect
import pstats
import tempfile
import time
from typing import Any

import numpy as np

import safe_envs
from safe_envs.errors import ConfigurationError
from safe_envs.interface import env_class
from safe_envs.spec import Array, SafetySpec
from train.config import parse_key_values
from train.run import RunConfig, run_training, validate
from train.timing import PARTS, time_parts
from wrappers.filter import FilterResult
from wrappers.registry import register_shield

#: the envs the package trains agents on (its one list)
ENVS = list(safe_envs.TRAINED_ENVS)
#: (label, file suffix, function name) of the profiled functions
PROFILED = (
    ("CBFSafetyWrapper.step", "wrappers/gym_wrapper.py", "step"),
    ("SafetyFilter.filter", "wrappers/filter.py", "filter"),
    ("shield_info", "wrappers/gym_wrapper.py", "shield_info"),
    ("copy.deepcopy", "copy.py", "deepcopy"),
)


class Unfiltered:
    """``--shell``'s stand-in shield: the proposal as the action, nothing computed. NOT SAFE.

    It answers as the filter answers a proposal that meets every row (a copy of the
    proposal, ``k`` barrier values, no slack, ``backend="none"``), with zeros for the
    values and rows it does not compute, so the wrapper and the logger do their usual
    work on it. It keeps the proposal's dtype (SB3 passes float32 actions; the filter
    converts them to float64, part of the filter's cost).
    """

    def __init__(self, spec: SafetySpec) -> None:
        self._low, self._high = spec.action_low, spec.action_high
        self._barriers = len(spec.barriers)

    def filter(self, x: Array, u_ref: Array) -> FilterResult:
        """``u_ref`` (an array, as the wrapper passes it) unchanged."""
        k, m = self._barriers, len(u_ref)
        return FilterResult(
            u_ref.copy(), False, True, 0.0, [0.0] * k, [0.0] * k, "none", 0.0,
            [[0.0] * m for _ in range(k)], [0.0] * k, self._low, self._high, None, u_ref,
        )  # fmt: skip


def _config(env: str, steps: int, shield: str, folder: str, **setup: Any) -> RunConfig:
    """PPO on ``env``; ``setup``: ``vec_env``, ``n_envs``, ``hyperparams`` (the flags)."""
    return RunConfig(
        algo="ppo",
        env=env,
        n_timesteps=steps,
        seed=0,
        shield=shield,
        log_folder=folder,
        eval_episodes=1,
        **setup,
    )


def _cumulative(stats: dict, suffix: str, name: str) -> float:
    return sum(
        v[3]
        for (f, _, n), v in stats.items()
        if n == name and f.replace("\\", "/").endswith(suffix)
    )


def profile(envs: list[str], steps: int, **setup: Any) -> None:
    """Where the shielded run's extra time goes (module docstring)."""
    print(f"PPO, {steps} steps per run under cProfile (profiled seconds)\n")
    header = f"{'env':30s} {'shield':>6s} {'run':>8s} " + " ".join(
        f"{label:>22s}" for label, _, _ in PROFILED
    )
    print(header + f" {'env step':>9s}", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        for env in envs:
            for shield in ("none", "cbf"):
                run_training(_config(env, steps, shield, f"{tmp}/warm", **setup))
            for shield in ("none", "cbf"):
                prof = cProfile.Profile()
                prof.enable()
                run_training(_config(env, steps, shield, f"{tmp}/{shield}", **setup))
                prof.disable()
                stats = pstats.Stats(prof).stats  # type: ignore[attr-defined]
                total = max(v[3] for v in stats.values())
                cols = [_cumulative(stats, suffix, name) for _, suffix, name in PROFILED]
                source = inspect.getsourcefile(env_class(env))
                step = sum(v[3] for (f, _, n), v in stats.items() if n == "step" and f == source)
                print(
                    f"{env:30s} {shield:>6s} {total:8.2f} "
                    + " ".join(f"{c:22.2f}" for c in cols)
                    + f" {step:9.2f}",
                    flush=True,
                )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--env", action="append", help="env id (repeatable; default: both)")
    parser.add_argument("--profile", action="store_true", help="where the shield's time goes")
    parser.add_argument(
        "--shell", action="store_true", help="also time the wrapper around a no-op shield"
    )
    parser.add_argument(
        "--vec-env",
        choices=("dummy", "native"),
        default="dummy",
        help="SB3's DummyVecEnv of single envs (the default) or the env's native vector env",
    )
    parser.add_argument("--n-envs", type=int, default=None, help="default: the YAML's")
    parser.add_argument(
        "--hyperparams", nargs="*", default=[], metavar="KEY:VALUE", help="as train's"
    )
    args = parser.parse_args()
    envs = args.env or ENVS
    if args.shell and args.vec_env == "native":
        parser.error("--shell times the single-env wrapper: leave out --vec-env native")
    try:
        setup = {
            "vec_env": args.vec_env,
            "n_envs": args.n_envs,
            "hyperparams": parse_key_values(args.hyperparams, "--hyperparams"),
        }
        for env in envs:  # the errors python -m train gives, before any run
            validate(_config(env, args.steps, "cbf", "runs", **setup))
    except ConfigurationError as err:
        parser.error(str(err))
    if args.profile:
        profile(envs, args.steps, **setup)
        return
    shields = ["none", "cbf"]
    if args.shell:
        register_shield("unfiltered", Unfiltered)
        shields.append("unfiltered")
    rounds = "rounds of three" if args.shell else "pairs"
    print(f"PPO, {args.steps} steps per run, median of {args.repeats} {rounds} after a warm-up\n")
    header = (
        f"{'env':30s} {'shield':>10s} {'clock':>5s} {'no shield s':>12s} {'shielded s':>11s} "
        f"{'ratio':>7s} {'pair ratio':>11s} {'pair ratios (min-max)':>22s}"
    )
    print(header, flush=True)
    #: per env, shield, part ("env steps", "forwards"): us per env step of each run
    inside: dict[str, dict[str, dict[str, list[float]]]] = {}
    per_step: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as tmp, time_parts() as spent:
        for env in envs:
            times: dict[str, dict[str, list[float]]] = {
                clock: {shield: [] for shield in shields} for clock in ("wall", "cpu")
            }
            inside[env] = {shield: {part: [] for part in PARTS} for shield in shields}
            for r in range(-1, args.repeats):  # r = -1: the warm-up pair
                turn = r % len(shields)
                for shield in shields[turn:] + shields[:turn]:
                    cfg = _config(env, args.steps, shield, f"{tmp}/{r}", **setup)
                    spent[:] = [0] * len(PARTS)
                    t0, c0 = time.perf_counter(), time.process_time()
                    steps = run_training(cfg)["training"]["steps"]  # whole rollouts
                    if r >= 0:
                        times["wall"][shield].append(time.perf_counter() - t0)
                        times["cpu"][shield].append(time.process_time() - c0)
                        for part, ns in zip(PARTS, spent, strict=True):
                            inside[env][shield][part].append(ns / 1e3 / steps)
            per_step[env] = 1e6 * float(np.median(times["wall"]["none"])) / steps
            for shield in shields[1:]:
                for clock, t in times.items():
                    a, b = np.median(t["none"]), np.median(t[shield])
                    pairs = np.array(t[shield]) / np.array(t["none"])
                    spread = f"{pairs.min():.3f}-{pairs.max():.3f}"
                    print(
                        f"{env:30s} {shield:>10s} {clock:>5s} {a:12.1f} {b:11.1f} {b / a:7.3f} "
                        f"{np.median(pairs):11.3f} {spread:>22s}",
                        flush=True,
                    )
    print(
        "\nInside the env steps and the logger, and inside PPO's forward passes while"
        "\ncollecting: us per env step (medians; extra = shielded - none; share = extra /"
        "\nthe unshielded run's wall time per env step)\n"
    )
    print(
        f"{'env':30s} {'shield':>10s} {'run, none':>10s} {'part':>10s} {'none':>8s} "
        f"{'shielded':>9s} {'extra':>8s} {'share':>7s}"
    )
    for env, sides in inside.items():
        for shield in shields[1:]:
            for part in PARTS:
                a = float(np.median(sides["none"][part]))
                b = float(np.median(sides[shield][part]))
                print(
                    f"{env:30s} {shield:>10s} {per_step[env]:10.1f} {part:>10s} {a:8.2f} "
                    f"{b:9.2f} {b - a:8.2f} {(b - a) / per_step[env]:7.2%}",
                    flush=True,
                )


if __name__ == "__main__":
    main()
