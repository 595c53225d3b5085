r"""``python -m eval.zoo``: ship finished runs as the package's agent zoo, evaluated.

    python -m eval.zoo --runs runs/zoo-sweep --algo sac --seeds 0 1 2 --episodes 100

For every env and training shield (``--envs``, ``--shields``) and seed, the
run folder a ``python -m train.sweep --log-folder RUNS`` with the *current*
defaults wrote (checked: :func:`train.run.finished`, so a zoo agent is always a
default agent) is copied into :data:`wrappers.zoo.ZOO_DIR`
(``<algo>/<Env>/<shield>/seed<k>/``) with ``model.zip`` re-saved without the
optimizer's moment estimates (prediction does not use them; the file shrinks
to the network weights), ``args.json``, ``config.yaml``, ``command.txt`` and
``summary.json``. Then each group is evaluated exactly as

    python -m eval --env ENV --compare zoo:ALGO/ENV/SHIELD:SHIELD --episodes N

evaluates it (one run per training seed, episode ``k`` of seed ``s`` reset with
seed ``1,000,000 + 1,000 s + k``), and ``manifest.json`` and ``ZOO.md`` record
the commands, the seeds, the training totals and these numbers.
``tests/test_zoo.py`` re-evaluates every agent against the manifest (slow).

Evaluation is deterministic given the model: the deterministic policy, seeded
resets, no training; the numbers reproduce on any machine with the same
library versions (a different BLAS could change the last bits of an action).
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import shutil
import sys
from pathlib import Path
from typing import Any

import safe_envs
from safe_envs.cli import StrictParser, count, existing_dir
from safe_envs.cli import env_id as env_id_type
from safe_envs.cli import seed as seed_type
from safe_envs.errors import ConfigurationError, SafeEnvsError

__all__ = ["evaluate_group", "main", "ship_run"]

#: the envs the package trains agents on (its one list)
ENVS = list(safe_envs.TRAINED_ENVS)
COPIED = ("args.json", "config.yaml", "command.txt", "summary.json", "vecnormalize.pkl")


def ship_run(run: Path, dest: Path, algo: str) -> None:
    """Copy the run folder ``run`` to ``dest``, its model without optimizer moments."""
    from stable_baselines3.common.save_util import recursive_getattr

    from train.algos import algo_class

    model = algo_class(algo).load(run / "model.zip", device="cpu")
    for name in model._get_torch_save_params()[0]:  # the state dicts SB3 saves
        if name.endswith("optimizer"):
            recursive_getattr(model, name).state.clear()
    model.ep_info_buffer.clear()
    model.ep_success_buffer.clear()
    dest.mkdir(parents=True, exist_ok=True)
    model.save(dest / "model.zip")
    for name in COPIED:
        if (run / name).exists():
            shutil.copyfile(run / name, dest / name)


def eval_command(group: str, env_id: str, shield: str, episodes: int) -> list[str]:
    """The ``python -m eval`` command that evaluates a zoo group as the manifest records it."""
    out = f"reports/zoo/{group.replace('/', '_')}"
    return ["python", "-m", "eval", "--env", env_id, "--compare", f"zoo:{group}:{shield}",
            "--episodes", str(episodes), "--out", out]  # fmt: skip


def evaluate_group(group: str, env_id: str, shield: str, episodes: int) -> dict[str, Any]:
    """The evaluation numbers of zoo group ``group`` behind ``shield`` (as ``python -m eval``)."""
    from eval.cli import build_configurations, evaluate_all
    from eval.metrics import summarize

    configs = build_configurations([env_id], [(f"zoo:{group}", shield)], {}, {})
    (result,) = evaluate_all(configs, [0], episodes, 0, False)
    s = summarize(result.episodes)
    keys = ("episodes", "seeds", "return_mean", "return_per_seed", "return_iqm",
            "return_iqm_ci95", "success_rate", "violation_rate", "violation_steps_total", "min_h",
            "intervention_rate")  # fmt: skip
    out = {"label": result.config.label, **{k: s[k] for k in keys}}
    # one seed has no interval over seeds: null, not NaN (manifest.json stays strict JSON)
    out["return_iqm_ci95"] = [None if math.isnan(v) else v for v in out["return_iqm_ci95"]]
    return out


def _markdown(manifest: dict[str, Any]) -> str:
    lines = [
        "# The agent zoo",
        "",
        "Default agents shipped with safe-envs, loadable by name: "
        "`python -m eval --compare zoo:NAME:SHIELD ...`, "
        '`train.agents.zoo_policy("NAME", env)`. Written by `python -m eval.zoo` (each agent\'s '
        "command below); every number below is in `manifest.json` with its command.",
        "",
        "Evaluation is deterministic given the model (deterministic policy, seeded resets): "
        "these numbers reproduce on any machine (up to the last bits of a different BLAS). "
        "Training is not: an agent retrained from the same command on another machine differs.",
        "",
        "| agent | steps | seeds | training violation steps | evaluation (shield) | "
        "episodes | return (mean) | IQM [95 % CI] over seeds | success | episodes with "
        "violation |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, a in manifest["agents"].items():
        e = a["evaluation"]
        lo, hi = e["return_iqm_ci95"]
        interval = f"[{lo:.2f}, {hi:.2f}]" if lo is not None else "(one seed)"
        lines.append(
            f"| `{name}` | {a['n_timesteps']:,} | {', '.join(map(str, a['seeds']))} | "
            f"{a['training_violation_steps']:,} | {e['shield']} | {e['episodes']} | "
            f"{e['return_mean']:.2f} | {e['return_iqm']:.2f} {interval} | "
            f"{e['success_rate']:.0%} | {e['violation_rate']:.0%} |"
        )
    lines += ["", "Commands:", ""]
    for name, a in manifest["agents"].items():
        lines += [
            f"- `{name}`: trained by `{a['train_command']}`; shipped by `{a['zoo_command']}`; "
            f"evaluated by `{a['evaluation']['command']}`",
        ]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Entry point: parse, ship and evaluate every group, write the manifest and ``ZOO.md``."""
    argv = sys.argv[1:] if argv is None else argv
    parser = _parser()
    args = parser.parse_args(argv)
    command = shlex.join(["python", "-m", "eval.zoo", *argv])
    from wrappers.zoo import ZOO_DIR

    try:
        for env_id in args.envs:  # every run folder checked before the zoo is touched
            for shield in args.shields:
                for seed in args.seeds:
                    _finished_run(args, env_id, shield, seed)
    except SafeEnvsError as exc:
        return parser.fail(exc)
    old = ZOO_DIR / "manifest.json"
    agents = json.loads(old.read_text())["agents"] if old.exists() else {}
    manifest: dict[str, Any] = {"agents": agents}
    try:
        for env_id in args.envs:
            for shield in args.shields:
                group = f"{args.algo}/{env_id.split('/')[-1]}/{shield}"
                manifest["agents"][group] = _ship_group(args, group, env_id, shield, command)
                e = manifest["agents"][group]["evaluation"]
                print(
                    f"{group}: success {e['success_rate']:.0%}, return {e['return_mean']:.2f}, "
                    f"{e['violation_steps_total']} violation steps",
                    flush=True,
                )
    except SafeEnvsError as exc:
        return parser.fail(exc)
    (ZOO_DIR / "manifest.json").write_text(json.dumps(manifest, indent=2, allow_nan=False) + "\n")
    (ZOO_DIR / "ZOO.md").write_text(_markdown(manifest))
    print(f"-> {ZOO_DIR / 'manifest.json'}, {ZOO_DIR / 'ZOO.md'}")
    return 0


