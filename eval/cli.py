r"""``python -m eval`` / ``safe-eval``: evaluate policies with shields and write a report.

    # one policy, with and without the CBF shield
    python -m eval --env safe_envs/ArmReach-v0 --policy nominal --shield none cbf \\
        --episodes 20 --seeds 0 1 2 --out reports/arm

    # compare mode: explicit POLICY[:SHIELD] entries side by side (run folders of
    # one sweep are grouped by their training seed into one configuration)
    python -m eval --env safe_envs/AdaptiveCruise-v0 --env-kwargs lead_profile:hard_braking \\
        --compare runs/sac/AdaptiveCruise_none_seed0 runs/sac/AdaptiveCruise_none_seed1 \\
        runs/sac/AdaptiveCruise_cbf_seed0:cbf nominal:cbf clf_cbf --out reports/acc

A policy is a built-in (``random``, ``zero``, ``nominal``, ``clf_cbf``), a run
folder of ``python -m train``, a model ``.zip`` or a shipped agent
``zoo:ALGO/ENV/SHIELD[/seedK]`` (``zoo:sac/ArmReach-v0/cbf``: its seeds, grouped).
With several ``--env``, built-ins run on each env and trained agents on the
env they were trained on. Bad input (unknown flags, names and keys, numbers out of
range, missing or corrupt run folders, an agent trained on another env) is a
one-line error naming the flag and the value, exit status 2, before any episode
runs (:mod:`safe_envs.cli`).
"""

from __future__ import annotations

import os
import shlex
import sys
from typing import Any

from eval.policies import ZOO_PREFIX, configuration_label, expand_policy, resolve_policy
from eval.runner import Configuration
from safe_envs.cli import StrictParser, count, not_a_file
from safe_envs.cli import env_id as env_id_type
from safe_envs.cli import seed as seed_type
from safe_envs.errors import ConfigurationError, SafeEnvsError, check_choice
from train.cli import shield_name

__all__ = ["build_configurations", "build_parser", "main"]


def build_parser() -> StrictParser:
    """The command-line interface."""
    p = StrictParser(prog="python -m eval", description=__doc__.splitlines()[0])
    p.add_argument("--env", type=env_id_type, nargs="+", default=None, help="environment id(s)")
    p.add_argument("--policy", nargs="+", default=None, help="policies (crossed with --shield)")
    p.add_argument(
        "--shield", type=shield_name, nargs="+", default=["none"], help="shields: none, cbf, ..."
    )
    p.add_argument(
        "--compare",
        nargs="+",
        default=None,
        metavar="POLICY[:SHIELD]",
        help="explicit policy:shield entries, side by side",
    )
    p.add_argument("--shield-kwargs", nargs="*", default=[], metavar="KEY:VALUE")
    p.add_argument("--env-kwargs", nargs="*", default=[], metavar="KEY:VALUE")
    p.add_argument("--episodes", type=count(1), default=10, help="episodes per run (seed)")
    p.add_argument(
        "--seeds", type=seed_type, nargs="+", default=[0, 1, 2],
        help="run seeds for built-in policies",
    )  # fmt: skip
    p.add_argument("--out", type=not_a_file, default="reports/eval", help="report folder")
    p.add_argument(
        "--traces", type=count(0), default=1, help="episodes per run kept for the figures"
    )
    p.add_argument("--animate", action="store_true", default=True, help="write the animation")
    p.add_argument("--no-animate", dest="animate", action="store_false")
    p.add_argument("--progress", action="store_true", default=True, help="show a progress bar")
    p.add_argument("--no-progress", dest="progress", action="store_false")
    return p


def _check_shield(name: str) -> str:
    from wrappers.registry import shield_names

    return check_choice("shield", name, ["none", *shield_names()])


def _split_entry(entry: str) -> tuple[str, str]:
    if entry.startswith(ZOO_PREFIX):  # zoo:NAME or zoo:NAME:SHIELD
        policy, sep, shield = entry[len(ZOO_PREFIX) :].partition(":")
        return ZOO_PREFIX + policy, shield if sep else "none"
    if ":" in entry:
        policy, shield = entry.rsplit(":", 1)
        if policy and not shield.startswith(("/", "\\")):
            return policy, shield
    return entry, "none"


def _check_envs(envs: list[str], env_kwargs: dict[str, Any]) -> None:
    """Every env id known, and its constructor taking ``env_kwargs`` (names, then values)."""
    import gymnasium as gym

    from safe_envs import ENV_IDS
    from safe_envs.cli import check_env_kwargs

    for env in envs:
        check_choice("--env", env, ENV_IDS)
        check_env_kwargs(env, env_kwargs)
        gym.make(env, **env_kwargs).close()


