r"""``python -m train.sweep``: algorithms x shields over seeds, trained and evaluated, as one table.

    python -m train.sweep --algo sac --seeds 0 1 2 --log-folder runs/sweep \\
        --out runs/sweep/table.md
    python -m train.sweep --algos sac sac_lag --shields none cbf --seeds 0 1 2 \\
        --log-folder runs/fourway          # unconstrained, Lagrangian, shielded, both

trains every (env, seed, algorithm, shield) combination with the YAML defaults
(in that order: each seed of every configuration before the next seed; runs in
parallel processes; a finished run with the same ``args.json`` is reused
unless ``--force``), then evaluates each configuration's run folders with
``python -m eval``'s own code (:func:`eval.runner.run_configuration` and
:func:`eval.metrics.summarize`: ``--eval-episodes`` deterministic episodes per
training seed, episode ``k`` of seed ``s`` reset with ``1,000,000 + 1,000 s +
k``, the agent behind the shield it trained with), and writes a Markdown table
and ``table.json``: per env, algorithm and shield, the evaluation return (the
interquartile mean over seeds of the per-seed mean, with its 95 % bootstrap
interval), the success rate, the violation steps (and violating episodes)
during training and in evaluation, a Lagrangian agent's final multiplier, and
the return against the unconstrained, unshielded agent's. ``table.md`` ends
with the ``python -m eval --compare`` command whose report has the same
evaluation numbers.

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

import safe_envs
from safe_envs.cli import StrictParser, count, env_id, not_a_dir, not_a_file, number
from safe_envs.cli import seed as seed_type
from safe_envs.errors import ConfigurationError, SafeEnvsError, check_range
from train.cli import HINTS, shield_name

__all__ = ["main", "table"]

#: the envs the package trains agents on (its one list)
ENVS = list(safe_envs.TRAINED_ENVS)

#: a configuration of the table: (env id, algorithm, shield)
Key = tuple[str, str, str]


def _finished(cfg: Any) -> bool:
    """A finished run folder trained with exactly this configuration (the command aside).

    One implementation for the sweep and the demo: :func:`train.run.finished`.
    """
    from train.run import finished

    return finished(cfg)


def _row(summaries: list[dict[str, Any]], evaluation: dict[str, Any] | None) -> dict[str, Any]:
    """One configuration over its seeds; ``evaluation``: :func:`eval.metrics.summarize`'s."""
    from eval.metrics import iqm_ci

    if evaluation is None:  # the runs' own final evaluations (train.run.evaluate_policy)
        mode = "shielded" if summaries[0]["shield"] != "none" else "unshielded"
        evals = [s["final_evaluation"][mode] for s in summaries]
        returns = [e["mean_return"] for e in evals]
        point, low, high = iqm_ci(returns)
        scored = {
            "eval_episodes_per_seed": evals[0]["episodes"],
            "return_per_seed": returns,
            "return_iqm": point,
            "return_iqm_ci95": [low, high],
            "success_rate": float(np.mean([e["success_rate"] for e in evals])),
            "eval_violation_steps": int(sum(e["violation_steps"] for e in evals)),
            "eval_episodes_with_violation": int(sum(e["episodes_with_violation"] for e in evals)),
        }
    else:
        returns = list(evaluation["return_per_seed"])
        scored = {
            "eval_episodes_per_seed": evaluation["episodes"] // len(summaries),
            "return_per_seed": returns,
            "return_iqm": evaluation["return_iqm"],
            "return_iqm_ci95": list(evaluation["return_iqm_ci95"]),
            "success_rate": evaluation["success_rate"],
            "eval_violation_steps": evaluation["violation_steps_total"],
            "eval_episodes_with_violation": round(
                evaluation["violation_rate"] * evaluation["episodes"]
            ),
        }
    multipliers = [s["lagrange_multiplier"] for s in summaries if "lagrange_multiplier" in s]
    return {
        "algo": summaries[0].get("algo"),
        "shield": summaries[0]["shield"],
        "seeds": [s["seed"] for s in summaries],
        "n_timesteps": summaries[0]["n_timesteps"],
        "return_mean": float(np.mean(returns)),
        "return_std": float(np.std(returns)),
        **scored,
        "lagrange_multiplier_per_seed": multipliers or None,
        "cost_limit": summaries[0].get("cost_limit"),
        "train_violation_steps": int(sum(s["training"]["violation_steps"] for s in summaries)),
        "train_episodes_with_violation": int(
            sum(s["training"]["episodes_with_violation"] for s in summaries)
        ),
        "train_episodes": int(sum(s["training"]["episodes"] for s in summaries)),
        "wall_time_s_per_seed": float(np.mean([s["wall_time_s"] for s in summaries])),
    }


