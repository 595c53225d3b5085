"""The Ray backend of ``python -m train.sweep``: every run of the grid as one Ray task.

    python -m train.sweep --algo sac --seeds 0 1 2 --backend ray                  # local Ray
    python -m train.sweep --algo sac --seeds 0 1 2 --backend ray --address auto   # a cluster

Each task trains one :class:`~train.run.RunConfig` with :func:`~train.run.run_training`
(the function the local process pool runs) on one CPU of whichever node Ray
picks. Ray is an optional extra (``pip install -e .[ray]``) and is imported only
here, when the backend is used.

**Where the run folders end up.** The task always trains into a scratch folder
of its worker and returns the run folder's files (a dict of relative path ->
bytes); the driver writes them under its own ``--log-folder``, ``summary.json``
last (so a folder the driver did not finish writing never counts as finished).
Always shipping, rather than writing in place when the worker shares the
driver's filesystem, was chosen because

* it is one code path, and the one a local Ray instance exercises is the one a
  cluster without a shared filesystem runs (a same-node shortcut would leave the
  shipping path untested on any single machine);
* only the driver writes the log folder, so no node needs write access to it
  and two nodes' relative ``runs/...`` paths cannot diverge;
* a run folder is small (the model, CSV logs, JSON: kilobytes to a few MB),
  so the copy through Ray's object store costs little next to training.

The files that record the log folder (``args.json``, ``config.yaml``) are
written with the driver's log folder, so a shipped folder is the one the local
backend writes (timings aside) and the finished-run check of a re-run
(:func:`train.sweep._finished`, done on the driver) reuses it.

**The same code on every node.** Ray imports this module's task function by
name on the workers, so the repository must be installed on every node. The
driver sends a fingerprint of its ``safe_envs``, ``wrappers`` and ``train``
sources (:func:`source_fingerprint`) with each task, and a worker whose sources
differ fails the run rather than train different code.

**Failures.** Ray's own retries are off (``max_retries=0``) so that the driver
sees every failure: a run whose task raised or whose worker process died is
reported (run, attempt, error) and submitted once more; a run that fails twice
is returned as a :class:`Failure` and left out of the table.

Testing hook: ``SAFE_ENVS_SWEEP_KILL=NAME[:N][,NAME[:N]...]`` (``NAME`` a run
folder's name, e.g. ``AdaptiveCruise_none_seed1``) makes the worker of that run
kill its own process with ``SIGKILL`` once training has started, on its first
``N`` attempts (default 1): a worker lost mid-run, as when a node goes away.
"""

from __future__ import annotations

import hashlib
import json
import os
import signal
import socket
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from safe_envs.errors import ConfigurationError

__all__ = ["KILL_ENV_VAR", "Failure", "run_on_ray", "source_fingerprint", "write_run_folder"]

KILL_ENV_VAR = "SAFE_ENVS_SWEEP_KILL"
ATTEMPTS = 2  # the first try and one retry
_SOURCE_SUFFIXES = (".py", ".yml", ".npz")


@dataclass(frozen=True)
class Failure:
    """A run that failed on every attempt: its folder and one error line per attempt."""

    run_dir: Path
    errors: tuple[str, ...]

    def describe(self) -> str:
        """``RUN: attempt 1: ERROR; attempt 2: ERROR``."""
        tries = "; ".join(f"attempt {k}: {e}" for k, e in enumerate(self.errors, start=1))
        return f"{self.run_dir}: {tries}"


def _import_ray() -> Any:
    try:
        import ray
    except ImportError as exc:
        raise ConfigurationError(
            "--backend ray needs Ray, which is not installed: pip install -e .[ray] "
            "(or use the default --backend local)"
        ) from exc
    return ray


