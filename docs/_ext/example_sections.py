"""A griffe extension for the docs build: a Google ``Example:`` section is read as ``Examples:``.

griffe's Google parser knows ``Examples:`` (code after ``>>>`` rendered as Python sessions)
but reads ``Example:`` as an admonition of plain Markdown, where a doctest's output such as
``['backend', 'fallback']`` or ``info["shield"]["safe_action"]`` parses as a Markdown
reference link and breaks ``mkdocs build --strict``. The docstrings in the source stay as they
are (ruff's Google convention accepts both titles); only the docs build reads them this way.
"""

from __future__ import annotations

import re
from typing import Any

from griffe import Extension, Object

__all__ = ["ExampleSections"]

_EXAMPLE = re.compile(r"^(\s*)Example:[ \t]*$", re.M)


class ExampleSections(Extension):
    """Rename every ``Example:`` section title of a docstring to ``Examples:``."""

    def on_instance(self, *, obj: Object, **kwargs: Any) -> None:
        """Rewrite the docstring of each object as griffe loads it (before it is parsed)."""
        if obj.docstring is not None:
            obj.docstring.value = _EXAMPLE.sub(r"\1Examples:", obj.docstring.value)
