"""The first hour's mistakes: each is caught where it is made, as one line that names it.

A table of typical mistakes, on every command line and at the public constructors.

* **Command lines** (``python -m train``, ``eval``, ``train.sweep``, ``wrappers.certify``,
  ``wrappers.hj``, ``eval.examples``, ``eval.demo``, ``eval.zoo``, ``eval.hj_comparison``):
  ``main(argv)`` is called
  in-process from an empty working folder; it must end with exit status 2 (returned, or
  argparse's ``SystemExit``) and exactly one line on stderr, no traceback, holding each
  expected fragment (the flag, the value, the did-you-mean of a misspelling), and must
  leave the working folder empty: the error comes before any work, so no run folder,
  report or table is written. A few go through a real interpreter, to show that nothing
  but that line reaches a terminal.
* **Python**: the constructor (or function) raises the package's error class
  (:class:`~safe_envs.errors.ConfigurationError` or a subclass), ``str(exc)`` is one line
  and holds each expected fragment.

``{file}``, ``{dir}`` and ``{missing}`` in a command line stand for an existing file, an
existing (empty) folder and a path that does not exist, outside the working folder; the
hint fragments are compared case-insensitively ("did you mean").
"""

from __future__ import annotations

import functools
import importlib
import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import safe_envs  # noqa: F401 - registers the ids
from safe_envs.errors import (
    ConfigurationError,
    ConfigurationTypeError,
    UncertifiedConfigurationError,
    UnknownOptionError,
)

ROOT = Path(__file__).resolve().parents[1]
ACC = "safe_envs/AdaptiveCruise-v0"
ARM = "safe_envs/ArmReach-v0"

#: ``python -m MODULE`` -> the module whose ``main(argv)`` it runs
MAINS = {
    "train": "train.cli",
    "eval": "eval.cli",
    "train.sweep": "train.sweep",
    "wrappers.certify": "wrappers.certify",
    "wrappers.hj": "wrappers.hj.__main__",
    "eval.examples": "eval.examples",
    "eval.demo": "eval.demo",
    "eval.zoo": "eval.zoo",
    "eval.hj_comparison": "eval.hj_comparison",
}

