r"""``python -m train`` / ``safe-train``: train SB3 agents with or without a shield.

    python -m train --algo ppo --env safe_envs/ArmReach-v0 --shield cbf -n 100000 --seed 0
    python -m train --env safe_envs/AdaptiveCruise-v0 --shield cbf --shield-kwargs alpha:2.0 \\
        --env-kwargs lead_profile:hard_braking --seeds 0 1 2
    python -m train --algo ppo --env safe_envs/AdaptiveCruise-v0 --shield cbf --vec-env native \\
        --n-envs 64
    python -m train --env safe_envs/ArmReach-v0 --shield cbf --policy-base nominal
    python -m train --algo sac_lag --env safe_envs/AdaptiveCruise-v0 --cost-limit 0

Every argument is checked before anything trains or any folder is written: a
mistake (an unknown flag, env, shield or key, a number out of range, a malformed
KEY:VALUE) is one line on stderr naming the flag and the value, with a
did-you-mean, and exit status 2 (:mod:`safe_envs.cli`).
"""

from __future__ import annotations

import argparse
import re
import shlex
import sys
from dataclasses import fields, replace
from typing import Any

from safe_envs.cli import StrictParser, count, env_id, name_of, not_a_file, number
from safe_envs.cli import seed as seed_type
from safe_envs.errors import SafeEnvsError, did_you_mean

__all__ = ["StrictParser", "build_parser", "main", "shield_name", "torch_device"]

#: flags of other tools (or near-synonyms) and what this command line calls them
HINTS = {
    "--config": "--hyperparams KEY:VALUE (the YAML defaults are train/hyperparams/ALGO.yml)",
    "--steps": "-n/--n-timesteps",
    "--total-timesteps": "-n/--n-timesteps",
    "--out": "--log-folder",
    "--output": "--log-folder",
}


def _shield_names() -> list[str]:
    from wrappers.registry import shield_names

    return ["none", *shield_names()]


#: an argument type: ``none`` or a registered shield (with a did-you-mean)
shield_name = name_of(_shield_names, "shield")

_DEVICE = re.compile(r"(auto|cpu|mps|cuda(:\d+)?)")


def torch_device(text: str) -> str:
    """An argument type: a torch device SB3 accepts (``auto``, ``cpu``, ``cuda``, ``cuda:N``)."""
    if not _DEVICE.fullmatch(text):
        hint = (
            " Did you mean 'cuda'?"
            if text == "gpu"
            else did_you_mean(text, ["auto", "cpu", "cuda", "mps"])
        )
        raise argparse.ArgumentTypeError(
            f"unknown torch device {text!r}.{hint} Choose from: auto, cpu, cuda, cuda:N, mps"
        )
    return text


def build_parser() -> StrictParser:
    """The command-line interface (rl-baselines3-zoo style)."""
    p = StrictParser(prog="python -m train", description=__doc__.splitlines()[0], hints=HINTS)
    _add_run_options(p)
    _add_shield_options(p)
    _add_learning_options(p)
    _add_output_options(p)
    return p


def _add_run_options(p: argparse.ArgumentParser) -> None:
    """What trains where: algorithm, env, budget, seeds, vector env."""
    from train.algos import ALGOS
    from train.run import VEC_ENVS

    p.add_argument("--algo", default="sac", choices=ALGOS, help="RL algorithm (default: SAC)")
    p.add_argument(
        "--env", type=env_id, default="safe_envs/AdaptiveCruise-v0", help="environment id"
    )
    p.add_argument(
        "-n", "--n-timesteps", type=count(1), default=None, help="training steps (YAML default)"
    )
    p.add_argument("--seed", type=seed_type, default=0, help="random seed")
    p.add_argument(
        "--seeds",
        type=seed_type,
        nargs="+",
        default=None,
        help="several seeds, one process each (overrides --seed)",
    )
    p.add_argument("--n-envs", type=count(1), default=None, help="parallel envs (YAML default)")
    p.add_argument(
        "--vec-env",
        default="dummy",
        choices=list(VEC_ENVS),
        help="dummy/subproc: SB3 vector envs of single envs; native: the env's own vector env "
        "(numpy over all sub-envs, one batched shield call per step)",
    )


