"""Training configuration: YAML hyperparameters, ``key:value`` options, strict validation.

Hyperparameters live in ``train/hyperparams/<algo>.yml``, keyed by env id with a
``default`` entry (as in rl-baselines3-zoo), read with ``yaml.safe_load``. Every
key given on the command line or in a file is checked against what it
configures (the env's constructor, the shield's, the SB3 algorithm's), and an
unknown one is an error with a did-you-mean, never silently ignored.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import yaml

from safe_envs.errors import ConfigurationError, check_keywords

__all__ = [
    "HYPERPARAMS_DIR",
    "LEARNING_DEFAULTS",
    "check_keys",
    "load_hyperparams",
    "parse_key_values",
    "signature_keys",
]

HYPERPARAMS_DIR = Path(__file__).with_name("hyperparams")

#: How the agent acts and what it is paid, when neither the YAML nor the command line says:
#: no base controller (``policy_base``: ``none``, ``nominal`` or ``clf_cbf``, see
#: :mod:`wrappers.residual`), the residual's scale and penalty ``c ||a||^2`` when there is
#: one, the steps a residual agent's output stays at zero while its critic learns
#: (``residual_warmup``, see :class:`train.callbacks.ResidualWarmup`), and no
#: potential-based shaping (``shaping_weight`` ``w`` of :mod:`wrappers.shaping`; ``0``: off).
LEARNING_DEFAULTS: dict[str, Any] = {
    "policy_base": "none",
    "residual_scale": 0.5,
    "residual_penalty": 0.0,
    "residual_warmup": 0,
    "shaping_weight": 0.0,
}

#: Keys of the YAML files that are not constructor arguments of the SB3 algorithm.
RUN_KEYS = {"n_timesteps", "n_envs", "normalize", "policy", *LEARNING_DEFAULTS}


def parse_key_values(items: Iterable[str] | None, flag: str) -> dict[str, Any]:
    """``["a:1", "b:x", "c:1e-3"]`` -> ``{"a": 1, "b": "x", "c": 0.001}``.

    A value is read as JSON where it is JSON (``1e-3`` is a number, which YAML 1.1 would
    read as text), else as a YAML scalar or list (``hard_braking``, ``[1, 2]``, ``true``).

    Raises:
        ConfigurationError: an item without ``KEY:``, a key given twice, or a value that
            is neither JSON nor YAML; one line naming ``flag`` and the item.
    """
    from safe_envs.cli import parse_json_key_values

    def yaml_value(raw: str, item: str) -> Any:
        try:
            return yaml.safe_load(raw) if raw != "" else ""
        except yaml.YAMLError as exc:
            reason = " ".join(str(exc).split())
            raise ConfigurationError(f"{flag} {item!r}: not a value ({reason})") from None

    return parse_json_key_values(items, flag, yaml_value)


def signature_keys(*callables: Callable[..., Any]) -> set[str]:
    """The keyword arguments the callables accept."""
    keys: set[str] = set()
    for fn in callables:
        for name, p in inspect.signature(fn).parameters.items():
            if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY) and not (
                name == "self" or name.startswith("_") or name.startswith("support")
            ):
                keys.add(name)
    return keys


def check_keys(given: Iterable[str], allowed: Iterable[str], what: str) -> None:
    """Raise with a did-you-mean for the first key of ``given`` not in ``allowed``."""
    check_keywords("", given, allowed, what=what)


def load_hyperparams(algo: str, env_id: str, folder: Path = HYPERPARAMS_DIR) -> dict[str, Any]:
    """The ``default`` entry of ``<algo>.yml`` updated by the entry for ``env_id``.

    A file with a top-level ``extends: <base algo>`` starts from the base algorithm's
    resolved entries for ``env_id`` (``sac_lag.yml`` extends ``sac.yml``: the Lagrangian
    agent trains with SAC's defaults plus its own keys).
    """
    path = folder / f"{algo}.yml"
    if not path.exists():
        raise ConfigurationError(f"no hyperparameter file for algo {algo!r} (expected {path})")
    table = yaml.safe_load(path.read_text()) or {}
    if not isinstance(table, dict):
        raise ConfigurationError(f"{path}: expected a mapping of env ids, got {type(table)}")
    base = table.get("extends")
    params = load_hyperparams(base, env_id, folder) if base else {}
    params.update(table.get("default") or {})
    params.update(table.get(env_id) or {})
    return params
