"""Process entry point of a node: ``python -m passive_haptics.graph.runner CONFIG.json``.

The launcher writes the config; this module loads the node class, ties the
process's life to the launcher's and runs the loop.
"""

from __future__ import annotations

import ctypes
import importlib
import os
import signal
import sys

from passive_haptics.graph.node import NodeConfig, find_node_class


def die_with_parent(sig: int = signal.SIGTERM) -> None:
    """Ask the kernel to signal us when the launcher dies, so no node outlives it."""
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, int(sig), 0, 0, 0)  # PR_SET_PDEATHSIG
    except OSError:
        pass


def resolve_module(name: str) -> str:
    """A bare node name refers to ``passive_haptics.nodes.<name>``; a dotted path is used as is."""
    return name if "." in name else f"passive_haptics.nodes.{name}"


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        print("usage: python -m passive_haptics.graph.runner CONFIG.json", file=sys.stderr)
        return 2
    config = NodeConfig.load(argv[0])
    parent = os.getppid()
    die_with_parent()
    if os.getppid() != parent:  # the launcher died before prctl took effect
        return 1
    module = importlib.import_module(resolve_module(config.module))
    node = find_node_class(module)(config)
    return node.run()


if __name__ == "__main__":
    sys.exit(main())
