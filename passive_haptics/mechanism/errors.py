"""Errors raised by the mechanism library.

Every error names the parameter at fault (``key``, also ``argument``) so that a
front end (the ``phd`` command line, a node) can report it in its own terms.
"""

from __future__ import annotations

from passive_haptics.errors import KeyedError


class MechanismError(KeyedError):
    """A bad value for a mechanism computation; ``argument`` (= ``key``) names the function's argument."""

    @property
    def argument(self) -> str:
        return self.key


class SingularConfigurationError(MechanismError):
    """The configuration is singular where an inverse (or a normalisation) is needed."""