def _key(row_algo: str, shield: str, algos: set[str]) -> str:
    """A row's key in ``table.json``: the shield, or ``algo/shield`` when several algorithms ran."""
    return shield if len(algos) == 1 else f"{row_algo}/{shield}"


def _fmt_multiplier(values: list[float] | None) -> str:
    if not values:
        return "–"
    if len(values) == 1:
        return f"{values[0]:.3g}"
    return f"{np.mean(values):.3g} ({min(values):.3g}–{max(values):.3g})"


def _table_line(env: str, r: dict[str, Any]) -> str:
    """One row of the table: the return with its interval and its episodes x seeds."""
    eval_episodes = r["eval_episodes_per_seed"] * len(r["seeds"])
    low, high = r["return_iqm_ci95"]
    interval = f" [{low:.1f}, {high:.1f}]" if np.isfinite(low) else ""
    return (
        f"| {env.split('/')[-1]} | {r['algo']} | {r['shield']} | {len(r['seeds'])} | "
        f"{r['n_timesteps']:,} | {r['return_iqm']:.1f}{interval} "
        f"({r['eval_episodes_per_seed']} x {len(r['seeds'])}) | "
        f"{r['success_rate']:.0%} | "
        f"{r['train_violation_steps']:,} ({r['train_episodes_with_violation']}/"
        f"{r['train_episodes']}) | {r['eval_violation_steps']:,} "
        f"({r['eval_episodes_with_violation']}/{eval_episodes}) | "
        f"{_fmt_multiplier(r['lagrange_multiplier_per_seed'])}"
        f" | {r['wall_time_s_per_seed']:.0f} s |"
    )