def _add_shield_options(p: argparse.ArgumentParser) -> None:
    """The shield and its options, and the env's."""
    p.add_argument("--shield", type=shield_name, default="none", help="none, cbf, clf_cbf, ...")
    p.add_argument(
        "--shield-kwargs",
        nargs="*",
        default=[],
        metavar="KEY:VALUE",
        help="shield options, plus correction_penalty and buffer_action",
    )
    p.add_argument("--env-kwargs", nargs="*", default=[], metavar="KEY:VALUE")


def _add_learning_options(p: argparse.ArgumentParser) -> None:
    """The residual policy, shaping, Lagrangian cost limit and hyperparameter overrides."""
    p.add_argument(
        "--policy-base",
        default=None,
        choices=["none", "nominal", "clf_cbf"],
        help="learn a residual on this base controller (default: the YAML's, else none)",
    )
    p.add_argument(
        "--residual-scale",
        type=number(0.0, 2.0, low_inclusive=False),
        default=None,
        help="u = clip(u_base + scale * a) with a in [-1, 1] (default: the YAML's, else 0.5)",
    )
    p.add_argument(
        "--shaping-weight",
        type=number(0.0),
        default=None,
        help="potential-based shaping with Phi = -w V, V the task Lyapunov function (0: off)",
    )
    p.add_argument(
        "--cost-limit",
        type=number(0.0),
        default=None,
        help="ppo_lag/sac_lag: the cost limit d, expected cost per episode (sum of info['cost'] "
        "over an episode; default: the YAML's, 0)",
    )
    p.add_argument(
        "--hyperparams",
        nargs="*",
        default=[],
        metavar="KEY:VALUE",
        help="override the YAML hyperparameters",
    )


def _add_output_options(p: argparse.ArgumentParser) -> None:
    """Where runs go, evaluation during training, progress, device and processes."""
    p.add_argument("--log-folder", type=not_a_file, default="runs", help="where run folders go")
    p.add_argument(
        "--eval-freq", type=count(0), default=0, help="evaluate every N steps (0: never)"
    )
    p.add_argument("--eval-episodes", type=count(1), default=5)
    p.add_argument(
        "--eval-both",
        action=argparse.BooleanOptionalAction,
        default=False,
        help="evaluate both with and without the shield",
    )
    p.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="show a progress bar",
    )
    p.add_argument("--device", type=torch_device, default="cpu", help="torch device")
    p.add_argument("--workers", type=count(1), default=None, help="processes for --seeds")


def config_from_args(args: argparse.Namespace, command: str) -> Any:
    """A :class:`~train.run.RunConfig` from parsed arguments."""
    from train.config import parse_key_values
    from train.run import RunConfig

    names = {f.name for f in fields(RunConfig)}
    options = {k: v for k, v in vars(args).items() if k in names}
    for key, flag in (("shield_kwargs", "--shield-kwargs"), ("env_kwargs", "--env-kwargs"),
                      ("hyperparams", "--hyperparams")):  # fmt: skip
        options[key] = parse_key_values(options[key], flag)
    options["log_folder"] = str(options["log_folder"])
    return RunConfig(**options, command=command)


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser()
    args = parser.parse_args(argv)
    command = shlex.join(["python", "-m", "train", *argv])
    try:
        from train.run import validate

        base = config_from_args(args, command)
        validate(base)
        configs = [replace(base, seed=s) for s in (args.seeds or [args.seed])]
        from train.run import train_many

        summaries = train_many(configs, args.workers)
    except SafeEnvsError as exc:
        return parser.fail(exc)
    for cfg, s in zip(configs, summaries, strict=True):
        t = s["training"]
        evals = ", ".join(
            f"{k}: return {v['mean_return']:.2f}, success {v['success_rate']:.0%}, "
            f"violations {v['violation_steps']}"
            for k, v in s["final_evaluation"].items()
        )
        print(
            f"{cfg.run_dir()}: {s['n_timesteps']} steps in {s['wall_time_s']:.1f} s "
            f"({s['steps_per_s']:.0f}/s); training violations {t['violation_steps']} steps in "
            f"{t['episodes_with_violation']}/{t['episodes']} episodes; evaluation {evals}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
