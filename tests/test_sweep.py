"""``python -m train.sweep`` on the local backend: options that reach every run."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from train.sweep import main


def test_shield_kwargs_reach_the_shielded_runs_only(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Every run is validated (a run without a shield refuses shield options) and handed
    to the pool with its options; the pool is replaced here, so nothing trains."""
    import train.run

    class Handed(Exception):
        pass

    handed: list = []

    def pool(configs: list, workers: int | None = None) -> list:
        handed.extend(configs)
        raise Handed

    monkeypatch.setattr(train.run, "train_many", pool)
    argv = [
        "--envs", "safe_envs/AdaptiveCruise-v0", "--shields", "none", "cbf", "--seeds", "0",
        "--log-folder", str(tmp_path), "--shield-kwargs", "correction_penalty:0.5",
    ]  # fmt: skip
    with pytest.raises(Handed):
        main(argv)
    assert {c.shield: c.shield_kwargs for c in handed} == {
        "none": {},
        "cbf": {"correction_penalty": 0.5},
    }


def test_an_unknown_shield_kwarg_is_refused_before_any_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["--shields", "cbf", "--log-folder", str(tmp_path), "--shield-kwargs", "corection:1"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "corection" in err and "correction_penalty" in err
    assert not list(tmp_path.iterdir())


@pytest.mark.skipif(not Path("/proc").exists(), reason="reads the process table from /proc")
def test_workers_exit_when_the_driver_is_killed(tmp_path: Path) -> None:
    """``kill`` of the driver alone (no signal to its workers) stops the training too."""
    script = (
        "from train.run import RunConfig, train_many\n"
        f"cfgs = [RunConfig(env='safe_envs/AdaptiveCruise-v0', seed=s, n_timesteps=10**7, "
        f"log_folder={str(tmp_path)!r}) for s in (0, 1)]\n"
        "train_many(cfgs, 2, status_every=0)\n"
    )
    driver = subprocess.Popen([sys.executable, "-c", script])
    try:
        deadline = time.monotonic() + 120
        workers: list[int] = []
        while time.monotonic() < deadline:  # both runs started: their folders exist
            children = Path(f"/proc/{driver.pid}/task/{driver.pid}/children").read_text().split()
            workers = [int(c) for c in children if _is_python(int(c))]
            if len(workers) >= 2 and len(list(tmp_path.glob("sac/*"))) == 2:
                break
            time.sleep(0.5)
        assert len(workers) >= 2, "the workers did not start"
        driver.send_signal(signal.SIGKILL)
        driver.wait()
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and any(_alive(w) for w in workers):
            time.sleep(0.2)
        assert not any(_alive(w) for w in workers), "a worker outlived its driver"
    finally:
        if driver.poll() is None:
            driver.kill()
    assert not list(tmp_path.glob("sac/*/summary.json"))  # unfinished: a re-run trains them


def _is_python(pid: int) -> bool:
    try:
        return "python" in Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace")
    except OSError:
        return False


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"  # a zombie has exited


def test_each_evaluation_says_which_it_is() -> None:
    """The issue: the sweep printed a run's own final evaluation on its line and another
    evaluation in the table, neither saying which. Each now names its episodes and seeds."""
    from train.run import FINAL_SEED, final_line
    from train.sweep import table

    final = {"shielded": {"episodes": 5, "mean_return": 270.1, "success_rate": 1.0,
                          "violation_steps": 0, "episodes_with_violation": 0}}  # fmt: skip
    line = final_line(final)
    assert line.startswith(f"final evaluation (5 episodes, reset seeds {FINAL_SEED}-")
    assert "shielded return 270.1, success 100%" in line
    summary = {"env": "safe_envs/AdaptiveCruise-v0", "shield": "cbf", "seed": 0,
               "n_timesteps": 100, "wall_time_s": 1.0, "final_evaluation": final,
               "training": {"violation_steps": 0, "episodes": 3,
                            "episodes_with_violation": 0}}  # fmt: skip
    own, _ = table([summary])
    assert "return in the runs' own final evaluations (episodes x seeds)" in own
    assert "270.1 (5 x 1)" in own
    evaluation = {"episodes": 4, "return_per_seed": [264.2], "return_iqm": 264.2,
                  "return_iqm_ci95": [float("nan")] * 2, "success_rate": 0.5,
                  "violation_steps_total": 0, "violation_rate": 0.0}  # fmt: skip
    swept, _ = table([summary], {("safe_envs/AdaptiveCruise-v0", "", "cbf"): evaluation})
    assert "return in the sweep's evaluation (episodes x seeds)" in swept
    assert "264.2 (4 x 1)" in swept and "270.1" not in swept
