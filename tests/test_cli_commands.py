"""The command table of ``phd``: each command names the module that adds it, and starts with that module alone."""

import argparse
import importlib
import subprocess
import sys

import pytest

from passive_haptics.cli.main import COMMANDS, build_parser


@pytest.mark.parametrize("module, function, names", COMMANDS, ids=[f"{m}.{f}" for m, f, _ in COMMANDS])
def test_each_function_adds_the_commands_the_table_names(module, function, names):
    sub = argparse.ArgumentParser().add_subparsers(dest="command")
    getattr(importlib.import_module(module), function)(sub)
    assert tuple(sub.choices) == names


def test_one_command_parses_as_with_every_command():
    argv = ["log", "diff", "a.mcap", "b.mcap", "--no-merits"]
    assert vars(build_parser("log").parse_args(argv)) == vars(build_parser().parse_args(argv))
    every = build_parser()._subparsers._group_actions[0].choices
    assert list(every) == [n for _, _, names in COMMANDS for n in names]
    assert list(build_parser("nonsense")._subparsers._group_actions[0].choices) == list(every)  # its error lists all


def test_a_launch_starts_without_the_other_commands_modules():
    code = ("import sys; from passive_haptics.cli.main import build_parser; build_parser('launch'); "
            "print(sorted(m for m in ('passive_haptics.cli.logs', 'passive_haptics.cli.analysis', "
            "'passive_haptics.cli.sweep', 'cantools', 'mcap') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
