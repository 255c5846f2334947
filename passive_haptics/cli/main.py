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

# (module, function, the commands it adds), in help order. A command names its module, so that its start imports
# that module alone (tests/test_cli_commands.py checks the names against what each function adds).
COMMANDS = (
    ("passive_haptics.cli.analysis", "register", ("fme", "guide", "workspace")),
    ("passive_haptics.cli.graph", "register", ("launch", "init", "topic", "node", "msg")),
    ("passive_haptics.cli.logs", "register_report", ("report",)),
    ("passive_haptics.cli.graph", "register_replay", ("replay",)),
    ("passive_haptics.cli.graph", "register_record", ("record",)),
    ("passive_haptics.cli.logs", "register_log", ("log",)),  # log info|export|plot|cat|diff
    ("passive_haptics.cli.sweep", "register_sweep", ("sweep",)),
    ("passive_haptics.cli.keys", "register", ("keys",)),  # keys create|list
    ("passive_haptics.cli.main", "register_completion", ("completion",)),  # completion bash|zsh|tcsh|fish
)

COMPLETION_SHELLS = ("bash", "zsh", "tcsh")

# A list of numbers whose first starts with '-': "-1,0", "-1e-3", "-1,0;0,-1" (matrix rows
# split by ';'), "-inf,0" (refused later, by name, rather than as an unknown option).
_NUMBER = r"[-+]?(?:\d[\d.eE+\-]*|\.\d[\d.eE+\-]*|inf(?:inity)?|nan)"
_NEGATIVE_VALUE = re.compile(rf"^(?=-){_NUMBER}(?:\s*[,;]\s*{_NUMBER})*$", re.IGNORECASE)


from passive_haptics import __version__  # noqa: E402
from passive_haptics.errors import CliError  # noqa: E402, F401  (re-exported for command modules)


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
    """The shell completion script for ``phd`` (shtab), from the parser itself: every command and option, and
    the dynamic parts (experiment names, a launch file's arguments, a running graph's topics) from
    ``phd completion --list KIND`` at completion time."""
    if args.list:
        print("\n".join(completion_candidates(args.list[0], args.list[1:])))
        return 0
    if args.shell is None:
        raise CliError("SHELL: expected one of " + ", ".join(COMPLETION_SHELLS))
    if args.shell == "fish":  # shtab writes none: a fish function asks phd for every candidate (--list line)
        sys.stdout.write(_FISH_SCRIPT)
        return 0
    import shtab

    parser = build_parser()
    hook_dynamic_completion(parser)
    # the hooks' functions as the script's preamble (shtab ≥ 1.6 takes it here; a preamble inside an action's
    # ``complete`` is read only by later releases)
    sys.stdout.write(shtab.complete(parser, shell=args.shell, preamble={"bash": _BASH_HOOKS, "zsh": _ZSH_HOOKS}))
    return 0


COMPLETION_KINDS = ("experiments", "launch-args", "topics", "line")
FILES = "<files>"  # what --list line prints where a path is expected: the shell completes it


def completion_candidates(kind: str, words: list[str]) -> list[str]:
    """What ``phd completion --list KIND [WORD]`` prints, one a line; nothing (not an error) when there is none.

    experiments: the packaged experiments' names; launch-args FILE: ``name=`` for each argument of the launch
    file or experiment FILE, and ``name=choice`` for each declared choice; topics [RUN_DIR]: the topics of
    the newest running graph under ./runs (or of RUN_DIR's); line TEXT: what may follow the command line TEXT
    (``phd launch virtual_wall st``), each ``candidate<TAB>help``, from the parser itself (fish)."""
    from passive_haptics.cli.experiments import experiments, resolve

    if kind not in COMPLETION_KINDS:
        raise CliError(f"--list {kind}: expected one of {', '.join(COMPLETION_KINDS)}")
    try:
        if kind == "line":
            return line_candidates(" ".join(words))
        if kind == "experiments":
            return list(experiments())
        if kind == "launch-args":
            from passive_haptics.graph.launch import declared_args

            if not words:
                return []
            out = []
            for name, a in declared_args(resolve(words[0])).items():
                out.append(f"{name}=")
                out += [f"{name}={c}" for c in a["choices"] or ()]
            return out
        from passive_haptics.graph.client import load_manifest

        return sorted(load_manifest(words[0] if words else None, "runs")["topics"])
    except Exception:  # a half-typed file, no running graph: nothing to offer
        return []


