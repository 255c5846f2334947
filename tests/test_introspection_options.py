"""`phd topic hz|echo` check their options before looking for a graph: exit 2 with a message naming the option.

By the CLI's main() in this process (no graph is looked up past the checks; one real subprocess for the
exit code the shell sees)."""

import pytest

from graphutil import phd, phd_here

BAD = [
    (["hz", "--window", "1"], "--window", "≥ 2"),
    (["hz", "--window", "0"], "--window", "≥ 2"),
    (["hz", "--window", "many"], "--window", "integer"),
    (["hz", "--duration", "-1"], "--duration", "> 0"),
    (["hz", "--duration", "0"], "--duration", "> 0"),
    (["hz", "--duration", "nan"], "--duration", "finite"),
    (["hz", "--duration", "inf"], "--duration", "finite"),
    (["hz", "--every", "-1"], "--every", "> 0"),
    (["hz", "--every", "0"], "--every", "> 0"),
    (["hz", "--every", "nan"], "--every", "finite"),
    (["echo", "-n", "-1"], "-n/--count", "≥ 1"),
    (["echo", "-n", "0"], "-n/--count", "≥ 1"),
    (["echo", "--timeout", "nan"], "--timeout", "finite"),
    (["echo", "--timeout", "-2"], "--timeout", "> 0"),
    (["echo", "--timeout", "0"], "--timeout", "> 0"),
]


@pytest.mark.parametrize("argv, option, expected", BAD, ids=[" ".join(b[0]) for b in BAD])
def test_bad_option_values(tmp_path, argv, option, expected):
    cmd, *opts = argv
    r = phd_here("topic", cmd, "joint_state", *opts, "--run-dir", str(tmp_path))
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert f"argument {option}:" in r.stderr and expected in r.stderr, r.stderr


@pytest.mark.parametrize("argv", [["hz", "--window", "2", "--every", "0.5", "--duration", "3"],
                                  ["echo", "-n", "1", "--timeout", "0.1"], ["hz"], ["echo"]])
def test_good_option_values_get_to_the_graph_lookup(tmp_path, argv):
    cmd, *opts = argv
    r = phd_here("topic", cmd, "joint_state", *opts, "--run-dir", str(tmp_path))
    assert r.returncode == 2 and "no graph.json there" in r.stderr, r.stderr  # past the option checks


def test_a_bad_option_is_exit_code_2_from_the_entry_point(tmp_path):
    r = phd("topic", "hz", "joint_state", "--window", "1", "--run-dir", str(tmp_path), timeout=30)
    assert r.returncode == 2 and "argument --window:" in r.stderr and "≥ 2" in r.stderr, r.stderr
