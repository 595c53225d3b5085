"""``make demo``: train, evaluate and report, both environments, with and without the shield.

    python -m eval.demo --out reports/demo

1. trains the default agent (SAC, ``train/hyperparams/sac.yml``: on ArmReach a
   residual agent on the CLF-CBF QP) on each env of :data:`safe_envs.TRAINED_ENVS`
   (ArmReach and AdaptiveCruise), unshielded and behind the CBF shield, on the
   small budget declared there (``--steps N``: N steps on every env; two
   processes, each printing a status line at least every 10 s). A run folder
   under ``--out/runs`` that finished with the same arguments
   (:func:`train.run.finished`) is reused, so a second demo trains nothing;
2. evaluates, per env: the unshielded agent alone and behind the shield, the
   agent trained with the shield, the zoo's default agents of the same seed
   (:mod:`wrappers.zoo`: full budget, shipped with the package, so their rows
   are the same on every machine, where the freshly trained rows vary), the
   nominal controller alone and behind the shield, and the CLF-CBF QP
   (eq. 9.34); on the envs of :data:`CONTROLLER_ENVS` (TorqueArmReach: eq. 9.2,
   torque control, whole-arm collision; SteppingStones: the chapter's Figure
   9.5 walker) the nominal controller alone and behind the shield and the
   CLF-CBF QP, no training;
3. writes the report (``report.md``, ``metrics.json``, figures, animation)
   into ``--out``; the run folders go to ``--out/runs``;
4. compares the classical CBF, the robust CBF and the two HJ filters on
   AdaptiveCruise with a hard-braking lead (chapter 9.4.3,
   :mod:`eval.hj_comparison`) into ``--out/hj``, and puts its table in the report.

Timings with the machine: docs/benchmarks.md, "The demo".
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
import time
from pathlib import Path
from typing import Any

import safe_envs

#: the demo's training envs and their budgets (steps): the package's one list
ENVS = safe_envs.TRAINED_ENVS
#: envs the demo evaluates with built-in controllers only (one row per shield): every other one
CONTROLLER_ENVS = tuple(e for e in safe_envs.ENV_IDS if e not in safe_envs.TRAINED_ENVS)
#: seconds between the training workers' status lines
STATUS_EVERY_S = 10.0


def main(argv: list[str] | None = None) -> int:
    """Entry point: parse, train, evaluate, compare with HJ, write the report."""
    argv = sys.argv[1:] if argv is None else argv
    parser = _parser()
    args = parser.parse_args(argv)
    budgets = {env: args.steps or steps for env, steps in ENVS.items()}
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    command = shlex.join(["python", "-m", "eval.demo", *argv])
    from eval.cli import print_summary
    from eval.report import write_report

    start = time.perf_counter()

    def say(line: str) -> None:  # every line says how long the demo has run
        print(f"{line} ({time.perf_counter() - start:.0f} s)", flush=True)

    configs = _run_configs(args, budgets, command)
    _train(configs, args)
    say("[2/4] evaluating")
    results, zoo = _evaluate(configs, args)
    say("[3/4] CBF vs HJ reachability (hard-braking lead)")
    from eval.hj_comparison import run_comparison

    _, section = run_comparison(
        args.out / "hj",
        command,
        [args.seed],
        args.episodes,
        progress=args.progress,
        title="safe-envs demo: CBF vs HJ reachability",
        report_progress=lambda what: say(f"      hj: {what}"),
    )
    say("[4/4] writing the report")
    write_report(
        results,
        args.out,
        command,
        [args.seed],
        args.episodes,
        title="safe-envs demo report",
        preamble=_preamble(args, budgets, bool(zoo), section),
        progress=lambda what: say(f"      {what}"),
    )
    print_summary(results)
    print(f"\nreport: {args.out / 'report.md'} ({time.perf_counter() - start:.0f} s)")
    return 0


def _parser() -> argparse.ArgumentParser:
    """The command line of ``python -m eval.demo`` (every value checked as it is parsed)."""
    from safe_envs.cli import StrictParser, count, not_a_file
    from safe_envs.cli import seed as seed_type
    from train.algos import ALGOS

    parser = StrictParser(prog="python -m eval.demo", description=__doc__.splitlines()[0])
    parser.add_argument(
        "--out", type=not_a_file, default=Path("reports/demo"), help="report folder"
    )
    parser.add_argument("--algo", default="sac", choices=ALGOS, help="RL algorithm")
    parser.add_argument(
        "--steps",
        type=count(1),
        default=None,
        help="training steps on every env (default: each env's budget in safe_envs.TRAINED_ENVS)",
    )
    parser.add_argument("--episodes", type=count(1), default=20, help="evaluation episodes")
    parser.add_argument(
        "--controller-episodes",
        "--torque-episodes",
        dest="controller_episodes",
        type=count(1),
        default=10,
        help="evaluation episodes on the controller-only envs (TorqueArmReach, SteppingStones)",
    )
    parser.add_argument("--seed", type=seed_type, default=0, help="training seed")
    parser.add_argument("--workers", type=count(1), default=2, help="training processes")
    parser.add_argument(
        "--no-zoo", dest="zoo", action="store_false", help="leave the zoo's agents out"
    )
    parser.add_argument(
        "--no-progress",
        dest="progress",
        action="store_false",
        help="no progress bars and no training status lines",
    )
    return parser


def _run_configs(args: argparse.Namespace, budgets: dict[str, int], command: str) -> list[Any]:
    """The demo's runs: every training env on its budget, unshielded and behind the CBF shield."""
    from train.run import RunConfig

    runs = args.out / "runs"
    return [
        RunConfig(
            algo=args.algo,
            env=env,
            shield=shield,
            seed=args.seed,
            n_timesteps=steps,
            log_folder=str(runs),
            eval_episodes=5,
            command=command,
        )
        for env, steps in budgets.items()
        for shield in ("none", "cbf")
    ]


