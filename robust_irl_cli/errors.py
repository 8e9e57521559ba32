"""Errors that are the user's to fix: the CLI prints them as one line and exits 2."""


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
