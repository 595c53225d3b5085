r"""``python -m train.sweep``: shielded vs unshielded training over seeds, as one table.

    python -m train.sweep --algo sac --seeds 0 1 2 --log-folder runs/sweep \\
        --out runs/sweep/table.md

trains every (env, shield, seed) combination with the YAML defaults (runs in
parallel processes; a run whose ``summary.json`` exists is reused unless
``--force``), then reads the run folders and writes a Markdown table and
``table.json``: per env and shield, over seeds, the final evaluation return
(each seed: the mean over ``--eval-episodes`` deterministic episodes), the
success rate, the violation steps during training and during evaluation, and
the shielded/unshielded return comparison the README quotes.

Backends (``--backend``):

* ``local`` (default): a pool of local processes (:func:`train.run.train_many`),
  ``--workers`` at a time;
* ``ray``: one Ray task per run (:mod:`train.ray_backend`), on a local Ray
  instance (``--ray-num-cpus`` CPUs) or on an existing cluster
  (``--address auto`` or ``HOST:PORT``). The run folders are shipped back and
  written by this process under ``--log-folder``; a failed run is retried once,
  and a run that fails twice is reported, left out of the table, and makes the
  exit status 1.

Both backends skip the same finished runs (same ``args.json``) and build the
table with the same code from the ``summary.json`` files, so the same grid and
seeds give the same table (wall times aside).
"""

from __future__ import annotations

import json
import shlex
import sys
from pathlib import Path
from typing import Any

import numpy as np

from safe_envs.errors import ConfigurationError, SafeEnvsError, check_range
from train.cli import StrictParser

__all__ = ["main", "table"]

ENVS = ["safe_envs/ArmReach-v0", "safe_envs/AdaptiveCruise-v0"]


def _finished(cfg: Any) -> bool:
    """A finished run folder trained with exactly this configuration (the command aside).

    One implementation for the sweep and the demo: :func:`train.run.finished`.
    """
    from train.run import finished

    return finished(cfg)


def _row(summaries: list[dict[str, Any]]) -> dict[str, Any]:
    mode = "shielded" if summaries[0]["shield"] != "none" else "unshielded"
    evals = [s["final_evaluation"][mode] for s in summaries]
    returns = [e["mean_return"] for e in evals]
    return {
        "seeds": [s["seed"] for s in summaries],
        "n_timesteps": summaries[0]["n_timesteps"],
        "eval_episodes_per_seed": evals[0]["episodes"],
        "return_mean": float(np.mean(returns)),
        "return_std": float(np.std(returns)),
        "return_per_seed": returns,
        "success_rate": float(np.mean([e["success_rate"] for e in evals])),
        "train_violation_steps": int(sum(s["training"]["violation_steps"] for s in summaries)),
        "train_episodes_with_violation": int(
            sum(s["training"]["episodes_with_violation"] for s in summaries)
        ),
        "train_episodes": int(sum(s["training"]["episodes"] for s in summaries)),
        "eval_violation_steps": int(sum(e["violation_steps"] for e in evals)),
        "eval_episodes_with_violation": int(sum(e["episodes_with_violation"] for e in evals)),
        "wall_time_s_per_seed": float(np.mean([s["wall_time_s"] for s in summaries])),
    }


