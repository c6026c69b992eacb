"""Exceptions raised for a user's mistake: they name the field, the value and what was expected."""

from __future__ import annotations

import difflib
from collections.abc import Iterable


def one_line(text: str) -> str:
    """``text`` with every non-printable character (newline, tab, escape codes) written as its escape.

    What a message echoes (keys, values, file names) comes from the user; escaped, it can neither
    break the message onto two lines nor drive the terminal.
    """
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


class InputError(ValueError):
    """Bad user input (problem file, vehicle data, API argument).

    The message is one line: the field, the value given, what was expected. Control characters in
    it are escaped (:func:`one_line`).
    """

    def __init__(self, message: str, field: str | None = None) -> None:
        super().__init__(one_line(str(message)))
        self.field = field


class InputWarning(UserWarning):
    """Input that is valid but partly unused or doubtful (one line, like :class:`InputError`)."""


def closest(name: str, valid: Iterable[str]) -> str:
    """``"; did you mean 'speed'?"`` for the valid name closest to ``name``, or ``""``."""
    hit = difflib.get_close_matches(name, sorted(valid), n=1, cutoff=0.6)
    return f"; did you mean {hit[0]!r}?" if hit else ""


def unknown_key(key: str, name: str, valid: Iterable[str]) -> InputError:
    """The error of an unknown key ``name`` at the path ``key``, with the closest valid key."""
    valid = sorted(valid)
    return InputError(f"{key}: unknown key{closest(name, valid)} (valid keys here: {', '.join(valid)})", field=key)


def reject_unknown(kwargs: dict, allowed: set[str] | frozenset[str], where: str) -> None:
    """Raise :class:`InputError` for any key of ``kwargs`` not in ``allowed``."""
    extra = sorted(set(kwargs) - set(allowed))
    if extra:
        raise InputError(
            f"{where}: unknown key(s) {', '.join(map(repr, extra))}{closest(extra[0], allowed)}; "
            f"valid keys: {', '.join(sorted(allowed))}",
            field=f"{where}.{extra[0]}",
        )
