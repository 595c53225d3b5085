"""What every command line of the package shares: its parser, its argument types, its errors.

Every ``python -m`` tool (``train``, ``train.sweep``, ``eval``, ``eval.demo``,
``eval.examples``, ``eval.zoo``, ``eval.hj_comparison``, ``wrappers.certify``,
``wrappers.hj``) checks its arguments before any work, and a mistake ends it with
exit status 2 and one line on stderr that names the flag and the value, never a
traceback::

    $ python -m wrappers.certify --env safe_envs/ArmReach-v0 --samples -10
    python -m wrappers.certify: error: argument --samples: must be an integer >= 1, got '-10'
    $ python -m eval --episode 3
    python -m eval: error: unrecognized arguments: --episode 3 (--episode: did you mean --episodes?)

:class:`StrictParser` is :class:`argparse.ArgumentParser` with one-line errors and a
did-you-mean for unknown flags and choices; the argument types below
(:func:`count`, :func:`number`, :func:`env_id`, :func:`name_of`, :func:`existing_file`,
...) refuse a bad value while the line is parsed, naming the flag. What can only be
checked once the arguments are known (an env's constructor keys, a shield's options)
raises :class:`~safe_envs.errors.SafeEnvsError`, which :meth:`StrictParser.fail` prints
the same way. This module lives in ``safe_envs`` so that the tools of ``wrappers``
may use it too (``safe_envs`` imports nothing of the other packages).
"""

from __future__ import annotations

import argparse
import difflib
import json
import math
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any, NoReturn

from safe_envs.errors import check_keywords, did_you_mean

__all__ = [
    "StrictParser",
    "check_env_kwargs",
    "count",
    "env_id",
    "existing_dir",
    "existing_file",
    "name_of",
    "not_a_dir",
    "not_a_file",
    "number",
    "one_line",
    "parse_json_key_values",
    "seed",
]


def one_line(text: str) -> str:
    """``text`` with its line breaks as spaces (an error message is one line)."""
    return " ".join(str(text).split())


class StrictParser(argparse.ArgumentParser):
    """argparse with one-line errors, a did-you-mean for flags and choices, no abbreviations.

    Args:
        *args: as :class:`argparse.ArgumentParser`.
        hints: what to suggest for flags of other tools and near-synonyms, before (and
            instead of) the closest flag by spelling (``{"--config": "--hyperparams"}``).
        **kwargs: as :class:`argparse.ArgumentParser` (``allow_abbrev`` defaults to false:
            ``--seed`` must not silently mean ``--seeds``).
    """

    def __init__(self, *args: Any, hints: Mapping[str, str] | None = None, **kwargs: Any) -> None:
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)
        self.hints = dict(hints or {})

    def error(self, message: str) -> NoReturn:
        """Print ``PROG: error: MESSAGE`` as one line (a did-you-mean added) and exit 2."""
        if "unrecognized arguments" in message:
            message += self._flag_hints(message.split(":", 1)[1].split())
        self.exit(2, f"{self.prog}: error: {one_line(message)}\n")

    def fail(self, exc: BaseException | str) -> int:
        """Print a check's error as :meth:`error` prints argparse's; return the exit status 2."""
        import sys

        print(f"{self.prog}: error: {one_line(str(exc))}", file=sys.stderr)
        return 2

    def _flag_hints(self, words: list[str]) -> str:
        options = [s for a in self._actions for s in a.option_strings]
        hints = []
        for word in words:
            if not word.startswith("-"):
                continue
            flag = word.split("=")[0]
            close = difflib.get_close_matches(flag, options, n=1)
            if flag in self.hints:  # (before difflib: --out is nearer --env than --log-folder)
                hints.append(f"{flag}: did you mean {self.hints[flag]}?")
            elif close:
                hints.append(f"{flag}: did you mean {close[0]}?")
        if not hints:
            return f" (see {self.prog} --help)"
        return " (" + "; ".join(hints) + ")"

    def _check_value(self, action: argparse.Action, value: Any) -> None:
        """The check of a choice, as argparse's, with the closest choice suggested."""
        choices = action.choices
        if choices is not None and value not in choices:
            names = [str(c) for c in choices]
            hint = did_you_mean(value, names)
            raise argparse.ArgumentError(
                action, f"invalid choice: {value!r} (choose from {', '.join(names)}).{hint}"
            )


def count(low: int = 1, high: int | None = None) -> Callable[[str], int]:
    """An argument type: a whole number in ``[low, high]`` (``count(0)`` for ``--region 0``)."""
    allowed = f">= {low}" if high is None else f"in [{low}, {high}]"

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"must be an integer {allowed}, got {text!r}"
            ) from None
        if value < low or (high is not None and value > high):
            raise argparse.ArgumentTypeError(f"must be an integer {allowed}, got {text!r}")
        return value

    parse.__name__ = f"integer {allowed}"
    return parse


#: a seed: numpy's and Gymnasium's generators take 0 .. 2**32 - 1
seed = count(0, 2**32 - 1)


