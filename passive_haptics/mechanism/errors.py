"""Errors raised by the mechanism library.

Every error names the parameter at fault (``argument``) so that a front end
(the ``phd`` command line, a node) can report it in its own terms.
"""

from __future__ import annotations


class MechanismError(ValueError):
    """A bad value for a mechanism computation; ``argument`` names the parameter."""

    def __init__(self, argument: str, message: str):
        super().__init__(f"{argument}: {message}")
        self.argument = argument
        self.reason = message


class SingularConfigurationError(MechanismError):
    """The configuration is singular where an inverse (or a normalisation) is needed."""