_BASH_HOOKS = r"""
_phd_experiments() { compgen -W "$(phd completion --list experiments 2>/dev/null)" -- "$1"; compgen -f -- "$1"; }
_phd_launch_args() {
  local i file=""
  for ((i = 1; i < ${#COMP_WORDS[@]}; i++)); do
    if [[ ${COMP_WORDS[i]} == launch ]]; then file=${COMP_WORDS[i + 1]}; break; fi
  done
  compgen -W "$(phd completion --list launch-args "$file" 2>/dev/null)" -- "$1"
}
_phd_topics() { compgen -W "$(phd completion --list topics 2>/dev/null)" -- "$1"; }
"""
_ZSH_HOOKS = r"""
_phd_experiments() { local -a c; c=(${(f)"$(phd completion --list experiments 2>/dev/null)"}); compadd -a c; _files -g '*.toml' }
_phd_launch_args() {
  # the whole line: within the file's arguments ``words`` holds only those (_arguments' ``*::``)
  local i file="" ; local -a w; w=(${(z)LBUFFER})
  for ((i = 1; i < ${#w}; i++)); do
    if [[ ${w[i]} == launch ]]; then file=${w[i + 1]}; break; fi
  done
  local -a c; c=(${(f)"$(phd completion --list launch-args "$file" 2>/dev/null)"}); compadd -S '' -a c
}
_phd_topics() { local -a c; c=(${(f)"$(phd completion --list topics 2>/dev/null)"}); compadd -a c }
"""


def line_candidates(text: str) -> list[str]:
    """The words that may complete the last word of the command line ``text`` (``"phd log export x --f"``),
    walking phd's own parser: subcommands and options with their help, an option's or a positional's choices,
    experiments, a launch file's ``name=`` arguments, a running graph's topics; ``FILES`` where a path goes."""
    import shlex

    try:
        words = shlex.split(text)
    except ValueError:  # an open quote
        words = text.split()
    if text[-1:].isspace() or not words:
        words.append("")
    done, current = words[1:-1], words[-1]
    parser, path, positionals, i = build_parser(), [], [], 0
    while i < len(done):
        word = done[i]
        action = _option_action(parser, word)
        if action is not None:
            i += 1 + (action.nargs != 0 and "=" not in word)  # an option and its value
            continue
        sub = _subcommands(parser).get(word)
        if sub is not None and not positionals:
            parser, path = sub, [*path, word]
        else:
            positionals.append(word)
        i += 1
    if done and not current.startswith("-"):
        prev = _option_action(parser, done[-1])
        if prev is not None and prev.nargs != 0 and "=" not in done[-1]:
            return _matching([str(c) for c in prev.choices] if prev.choices else [FILES], current)
    if current.startswith("-"):
        return _matching([f"{o}\t{a.help or ''}" for a in parser._actions for o in a.option_strings
                          if a.help != argparse.SUPPRESS], current)
    subs = _subcommands(parser)
    if subs and not positionals:
        helps = {a.dest: a.help for a in next(a for a in parser._actions
                                              if isinstance(a, argparse._SubParsersAction))._choices_actions}
        return _matching([f"{name}\t{helps.get(name) or ''}" for name in subs], current)
    action = _positional_at(parser, len(positionals))
    if action is None:
        return []
    if path == ["launch"] and action.dest == "file":
        return _matching(list(experiments_or_none()), current) + [FILES]
    if path == ["launch"] and action.dest == "arguments" and positionals:
        return _matching(completion_candidates("launch-args", positionals[:1]), current)
    if path[:1] == ["topic"] and action.dest == "topic":
        return _matching(completion_candidates("topics", []), current)
    if action.choices:
        return _matching([str(c) for c in action.choices], current)
    return [FILES]