def number(
    low: float = -math.inf, high: float = math.inf, *, low_inclusive: bool = True
) -> Callable[[str], float]:
    """An argument type: a finite number in ``[low, high]`` (``(low, high]`` if not inclusive)."""
    if math.isinf(high):
        allowed = f"a finite number {'>=' if low_inclusive else '>'} {low:g}"
    else:
        allowed = f"a number in {'[' if low_inclusive else '('}{low:g}, {high:g}]"
    if math.isinf(low) and math.isinf(high):
        allowed = "a finite number"

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be {allowed}, got {text!r}") from None
        ok_low = value >= low if low_inclusive else value > low
        if not (math.isfinite(value) and ok_low and value <= high):
            raise argparse.ArgumentTypeError(f"must be {allowed}, got {text!r}")
        return value

    parse.__name__ = allowed
    return parse


def name_of(names: Callable[[], Iterable[str]], what: str) -> Callable[[str], str]:
    """An argument type: one of ``names()`` (read when the line is parsed), with a did-you-mean."""

    def parse(text: str) -> str:
        allowed = list(names())
        if text not in allowed:
            raise argparse.ArgumentTypeError(
                f"unknown {what} {text!r}.{did_you_mean(text, allowed)} "
                f"Choose from: {', '.join(allowed)}"
            )
        return text

    parse.__name__ = what
    return parse


def _env_ids() -> list[str]:
    import safe_envs

    return sorted(safe_envs.ENV_IDS)


#: an argument type: an environment id the package registers (with a did-you-mean)
env_id = name_of(_env_ids, "environment id")


def existing_file(text: str) -> Path:
    """An argument type: the path of an existing file."""
    path = Path(text)
    if not path.is_file():
        reason = "is a folder, not a file" if path.is_dir() else "does not exist"
        raise argparse.ArgumentTypeError(f"{text!r} {reason}")
    return path


def existing_dir(text: str) -> Path:
    """An argument type: the path of an existing folder."""
    path = Path(text)
    if not path.is_dir():
        reason = "is a file, not a folder" if path.exists() else "does not exist"
        raise argparse.ArgumentTypeError(f"{text!r} {reason}")
    return path


def _check_writable(path: Path, text: str) -> None:
    """The nearest existing folder above ``path`` takes a new entry (tried, then removed)."""
    import tempfile

    for parent in (path, *path.parents):  # a file where a folder must go
        if parent.exists() and not parent.is_dir():
            raise argparse.ArgumentTypeError(f"{text!r}: {str(parent)!r} is a file, not a folder")
    existing = next((p for p in (path, *path.parents) if p.exists()), Path("."))
    try:
        Path(tempfile.mkdtemp(dir=existing, prefix=".safe-envs-write-check-")).rmdir()
    except OSError as exc:
        raise argparse.ArgumentTypeError(
            f"{text!r}: cannot write in {str(existing)!r} ({exc.strerror or exc})"
        ) from None


def not_a_file(text: str) -> Path:
    """An argument type: a folder to write into (it may not exist yet; a file is refused)."""
    path = Path(text)
    if not text:
        raise argparse.ArgumentTypeError("'' names no folder")
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} is a file; give a folder")
    _check_writable(path, text)
    return path


def not_a_dir(text: str) -> Path:
    """An argument type: a file to write (it may not exist yet; a folder is refused)."""
    path = Path(text)
    if not text or path.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} is a folder; give a file name")
    _check_writable(path.parent if str(path.parent) else Path("."), text)
    return path


def parse_json_key_values(
    items: Iterable[str] | None, flag: str, text: Callable[[str, str], Any] | None = None
) -> dict[str, Any]:
    """``["a:1", "b:[1, 2]", "c:x"]`` -> ``{"a": 1, "b": [1, 2], "c": "x"}``.

    Each value is read as JSON; one that is not JSON is kept as text, or given to
    ``text(raw, item)`` where the caller reads more (train's YAML scalars).

    Raises:
        ConfigurationError: an item without ``KEY:`` or a key given twice.
    """
    from safe_envs.errors import ConfigurationError

    out: dict[str, Any] = {}
    for item in items or []:
        key, sep, raw = item.partition(":")
        if not sep or not key:
            raise ConfigurationError(f"{flag} expects key:value pairs, got {item!r}")
        if key in out:
            raise ConfigurationError(f"{flag} gives {key!r} twice ({item!r})")
        try:
            out[key] = json.loads(raw)
        except json.JSONDecodeError:
            out[key] = raw if text is None else text(raw, item)
    return out


def check_env_kwargs(env: str, kwargs: Mapping[str, Any], flag: str = "--env-kwargs") -> None:
    """Refuse a key of ``kwargs`` that the constructor of env ``env`` does not take.

    Raises:
        UnknownOptionError: the first unknown key, with the closest constructor argument.
    """
    from safe_envs.errors import keyword_names
    from safe_envs.interface import env_class

    cls: Any = env_class(env)
    names = keyword_names(cls.__init__)
    if names is not None:
        check_keywords(flag, kwargs, names - {"render_mode"}, what=f"{env.split('/')[-1]} argument")