# (module, argv, fragments of the one line on stderr)
CLI_CASES: list[tuple[str, list[str], list[str]]] = [
    # ------------------------------------------------------------ python -m train
    ("train", ["-n", "-5"], ["-n/--n-timesteps", "'-5'", ">= 1"]),
    ("train", ["--n-envs", "0"], ["--n-envs", "'0'"]),
    ("train", ["--seed", "-1"], ["--seed", "'-1'"]),
    ("train", ["--eval-freq", "often"], ["--eval-freq", "'often'"]),
    ("train", ["--config", "a.yml"], ["--config", "did you mean --hyperparams"]),
    ("train", ["--out", "{missing}"], ["--out", "did you mean --log-folder"]),
    ("train", ["--n-timestep", "5"], ["--n-timestep", "did you mean --n-timesteps"]),
    ("train", ["--algo", "sacc"], ["--algo", "'sacc'", "did you mean 'sac'"]),
    ("train", ["--env", "safe_envs/ArmRech-v0"], ["--env", "did you mean 'safe_envs/ArmReach-v0'"]),
    ("train", ["--shield", "cbff"], ["--shield", "'cbff'", "did you mean 'cbf'"]),
    (
        "train",
        ["--shield", "cbf", "--shield-kwargs", "alpah:2"],
        ["'alpah'", "did you mean 'alpha'"],
    ),
    ("train", ["--shield", "cbf", "--shield-kwargs", "alpha:-1"], ["--shield-kwargs", "alpha=-1"]),
    (
        "train",
        ["--shield", "cbf", "--shield-kwargs", "relax:slak"],
        ["relax='slak'", "did you mean 'slack'"],
    ),
    (
        "train",
        ["--shield", "cbf", "--shield-kwargs", "correction_penalty:abc"],
        ["correction_penalty='abc'"],
    ),
    (
        "train",
        ["--shield", "hj", "--shield-kwargs", "table:{missing}"],
        ["table=", "does not exist"],
    ),
    ("train", ["--shield-kwargs", "alpha:2"], ["--shield-kwargs", "--shield none"]),
    ("train", ["--env-kwargs", "lead_profile"], ["--env-kwargs", "'lead_profile'", "key:value"]),
    (
        "train",
        ["--env-kwargs", "lead_profil:constant"],
        ["--env-kwargs", "did you mean 'lead_profile'"],
    ),
    (
        "train",
        ["--env-kwargs", "lead_profile:hard_brakng"],
        ["lead_profile='hard_brakng'", "did you mean 'hard_braking'"],
    ),
    (
        "train",
        ["--hyperparams", "learnin_rate:0.1"],
        ["--hyperparams", "did you mean 'learning_rate'"],
    ),
    ("train", ["--hyperparams", "learning_rate:abc"], ["--hyperparams", "learning_rate='abc'"]),
    ("train", ["--hyperparams", "batch_size:-3"], ["--hyperparams", "batch_size=-3"]),
    ("train", ["--algo", "ppo", "--hyperparams", "gamma:1.5"], ["--hyperparams", "gamma=1.5"]),
    ("train", ["--policy-base", "nominl"], ["--policy-base", "did you mean 'nominal'"]),
    ("train", ["--policy-base", "nominal", "--residual-scale", "3"], ["--residual-scale", "'3'"]),
    ("train", ["--algo", "sac_lag", "--cost-limit", "nan"], ["--cost-limit", "'nan'"]),
    ("train", ["--device", "gpu"], ["--device", "'gpu'", "did you mean 'cuda'"]),
    ("train", ["--log-folder", "{file}"], ["--log-folder", "is a file"]),
    # ------------------------------------------------------------ python -m eval
    ("eval", ["--env", ACC, "--policy", "nominl"], ["'nominl'", "did you mean 'nominal'"]),
    (
        "eval",
        ["--env", ACC, "--policy", "zero", "--shield", "cbff"],
        ["--shield", "did you mean 'cbf'"],
    ),
    (
        "eval",
        ["--env", "safe_envs/AdaptiveCruis-v0", "--policy", "zero"],
        ["--env", f"did you mean '{ACC}'"],
    ),
    ("eval", ["--env", ACC, "--policy", "zero", "--episodes", "0"], ["--episodes", "'0'"]),
    ("eval", ["--env", ACC, "--policy", "zero", "--seeds", "0", "-1"], ["--seeds", "'-1'"]),
    ("eval", ["--episode", "3"], ["--episode", "did you mean --episodes"]),
    (
        "eval",
        ["--env", ACC, "--policy", "zero", "--shield", "cbf", "--shield-kwargs", "alpah:2"],
        ["--shield-kwargs", "did you mean 'alpha'"],
    ),
    (
        "eval",
        ["--env", ACC, "--policy", "zero", "--shield-kwargs", "alpha:2"],
        ["--shield-kwargs", "no configuration has a shield"],
    ),
    (
        "eval",
        ["--env", ACC, "--policy", "zero", "--env-kwargs", "lead_profil:constant"],
        ["--env-kwargs", "did you mean 'lead_profile'"],
    ),
    ("eval", ["--env", ACC, "--policy", "{missing}"], ["missing", "neither a built-in"]),
    ("eval", ["--env", ACC, "--policy", "zero", "--compare", "nominal"], ["--policy", "--compare"]),
    ("eval", ["--env", ACC, "--policy", "zero", "--out", "{file}"], ["--out", "is a file"]),
    (
        "eval",
        ["--env", ACC, "--compare", "zoo:sac/AdaptivCruise-v0/cbf"],
        ["did you mean 'sac/AdaptiveCruise-v0/cbf'"],
    ),
    # ------------------------------------------------------------ python -m train.sweep
    ("train.sweep", ["--algos", "sac", "sacc"], ["--algos", "'sacc'", "did you mean 'sac'"]),
    ("train.sweep", ["--envs", "ArmReach-v0"], ["--envs", f"did you mean '{ARM}'"]),
    ("train.sweep", ["--shields", "none", "cbff"], ["--shields", "did you mean 'cbf'"]),
    ("train.sweep", ["--seeds", "0", "-1"], ["--seeds", "'-1'"]),
    ("train.sweep", ["--eval-episodes", "0"], ["--eval-episodes", "'0'"]),
    (
        "train.sweep",
        ["--shields", "cbf", "--shield-kwargs", "corection:1"],
        ["'corection'", "did you mean 'correction_penalty'"],
    ),
    (
        "train.sweep",
        ["--shields", "none", "--shield-kwargs", "alpha:2"],
        ["--shield-kwargs", "--shields none"],
    ),
    ("train.sweep", ["--workers", "0"], ["--workers", "0"]),
    ("train.sweep", ["--backend", "rey"], ["--backend", "did you mean 'ray'"]),
    ("train.sweep", ["--out", "{dir}"], ["--out", "is a folder"]),
    # ------------------------------------------------------------ python -m wrappers.certify
    ("wrappers.certify", ["--env", "safe_envs/ArmRech-v0"], ["--env", f"did you mean '{ARM}'"]),
    ("wrappers.certify", ["--env", ACC, "--samples", "-10"], ["--samples", "'-10'"]),
    ("wrappers.certify", ["--env", ACC, "--layouts", "0"], ["--layouts", "'0'"]),
    ("wrappers.certify", ["--env", ACC, "--region", "x"], ["--region", "'x'"]),
    (
        "wrappers.certify",
        ["--env", ACC, "--env-kwargs", "lead_profil:constant"],
        ["--env-kwargs", "did you mean 'lead_profile'"],
    ),
    (
        "wrappers.certify",
        ["--env", ACC, "--env-kwargs", "headway"],
        ["--env-kwargs", "'headway'", "key:value"],
    ),
    ("wrappers.certify", ["--env", ACC, "--env-kwargs", "headway:-1"], ["headway=-1"]),
    ("wrappers.certify", ["--samples", "10"], ["--env", "required"]),
    ("wrappers.certify", ["--env", ACC, "--sample", "10"], ["did you mean --samples"]),
    ("wrappers.certify", ["--check", "no_such_proof.json"], ["--check", "no_such_proof.json"]),
    ("wrappers.certify", ["--env", ARM, "--prove"], ["--prove", "enclosures", "allowed"]),
    ("wrappers.certify", ["--env", ACC, "--out", "p.json"], ["--out", "needs --prove"]),
    ("wrappers.certify", ["--env", ACC, "--prove", "--max-cells", "0"], ["--max-cells", "'0'"]),
    # ------------------------------------------------------------ python -m wrappers.hj
    ("wrappers.hj", ["comput", "--env", ACC], ["'comput'", "did you mean 'compute'"]),
    (
        "wrappers.hj",
        ["compute", "--env", ACC, "--accuracy", "hgh"],
        ["--accuracy", "did you mean 'high'"],
    ),
    (
        "wrappers.hj",
        ["compute", "--env", ACC, "--problem", "cruise_brt"],
        ["--problem", "did you mean 'cruise_headway_brt'"],
    ),
    ("wrappers.hj", ["compute", "--env", ACC, "--shape", "1", "40", "40"], ["--shape", "'1'"]),
    ("wrappers.hj", ["compute", "--env", ACC, "--horizon", "-2"], ["--horizon", "'-2'"]),
    (
        "wrappers.hj",
        ["compute", "--env", ACC, "--env-kwargs", "lead_profil:constant"],
        ["--env-kwargs", "did you mean 'lead_profile'"],
    ),
    ("wrappers.hj", ["compute", "--env", ACC, "--out", "{dir}"], ["--out", "is a folder"]),
    (
        "wrappers.hj",
        ["compute", "--env", "safe_envs/AdaptiveCruse-v0"],
        ["--env", f"did you mean '{ACC}'"],
    ),
    ("wrappers.hj", ["show", "{missing}"], ["path", "does not exist"]),
    # ------------------------------------------------------------ python -m eval.examples
    (
        "eval.examples",
        ["--only", "three_lnk"],
        ["--only", "'three_lnk'", "did you mean 'three_link'"],
    ),
    ("eval.examples", ["--out", "{file}"], ["--out", "is a file"]),
    ("eval.examples", ["--qick"], ["did you mean --quick"]),
    # ------------------------------------------------------------ python -m eval.demo
    ("eval.demo", ["--steps", "0"], ["--steps", "'0'"]),
    ("eval.demo", ["--algo", "sacc"], ["--algo", "did you mean 'sac'"]),
    ("eval.demo", ["--episodes", "-3"], ["--episodes", "'-3'"]),
    ("eval.demo", ["--workers", "0"], ["--workers", "'0'"]),
    ("eval.demo", ["--out", "{file}"], ["--out", "is a file"]),
    ("eval.demo", ["--no-zo"], ["did you mean --no-zoo"]),
    # ------------------------------------------------------------ bounds and places to write
    ("train", ["--seed", "4294967296"], ["--seed", "'4294967296'", "4294967295"]),
    (
        "eval",
        ["--env", ACC, "--policy", "zero", "--seeds", "4294967296"],
        ["--seeds", "4294967295"],
    ),
    ("train", ["--hyperparams", "batch_size:1.5"], ["batch_size=1.5", "whole number"]),
    ("wrappers.certify", ["--env", ACC, "--samples", "10" * 13], ["--samples", "100000000"]),
    ("wrappers.hj", ["compute", "--env", ACC, "--shape", "40", "40"], ["--shape 40 40", "has 3"]),
    (
        "wrappers.hj",
        ["compute", "--env", ACC, "--shape", "1001", "1001", "1001"],
        ["--shape", "grid points"],
    ),
    ("eval.demo", ["--out", "/proc/safe-envs-nope"], ["--out", "cannot write"]),
    ("eval.examples", ["--out", "/proc/safe-envs-nope"], ["--out", "cannot write"]),
    # ------------------------------------------------------------ python -m eval.zoo
    ("eval.zoo", ["--runs", "{missing}"], ["--runs", "does not exist"]),
    ("eval.zoo", ["--runs", "{dir}", "--algo", "sacc"], ["--algo", "did you mean 'sac'"]),
    ("eval.zoo", ["--runs", "{dir}", "--shields", "cbff"], ["--shields", "did you mean 'cbf'"]),
    ("eval.zoo", ["--runs", "{dir}", "--episodes", "0"], ["--episodes", "'0'"]),
    ("eval.zoo", ["--runs", "{dir}", "--envs", ACC, "--seeds", "0"], ["not a finished run"]),
    # ------------------------------------------------------------ python -m eval.hj_comparison
    ("eval.hj_comparison", ["--episodes", "0"], ["--episodes", "'0'"]),
    ("eval.hj_comparison", ["--policy", "nominl", "--no-progress"], ["did you mean 'nominal'"]),
    ("eval.hj_comparison", ["--out", "{file}"], ["--out", "is a file"]),
]