def _train(configs: list[Any], args: argparse.Namespace) -> None:
    """Stage 1: train the runs not finished with the same arguments, a line per trained run."""
    from train.run import finished, train_many

    todo = [cfg for cfg in configs if not finished(cfg)]
    print(
        f"[1/4] training {len(todo)} {args.algo.upper()} agents -> {args.out / 'runs'} "
        f"({len(configs) - len(todo)} finished runs with the same arguments reused)",
        flush=True,
    )
    trained = train_many(todo, args.workers, STATUS_EVERY_S if args.progress else 0.0)
    for cfg, s in zip(todo, trained, strict=True):
        t = s["training"]
        print(
            f"      {cfg.run_dir().name}: {s['n_timesteps']} steps in "
            f"{s['wall_time_s']:.0f} s, {t['violation_steps']} violation steps in training",
            flush=True,
        )


def _evaluate(
    configs: list[Any], args: argparse.Namespace
) -> tuple[list[Any], list[tuple[str, str]]]:
    """Stage 2: the trained agents, the zoo's and the controllers; the results and zoo entries.

    On the training envs: each unshielded agent alone and behind the shield, each
    shielded agent behind its shield, the zoo's agents (unless ``--no-zoo``), the
    nominal controller alone and shielded and the CLF-CBF QP; on
    :data:`CONTROLLER_ENVS`, the controllers only.
    """
    from eval.cli import build_configurations, evaluate_all

    entries = []
    for cfg in configs:
        folder = str(cfg.run_dir())
        if cfg.shield == "none":
            entries += [(folder, "none"), (folder, "cbf")]
        else:
            entries.append((folder, "cbf"))
    zoo = _zoo_entries(args.algo, args.seed) if args.zoo else []
    entries += zoo
    entries += [("nominal", "none"), ("nominal", "cbf"), ("clf_cbf", "none")]
    evaluation = build_configurations(list(ENVS), entries, {}, {})
    if not CONTROLLER_ENVS:
        return evaluate_all(evaluation, [args.seed], args.episodes, 1, args.progress), zoo
    # the controller-only envs in a second process meanwhile (their episodes are the long
    # ones: 1,000 steps of TorqueArmReach); spawned, as torch does not survive a fork
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    spawn = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=1, mp_context=spawn) as pool:
        controllers = pool.submit(_evaluate_controllers, args.seed, args.controller_episodes)
        results = evaluate_all(evaluation, [args.seed], args.episodes, 1, args.progress)
        if not controllers.done():
            names = ", ".join(_short(e) for e in CONTROLLER_ENVS)
            print(f"      waiting for the controllers on {names} (a second process)", flush=True)
        results += controllers.result()
    return results, zoo


def _evaluate_controllers(seed: int, episodes: int) -> list[Any]:
    """The controllers on :data:`CONTROLLER_ENVS`: nominal alone and shielded, the CLF-CBF QP."""
    from eval.cli import build_configurations, evaluate_all

    controllers = build_configurations(
        list(CONTROLLER_ENVS),
        [("nominal", "none"), ("nominal", "cbf"), ("clf_cbf", "none")],
        {},
        {},
    )
    return evaluate_all(controllers, [seed], episodes, 1, False)


def _preamble(args: argparse.Namespace, budgets: dict[str, int], zoo: bool, section: str) -> str:
    """The report's opening: what was trained and evaluated, then the CBF-vs-HJ ``section``."""
    controller_names = " and ".join(_short(e) for e in CONTROLLER_ENVS)
    trained_for = " and ".join(f"{n:,} ({_short(e)})" for e, n in budgets.items())
    preamble = (
        f"The demo: {args.algo.upper()} trained for {trained_for} "
        f"steps, seed {args.seed}, unshielded and behind "
        "the CBF shield, evaluated beside "
        + ("the zoo's default agents of the same seed (`zoo`), " if zoo else "")
        + "the nominal controllers and the CLF-CBF QP (eq. 9.34); "
        f"{controller_names} ({args.controller_episodes} episodes): the nominal controller alone "
        "and behind the shield, and the CLF-CBF QP. "
        "The run folders are in `runs/`. A small budget: for the multi-seed training table see "
        "docs/training.md (`python -m train.sweep`).\n\n"
        "**The freshly trained agents' rows vary across machines** (training is chaotic: any "
        "difference in floating point, from the machine's libraries or the code, changes the "
        "agent). The other rows reproduce exactly on any machine: the controllers are "
        "deterministic, and the zoo's agents (rows with `zoo`, shipped with the package, see "
        "`safe_envs/data/agents/ZOO.md`) are fixed models evaluated on seeded episodes."
    )
    return preamble + (
        "\n\n"
        + section
        + ("Full CBF-vs-HJ report (figures, per-shield tables): [hj/report.md](hj/report.md).")
    )


def _short(env_id: str) -> str:
    """``"safe_envs/ArmReach-v0"`` -> ``"ArmReach"``."""
    return env_id.split("/")[-1].split("-")[0]


def _zoo_entries(algo: str, seed: int) -> list[tuple[str, str]]:
    """The zoo's agents of ``algo`` and ``seed`` on the demo's envs: each behind its shield."""
    from wrappers.zoo import zoo_folders, zoo_names

    names = set(zoo_names())
    entries = []
    for env in ENVS:
        for shield in ("none", "cbf"):
            group = f"{algo}/{env.split('/')[-1]}/{shield}"
            if group in names and any(f.name == f"seed{seed}" for f in zoo_folders(group)):
                entries.append((f"zoo:{group}/seed{seed}", shield))
    return entries


if __name__ == "__main__":
    raise SystemExit(main())