def source_fingerprint() -> str:
    """SHA-256 (16 hex digits) of the installed ``safe_envs``, ``wrappers`` and ``train`` sources.

    Covers the ``.py`` files, the hyperparameter YAML and the shipped HJ tables,
    by path relative to each package, so an editable install and a wheel of the
    same revision agree.
    """
    import safe_envs
    import train
    import wrappers

    digest = hashlib.sha256()
    for package in (safe_envs, wrappers, train):
        root = Path(str(package.__file__)).parent
        for path in sorted(root.rglob("*")):
            if path.suffix in _SOURCE_SUFFIXES and "__pycache__" not in path.parts:
                digest.update(f"{package.__name__}/{path.relative_to(root).as_posix()}\0".encode())
                digest.update(path.read_bytes())
                digest.update(b"\0")
    return digest.hexdigest()[:16]


def _kill_once_started(marker: Path) -> None:
    """SIGKILL this process as soon as ``marker`` exists (the testing hook)."""

    def watch() -> None:
        while not marker.exists():
            time.sleep(0.01)
        os.kill(os.getpid(), signal.SIGKILL)

    threading.Thread(target=watch, daemon=True).start()


def _train_task(cfg: Any, fingerprint: str, kill: bool) -> dict[str, Any]:
    """The Ray task: train ``cfg`` in a scratch folder and return the run folder's files."""
    import yaml

    from train.run import run_training

    mine = source_fingerprint()
    if mine != fingerprint:
        raise RuntimeError(
            f"this node ({socket.gethostname()}) has different safe-envs sources than the "
            f"driver (fingerprint {mine} vs {fingerprint}): install the driver's revision of "
            "the repository on every node"
        )
    with tempfile.TemporaryDirectory(prefix="safe-envs-sweep-") as scratch:
        local = replace(cfg, log_folder=scratch, progress=False)
        folder = local.run_dir()
        if kill:
            _kill_once_started(folder / "args.json")  # written just before learning starts
        run_training(local)
        if kill:  # training outran the watcher: still fail this attempt, as asked
            os.kill(os.getpid(), signal.SIGKILL)
        files = {
            p.relative_to(folder).as_posix(): p.read_bytes()
            for p in sorted(folder.rglob("*"))
            if p.is_file()
        }
    # the two records of the log folder name the driver's, as run_training would have there
    args = json.loads(files["args.json"])
    args["log_folder"] = cfg.log_folder
    files["args.json"] = json.dumps(args, indent=2).encode()
    config = yaml.safe_load(files["config.yaml"])
    config["log_folder"] = cfg.log_folder
    files["config.yaml"] = yaml.safe_dump(config, sort_keys=False).encode()
    return {"files": files, "host": socket.gethostname()}


def write_run_folder(folder: Path, files: dict[str, bytes]) -> None:
    """Write shipped run files under ``folder``, ``summary.json`` last."""
    for rel in sorted(files, key=lambda r: (r == "summary.json", r)):
        path = folder / rel
        if Path(rel).is_absolute() or ".." in Path(rel).parts:
            raise ValueError(f"shipped file {rel!r} lies outside the run folder {folder}")
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(files[rel])


def _kill_plan(value: str) -> dict[str, int]:
    """``"A:1,B:2"`` -> ``{"A": 1, "B": 2}`` (the testing hook's variable)."""
    plan: dict[str, int] = {}
    for item in filter(None, (s.strip() for s in value.split(","))):
        name, _, count = item.partition(":")
        try:
            n = int(count) if count else 1
        except ValueError:
            n = -1
        if not name or n < 0:
            raise ConfigurationError(
                f"{KILL_ENV_VAR}={value!r}: expected NAME[:N] items separated by commas, "
                f"N a whole number of attempts >= 0; got {item!r}"
            )
        plan[name] = n
    return plan


def _describe(exc: BaseException, ray: Any) -> str:
    """One line for an attempt's failure."""
    if isinstance(exc, ray.exceptions.RayTaskError):
        cause = exc.cause if getattr(exc, "cause", None) is not None else exc
        return f"{type(cause).__name__}: {cause}".splitlines()[0]
    if isinstance(exc, ray.exceptions.WorkerCrashedError | ray.exceptions.NodeDiedError):
        return f"the worker process died ({type(exc).__name__})"
    return f"{type(exc).__name__}: {exc}".splitlines()[0]


