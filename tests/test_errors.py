"""``first_line``: how an error is named in the kit's one-line messages."""

from __future__ import annotations

from robotkit.errors import first_line


def test_first_line_is_the_first_line_with_text() -> None:
    error = ValueError("\n  replay.npz is cut short  \ndetails the user need not read")
    assert first_line(error) == "replay.npz is cut short"


def test_an_error_without_a_message_is_named_by_its_type() -> None:
    """``str(EOFError())`` is empty; ``splitlines()[0]`` of it raised IndexError inside the
    handler that was meant to report it."""
    assert first_line(EOFError()) == "EOFError"
    assert first_line(OSError("  \n ")) == "OSError"