def _parser() -> StrictParser:
    """The command line of ``python -m eval.zoo`` (every value checked as it is parsed)."""
    from train.algos import ALGOS
    from train.cli import shield_name

    p = StrictParser(prog="python -m eval.zoo", description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=existing_dir, required=True, help="the sweep's --log-folder")
    p.add_argument("--algo", default="sac", choices=ALGOS)
    p.add_argument("--envs", type=env_id_type, nargs="+", default=ENVS)
    p.add_argument("--shields", type=shield_name, nargs="+", default=["none", "cbf"])
    p.add_argument("--seeds", type=seed_type, nargs="+", default=[0, 1, 2])
    p.add_argument("--episodes", type=count(1), default=100, help="evaluation episodes per seed")
    p.add_argument(
        "--eval-episodes", type=count(1), default=100, help="the sweep's --eval-episodes"
    )
    return p


def _finished_run(args: argparse.Namespace, env_id: str, shield: str, seed: int) -> Any:
    """The run configuration of ``(env_id, shield, seed)`` under ``--runs``, checked finished.

    Raises:
        ConfigurationError: its run folder is not a finished run of the current defaults.
    """
    from train.run import RunConfig, finished

    cfg = RunConfig(
        algo=args.algo,
        env=env_id,
        shield=shield,
        seed=seed,
        log_folder=str(args.runs),
        eval_episodes=args.eval_episodes,
    )
    if not finished(cfg):
        raise ConfigurationError(
            f"{cfg.run_dir()} is not a finished run of the current defaults (train it with "
            f"python -m train.sweep --algo {args.algo} --log-folder {args.runs} "
            f"--eval-episodes {args.eval_episodes})"
        )
    return cfg


def _ship_group(
    args: argparse.Namespace, group: str, env_id: str, shield: str, command: str
) -> dict[str, Any]:
    """Ship every seed's run of ``group`` into the zoo and evaluate it: its manifest entry.

    Raises:
        ConfigurationError: a seed's run folder is not a finished run of the current defaults.
    """
    from wrappers.zoo import ZOO_DIR

    summaries, commands = [], set()
    for seed in args.seeds:
        cfg = _finished_run(args, env_id, shield, seed)
        run = cfg.run_dir()
        dest = ZOO_DIR / group / f"seed{seed}"
        if dest.exists():
            shutil.rmtree(dest)
        ship_run(run, dest, args.algo)
        summaries.append(json.loads((run / "summary.json").read_text()))
        commands.add((run / "command.txt").read_text().strip())
        print(f"{run} -> {dest}", flush=True)
    learning = cfg.learning()
    evaluation = evaluate_group(group, env_id, shield, args.episodes)
    evaluation["shield"] = shield
    evaluation["command"] = shlex.join(eval_command(group, env_id, shield, args.episodes))
    return {
        "zoo_command": command,
        "env": env_id,
        "algo": args.algo,
        "shield": shield,
        "policy_base": learning["policy_base"],
        "seeds": list(args.seeds),
        "n_timesteps": summaries[0]["n_timesteps"],
        "train_command": " / ".join(sorted(commands)),
        "training_violation_steps": sum(s["training"]["violation_steps"] for s in summaries),
        "training_episodes_with_violation": sum(
            s["training"]["episodes_with_violation"] for s in summaries
        ),
        "evaluation": evaluation,
    }


if __name__ == "__main__":
    raise SystemExit(main())
