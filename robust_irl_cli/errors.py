"""Errors that are the user's to fix: the CLI prints them as one line and exits 2."""

import os


class UserError(Exception):
    """Bad input (a file, a config, an argument): one clear line, exit code 2."""


class ConfigError(UserError):
    """A configuration problem; the message names the offending key."""


def escape_key(key) -> str:
    """``key`` for an error message, on one line: as is when every character is printable,
    else quoted and escaped as Python's ``repr`` does (``'a\\nb'``, ``'a\\tb'``), so a key
    holding a newline or another control character cannot break the message in two."""
    text = str(key)
    return text if text.isprintable() else repr(text)


VALUE_LIMIT = 300  # characters of one value that a one-line message shows


def escape_controls(text) -> str:
    """``text`` with every character that is not printable (newlines, tabs, ESC and the other
    C0/C1 controls, bidirectional overrides) written as Python writes it in a string
    literal (``\\n``, ``\\x1b``, ``\\u202e``): it cannot break a line or restyle a terminal."""
    text = str(text)
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


def cut(text: str, limit: int = VALUE_LIMIT) -> str:
    """``text``, or its first ``limit`` characters and an ellipsis saying how many more."""
    if len(text) <= limit:
        return text
    return f"{text[:limit]}… ({len(text) - limit} more characters)"


def one_line(message) -> str:
    """``message`` fit for one line of a terminal: controls escaped (``escape_controls``), and
    each of its ``": "``-separated parts (a path, a key, a value, the reason) cut to
    ``VALUE_LIMIT`` characters, so that a huge value cannot bury the rest."""
    return ": ".join(cut(part) for part in escape_controls(message).split(": "))


def os_error_message(exc: OSError) -> str:
    """An ``OSError`` of a path as one line: the path (and the second path, for a rename),
    then the system's reason, e.g. ``/dev/null/x: Not a directory``."""
    reason = exc.strerror or str(exc) or type(exc).__name__
    paths = [p for p in (exc.filename, exc.filename2) if p is not None]
    where = " -> ".join(os.fsdecode(p) if isinstance(p, bytes) else str(p) for p in paths)
    return f"{where}: {reason}" if where else reason
