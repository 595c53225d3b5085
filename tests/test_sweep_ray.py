"""``python -m train.sweep --backend ray``: the local backend's table, re-runs skipped, failures.

One local Ray instance (2 CPUs) serves every test of the module; the sweep's
driver finds it initialized and uses it. Training is tiny (PPO, 128 steps, one
env, one evaluation episode), as in tests/test_train.py.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import pytest
import yaml

from train.sweep import main

ACC = "safe_envs/AdaptiveCruise-v0"
TINY = [
    "--algo", "ppo", "--envs", ACC, "--shields", "none", "cbf", "-n", "128", "--n-envs", "1",
    "--eval-episodes", "1", "--hyperparams", "n_steps:64", "batch_size:64", "n_epochs:1",
]  # fmt: skip


@pytest.fixture(scope="module")
def ray_instance(tmp_path_factory: pytest.TempPathFactory) -> Any:
    ray = pytest.importorskip("ray")
    # the workers' scratch folders under pytest's, so a killed worker's leftovers go with them
    scratch = str(tmp_path_factory.mktemp("ray-scratch"))
    ray.init(num_cpus=2, include_dashboard=False, runtime_env={"env_vars": {"TMPDIR": scratch}})
    yield ray
    ray.shutdown()


def _sweep(capsys: pytest.CaptureFixture[str], folder: Path, *extra: str) -> tuple[int, str, str]:
    rc = main([*TINY, "--log-folder", str(folder), *extra])
    out, err = capsys.readouterr()
    return rc, out, err


def _untimed(folder: Path) -> tuple[list[str], dict[str, Any]]:
    """table.md below its command line without the wall-time column, and table.json's rows.

    The log folder itself (named in the tables' ``python -m eval --compare`` command) reads
    ``LOG`` in both.
    """
    lines = (folder / "table.md").read_text().replace(str(folder), "LOG").splitlines()[1:]
    text = [line.rsplit("|", 2)[0] if line.startswith("|") else line for line in lines]
    data = json.loads((folder / "table.json").read_text().replace(str(folder), "LOG"))["table"]
    for rows in data.values():
        for row in rows.values():
            row.pop("wall_time_s_per_seed")
    return text, data


def _mtimes(folder: Path) -> dict[Path, int]:
    return {p: p.stat().st_mtime_ns for p in folder.rglob("summary.json")}


def test_the_ray_table_is_the_local_table_and_a_rerun_trains_nothing(
    ray_instance: Any, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch
) -> None:
    rc, _, _ = _sweep(capsys, tmp_path / "local", "--seeds", "0")
    assert rc == 0
    rc, out, err = _sweep(capsys, tmp_path / "ray", "--seeds", "0", "--backend", "ray")
    assert rc == 0 and "2 runs, 0 reused, 2 to train" in out, err
    local_text, local_data = _untimed(tmp_path / "local")
    ray_text, ray_data = _untimed(tmp_path / "ray")
    assert ray_data == local_data and ray_text == local_text
    assert ray_data[ACC]["cbf"]["return_per_seed"] != ray_data[ACC]["none"]["return_per_seed"]
    run = tmp_path / "ray" / "ppo" / "AdaptiveCruise_cbf_seed0"
    assert (run / "model.zip").exists() and (run / "episodes.csv").exists()
    for name, load in (("args.json", json.loads), ("config.yaml", yaml.safe_load)):
        shipped = load((run / name).read_text())
        local = load((tmp_path / "local" / "ppo" / run.name / name).read_text())
        assert shipped.pop("log_folder") == str(tmp_path / "ray")  # the driver's, not scratch
        assert "--backend ray" in shipped.pop("command")
        local.pop("log_folder"), local.pop("command")
        assert shipped == local, name

    import train.ray_backend

    def no_training(*args: Any, **kwargs: Any) -> None:
        raise AssertionError("a finished run was trained again")

    monkeypatch.setattr(train.ray_backend, "run_on_ray", no_training)
    before = _mtimes(tmp_path / "ray")
    rc, out, _ = _sweep(capsys, tmp_path / "ray", "--seeds", "0", "--backend", "ray")
    assert rc == 0 and "2 runs, 2 reused, 0 to train" in out
    assert _mtimes(tmp_path / "ray") == before and len(before) == 2
    assert _untimed(tmp_path / "ray") == (ray_text, ray_data)


@pytest.mark.slow  # 45 s of Ray workers killed and restarted: make test-slow
def test_a_killed_worker_is_retried_and_a_run_killed_twice_is_reported(
    ray_instance: Any, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch
) -> None:
    from train.ray_backend import KILL_ENV_VAR

    monkeypatch.setenv(KILL_ENV_VAR, "AdaptiveCruise_none_seed1:1,AdaptiveCruise_cbf_seed1:2")
    rc, out, err = _sweep(capsys, tmp_path, "--seeds", "1", "--backend", "ray")
    assert rc == 1
    retried = tmp_path / "ppo" / "AdaptiveCruise_none_seed1"
    lost = tmp_path / "ppo" / "AdaptiveCruise_cbf_seed1"
    assert f"{retried}: attempt 1 failed (the worker process died" in out
    assert (retried / "summary.json").exists() and not (lost / "summary.json").exists(), out + err
    assert "1 of 2 runs failed twice" in err
    assert f"{lost}: attempt 1: the worker process died" in err
    assert "attempt 2: the worker process died" in err
    report = json.loads((tmp_path / "table.json").read_text())
    assert list(report["table"][ACC]) == ["none"]
    assert report["failed"] == {str(lost): ["the worker process died (WorkerCrashedError)"] * 2}
    assert str(lost) in (tmp_path / "table.md").read_text()


def test_without_ray_the_backend_names_the_extra(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch
) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    rc, _, err = _sweep(capsys, tmp_path, "--seeds", "0", "--backend", "ray")
    assert rc == 2 and "pip install -e .[ray]" in err
    assert not (tmp_path / "ppo").exists()


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--address", "auto"], "--address auto needs --backend ray"),
        (["--ray-num-cpus", "2"], "--ray-num-cpus 2 needs --backend ray"),
        (["--backend", "ray", "--ray-num-cpus", "0"], "--ray-num-cpus=0 is out of range"),
        (["--backend", "ray", "--ray-num-cpus", "2", "--address", "auto"], "cluster's CPUs"),
        (["--workers", "0"], "--workers=0 is out of range"),
    ],
)
def test_backend_options_are_checked(
    extra: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rc, _, err = _sweep(capsys, tmp_path, "--seeds", "0", *extra)
    assert rc == 2 and message in err
    assert not (tmp_path / "ppo").exists()


def test_a_bad_kill_hook_value_is_an_error(
    ray_instance: Any, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch
) -> None:
    from train.ray_backend import KILL_ENV_VAR

    monkeypatch.setenv(KILL_ENV_VAR, "AdaptiveCruise_none_seed0:twice")
    rc, _, err = _sweep(capsys, tmp_path, "--seeds", "0", "--backend", "ray")
    assert rc == 2 and f"{KILL_ENV_VAR}=" in err and "'AdaptiveCruise_none_seed0:twice'" in err


def test_an_address_nobody_listens_on_fails_fast() -> None:
    from safe_envs.errors import ConfigurationError
    from train.ray_backend import _check_reachable

    with pytest.raises(ConfigurationError, match="--address 127.0.0.1:1: nothing answers there"):
        _check_reachable("127.0.0.1:1")
