"""The ``phd`` (Passive Haptic Device) command line.

One module per command family (``analysis``, ``graph``, ``logs``), each exposing
``register*(subparsers)`` functions; this module only assembles them, in the
order ``COMMANDS`` gives for ``phd --help``. Shared argument types and option
builders are in ``args``. A command handler returns an exit code. Usage errors
exit with code 2 and a message naming the argument.
"""

from __future__ import annotations

import argparse
import importlib
import os
import re
import sys

# (module, function) adding subcommands, in help order.
COMMANDS = (
    ("passive_haptics.cli.analysis", "register"),         # fme, guide, workspace
    ("passive_haptics.cli.graph", "register"),            # launch, topic, node, msg
    ("passive_haptics.cli.logs", "register_report"),      # report
    ("passive_haptics.cli.graph", "register_replay"),     # replay
    ("passive_haptics.cli.graph", "register_record"),     # record
    ("passive_haptics.cli.logs", "register_log"),         # log info|export|plot|cat|diff
    ("passive_haptics.cli.sweep", "register_sweep"),      # sweep
    ("passive_haptics.cli.keys", "register"),             # keys create|list
    ("passive_haptics.cli.main", "register_completion"),  # completion bash|zsh
)

COMPLETION_SHELLS = ("bash", "zsh", "tcsh")

# A list of numbers whose first starts with '-': "-1,0", "-1e-3", "-1,0;0,-1" (matrix rows
# split by ';'), "-inf,0" (refused later, by name, rather than as an unknown option).
_NUMBER = r"[-+]?(?:\d[\d.eE+\-]*|\.\d[\d.eE+\-]*|inf(?:inity)?|nan)"
_NEGATIVE_VALUE = re.compile(rf"^(?=-){_NUMBER}(?:\s*[,;]\s*{_NUMBER})*$", re.IGNORECASE)


from passive_haptics import __version__
from passive_haptics.errors import CliError  # noqa: F401  (re-exported for command modules)


def join_negative_values(argv: list[str]) -> list[str]:
    """Let ``--opt -1,0`` mean ``--opt=-1,0``.

    argparse treats ``-1,0`` as an unknown option; lists of negative numbers are
    common here (forces, normals, ``--transmission "-1,0;0,-1"``), so an option
    followed by such a token is joined with it before parsing.
    """
    out: list[str] = []
    i = 0
    while i < len(argv):
        tok = argv[i]
        if (
            tok.startswith("--")
            and "=" not in tok
            and i + 1 < len(argv)
            and _NEGATIVE_VALUE.match(argv[i + 1])
        ):
            out.append(f"{tok}={argv[i + 1]}")
            i += 2
            continue
        out.append(tok)
        i += 1
    return out


_LAUNCH_ARG = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*=")
_LAUNCH_VALUED = {"--run-dir", "--runs", "--transport", "--bind"}


def gather_launch_arguments(argv: list[str]) -> list[str]:
    """``phd launch FILE --dry-run a=1 --quiet b=2``: put the name=value tokens right after FILE,
    where argparse expects the positional list (it will not take one split by options)."""
    if not argv or argv[0] != "launch":
        return argv
    rest, assigns, i = [], [], 1
    while i < len(argv):
        tok = argv[i]
        if tok in _LAUNCH_VALUED and i + 1 < len(argv):
            rest += [tok, argv[i + 1]]
            i += 2
            continue
        (assigns if _LAUNCH_ARG.match(tok) else rest).append(tok)
        i += 1
    for k, tok in enumerate(rest):
        if not tok.startswith("-") and (k == 0 or rest[k - 1] not in _LAUNCH_VALUED):
            return ["launch", *rest[:k + 1], *assigns, *rest[k + 1:]]
    return ["launch", *rest, *assigns]


def cmd_completion(args) -> int:
    """The shell completion script for ``phd`` (shtab), from the parser itself: every command and option."""
    import shtab

    sys.stdout.write(shtab.complete(build_parser(), shell=args.shell))
    return 0


def register_completion(sub) -> None:
    p = sub.add_parser("completion", help="print the shell completion script (bash, zsh, tcsh)",
                       description="Print a completion script for phd. bash: add "
                                   "'eval \"$(phd completion bash)\"' to ~/.bashrc; zsh: "
                                   "'phd completion zsh > ~/.zfunc/_phd' with ~/.zfunc on fpath before compinit.")
    p.add_argument("shell", choices=COMPLETION_SHELLS)
    p.set_defaults(func=cmd_completion)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="phd",
        description="passive-haptics: analysis, experiments and records for planar brake-based haptic devices.",
    )
    parser.add_argument("--version", action="version", version=f"passive-haptics {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, function in COMMANDS:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:
                continue
            raise
        getattr(module, function)(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = gather_launch_arguments(join_negative_values(list(sys.argv[1:] if argv is None else argv)))
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    from passive_haptics.mechanism.errors import MechanismError

    try:
        return int(args.func(args) or 0)
    except (CliError, MechanismError) as exc:
        print(f"phd {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        # the reader went away (`phd ... | head`): not an error; silence the final flush
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
