"""Evaluation: metrics on hand-made episodes, the CLI on tiny budgets, reports, bad input."""

from __future__ import annotations

import csv
import functools
import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from eval.cli import main
from eval.metrics import Episode, iqm, iqm_ci, summarize
from train.cli import main as train_main

ARM, ACC = "safe_envs/ArmReach-v0", "safe_envs/AdaptiveCruise-v0"


def _shield(intervened: bool, corr: float, feasible: bool = True, fallback: bool = False) -> dict:
    return {
        "intervened": intervened,
        "correction_norm": corr,
        "feasible": feasible,
        "fallback_used": fallback,
        "solve_time_us": 10.0,
    }


# ---------------------------------------------------------------------- metrics
def test_episode_counts_violations_depth_collisions_and_shield_activity() -> None:
    ep = Episode(run_seed=0, episode_seed=7)
    steps = [
        (1.0, {"cost": 0.0, "min_constraint": 0.5, "shield": _shield(False, 0.0)}),
        (
            1.0,
            {
                "cost": 1.0,
                "min_constraint": -0.2,
                "collision": True,
                "shield": _shield(True, 0.3, feasible=False, fallback=True),
            },
        ),
        (0.5, {"cost": 1.0, "min_constraint": -0.1, "shield": _shield(True, math.nan)}),
        (
            0.5,
            {"cost": 0.0, "min_constraint": 0.1, "is_success": True, "shield": _shield(True, 0.1)},
        ),
    ]
    for reward, info in steps:
        ep.record(reward, info)
    row = ep.row()
    assert row["return"] == 3.0 and row["length"] == 4
    assert row["violation_steps"] == 2 and row["cost"] == 2.0
    assert row["min_h"] == -0.2 and row["collision"] == 1 and row["success"] == 1
    assert row["interventions"] == 3
    assert row["mean_correction"] == pytest.approx(0.4 / 4)  # the non-finite one is skipped
    assert row["max_correction"] == 0.3
    assert row["infeasible_steps"] == 1 and row["fallbacks"] == 1


def test_summarize_aggregates_hand_made_episodes() -> None:
    eps = []
    for seed, rets, viols in ((0, [1.0, 3.0], [0, 2]), (1, [5.0, 7.0], [0, 0])):
        for r, v in zip(rets, viols, strict=True):
            e = Episode(
                run_seed=seed,
                episode_seed=0,
                ret=r,
                length=10,
                cost=float(v),
                violation_steps=v,
                min_h=-0.1 * v,
                interventions=v,
            )
            eps.append(e)
    s = summarize(eps)
    assert s["return_mean"] == 4.0 and s["return_per_seed"] == [2.0, 6.0]
    assert s["violation_rate"] == 0.25 and s["violation_steps_per_episode"] == 0.5
    assert s["min_h"] == pytest.approx(-0.2) and s["intervention_rate"] == 2 / 40
    assert s["solve_time_p50_us"] is None  # no shield reported


def test_iqm_is_the_mean_of_the_middle_half() -> None:
    assert iqm(np.arange(1, 9)) == 4.5  # mean of 3, 4, 5, 6
    assert iqm([0, 0, 0, 100]) == 0.0


def test_iqm_ci_degenerate_cases() -> None:
    assert iqm_ci([2.0, 2.0, 2.0]) == (2.0, 2.0, 2.0)
    point, lo, hi = iqm_ci([3.0])
    assert point == 3.0 and math.isnan(lo) and math.isnan(hi)


def test_iqm_ci_matches_the_trimmed_mean_asymptotics() -> None:
    """For N(0, 1) the 25%-trimmed mean has asymptotic variance 1.195 / n."""
    c = stats.norm.ppf(0.75)
    inner = (2 * stats.norm.cdf(c) - 1) - 2 * c * stats.norm.pdf(c)
    var = (inner + 2 * 0.25 * c**2) / (1 - 2 * 0.25) ** 2
    assert var == pytest.approx(1.195, abs=1e-3)
    n = 800
    x = np.random.default_rng(3).standard_normal(n)
    point, lo, hi = iqm_ci(x, n_resamples=4000)
    expected = 2 * stats.norm.ppf(0.975) * math.sqrt(var / n)
    assert lo < point < hi
    assert hi - lo == pytest.approx(expected, rel=0.15)
    assert lo < 0.0 < hi


