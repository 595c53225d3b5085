"""The agent zoo: trained agents shipped with the package, found by name.

The default agents (``train/hyperparams/<algo>.yml``) per env and training
shield live in ``safe_envs/data/agents/<algo>/<Env>/<shield>/seed<k>/``, each a
run folder as ``python -m train`` writes it (``model.zip`` with the optimizer
state cleared, ``args.json``, ``config.yaml``, ``command.txt``, ``summary.json``).
``manifest.json`` beside them records the command and seeds that trained each
agent and the ``python -m eval`` evaluation that produced its numbers
(``ZOO.md`` is the same as a table; ``python -m eval.zoo`` writes both).

A name is ``ALGO/ENV/SHIELD`` (every seed, e.g. ``sac/ArmReach-v0/cbf``) or
``ALGO/ENV/SHIELD/seedK`` (one), optionally prefixed ``zoo:`` as on the
``python -m eval`` command line. Deploy one behind a shield with
:func:`train.agents.zoo_policy`, which loads it as ``python -m eval`` does
(:func:`train.agents.load_agent`); nothing here imports SB3.
"""

from __future__ import annotations

import difflib
from pathlib import Path

import safe_envs
from safe_envs.errors import ConfigurationError, ConfigurationTypeError

__all__ = ["ZOO_DIR", "zoo_folders", "zoo_names"]

#: where the zoo's run folders are (package data of ``safe_envs``)
ZOO_DIR = Path(safe_envs.__file__).resolve().parent / "data" / "agents"


def _seed_folders(group: Path) -> list[Path]:
    folders = [p for p in group.glob("seed*") if (p / "model.zip").is_file()]
    return sorted(folders, key=lambda p: int(p.name[4:]) if p.name[4:].isdigit() else 1 << 30)


def zoo_names(root: Path = ZOO_DIR) -> list[str]:
    """Every ``ALGO/ENV/SHIELD`` of the zoo that holds at least one agent, sorted."""
    if not root.is_dir():
        return []
    groups = {p.parent.parent for p in root.glob("*/*/*/seed*/model.zip")}
    return sorted(str(g.relative_to(root).as_posix()) for g in groups)


def _unknown(name: str, names: list[str]) -> ConfigurationError:
    close = difflib.get_close_matches(name, names, n=1)
    hint = f" Did you mean {close[0]!r}?" if close else ""
    listed = ", ".join(names) if names else "none (the package data is missing)"
    return ConfigurationError(
        f"no zoo agent {name!r} (ALGO/ENV/SHIELD[/seedK]).{hint} Available: {listed}"
    )


def zoo_folders(name: str, root: Path = ZOO_DIR) -> list[Path]:
    """The run folders of ``name`` (``[zoo:]ALGO/ENV/SHIELD[/seedK]``), seed order.

    Raises:
        ConfigurationError: a name the zoo does not hold, listing the available ones.
    """
    if not isinstance(name, str):
        raise ConfigurationTypeError(
            f"a zoo agent's name must be text, ALGO/ENV/SHIELD[/seedK], got {name!r}"
        )
    key = name.removeprefix("zoo:").strip("/")
    names = zoo_names(root)
    parts = key.split("/")
    group, seed = "/".join(parts[:3]), parts[3] if len(parts) == 4 else None
    if len(parts) not in (3, 4) or group not in names:
        raise _unknown(key, names)
    folders = _seed_folders(root / group)
    if seed is None:
        return folders
    chosen = [f for f in folders if f.name == seed]
    if not chosen:
        seeds = ", ".join(f.name for f in folders)
        raise ConfigurationError(f"zoo agent {group!r} has no {seed!r} (its seeds: {seeds})")
    return chosen