def build_configurations(
    envs: list[str] | None,
    entries: list[tuple[str, str]],
    env_kwargs: dict[str, Any],
    shield_kwargs: dict[str, Any],
) -> list[Configuration]:
    """``(policy, shield)`` entries -> configurations, trained seeds grouped, envs routed."""
    resolved = [
        (resolve_policy(one), _check_shield(s)) for p, s in entries for one in expand_policy(p)
    ]
    if not envs:
        envs = sorted({src.env_id for src, _ in resolved if src.env_id})
        if not envs or any(not src.trained for src, _ in resolved):
            raise ConfigurationError("--env is required when a built-in policy is evaluated")
    _check_envs(envs, env_kwargs)
    configs: dict[tuple[Any, ...], Configuration] = {}
    for source, shield in resolved:
        if source.trained:
            if source.env_id is not None and source.env_id not in envs:
                raise ConfigurationError(
                    f"the model in {source.path} was trained on {source.env_id}, which is not "
                    f"among --env {' '.join(envs)}; evaluate it with --env {source.env_id}"
                )
            targets = [source.env_id] if source.env_id else envs
            parent = source.path.parent if source.path is not None else None
            key: tuple[Any, ...] = (source.algo, source.trained_shield, source.policy_base)
            key += (parent, shield)
        else:
            targets, key = envs, (source.name, shield)
        shield_opts = shield_kwargs if shield != "none" else {}
        if shield_opts:
            from wrappers.registry import check_shield

            check_shield(shield, shield_opts, owner="--shield-kwargs")
        for env_id in targets:
            cfg = configs.get((env_id, *key))
            if cfg is None:
                configs[(env_id, *key)] = Configuration(
                    label=configuration_label(source, shield),
                    env_id=env_id,
                    policies=[source],
                    shield=shield,
                    shield_kwargs=shield_opts,
                    env_kwargs=env_kwargs,
                )
            elif source.trained:
                if any(p.seed == source.seed for p in cfg.policies):
                    raise ConfigurationError(
                        f"{source.path} repeats training seed {source.seed} of {cfg.label}"
                    )
                cfg.policies.append(source)
    return list(configs.values())


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser()
    args = parser.parse_args(argv)
    command = shlex.join(["python", "-m", "eval", *argv])
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    try:
        from train.config import parse_key_values

        if (args.policy is None) == (args.compare is None):
            raise ConfigurationError("give either --policy (with --shield) or --compare")
        if args.compare is not None:
            entries = [_split_entry(e) for e in args.compare]
        else:
            entries = [(p, s) for p in args.policy for s in args.shield]
        if args.shield_kwargs and all(s == "none" for _, s in entries):
            raise ConfigurationError("--shield-kwargs given but no configuration has a shield")
        configs = build_configurations(
            args.env,
            entries,
            parse_key_values(args.env_kwargs, "--env-kwargs"),
            parse_key_values(args.shield_kwargs, "--shield-kwargs"),
        )
        results = evaluate_all(configs, args.seeds, args.episodes, args.traces, args.progress)
        from pathlib import Path

        from eval.report import write_report

        out = Path(args.out)
        write_report(results, out, command, args.seeds, args.episodes, animate=args.animate)
    except SafeEnvsError as exc:
        return parser.fail(exc)
    print_summary(results)
    print(f"\nreport: {out / 'report.md'}")
    return 0


def evaluate_all(
    configs: list[Configuration], seeds: list[int], episodes: int, traces: int, progress: bool
) -> list[Any]:
    """Run every configuration with one progress bar over all episodes."""
    from eval.runner import run_configuration

    total = sum(len(c.runs(seeds)) * episodes for c in configs)
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=total, unit="episode", desc="evaluating")
    try:
        return [run_configuration(c, seeds, episodes, traces, bar) for c in configs]
    finally:
        if bar is not None:
            bar.close()


def print_summary(results: list[Any]) -> None:
    """One line per configuration on stdout, then what the numbers mean, per env.

    Below the table: the intervention threshold, each env's success definition and,
    where a shielded return differs from the same policy's unshielded one, why
    (:mod:`eval.tables`). ``-``: a configuration without a shield has no interventions.
    """
    from eval.metrics import summarize
    from eval.tables import intervention_text, return_notes, success_text

    width = max(len(r.config.label) for r in results)
    print(
        f"\n{'env':17s} {'configuration':{width}s} {'return':>9s} {'success':>7s} "
        f"{'viol.ep':>7s} {'min h':>8s} {'interv.':>7s} {'corr. p50/p95':>13s}  unit of h"
    )
    order = list(dict.fromkeys(r.config.env_id for r in results))
    by_env: dict[str, list[Any]] = {env: [] for env in order}
    summaries: dict[str, dict[str, dict[str, Any]]] = {env: {} for env in order}
    for r in sorted(results, key=lambda r: order.index(r.config.env_id)):
        s = summaries[r.config.env_id][r.config.label] = summarize(r.episodes)
        by_env[r.config.env_id].append(r)
        env = r.config.env_id.split("/")[-1]
        print(
            f"{env:17s} {r.config.label:{width}s} {s['return_mean']:9.2f} "
            f"{s['success_rate']:7.0%} {s['violation_rate']:7.0%} {s['min_h']:8.3f} "
            f"{_interventions(s)}  {r.constraint_unit or ''}"
        )
    print(f"\ninterv.: {intervention_text()}")
    for env_id, env_results in by_env.items():
        env = env_id.split("/")[-1]
        print(f"success, {env}: {success_text(env_results[0])}")
        for note in return_notes(env_results, summaries[env_id]):
            print(f"return, {env}, {note}")


def _interventions(s: dict[str, Any]) -> str:
    """The console's ``interv.`` and ``corr. p50/p95`` columns (``-`` without a shield)."""
    if not s.get("shielded", True):
        return f"{'-':>7s} {'-':>13s}"
    sizes = "-"
    if s["correction_p50"] is not None:
        sizes = f"{100 * s['correction_p50']:.1f}/{100 * s['correction_p95']:.1f}%"
    return f"{s['intervention_rate']:7.1%} {sizes:>13s}"


if __name__ == "__main__":
    raise SystemExit(main())