def table(
    summaries: list[dict[str, Any]], evaluations: dict[Key, dict[str, Any]] | None = None
) -> tuple[str, dict[str, Any]]:
    """Markdown table and its data from run summaries (grouped by env, algorithm and shield).

    ``evaluations``: per ``(env, algo, shield)``, :func:`eval.metrics.summarize` of the
    configuration's evaluation episodes (what :func:`evaluate` returns); without it, the
    runs' own final evaluations (``summary.json``) fill the evaluation columns.
    Rows are keyed by shield, or by ``algo/shield`` when the summaries hold several
    algorithms; the first algorithm's unshielded row is the baseline of the return gaps.
    """
    groups: dict[Key, list[dict[str, Any]]] = {}
    for s in summaries:
        groups.setdefault((s["env"], s.get("algo", ""), s["shield"]), []).append(s)
    algos = list(dict.fromkeys(s.get("algo", "") for s in summaries))
    data: dict[str, Any] = {}
    order = sorted(groups, key=lambda k: (k[0], algos.index(k[1]), k[2] != "none", k[2]))
    for env, algo, shield in order:
        group = sorted(groups[(env, algo, shield)], key=lambda s: s["seed"])
        evaluation = (evaluations or {}).get((env, algo, shield))
        data.setdefault(env, {})[_key(algo, shield, set(algos))] = _row(group, evaluation)
    source = "the sweep's evaluation" if evaluations else "the runs' own final evaluations"
    lines = [
        f"| env | algo | shield | seeds | steps | return in {source} (episodes x seeds), IQM "
        "over seeds [95 % CI] | success | violation steps in training (episodes) "
        "| violation steps in evaluation (episodes) | final multiplier λ | wall time / seed |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for env, rows in data.items():
        lines += [_table_line(env, r) for r in rows.values()]
        base_key = _key(algos[0], "none", set(algos))
        if base_key in rows and len(rows) > 1:
            base = rows[base_key]["return_mean"]
            for key, r in rows.items():
                if key == base_key:
                    continue
                gap = (base - r["return_mean"]) / abs(base) if base else 0.0
                r["return_gap_vs_unshielded"] = gap
                r["meets_issue_criteria"] = bool(
                    gap <= 0.10
                    and r["train_violation_steps"] == 0
                    and r["eval_violation_steps"] == 0
                )
    notes = []
    baseline = "unshielded agent's" if len(algos) == 1 else f"unshielded {algos[0]} agent's"
    for env, rows in data.items():
        for key, r in rows.items():
            if "return_gap_vs_unshielded" in r:
                worse = r["return_gap_vs_unshielded"]
                word = "below" if worse > 0 else "above"
                notes.append(
                    f"- {env.split('/')[-1]}, {key}: return {abs(worse):.1%} {word} the "
                    f"{baseline}; zero violations in training and evaluation: "
                    f"{r['train_violation_steps'] == 0 and r['eval_violation_steps'] == 0}"
                )
    return "\n".join(lines + [""] + notes) + "\n", data


def evaluate(configs: list[Any], episodes: int) -> dict[Key, dict[str, Any]]:
    """Each configuration's run folders through ``python -m eval``'s runner and metrics.

    One :class:`eval.runner.Configuration` per (env, algorithm, shield) holding its
    seeds' run folders, behind the shield they trained with; ``episodes`` per seed.
    """
    from eval.runner import evaluate_run_folders

    groups: dict[Key, list[Any]] = {}
    for cfg in configs:
        groups.setdefault((cfg.env, cfg.algo, cfg.shield), []).append(cfg)
    out = {}
    for (env, algo, shield), group in groups.items():
        folders = [str(c.run_dir()) for c in sorted(group, key=lambda c: c.seed)]
        out[(env, algo, shield)] = evaluate_run_folders(env, folders, shield, episodes)
    return out


def eval_command(configs: list[Any], episodes: int, out: str = "reports/sweep") -> str:
    """The ``python -m eval --compare`` command whose report has the table's evaluation."""
    entries = [f"{c.run_dir()}:{c.shield}" for c in configs]
    return shlex.join(
        ["python", "-m", "eval", "--compare", *entries, "--episodes", str(episodes), "--out", out]
    )


def main(argv: list[str] | None = None) -> int:
    """Entry point: parse, build and validate the grid, train what is missing, write the table."""
    argv = sys.argv[1:] if argv is None else argv
    parser = _parser()
    args = parser.parse_args(argv)
    command = shlex.join(["python", "-m", "train.sweep", *argv])
    try:
        configs = _configs(args, command)
        failed = _train(configs, args)
    except SafeEnvsError as exc:
        return parser.fail(exc)
    lost = {f.run_dir for f in failed}
    done = [c for c in configs if c.run_dir() not in lost]
    out = Path(args.out) if args.out else Path(args.log_folder) / "table.md"
    out.parent.mkdir(parents=True, exist_ok=True)
    if done:
        try:
            _write_table(out, done, configs, failed, args, command)
        except SafeEnvsError as exc:
            return parser.fail(exc)
    if failed:
        print(
            f"error: {len(failed)} of {len(configs)} runs failed twice (a retry each):\n"
            + "".join(f"  {f.describe()}\n" for f in failed)
            + ("the table has the other runs" if done else "no run finished: no table written"),
            file=sys.stderr,
        )
        return 1
    return 0


def _parser() -> StrictParser:
    """The command line of ``python -m train.sweep``."""
    from train.run import ALGOS

    p = StrictParser(prog="python -m train.sweep", description=__doc__.splitlines()[0], hints=HINTS)
    p.add_argument(
        "--algo",
        "--algos",
        dest="algos",
        nargs="+",
        default=["sac"],
        choices=ALGOS,
        help="one or more algorithms (e.g. sac sac_lag: unconstrained and Lagrangian)",
    )
    p.add_argument(
        "--cost-limit",
        type=number(0.0),
        default=None,
        help="the Lagrangian algorithms' cost limit, expected cost per episode (YAML default)",
    )
    p.add_argument("--envs", type=env_id, nargs="+", default=ENVS)
    p.add_argument("--shields", type=shield_name, nargs="+", default=["none", "cbf"])
    p.add_argument("--seeds", type=seed_type, nargs="+", default=[0, 1, 2])
    p.add_argument("-n", "--n-timesteps", type=count(1), default=None, help="steps (YAML default)")
    p.add_argument("--eval-episodes", type=count(1), default=50)
    p.add_argument("--log-folder", type=not_a_file, default="runs/sweep")
    p.add_argument(
        "--out", type=not_a_dir, default=None, help="Markdown table (default: LOG_FOLDER/table.md)"
    )
    p.add_argument(
        "--n-envs", type=count(1), default=None, help="parallel envs per run (YAML default)"
    )
    p.add_argument(
        "--hyperparams",
        nargs="*",
        default=[],
        metavar="KEY:VALUE",
        help="override the YAML hyperparameters of every run",
    )
    p.add_argument(
        "--shield-kwargs",
        nargs="*",
        default=[],
        metavar="KEY:VALUE",
        help="shield options of every shielded run (correction_penalty, buffer_action, ...); "
        "runs without a shield take none",
    )
    p.add_argument("--workers", type=int, default=None, help="runs at a time (default: CPUs)")
    p.add_argument("--force", action="store_true", help="retrain runs that already finished")
    _add_backend_options(p)
    return p


def _add_backend_options(p: StrictParser) -> None:
    """``--backend`` and the options of the Ray backend."""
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


def _configs(args: Any, command: str) -> list[Any]:
    """Every run of the grid (env, seed, algorithm, shield, in that order), each validated.

    Raises:
        SafeEnvsError: an option or a run's configuration is invalid.
    """
    from train.algos import LAGRANGIAN
    from train.config import parse_key_values
    from train.run import RunConfig, validate

    _check_backend_options(args)
    hyperparams = parse_key_values(args.hyperparams, "--hyperparams")
    shield_kwargs = parse_key_values(args.shield_kwargs, "--shield-kwargs")
    if shield_kwargs and set(args.shields) == {"none"}:
        raise ConfigurationError("--shield-kwargs given but --shields none (no run has a shield)")
    if args.cost_limit is not None and not set(args.algos) & set(LAGRANGIAN):
        raise ConfigurationError(
            f"--cost-limit {args.cost_limit} needs a Lagrangian algorithm among --algos "
            f"({', '.join(LAGRANGIAN)})"
        )
    configs = [
        RunConfig(
            algo=algo,
            env=env,
            shield=shield,
            shield_kwargs=dict(shield_kwargs) if shield != "none" else {},
            seed=seed,
            n_timesteps=args.n_timesteps,
            n_envs=args.n_envs,
            hyperparams=dict(hyperparams),
            log_folder=str(args.log_folder),
            eval_episodes=args.eval_episodes,
            command=command,
            cost_limit=args.cost_limit if algo in LAGRANGIAN else None,
        )
        for env in args.envs
        for seed in args.seeds
        for algo in dict.fromkeys(args.algos)
        for shield in args.shields
    ]
    for cfg in configs:
        validate(cfg)
    return configs


def _train(configs: list[Any], args: Any) -> list[Any]:
    """Train the runs not finished yet (all with ``--force``) on the chosen backend.

    Returns:
        The runs that failed on both attempts (:func:`train.ray_backend.run_on_ray`'s
        failures; always empty with the local backend, where a failing run raises).
    """
    todo = [c for c in configs if args.force or not _finished(c)]
    print(f"{len(configs)} runs, {len(configs) - len(todo)} reused, {len(todo)} to train")
    if todo and args.backend == "ray":
        from train.ray_backend import run_on_ray

        return run_on_ray(
            todo,
            address=args.address,
            num_cpus=args.ray_num_cpus,
            max_in_flight=args.workers,
            log=lambda line: print(line, flush=True),
        )
    if todo:
        from train.run import final_line, train_many

        for cfg, s in zip(todo, train_many(todo, args.workers), strict=True):
            line = final_line(s["final_evaluation"])
            print(f"  {cfg.run_dir()}: {s['wall_time_s']:.0f} s; its {line}", flush=True)
    return []


def _write_table(
    out: Path, done: list[Any], configs: list[Any], failed: list[Any], args: Any, command: str
) -> None:
    """Evaluate the finished runs and write ``out`` (Markdown) and its ``.json``, then print it.

    Raises:
        SafeEnvsError: the evaluation failed.
    """
    from train.run import FINAL_SEED

    summaries = [json.loads((c.run_dir() / "summary.json").read_text()) for c in done]
    print(
        f"evaluating {len(done)} runs for the table: {args.eval_episodes} episodes each, "
        "episode k of training seed s reset with seed 1,000,000 + 1,000 s + k (the runs' own "
        f"final evaluations above reset with {FINAL_SEED:,} + k)",
        flush=True,
    )
    evaluations = evaluate(done, args.eval_episodes)
    text, data = table(summaries, evaluations)
    again = eval_command(done, args.eval_episodes)
    text += (
        "\nThe evaluation columns are the sweep's evaluation: the run folders through "
        f"`python -m eval`'s runner, {args.eval_episodes} episodes per seed (episode k of "
        "seed s reset with 1,000,000 + 1,000 s + k), each agent behind the shield it trained "
        f"with; the same numbers as the report of\n\n    {again}\n\n"
        "Each run's own final evaluation (the `done:` line it printed, `final_evaluation` in "
        f"its summary.json) is another one: {args.eval_episodes} episodes reset with "
        f"{FINAL_SEED:,} + k, the same for every seed, so its numbers differ from these.\n"
    )
    report: dict[str, Any] = {"command": command, "eval_command": again, "table": data}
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