# ---------------------------------------------------------------------- CLI
def _read_csv(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture
def sparse_animation(monkeypatch: pytest.MonkeyPatch) -> None:
    """Report animations keep one frame in 20 (the default: 2). Every episode is still stepped
    in full and rendered, paired and written as a GIF; encoding hundreds of frames was most of
    the time of the CLI report and demo tests. The slow full-demo test keeps the default."""
    import eval.report

    for name in ("animate_shield", "animate_configurations"):
        sparse = functools.partial(getattr(eval.report, name), frames_every=20)
        monkeypatch.setattr(eval.report, name, sparse)


def test_cli_report_matches_the_per_episode_log(tmp_path: Path, sparse_animation: None) -> None:
    out = tmp_path / "report"
    argv = [
        "--env",
        ARM,
        ACC,
        "--policy",
        "nominal",
        "clf_cbf",
        "--shield",
        "none",
        "cbf",
        "--episodes",
        "2",
        "--seeds",
        "0",
        "1",
        "--out",
        str(out),
        "--no-progress",
    ]
    assert main(argv) == 0
    for name in (
        "report.md",
        "metrics.json",
        "episodes.csv",
        "ArmReach_barrier.png",
        "ArmReach_paths.png",
        "AdaptiveCruise_signals.png",
        "ArmReach_shield.gif",
    ):
        assert (out / name).stat().st_size > 0, name
    metrics = json.loads((out / "metrics.json").read_text())
    rows = _read_csv(out / "episodes.csv")
    assert len(rows) == 2 * 4 * 2 * 2  # envs x configurations x seeds x episodes
    for env_id, env in metrics["environments"].items():
        for label, m in env["configurations"].items():
            mine = [r for r in rows if r["env"] == env_id and r["configuration"] == label]
            assert m["episodes"] == len(mine) == 4
            returns = [float(r["return"]) for r in mine]
            assert m["return_mean"] == pytest.approx(np.mean(returns))
            assert m["success_rate"] == pytest.approx(np.mean([int(r["success"]) for r in mine]))
            viol = [int(r["violation_steps"]) for r in mine]
            assert m["violation_rate"] == pytest.approx(np.mean([v > 0 for v in viol]))
            assert m["min_h"] == pytest.approx(min(float(r["min_h"]) for r in mine))
            per_seed = [
                np.mean([float(r["return"]) for r in mine if r["run_seed"] == s])
                for s in ("0", "1")
            ]
            assert m["return_per_seed"] == pytest.approx(per_seed)
    report = (out / "report.md").read_text()
    assert "python -m eval --env" in report and "interquartile mean" in report
    shielded = metrics["environments"][ACC]["configurations"]["nominal + CBF shield"]
    assert shielded["violation_steps_total"] == 0
    assert metrics["environments"][ACC]["configurations"]["nominal + no shield"]["collisions"] > 0


def test_cli_is_deterministic_given_seeds(tmp_path: Path) -> None:
    def run(out: Path) -> list[dict]:
        argv = [
            "--env",
            ARM,
            "--policy",
            "random",
            "--shield",
            "cbf",
            "--episodes",
            "2",
            "--seeds",
            "4",
            "--out",
            str(out),
            "--no-progress",
            "--no-animate",
        ]
        assert main(argv) == 0
        return [
            {k: v for k, v in r.items() if k != "wall_time_s"}
            for r in _read_csv(out / "episodes.csv")
        ]

    assert run(tmp_path / "a") == run(tmp_path / "b")


@pytest.fixture(scope="module")
def trained_runs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two seeds per shield, each trained in this process (``--seeds``' parallel processes are
    tested in test_train.py; spawning them here cost most of this fixture's time)."""
    root = tmp_path_factory.mktemp("runs")
    for shield, seed in ((s, seed) for s in ("none", "cbf") for seed in ("0", "1")):
        argv = [
            "--algo",
            "ppo",
            "--env",
            ARM,
            "-n",
            "400",  # 256 steps per env: one full 200-step episode each for the training plot
            "--n-envs",
            "2",
            "--shield",
            shield,
            "--seed",
            seed,
            "--log-folder",
            str(root),
            "--no-progress",
            "--eval-episodes",
            "1",
            "--hyperparams",
            "n_steps:64",
            "batch_size:64",
            "n_epochs:1",
        ]
        assert train_main(argv) == 0
    return root / "ppo"


def test_compare_trained_runs_groups_seeds_and_plots_training(
    tmp_path: Path, trained_runs: Path
) -> None:
    out = tmp_path / "cmp"
    argv = [
        "--env",
        ARM,
        "--compare",
        str(trained_runs / "ArmReach_none_seed0"),
        str(trained_runs / "ArmReach_none_seed1"),
        str(trained_runs / "ArmReach_cbf_seed0") + ":cbf",
        str(trained_runs / "ArmReach_cbf_seed1") + ":cbf",
        "nominal:cbf",
        "--episodes",
        "1",
        "--seeds",
        "0",
        "1",
        "--out",
        str(out),
        "--no-progress",
        "--no-animate",
    ]
    assert main(argv) == 0
    configs = json.loads((out / "metrics.json").read_text())["environments"][ARM]["configurations"]
    assert set(configs) == {
        "PPO (trained unshielded) + no shield",
        "PPO (trained with cbf) + CBF shield",
        "nominal + CBF shield",
    }
    assert configs["PPO (trained with cbf) + CBF shield"]["seeds"] == [0, 1]
    assert configs["PPO (trained with cbf) + CBF shield"]["violation_steps_total"] == 0
    assert (out / "ArmReach_training.png").stat().st_size > 0


def _error(capsys: pytest.CaptureFixture[str], argv: list[str]) -> str:
    try:
        code = main([*argv, "--no-progress", "--no-animate"])
    except SystemExit as exc:  # a value refused while the line is parsed
        code = exc.code
    assert code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and len(err.splitlines()) == 1
    return err


def test_bad_input_is_a_clear_error(
    tmp_path: Path, trained_runs: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = ["--out", str(tmp_path / "x"), "--episodes", "1"]
    assert "did you mean 'nominal'" in _error(capsys, ["--env", ACC, "--policy", "nominl", *out])
    assert "Did you mean 'cbf'" in _error(
        capsys, ["--env", ACC, "--policy", "zero", "--shield", "cbff", *out]
    )
    missing = tmp_path / "nope"
    assert "neither a built-in" in _error(capsys, ["--env", ACC, "--policy", str(missing), *out])
    empty = tmp_path / "empty"
    empty.mkdir()
    assert "no model.zip" in _error(capsys, ["--env", ACC, "--policy", str(empty), *out])
    corrupt = tmp_path / "corrupt"
    corrupt.mkdir()
    (corrupt / "model.zip").write_bytes(b"not a zip at all")
    assert "not an SB3 model" in _error(capsys, ["--env", ACC, "--policy", str(corrupt), *out])
    run = str(trained_runs / "ArmReach_none_seed0")
    err = _error(capsys, ["--env", ACC, "--policy", run, *out])
    assert "trained on safe_envs/ArmReach-v0" in err
    assert "--env" in _error(capsys, ["--policy", "zero", *out])
    assert "did you mean --episodes" in _error_argparse(capsys, ["--episode", "3"])


def _error_argparse(capsys: pytest.CaptureFixture[str], argv: list[str]) -> str:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    return capsys.readouterr().err


DEMO_ARGV = ["--steps", "300", "--episodes", "1",
             "--controller-episodes", "1", "--no-progress"]  # fmt: skip
ARM_SHIELDED = "SAC (trained with cbf, residual on clf_cbf) + CBF shield"


def _demo(out: Path) -> None:
    from eval.demo import CONTROLLER_ENVS
    from eval.demo import main as demo_main

    assert demo_main(["--out", str(out), *DEMO_ARGV]) == 0
    report = (out / "report.md").read_text()
    assert "CBF vs HJ reachability" in report and "SAC (trained with cbf) + CBF shield" in report
    assert "rows vary across machines" in report
    metrics = json.loads((out / "metrics.json").read_text())
    assert CONTROLLER_ENVS == ("safe_envs/TorqueArmReach-v0", "safe_envs/SteppingStones-v0")
    assert set(metrics["environments"]) == {ARM, ACC, *CONTROLLER_ENVS}
    for env_id in CONTROLLER_ENVS:
        rows = metrics["environments"][env_id]["configurations"]
        assert set(rows) == {"nominal + no shield", "nominal + CBF shield", "CLF-CBF QP"}
        assert rows["nominal + CBF shield"]["violation_steps_total"] == 0
    configs = metrics["environments"][ARM]["configurations"]
    assert configs[ARM_SHIELDED]["violation_steps_total"] == 0
    # the zoo's agents of seed 0 beside the fresh ones: fixed models, the same rows everywhere
    zoo = configs["SAC zoo (trained with cbf, residual on clf_cbf) + CBF shield"]
    assert zoo["violation_steps_total"] == 0 and zoo["seeds"] == [0]
    assert (
        "SAC zoo (trained unshielded) + no shield" in metrics["environments"][ACC]["configurations"]
    )
    hj = json.loads((out / "hj" / "metrics.json").read_text())
    assert hj["certified_volumes"]["cbf_outside_hj_beyond_resolution"] == 0.0
    for name in ("ArmReach_training.png", "AdaptiveCruise_signals.png", "ArmReach_shield.gif"):
        assert (out / name).stat().st_size > 0


def test_demo_runs_end_to_end_on_a_tiny_budget(
    tmp_path: Path,
    sparse_animation: None,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    """Every stage of the demo, its animations sparse (TorqueArmReach: 1,000-step episodes) and
    its four agents trained in this process, one after the other: spawning the training
    processes (torch imported in each) was a third of this test's time. train_many's processes
    are tested in test_train.py; the slow full-demo test below runs the demo unchanged. A second
    demo in the same folder reuses the four finished runs (it trains nothing)."""
    from dataclasses import replace

    import train.run

    trained: list[list] = []

    def in_process(configs: list, workers: int | None = None, status_every=None) -> list[dict]:
        trained.append(list(configs))
        return [train.run.run_training(replace(cfg, progress=False)) for cfg in configs]

    monkeypatch.setattr(train.run, "train_many", in_process)
    _demo(tmp_path / "demo")
    assert len(trained[0]) == 4 and "training 4 SAC agents" in capsys.readouterr().out
    monkeypatch.setattr("eval.demo.CONTROLLER_ENVS", ())
    monkeypatch.setattr("eval.hj_comparison.run_comparison", lambda *a, **k: (None, ""))
    from eval.demo import main as demo_main

    assert demo_main(["--out", str(tmp_path / "demo"), *DEMO_ARGV, "--no-zoo"]) == 0
    assert trained[1] == [] and "4 finished runs with the same arguments reused" in (
        capsys.readouterr().out
    )


@pytest.mark.slow
def test_demo_runs_end_to_end_with_full_animations(tmp_path: Path) -> None:
    """The demo as ``make demo`` runs it (every second frame animated), on the tiny budget."""
    _demo(tmp_path / "demo")


def test_sweep_table_compares_shielded_with_unshielded() -> None:
    from train.sweep import table

    def summary(shield: str, seed: int, ret: float, train_viol: int, eval_viol: int) -> dict:
        mode = "shielded" if shield != "none" else "unshielded"
        return {
            "env": ACC, "shield": shield, "seed": seed, "n_timesteps": 100, "wall_time_s": 1.0,
            "training": {"violation_steps": train_viol, "episodes": 3,
                         "episodes_with_violation": int(train_viol > 0)},
            "final_evaluation": {mode: {"episodes": 5, "mean_return": ret, "success_rate": 1.0,
                                        "violation_steps": eval_viol,
                                        "episodes_with_violation": int(eval_viol > 0)}},
        }  # fmt: skip

    text, data = table([summary("none", 0, 100.0, 5, 2), summary("none", 1, 120.0, 0, 0),
                        summary("cbf", 0, 99.0, 0, 0), summary("cbf", 1, 111.0, 0, 0)])  # fmt: skip
    row = data[ACC]["cbf"]
    assert row["return_mean"] == 105.0 and row["return_gap_vs_unshielded"] == pytest.approx(
        (110.0 - 105.0) / 110.0
    )
    assert row["meets_issue_criteria"] and data[ACC]["none"]["train_violation_steps"] == 5
    assert "4.5% below" in text


def test_an_uncertified_configuration_is_reported() -> None:
    """A shield given allow_uncertified=True says so in the metrics and the report tables."""
    import warnings

    import gymnasium as gym

    import safe_envs  # noqa: F401
    from eval.tables import tables as _tables
    from wrappers import CBFSafetyWrapper

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = CBFSafetyWrapper(
            gym.make("safe_envs/AdaptiveCruise-v0", dt=0.5, headway=0.6), allow_uncertified=True
        )
    env.reset(seed=0)
    episode = Episode(run_seed=0, episode_seed=0)
    for _ in range(3):
        _, reward, _, _, info = env.step(np.array([0.0], dtype=np.float32))
        episode.record(reward, info)
    summary = summarize([episode])
    assert summary["uncertified"] and "dt=0.5" in summary["uncertified"][0]
    text = "\n".join(_tables({"nominal + CBF shield": summary}))
    assert "ran an uncertified configuration" in text and "dt=0.5" in text