def experiments_or_none() -> list[str]:
    from passive_haptics.cli.experiments import experiments

    return list(experiments())


def _matching(candidates: list[str], current: str) -> list[str]:
    return [c for c in candidates if c.startswith(current)]


def _option_action(parser: argparse.ArgumentParser, word: str):
    if not word.startswith("-") or word == "-":
        return None
    name = word.split("=", 1)[0]
    return next((a for a in parser._actions if name in a.option_strings), None)


def _positional_at(parser: argparse.ArgumentParser, index: int):
    """The positional argument that the ``index``-th positional word fills (one taking many: the rest)."""
    k = 0
    for action in parser._actions:
        if action.option_strings or isinstance(action, argparse._SubParsersAction):
            continue
        many = action.nargs in ("*", "+", argparse.REMAINDER)
        width = 1 if action.nargs in (None, "?") or many else int(action.nargs)
        if many or index < k + width:
            return action
        k += width
    return None


_FISH_SCRIPT = r"""# phd completion fish > ~/.config/fish/completions/phd.fish
function __phd_complete
    for c in (phd completion --list line (commandline -cp) 2>/dev/null)
        if test "$c" = "<files>"
            __fish_complete_path (commandline -ct)
        else
            echo $c
        end
    end
end
complete -c phd -f -a '(__phd_complete)'
"""


def hook_dynamic_completion(parser: argparse.ArgumentParser) -> None:
    """Mark the arguments completed at completion time (shtab's ``complete``): ``phd launch FILE name=value``
    and every ``phd topic ... TOPIC``."""
    def hook(action, fn):
        action.complete = {"bash": fn, "zsh": fn}

    commands = _subcommands(parser)
    launch = commands.get("launch")
    if launch is not None:
        for action in launch._actions:
            if action.dest == "file":
                hook(action, "_phd_experiments")
            elif action.dest == "arguments":
                hook(action, "_phd_launch_args")
    topic = commands.get("topic")
    for sub in _subcommands(topic).values() if topic is not None else ():
        for action in sub._actions:
            if action.dest == "topic" and not action.option_strings:
                hook(action, "_phd_topics")


def _subcommands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def register_completion(sub) -> None:
    p = sub.add_parser("completion", help="print the shell completion script (bash, zsh, tcsh, fish)",
                       description="Print a completion script for phd. bash: add "
                                   "'eval \"$(phd completion bash)\"' to ~/.bashrc; zsh: "
                                   "'phd completion zsh > ~/.zfunc/_phd' with ~/.zfunc on fpath before compinit. "
                                   "bash and zsh complete experiment names, a launch file's arguments (name=, and "
                                   "name=choice where declared) and a running graph's topics as you type, from "
                                   "'phd completion --list KIND'. fish: 'phd completion fish > "
                                   "~/.config/fish/completions/phd.fish' (every word from 'phd completion --list line').")
    p.add_argument("shell", nargs="?", choices=(*COMPLETION_SHELLS, "fish"))
    p.add_argument("--list", nargs="+", metavar="KIND", help="print the candidates of KIND, one a line: experiments, "
                   "'launch-args FILE', 'topics [RUN_DIR]', 'line TEXT' (what the scripts call)")
    p.set_defaults(func=cmd_completion)


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser of every command, or with ``command`` (a name of COMMANDS) only of the commands its module adds:
    `phd launch` then does not import what `phd log` or `phd fme` need (mcap, cantools, matplotlib: a third of a
    launch's start-up)."""
    parser = argparse.ArgumentParser(
        prog="phd",
        description="passive-haptics: analysis, experiments and records for planar brake-based haptic devices.",
    )
    parser.add_argument("--version", action="version", version=f"passive-haptics {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    only = command if any(command in names for _, _, names in COMMANDS) else None
    for name, function, names in COMMANDS:
        if only is not None and only not in names:
            continue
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
    parser = build_parser(argv[0] if argv else None)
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