def _case_id(case: tuple[str, list[str], list[str]]) -> str:
    module, argv, _ = case
    return f"{module}:{' '.join(argv)}"


@pytest.fixture
def places(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> dict[str, Path]:
    """An empty working folder (the cwd) and, beside it, a file, a folder and a missing path."""
    given = tmp_path / "given"
    given.mkdir()
    (given / "file.txt").write_text("not a folder\n")
    (given / "folder").mkdir()
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    return {
        "cwd": cwd,
        "file": given / "file.txt",
        "dir": given / "folder",
        "missing": given / "missing.npz",
    }


def _argv(argv: list[str], places: dict[str, Path]) -> list[str]:
    names = {k: str(v) for k, v in places.items() if k != "cwd"}
    return [a.format(**names) if "{" in a else a for a in argv]


def _outputs(module: str, cwd: Path) -> list[str]:
    """Where each command line would write, inside the working folder."""
    return {
        "train": ["--log-folder", str(cwd / "runs")],
        "train.sweep": ["--log-folder", str(cwd / "sweep")],
        "eval": ["--out", str(cwd / "report"), "--no-progress", "--no-animate"],
    }.get(module, [])


def _run_main(module: str, argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[Any, str]:
    main = importlib.import_module(MAINS[module]).main
    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code
    return code, capsys.readouterr().err


def _check_line(err: str, fragments: list[str]) -> None:
    assert "Traceback" not in err
    lines = err.splitlines()
    assert len(lines) == 1, f"expected one line on stderr, got {len(lines)}:\n{err}"
    for fragment in fragments:
        assert fragment.lower() in err.lower(), f"{fragment!r} not in {err!r}"


@pytest.mark.parametrize(("module", "argv", "fragments"), CLI_CASES, ids=map(_case_id, CLI_CASES))
def test_a_command_line_mistake_is_one_line_before_any_work(
    module: str,
    argv: list[str],
    fragments: list[str],
    places: dict[str, Path],
    capsys: pytest.CaptureFixture[str],
) -> None:
    full = _argv(argv, places)
    if module not in ("eval.examples", "eval.demo") or "--out" not in argv:
        full += _outputs(module, places["cwd"])
    code, err = _run_main(module, full, capsys)
    assert code == 2, f"exit status {code}, stderr: {err}"
    _check_line(err, [f.format(**{k: str(v) for k, v in places.items()}) for f in fragments])
    assert not list(places["cwd"].iterdir()), "the command wrote before it checked"


def test_the_table_covers_every_command_line_and_enough_mistakes() -> None:
    assert {module for module, _, _ in CLI_CASES} == set(MAINS)
    assert len(CLI_CASES) + len(PY_CASES) >= 60


SUBPROCESS_CASES = [
    ["wrappers.certify", "--env", "safe_envs/ArmRech-v0"],
    ["wrappers.certify", "--env", ACC, "--samples", "-10"],
    ["train", "-n", "-5"],
    ["eval.examples", "--only", "three_lnk"],
]


@pytest.mark.parametrize("argv", SUBPROCESS_CASES, ids=" ".join)
def test_a_real_terminal_sees_one_line_and_no_traceback(argv: list[str], tmp_path: Path) -> None:
    env = dict(os.environ, PYTHONPATH=str(ROOT), SDL_VIDEODRIVER="dummy", MPLBACKEND="Agg")
    proc = subprocess.run(
        [sys.executable, "-m", *argv],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 2, proc.stderr
    assert proc.stdout == ""
    assert len(proc.stderr.splitlines()) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert proc.stderr.startswith(f"python -m {argv[0]}: error: ")
    assert not list(tmp_path.iterdir())


# ---------------------------------------------------------------------- Python constructors
@functools.cache
def _acc() -> gym.Env:
    return gym.make(ACC)


@functools.cache
def _arm() -> gym.Env:
    return gym.make(ARM)


@functools.cache
def _spec() -> Any:
    env = gym.make(ACC)
    env.reset(seed=0)
    return env.unwrapped.safety


@functools.cache
def _vec() -> Any:
    return gym.make_vec(ACC, 2)


def _policy(obs: Any) -> Any:
    return np.zeros(1)


def _cbf(env: Any = None, **kwargs: Any) -> Any:
    from wrappers import CBFSafetyWrapper

    return CBFSafetyWrapper(_acc() if env is None else env, **kwargs)


def _vcbf(env: Any = None, **kwargs: Any) -> Any:
    from wrappers import VectorCBFSafetyWrapper

    return VectorCBFSafetyWrapper(_vec() if env is None else env, **kwargs)


def _safe_policy(policy: Any = _policy, env: Any = None, **kwargs: Any) -> Any:
    from wrappers import SafePolicy

    return SafePolicy.for_env(policy, _acc() if env is None else env, **kwargs)


def _w(name: str) -> Any:
    """A name of :mod:`wrappers` (imported when the case runs)."""
    import wrappers

    return getattr(wrappers, name)


def _typo_barrier() -> Any:
    name = _spec().barriers[0].name
    return _w("SafetyFilter")(_spec(), barriers=[name + "x"])


def _validate(**kwargs: Any) -> Any:
    from train.run import RunConfig, validate

    return validate(RunConfig(**kwargs))


def _zoo_policy(name: str) -> Any:
    from train.agents import zoo_policy

    return zoo_policy(name, _acc())


def _parse(items: list[str]) -> Any:
    from train.config import parse_key_values

    return parse_key_values(items, "--hyperparams")


def _register(*args: Any) -> Any:
    return _w("register_shield")(*args)


def _shield_options(name: str) -> Any:
    from wrappers.registry import shield_options

    return shield_options(name)


# (case id, call, expected error class, fragments of str(exc))
PY_CASES: list[tuple[str, Callable[[], Any], type[Exception], list[str]]] = [
    # ------------------------------------------------------------ CBFSafetyWrapper
    (
        "wrapper-shield-typo",
        lambda: _cbf(shield="cbff"),
        ConfigurationError,
        ["shield='cbff'", "did you mean 'cbf'"],
    ),
    (
        "wrapper-option-typo",
        lambda: _cbf(alpah=2.0),
        UnknownOptionError,
        ["CBFSafetyWrapper", "'alpah'", "did you mean 'alpha'"],
    ),
    (
        "wrapper-own-arg-typo",
        lambda: _cbf(correction_penalt=1.0),
        UnknownOptionError,
        ["'correction_penalt'", "did you mean 'correction_penalty'"],
    ),
    (
        "wrapper-alpha-negative",
        lambda: _cbf(alpha=-1.0),
        ConfigurationError,
        ["alpha=-1.0", "out of range"],
    ),
    (
        "wrapper-relax-typo",
        lambda: _cbf(relax="slak"),
        ConfigurationError,
        ["relax='slak'", "did you mean 'slack'"],
    ),
    (
        "wrapper-form-typo",
        lambda: _cbf(form="zeroin"),
        ConfigurationError,
        ["form='zeroin'", "did you mean 'zeroing'"],
    ),
    (
        "wrapper-solver-typo",
        lambda: _cbf(solver="clarabl"),
        ConfigurationError,
        ["solver='clarabl'", "did you mean 'clarabel'"],
    ),
    (
        "wrapper-robust-text",
        lambda: _cbf(robust="yes"),
        ConfigurationError,
        ["robust='yes'", "True or False"],
    ),
    (
        "wrapper-barriers-string",
        lambda: _cbf(barriers="headway"),
        ConfigurationError,
        ["barriers='headway'", "list"],
    ),
    (
        "wrapper-penalty-negative",
        lambda: _cbf(correction_penalty=-1),
        ConfigurationError,
        ["correction_penalty=-1"],
    ),
    (
        "wrapper-shield-number",
        lambda: _cbf(shield=3),
        ConfigurationTypeError,
        ["shield=3", "registered name"],
    ),
    (
        "wrapper-env-id",
        lambda: _w("CBFSafetyWrapper")(ACC),
        ConfigurationTypeError,
        ["env", f"gym.make('{ACC}')"],
    ),
    (
        "wrapper-vector-env",
        lambda: _cbf(_vec()),
        ConfigurationTypeError,
        ["env", "VectorCBFSafetyWrapper"],
    ),
    (
        "wrapper-hj-table-missing",
        lambda: _cbf(shield="hj", table="no_such.npz"),
        ConfigurationError,
        ["table='no_such.npz'", "does not exist"],
    ),
    (
        "wrapper-hj-option-typo",
        lambda: _cbf(shield="hj", treshold=1.0),
        UnknownOptionError,
        ["'treshold'", "did you mean 'threshold'"],
    ),
    (
        "wrapper-hj-threshold-negative",
        lambda: _cbf(shield="hj", threshold=-1.0),
        ConfigurationError,
        ["threshold=-1.0"],
    ),
    (
        "wrapper-hj-cbf-margin-negative",
        lambda: _cbf(shield="hj_cbf", margin=-0.5),
        ConfigurationError,
        ["margin=-0.5"],
    ),
    (
        "wrapper-clf-option-typo",
        lambda: _cbf(shield="clf_cbf", relaxation_penalt=2.0),
        UnknownOptionError,
        ["'relaxation_penalt'", "did you mean 'relaxation_penalty'"],
    ),
    (
        "wrapper-clf-weight-negative",
        lambda: _cbf(shield="clf_cbf", weight=-1.0),
        ConfigurationError,
        ["weight=-1.0"],
    ),
    (
        "wrapper-clf-rate-zero",
        lambda: _cbf(shield="clf_cbf", clf_rate=0.0),
        ConfigurationError,
        ["clf_rate=0.0"],
    ),
    (
        "wrapper-factory-option-typo",
        lambda: _cbf(shield=_w("SafetyFilter"), alpah=2.0),
        UnknownOptionError,
        ["'alpah'", "did you mean 'alpha'"],
    ),
    # ------------------------------------------------------------ VectorCBFSafetyWrapper
    (
        "vector-option-typo",
        lambda: _vcbf(alpah=2.0),
        UnknownOptionError,
        ["VectorCBFSafetyWrapper", "did you mean 'alpha'"],
    ),
    (
        "vector-shield-typo",
        lambda: _vcbf(shield="cbff"),
        ConfigurationError,
        ["shield='cbff'", "did you mean 'cbf'"],
    ),
    (
        "vector-single-env",
        lambda: _vcbf(_acc()),
        ConfigurationTypeError,
        ["VectorCBFSafetyWrapper", "CBFSafetyWrapper"],
    ),
    # ------------------------------------------------------------ SafePolicy
    (
        "policy-shield-typo",
        lambda: _safe_policy(shield="cbff"),
        ConfigurationError,
        ["shield='cbff'", "did you mean 'cbf'"],
    ),
    (
        "policy-option-typo",
        lambda: _safe_policy(alpah=2.0),
        UnknownOptionError,
        ["SafePolicy", "did you mean 'alpha'"],
    ),
    (
        "policy-not-callable",
        lambda: _safe_policy(np.zeros(1)),
        ConfigurationTypeError,
        ["policy", "ndarray"],
    ),
    (
        "policy-state-not-callable",
        lambda: _w("SafePolicy")(_policy, np.zeros(3), lambda: _spec()),
        ConfigurationTypeError,
        ["state_fn", "ndarray"],
    ),
    (
        "policy-env-id",
        lambda: _safe_policy(env=ACC),
        ConfigurationTypeError,
        ["env", f"gym.make('{ACC}')"],
    ),
    # ------------------------------------------------------------ the registry
    (
        "make-shield-typo",
        lambda: _w("make_shield")("cbff", _spec()),
        ConfigurationError,
        ["shield='cbff'", "did you mean 'cbf'"],
    ),
    (
        "make-shield-option-typo",
        lambda: _w("make_shield")("cbf", _spec(), alpah=2.0),
        UnknownOptionError,
        ["make_shield", "did you mean 'alpha'"],
    ),
    (
        "shield-options-typo",
        lambda: _shield_options("clf_cbff"),
        ConfigurationError,
        ["shield='clf_cbff'", "did you mean 'clf_cbf'"],
    ),
    (
        "register-empty-name",
        lambda: _register("", _w("SafetyFilter")),
        ConfigurationTypeError,
        ["name=''"],
    ),
    (
        "register-factory-not-callable",
        lambda: _register("mine", "SafetyFilter"),
        ConfigurationTypeError,
        ["factory='SafetyFilter'", "callable"],
    ),
    # ------------------------------------------------------------ SafetyFilter, CLF-CBF
    (
        "filter-option-typo",
        lambda: _w("SafetyFilter")(_spec(), alpah=2.0),
        UnknownOptionError,
        ["SafetyFilter", "'alpah'", "did you mean 'alpha'"],
    ),
    (
        "filter-env-for-spec",
        lambda: _w("SafetyFilter")(_acc()),
        ConfigurationTypeError,
        ["spec", "env.unwrapped.safety"],
    ),
    (
        "filter-slack-penalty-zero",
        lambda: _w("SafetyFilter")(_spec(), slack_penalty=0),
        ConfigurationError,
        ["slack_penalty=0"],
    ),
    ("filter-barrier-typo", _typo_barrier, ConfigurationError, ["barriers=", "did you mean"]),
    (
        "filter-alpha-decreasing",
        lambda: _w("SafetyFilter")(_spec(), alpha=lambda h: -h),
        ConfigurationError,
        ["alpha", "increasing"],
    ),
    (
        "clf-cbf-option-typo",
        lambda: _w("CLFCBFController")(_spec(), alpah=2.0),
        UnknownOptionError,
        ["CLFCBFController", "did you mean 'alpha'"],
    ),
    (
        "clf-cbf-penalty-zero",
        lambda: _w("CLFCBFController")(_spec(), relaxation_penalty=0),
        ConfigurationError,
        ["relaxation_penalty=0"],
    ),
    (
        "clf-option-typo",
        lambda: _w("CLFController")(_spec(), weigth=1.0),
        UnknownOptionError,
        ["'weigth'", "did you mean 'weight'"],
    ),
    # ------------------------------------------------------------ residual and shaping wrappers
    (
        "residual-base-typo",
        lambda: _w("ResidualPolicyWrapper")(_arm(), base="nominl"),
        ConfigurationError,
        ["policy_base='nominl'", "did you mean 'nominal'"],
    ),
    (
        "residual-scale-large",
        lambda: _w("ResidualPolicyWrapper")(_arm(), residual_scale=3.0),
        ConfigurationError,
        ["residual_scale=3.0"],
    ),
    (
        "residual-arg-typo",
        lambda: _w("ResidualPolicyWrapper")(_arm(), residual_scal=1.0),
        UnknownOptionError,
        ["'residual_scal'", "did you mean 'residual_scale'"],
    ),
    (
        "residual-env-id",
        lambda: _w("ResidualPolicyWrapper")(ARM),
        ConfigurationTypeError,
        ["env", f"gym.make('{ARM}')"],
    ),
    (
        "residual-policy-named-base",
        lambda: _w("ResidualPolicy")(_policy, "nominal", 0.5, _arm().action_space),
        ConfigurationTypeError,
        ["base", "'nominal'", "make_policy_base"],
    ),
    (
        "shaping-gamma-large",
        lambda: _w("PotentialShapingWrapper")(_arm(), gamma=1.5),
        ConfigurationError,
        ["gamma=1.5"],
    ),
    (
        "shaping-arg-typo",
        lambda: _w("PotentialShapingWrapper")(_arm(), gamma=0.99, wieght=1.0),
        UnknownOptionError,
        ["'wieght'", "did you mean 'weight'"],
    ),
    # ------------------------------------------------------------ envs through gym.make
    (
        "make-env-kwarg-typo",
        lambda: gym.make(ARM, n_link=3),
        UnknownOptionError,
        ["ArmReachEnv", "'n_link'", "did you mean 'n_links'"],
    ),
    (
        "make-env-value-typo",
        lambda: gym.make(ACC, lead_profile="hard_brakng"),
        ConfigurationError,
        ["lead_profile='hard_brakng'", "did you mean 'hard_braking'"],
    ),
    (
        "make-vec-kwarg-typo",
        lambda: gym.make_vec(ACC, 2, lead_profle="constant"),
        UnknownOptionError,
        ["'lead_profle'", "did you mean 'lead_profile'"],
    ),
    # ------------------------------------------------------------ training and the zoo in Python
    (
        "validate-n-timesteps",
        lambda: _validate(n_timesteps=-5),
        ConfigurationError,
        ["n_timesteps=-5", "-n/--n-timesteps"],
    ),
    (
        "validate-env-kwarg-typo",
        lambda: _validate(env_kwargs={"lead_profil": "constant"}),
        UnknownOptionError,
        ["'lead_profil'", "did you mean 'lead_profile'"],
    ),
    (
        "parse-key-value-pair",
        lambda: _parse(["learning_rate"]),
        ConfigurationError,
        ["--hyperparams", "'learning_rate'", "key:value"],
    ),
    (
        "zoo-name-typo",
        lambda: _zoo_policy("sac/AdaptivCruise-v0/cbf"),
        ConfigurationError,
        ["did you mean 'sac/AdaptiveCruise-v0/cbf'"],
    ),
    ("zoo-name-not-text", lambda: _zoo_policy(3), ConfigurationTypeError, ["got 3"]),
    (
        "wrapper-factory-returns-no-shield",  # found at the first reset, where the spec exists
        lambda: _cbf(shield=lambda spec: 3).reset(seed=0),
        ConfigurationTypeError,
        ["returned int, not a shield", "filter(x, u_ref)"],
    ),
    (
        "arm-n-links-huge",
        lambda: gym.make(ARM, n_links=10**100),
        ConfigurationError,
        ["n_links=", "[2, 16]"],
    ),
    (
        "arm-link-lengths-a-number",
        lambda: gym.make(ARM, link_lengths=1.0),
        ConfigurationError,
        ["link_lengths=1.0", "sequence of 3"],
    ),
    (
        "allow-uncertified-given-to-the-env",  # the env always builds: it is the shield's
        lambda: gym.make(ARM, allow_uncertified=True),
        ConfigurationError,
        ["allow_uncertified is a shield's option", "CBFSafetyWrapper(env, allow_uncertified=True)"],
    ),
    (
        "uncertified-spec-to-a-shield",
        lambda: _cbf(gym.make(ARM, n_links=5, joint_speed_noise=0.05)),
        UncertifiedConfigurationError,
        ["n_links=5", "method:", "allow_uncertified=True to the shield"],
    ),
    (
        "uncertified-native-vector-env-to-a-shield",
        lambda: _vcbf(
            gym.make_vec(
                ARM,
                num_envs=2,
                vectorization_mode="vector_entry_point",
                n_links=5,
                joint_speed_noise=0.05,
            )
        ),
        UncertifiedConfigurationError,
        ["VectorCBFSafetyWrapper", "n_links=5", "allow_uncertified=True to the shield"],
    ),  # fmt: skip
    (
        "allow-uncertified-not-a-bool",
        lambda: _cbf(allow_uncertified="yes"),
        ConfigurationError,
        ["allow_uncertified=", "True or False"],
    ),
]


@pytest.mark.parametrize(
    ("call", "error", "fragments"),
    [case[1:] for case in PY_CASES],
    ids=[case[0] for case in PY_CASES],
)
def test_a_constructor_mistake_is_one_line_of_the_package_s_error(
    call: Callable[[], Any], error: type[Exception], fragments: list[str]
) -> None:
    with pytest.raises(ConfigurationError) as info:
        call()
    exc = info.value
    assert isinstance(exc, error), f"{type(exc).__name__}: {exc}"
    text = str(exc)
    assert "\n" not in text, text
    for fragment in fragments:
        assert fragment.lower() in text.lower(), f"{fragment!r} not in {text!r}"


def test_the_type_errors_are_type_errors_too() -> None:
    with pytest.raises(TypeError, match="gym.make"):
        _w("CBFSafetyWrapper")(ACC)
    with pytest.raises(ValueError, match="Did you mean 'alpha'"):
        _cbf(alpah=2.0)


def test_a_checked_wrapper_still_works() -> None:
    """The checks refuse mistakes only: the wrapper built with valid options steps."""
    env = _w("CBFSafetyWrapper")(gym.make(ACC), alpha=20.0, relax="slack", correction_penalty=0.1)
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.ones(1))
    assert "shield" in info
