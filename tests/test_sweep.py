"""``python -m train.sweep`` on the local backend: options that reach every run."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from train.sweep import main


def test_shield_kwargs_reach_the_shielded_runs_only(tmp_path: Path) -> None:
    argv = [
        "--envs", "safe_envs/AdaptiveCruise-v0", "--shields", "none", "cbf", "--seeds", "0",
        "-n", "64", "--eval-episodes", "1", "--workers", "1", "--log-folder", str(tmp_path),
        "--shield-kwargs", "correction_penalty:0.5",
    ]  # fmt: skip
    assert main(argv) == 0
    args = {
        shield: json.loads(
            (tmp_path / "sac" / f"AdaptiveCruise_{shield}_seed0" / "args.json").read_text()
        )  # fmt: skip
        for shield in ("none", "cbf")
    }
    assert args["cbf"]["shield_kwargs"] == {"correction_penalty": 0.5}
    assert args["none"]["shield_kwargs"] == {}


def test_an_unknown_shield_kwarg_is_refused_before_any_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["--shields", "cbf", "--log-folder", str(tmp_path), "--shield-kwargs", "corection:1"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "corection" in err and "correction_penalty" in err
    assert not list(tmp_path.iterdir())