def _check_reachable(address: str, timeout_s: float = 10.0) -> None:
    """Fail fast on a ``HOST:PORT`` nobody listens on (Ray itself retries it for minutes)."""
    host, sep, port = address.rpartition(":")
    if address == "auto" or "://" in address or not sep or not port.isdigit():
        return  # Ray resolves these itself and says what is wrong quickly
    try:
        socket.create_connection((host, int(port)), timeout=timeout_s).close()
    except OSError as exc:
        raise ConfigurationError(
            f"--address {address}: nothing answers there ({exc}); give the head node's "
            "address as `ray start --head` printed it (HOST:6379 by default), or auto on a "
            "node of the cluster"
        ) from exc


def run_on_ray(
    configs: list[Any],
    *,
    address: str | None = None,
    num_cpus: int | None = None,
    max_in_flight: int | None = None,
    log: Callable[[str], None] = print,
) -> list[Failure]:
    """Train every config as a Ray task, write each finished run folder, return the failures.

    Args:
        configs: the :class:`~train.run.RunConfig` of each run to train.
        address: an existing cluster (``"auto"``, ``"HOST:PORT"``, ``"ray://HOST:PORT"``);
            ``None`` starts a local Ray instance for the sweep. A Ray already initialized
            in this process (a notebook, a test) is used as it is.
        num_cpus: CPUs of the local instance (default: all); not with ``address``.
        max_in_flight: at most this many runs at once (default: as many as Ray schedules).
        log: where progress lines go.

    Returns:
        The runs that failed on both attempts (empty if every run finished).
    """
    ray = _import_ray()
    plan = _kill_plan(os.environ.get(KILL_ENV_VAR, ""))
    started = False
    if not ray.is_initialized():
        try:
            if address is None:
                ray.init(num_cpus=num_cpus, include_dashboard=False)
            else:
                _check_reachable(address)
                ray.init(address=address)
        except ConnectionError as exc:
            raise ConfigurationError(
                f"--address {address}: no Ray cluster answered ({exc}); start one with "
                "`ray start --head` and pass its address, or leave --address out for a local one"
            ) from exc
        started = True
    try:
        return _run(ray, configs, plan, max_in_flight or len(configs), log)
    finally:
        if started:
            ray.shutdown()


def _run(
    ray: Any,
    configs: list[Any],
    plan: dict[str, int],
    max_in_flight: int,
    log: Callable[[str], None],
) -> list[Failure]:
    task = ray.remote(num_cpus=1, max_retries=0)(_train_task)
    errors: dict[int, list[str]] = {k: [] for k in range(len(configs))}
    pending = list(range(len(configs)))
    in_flight: dict[Any, int] = {}
    failures: list[Failure] = []
    while pending or in_flight:
        while pending and len(in_flight) < max_in_flight:
            k = pending.pop(0)
            cfg = configs[k]
            kill = len(errors[k]) < plan.get(cfg.run_dir().name, 0)
            # the sources as they are now (a few ms): a worker checks them when it starts the run
            in_flight[task.remote(cfg, source_fingerprint(), kill)] = k
        (ref,), _ = ray.wait(list(in_flight), num_returns=1)
        k = in_flight.pop(ref)
        cfg = configs[k]
        try:
            result = ray.get(ref)
        except Exception as exc:  # noqa: BLE001 - a task error or a lost worker: one retry, then reported
            errors[k].append(_describe(exc, ray))
            attempt = len(errors[k])
            if attempt < ATTEMPTS:
                log(f"  {cfg.run_dir()}: attempt {attempt} failed ({errors[k][-1]}); retrying")
                pending.append(k)
            else:
                log(f"  {cfg.run_dir()}: attempt {attempt} failed ({errors[k][-1]}); giving up")
                failures.append(Failure(cfg.run_dir(), tuple(errors[k])))
            continue
        write_run_folder(cfg.run_dir(), result["files"])
        summary = json.loads(result["files"]["summary.json"])
        log(f"  {cfg.run_dir()}: {summary['wall_time_s']:.0f} s on {result['host']}")
    return failures
