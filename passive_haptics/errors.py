"""Errors shared across the package."""


class CliError(Exception):
    """A bad command-line value; the message names the argument. ``phd`` exits with code 2."""