def table(summaries: list[dict[str, Any]]) -> tuple[str, dict[str, Any]]:
    """Markdown table and its data from run summaries (grouped by env and shield)."""
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for s in summaries:
        groups.setdefault((s["env"], s["shield"]), []).append(s)
    data: dict[str, Any] = {}
    for (env, shield), group in sorted(
        groups.items(), key=lambda kv: (kv[0][0], kv[0][1] != "none")
    ):
        data.setdefault(env, {})[shield] = _row(sorted(group, key=lambda s: s["seed"]))
    lines = [
        "| env | shield | seeds | steps | final eval return (mean ± std over seeds) | success "
        "| violation steps in training (episodes) | violation steps in evaluation "
        "| wall time / seed |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for env, rows in data.items():
        for shield, r in rows.items():
            eval_episodes = r["eval_episodes_per_seed"] * len(r["seeds"])
            lines.append(
                f"| {env.split('/')[-1]} | {shield} | {len(r['seeds'])} | {r['n_timesteps']:,} | "
                f"{r['return_mean']:.1f} ± {r['return_std']:.1f} | {r['success_rate']:.0%} | "
                f"{r['train_violation_steps']:,} ({r['train_episodes_with_violation']}/"
                f"{r['train_episodes']}) | {r['eval_violation_steps']:,} "
                f"({r['eval_episodes_with_violation']}/{eval_episodes})"
                f" | {r['wall_time_s_per_seed']:.0f} s |"
            )
        if "none" in rows and len(rows) > 1:
            base = rows["none"]["return_mean"]
            for shield, r in rows.items():
                if shield == "none":
                    continue
                gap = (base - r["return_mean"]) / abs(base) if base else 0.0
                r["return_gap_vs_unshielded"] = gap
                r["meets_issue_criteria"] = bool(
                    gap <= 0.10
                    and r["train_violation_steps"] == 0
                    and r["eval_violation_steps"] == 0
                )
    notes = []
    for env, rows in data.items():
        for shield, r in rows.items():
            if "return_gap_vs_unshielded" in r:
                worse = r["return_gap_vs_unshielded"]
                word = "below" if worse > 0 else "above"
                notes.append(
                    f"- {env.split('/')[-1]}, {shield}: return {abs(worse):.1%} {word} the "
                    f"unshielded agent's; zero violations in training and evaluation: "
                    f"{r['train_violation_steps'] == 0 and r['eval_violation_steps'] == 0}"
                )
    return "\n".join(lines + [""] + notes) + "\n", data


def main(argv: list[str] | None = None) -> int:
    """Entry point."""
    argv = sys.argv[1:] if argv is None else argv
    p = StrictParser(
        prog="python -m train.sweep", description=__doc__.splitlines()[0], allow_abbrev=False
    )
    from train.run import ALGOS, RunConfig

    p.add_argument("--algo", default="sac", choices=ALGOS)
    p.add_argument("--envs", nargs="+", default=ENVS)
    p.add_argument("--shields", nargs="+", default=["none", "cbf"])
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("-n", "--n-timesteps", type=int, default=None, help="steps (YAML default)")
    p.add_argument("--eval-episodes", type=int, default=50)
    p.add_argument("--log-folder", default="runs/sweep")
    p.add_argument("--out", default=None, help="Markdown table (default: LOG_FOLDER/table.md)")
    p.add_argument("--n-envs", type=int, default=None, help="parallel envs per run (YAML default)")
    p.add_argument(
        "--hyperparams",
        nargs="*",
        default=[],
        metavar="KEY:VALUE",
        help="override the YAML hyperparameters of every run",
    )
    p.add_argument("--workers", type=int, default=None, help="runs at a time (default: CPUs)")
    p.add_argument("--force", action="store_true", help="retrain runs that already finished")
    p.add_argument(
        "--backend",
        default="local",
        choices=["local", "ray"],
        help="local processes (default) or Ray tasks (pip install -e .[ray])",
    )
    p.add_argument(
        "--address",
        default=None,
        help="ray: an existing cluster (auto, HOST:PORT); default: start a local Ray",
    )
    p.add_argument(
        "--ray-num-cpus", type=int, default=None, help="ray: CPUs of the local Ray (default: all)"
    )
    args = p.parse_args(argv)
    command = shlex.join(["python", "-m", "train.sweep", *argv])
    try:
        from train.config import parse_key_values
        from train.run import validate

        _check_backend_options(args)
        hyperparams = parse_key_values(args.hyperparams, "--hyperparams")
        configs = [
            RunConfig(
                algo=args.algo,
                env=env,
                shield=shield,
                seed=seed,
                n_timesteps=args.n_timesteps,
                n_envs=args.n_envs,
                hyperparams=dict(hyperparams),
                log_folder=args.log_folder,
                eval_episodes=args.eval_episodes,
                command=command,
            )
            for env in args.envs
            for shield in args.shields
            for seed in args.seeds
        ]
        for cfg in configs:
            validate(cfg)
        todo = [c for c in configs if args.force or not _finished(c)]
        print(f"{len(configs)} runs, {len(configs) - len(todo)} reused, {len(todo)} to train")
        failed: list[Any] = []
        if todo and args.backend == "ray":
            from train.ray_backend import run_on_ray

            failed = run_on_ray(
                todo,
                address=args.address,
                num_cpus=args.ray_num_cpus,
                max_in_flight=args.workers,
                log=lambda line: print(line, flush=True),
            )
        elif todo:
            from train.run import train_many

            for cfg, s in zip(todo, train_many(todo, args.workers), strict=True):
                print(f"  {cfg.run_dir()}: {s['wall_time_s']:.0f} s", flush=True)
    except SafeEnvsError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    lost = {f.run_dir for f in failed}
    done = [c for c in configs if c.run_dir() not in lost]
    out = Path(args.out) if args.out else Path(args.log_folder) / "table.md"
    out.parent.mkdir(parents=True, exist_ok=True)
    if done:
        summaries = [json.loads((c.run_dir() / "summary.json").read_text()) for c in done]
        text, data = table(summaries)
        report: dict[str, Any] = {"command": command, "table": data}
        if failed:
            text += (
                f"\n{len(failed)} of {len(configs)} runs failed twice and are not in this table:\n"
                + "".join(f"- {f.describe()}\n" for f in failed)
            )
            report["failed"] = {str(f.run_dir): list(f.errors) for f in failed}
        out.write_text(f"Produced by `{command}`.\n\n" + text)
        out.with_suffix(".json").write_text(json.dumps(report, indent=2))
        print(text)
        print(f"-> {out}")
    if failed:
        print(
            f"error: {len(failed)} of {len(configs)} runs failed twice (a retry each):\n"
            + "".join(f"  {f.describe()}\n" for f in failed)
            + ("the table has the other runs" if done else "no run finished: no table written"),
            file=sys.stderr,
        )
        return 1
    return 0


def _check_backend_options(args: Any) -> None:
    """Options that only one backend takes, and the counts, are checked before any run."""
    if args.workers is not None:
        check_range("--workers", args.workers, 1)
    if args.backend != "ray":
        for flag, value in (("--address", args.address), ("--ray-num-cpus", args.ray_num_cpus)):
            if value is not None:
                raise ConfigurationError(f"{flag} {value} needs --backend ray")
        return
    if args.ray_num_cpus is not None:
        check_range("--ray-num-cpus", args.ray_num_cpus, 1)
        if args.address is not None:
            raise ConfigurationError(
                f"--ray-num-cpus {args.ray_num_cpus} sizes a local Ray instance; with "
                f"--address {args.address} the cluster's CPUs are used (set them with "
                "`ray start --num-cpus`)"
            )


if __name__ == "__main__":
    raise SystemExit(main())
