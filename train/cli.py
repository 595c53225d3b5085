r"""``python -m train`` / ``safe-train``: train SB3 agents with or without a shield.

    python -m train --algo ppo --env safe_envs/ArmReach-v0 --shield cbf -n 100000 --seed 0
    python -m train --env safe_envs/AdaptiveCruise-v0 --shield cbf --shield-kwargs alpha:2.0 \\
        --env-kwargs lead_profile:hard_braking --seeds 0 1 2
    python -m train --algo ppo --env safe_envs/AdaptiveCruise-v0 --shield cbf --vec-env native \\
        --n-envs 64
    python -m train --env safe_envs/ArmReach-v0 --shield cbf --policy-base nominal
    python -m train --algo sac_lag --env safe_envs/AdaptiveCruise-v0 --cost-limit 0

Unknown flags and unknown keys are errors with a did-you-mean.
"""

from __future__ import annotations

import argparse
import difflib
import shlex
import sys
from dataclasses import fields, replace
from typing import Any, NoReturn

from safe_envs.errors import SafeEnvsError

__all__ = ["build_parser", "main"]


class StrictParser(argparse.ArgumentParser):
    """argparse that suggests the closest flag for a mistyped one."""

    def error(self, message: str) -> NoReturn:
        """Add a did-you-mean to unrecognized-argument errors."""
        if "unrecognized arguments" in message:
            options = [s for a in self._actions for s in a.option_strings]
            bad = message.split(":", 1)[1].split()
            hints = []
            for word in bad:
                flag = word.split("=")[0]
                close = difflib.get_close_matches(flag, options, n=1)
                if close:
                    hints.append(f"{flag}: did you mean {close[0]}?")
            if hints:
                message += " (" + "; ".join(hints) + ")"
        super().error(message)


def build_parser() -> argparse.ArgumentParser:
    """The command-line interface (rl-baselines3-zoo style)."""
    from train.algos import ALGOS
    from train.run import VEC_ENVS

    p = StrictParser(
        prog="python -m train", description=__doc__.splitlines()[0], allow_abbrev=False
    )
    p.add_argument("--algo", default="sac", choices=ALGOS, help="RL algorithm (default: SAC)")
    p.add_argument("--env", default="safe_envs/AdaptiveCruise-v0", help="environment id")
    p.add_argument(
        "-n", "--n-timesteps", type=int, default=None, help="training steps (YAML default)"
    )
    p.add_argument("--seed", type=int, default=0, help="random seed")
    p.add_argument(
        "--seeds",
        type=int,
        nargs="+",
        default=None,
        help="several seeds, one process each (overrides --seed)",
    )
    p.add_argument("--n-envs", type=int, default=None, help="parallel envs (YAML default)")
    p.add_argument(
        "--vec-env",
        default="dummy",
        choices=list(VEC_ENVS),
        help="dummy/subproc: SB3 vector envs of single envs; native: the env's own vector env "
        "(numpy over all sub-envs, one batched shield call per step)",
    )
    p.add_argument("--shield", default="none", help="none, cbf, clf_cbf, ...")
    p.add_argument(
        "--shield-kwargs",
        nargs="*",
        default=[],
        metavar="KEY:VALUE",
        help="shield options, plus correction_penalty and buffer_action",
    )
    p.add_argument("--env-kwargs", nargs="*", default=[], metavar="KEY:VALUE")
    p.add_argument(
        "--policy-base",
        default=None,
        choices=["none", "nominal", "clf_cbf"],
        help="learn a residual on this base controller (default: the YAML's, else none)",
    )
    p.add_argument(
        "--residual-scale",
        type=float,
        default=None,
        help="u = clip(u_base + scale * a) with a in [-1, 1] (default: the YAML's, else 0.5)",
    )
    p.add_argument(
        "--shaping-weight",
        type=float,
        default=None,
        help="potential-based shaping with Phi = -w V, V the task Lyapunov function (0: off)",
    )
    p.add_argument(
        "--cost-limit",
        type=float,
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
    p.add_argument("--log-folder", default="runs", help="where run folders go")
    p.add_argument("--eval-freq", type=int, default=0, help="evaluate every N steps (0: never)")
    p.add_argument("--eval-episodes", type=int, default=5)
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
    p.add_argument("--device", default="cpu", help="torch device")
    p.add_argument("--workers", type=int, default=None, help="processes for --seeds")
    return p


def config_from_args(args: argparse.Namespace, command: str) -> Any:
    """A :class:`~train.run.RunConfig` from parsed arguments."""
    from train.config import parse_key_values
    from train.run import RunConfig

    names = {f.name for f in fields(RunConfig)}
    options = {k: v for k, v in vars(args).items() if k in names}
    for key, flag in (("shield_kwargs", "--shield-kwargs"), ("env_kwargs", "--env-kwargs"),
                      ("hyperparams", "--hyperparams")):  # fmt: skip
        options[key] = parse_key_values(options[key], flag)
    return RunConfig(**options, command=command)


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    argv = sys.argv[1:] if argv is None else argv
    args = build_parser().parse_args(argv)
    command = shlex.join(["python", "-m", "train", *argv])
    try:
        from train.run import validate

        base = config_from_args(args, command)
        validate(base)
        configs = [replace(base, seed=s) for s in (args.seeds or [args.seed])]
        from train.run import train_many

        summaries = train_many(configs, args.workers)
    except SafeEnvsError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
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
