"""A griffe extension for the docs build: reads the source's reST-flavoured Google docstrings.

The docstrings in the source stay as they are; only the docs build reads them this way:

* a Google ``Example:`` section is read as ``Examples:``. griffe's Google parser knows
  ``Examples:`` (code after ``>>>`` rendered as Python sessions) but reads ``Example:`` as an
  admonition of plain Markdown, where a doctest's output such as ``['backend', 'fallback']`` or
  ``info["shield"]["safe_action"]`` parses as a Markdown reference link and breaks
  ``mkdocs build --strict``;
* a Sphinx role (``:class:`~wrappers.filter.FilterResult```, ``:func:`x```, ``:meth:``,
  ``:mod:``, ``:data:``, ``:attr:``) is read as inline code (``FilterResult``, with ``~`` keeping
  the last component, as Sphinx shows it), which Markdown would otherwise print verbatim.
"""

from __future__ import annotations

import re
from typing import Any

from griffe import Extension, Object

__all__ = ["ExampleSections"]

_EXAMPLE = re.compile(r"^(\s*)Example:[ \t]*$", re.M)
_ROLE = re.compile(r":(?:py:)?(?:class|func|meth|mod|data|attr|exc|obj):`(~?)([^`]+)`")


def _role(match: re.Match[str]) -> str:
    target = match.group(2)
    return f"`{target.rsplit('.', 1)[-1] if match.group(1) else target}`"


class ExampleSections(Extension):
    """Read ``Example:`` sections as ``Examples:`` and Sphinx roles as inline code."""

    def on_instance(self, *, obj: Object, **kwargs: Any) -> None:
        """Rewrite the docstring of each object as griffe loads it (before it is parsed)."""
        if obj.docstring is not None:
            value = _EXAMPLE.sub(r"\1Examples:", obj.docstring.value)
            obj.docstring.value = _ROLE.sub(_role, value)
