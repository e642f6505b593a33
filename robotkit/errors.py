"""How an error is named in a one-line message."""

from __future__ import annotations


def first_line(error: BaseException) -> str:
    """The first non-blank line of ``error``'s message, or its type's name when it has none
    (``str(ValueError())`` is empty, and an empty message would read as nothing wrong)."""
    for line in str(error).splitlines():
        if line.strip():
            return line.strip()
    return type(error).__name__
