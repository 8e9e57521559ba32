"""Errors that are the user's to fix: the CLI prints them as one line and exits 2."""


class UserError(Exception):
    """Bad input (a file, a config, an argument): one clear line, exit code 2."""


class ConfigError(UserError):
    """A configuration problem; the message names the offending key."""
