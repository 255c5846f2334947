"""The ``phd`` (Passive Haptic Device) command line: one module per command family.

- ``main``: the entry point, assembles the command modules;
- ``analysis``: ``phd fme``, ``phd guide``, ``phd workspace`` (the mechanism library);
- ``graph``: ``phd launch``, ``topic``, ``node``, ``msg`` (the graph runtime);
- ``logs``: ``phd log``, ``report``, ``replay``, ``record`` (the records package).
"""

from passive_haptics.errors import CliError
from passive_haptics.cli.main import build_parser, join_negative_values, main

__all__ = ["CliError", "build_parser", "join_negative_values", "main"]
