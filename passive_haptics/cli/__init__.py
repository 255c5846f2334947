"""The ``phd`` (Passive Haptic Device) command line: one module per command family.

- ``main``: the entry point, assembles the command modules;
- ``args``: argument types and option builders every command module uses;
- ``analysis``: ``phd fme``, ``phd guide``, ``phd workspace`` (``mechanism.analysis``, ``plots``);
- ``graph``: ``phd launch``, ``topic``, ``node``, ``msg``, ``replay``, ``record`` (the graph runtime, ``graph.client``);
- ``logs``: ``phd log``, ``report`` (the records package).
"""

from passive_haptics.errors import CliError
from passive_haptics.cli.main import build_parser, join_negative_values, main

__all__ = ["CliError", "build_parser", "join_negative_values", "main"]
