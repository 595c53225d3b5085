"""What marks prose as history: commit hashes and issue numbers (``docs/history.md`` holds them).

Shared by the docs test (every page but the history) and the house test (every source
file, comment, docstring and message).
"""

from __future__ import annotations

import re

# A commit hash: 7 to 40 hex digits with at least one letter and at least two digits (so neither
# a number nor a word such as "deadbeef" or "facade"), not part of a longer word or number, not
# a colour ("#1f9bc7a"), not a hex literal ("0x1f9bc7a"), not a float's digits ("3.0517578125e").
# An all-digit hash ("9633553") counts where it reads as one: in backticks or after "commit".
HASH = re.compile(
    r"(?<![\w#.])(?!0x)(?=[0-9a-f]*[a-f])(?=(?:[a-f]*[0-9]){2})[0-9a-f]{7,40}(?!\w)"
    r"|(?<=`)[0-9]{7,40}(?=`)|(?<=\bcommit )[0-9]{7,40}\b"
)
ISSUE = re.compile(
    r"\bissues?\s+(?:#\s*)?\d+(?:\s*(?:-|–|to|and|,)\s*\d+)*\b|(?<![\w&/])#\d+\b", re.I
)


def marks(line: str) -> list[str]:
    """The commit hashes and issue numbers ``line`` names."""
    return HASH.findall(line) + ISSUE.findall(line)
