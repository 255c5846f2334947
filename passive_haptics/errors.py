"""Errors shared across the package.

Every error the package raises on purpose derives from :class:`PassiveHapticsError`, so a library caller
(a notebook, the sweep) catches them all with one ``except`` (python-can's ``CanError``); the built-in
exceptions the package raises (``ValueError`` of a wrong argument type or shape, ``NotImplementedError``)
are a programmer's mistakes, not errors to handle. ``tests/test_errors.py`` finds a project exception
class outside the root.

Every error about a value carries the value's name as data (``key``) beside the
``reason``: a front end (the launcher, the ``phd`` command line, a node) reports
it in its own terms — ``file: node[2].params.stiffness_N_m: ...`` — without
parsing a message back.
"""

from __future__ import annotations

import re


class PassiveHapticsError(Exception):
    """The root of the package's errors. ``key``: what is wrong (a parameter, a launch file's key, a topic, a
    command-line argument, a frame; '' when it is the whole input); each subclass documents its other data."""

    key: str = ""


class KeyedError(PassiveHapticsError, ValueError):
    """A bad value: ``key`` names it (``walls[1].radius_m``, ``stiffness_N_m``), ``reason`` says what was expected."""

    def __init__(self, key: str, reason: str):
        super().__init__(key, reason)
        self.key = key
        self.reason = reason

    def __str__(self) -> str:
        return f"{self.key}: {self.reason}" if self.key else self.reason

    def under(self, prefix: str) -> "KeyedError":
        """The same error with ``prefix`` put before the key (a value nested in a larger table)."""
        return type(self)(f"{prefix}{self.key}", self.reason)

    @property
    def top_key(self) -> str:
        """The outermost name of the key: ``walls`` of ``walls[1].radius_m``, ``operator`` of ``operator.waypoints``."""
        return re.split(r"[.\[]", self.key, maxsplit=1)[0]


class CliError(PassiveHapticsError):
    """A bad command-line value; the message names the argument (``key``, when the raiser gives it).
    ``phd`` exits with code 2."""

    def __init__(self, message: str, key: str = ""):
        super().__init__(message)
        self.key = key
