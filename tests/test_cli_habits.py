"""Shell completion (phd completion) and the live console's NO_COLOR / TERM=dumb, seen through a real terminal."""

from __future__ import annotations

import io
import os
import pty
import re
import select
import shutil
import subprocess
import sys
import time

import pytest

from graphutil import REPO
from passive_haptics.cli import main
from passive_haptics.graph.launcher import console_mode


SGR_COLOUR = re.compile(rb"\x1b\[3\dm")


class _Tty(io.StringIO):
    def isatty(self):
        return True


@pytest.mark.parametrize("tty, env, expected", [
    (True, {"TERM": "xterm-256color"}, (True, True)),
    (True, {"TERM": "xterm", "NO_COLOR": "1"}, (True, False)),
    (True, {"TERM": "xterm", "NO_COLOR": ""}, (True, True)),  # set but empty: no effect (no-color.org)
    (True, {"TERM": "dumb"}, (False, False)),
    (False, {"TERM": "xterm"}, (False, False)),
])
def test_console_mode(tty, env, expected):
    assert console_mode(_Tty() if tty else io.StringIO(), env) == expected


def test_completion_prints_a_script_that_completes_commands_and_options(capsys):
    assert main(["completion", "bash"]) == 0
    script = capsys.readouterr().out
    assert "_shtab_phd" in script
    assert main(["completion", "zsh"]) == 0
    assert "#compdef phd" in capsys.readouterr().out
    if shutil.which("bash") is None:
        pytest.skip("no bash to run the completion with")

    def complete(*words):
        line = " ".join(words)
        r = subprocess.run(["bash", "-c", f'source /dev/stdin; COMP_WORDS=({line}); COMP_CWORD={len(words) - 1}; '
                                          f'_shtab_phd phd {words[-1]} {words[-2]}; echo "${{COMPREPLY[@]}}"'],
                           input=script, capture_output=True, text=True, timeout=30)
        assert r.returncode == 0, r.stderr
        return r.stdout.split()

    assert complete("phd", "topic", "p") == ["pub"]
    assert complete("phd", "launch", "--l") == ["--list"]
    assert "completion" in complete("phd", "c")


def _console_outputs(tmp_path, envs: list[dict]) -> list[bytes]:
    """What `phd launch demo` prints on a terminal (a pty) with each of ``envs``: the runs side by side (each a
    realtime run of 2.5 s that mostly waits), every pty read until its child closes it."""
    children = []  # (pid, fd)
    for i, env in enumerate(envs):
        pid, fd = pty.fork()
        if pid == 0:  # the child: phd on the pty
            os.chdir(REPO)
            os.execve(sys.executable, [sys.executable, "-m", "passive_haptics.cli", "launch", "demo", "duration=2.5",
                                       "--run-dir", str(tmp_path / f"run{i}")],
                      {**{k: v for k, v in os.environ.items() if k not in ("NO_COLOR", "TERM")}, **env})
        children.append((pid, fd))
    out = {fd: b"" for _, fd in children}
    open_fds = set(out)
    end = time.monotonic() + 90
    try:
        while open_fds and time.monotonic() < end:
            for fd in select.select(list(open_fds), [], [], 1.0)[0]:
                try:
                    chunk = os.read(fd, 65536)
                except OSError:  # the child closed the pty
                    chunk = b""
                if chunk:
                    out[fd] += chunk
                else:
                    open_fds.discard(fd)
    finally:
        for pid, fd in children:
            done, status = os.waitpid(pid, os.WNOHANG)
            if not done:
                os.kill(pid, 9)
                os.waitpid(pid, 0)
            os.close(fd)
    for _, fd in children:
        assert b"[launch] stopped" in out[fd], out[fd][-2000:]
    return [out[fd] for _, fd in children]


@pytest.mark.process
def test_the_live_console_on_a_terminal_honours_no_color_and_term_dumb(tmp_path):
    coloured, plain, dumb = _console_outputs(tmp_path, [{"TERM": "xterm"}, {"TERM": "xterm", "NO_COLOR": "1"},
                                                        {"TERM": "dumb"}])
    assert SGR_COLOUR.search(coloured) and b"F\x1b[J" in coloured  # coloured states, redrawn lines
    assert b"running" in plain and b"F\x1b[J" in plain and not SGR_COLOUR.search(plain)
    assert b"\x1b" not in dumb and b"[launch] graph started" in dumb


def test_topic_pub_and_info_refuse_bad_numbers_before_looking_for_a_graph(tmp_path, capsys):
    assert main(["topic", "pub", "js", "JointState", "--rate", "-1", "--runs", str(tmp_path)]) == 2
    assert "--rate -1: must be a finite number ≥ 0" in capsys.readouterr().err
    assert main(["topic", "info", "js", "--duration", "inf", "--runs", str(tmp_path)]) == 2
    assert "--duration inf" in capsys.readouterr().err
    assert main(["topic", "info", "js", "--runs", str(tmp_path)]) == 2
    assert "no running graph" in capsys.readouterr().err


def test_completion_offers_experiments_launch_arguments_and_running_topics(tmp_path, capsys):
    import json

    assert main(["completion", "--list", "experiments"]) == 0
    assert "virtual_wall" in capsys.readouterr().out.split()
    assert main(["completion", "--list", "launch-args", "virtual_wall"]) == 0
    offered = capsys.readouterr().out.split()
    assert {"stiffness=", "strategy=", "strategy=projection", "clock=lockstep"} <= set(offered)
    run = tmp_path / "runs" / "g"
    run.mkdir(parents=True)
    (run / "graph.json").write_text(json.dumps({  # a running graph: this process as its launcher
        "name": "g", "run_dir": str(run), "launcher_pid": os.getpid(), "state": "running", "nodes": [],
        "topics": {"joint_state": {"type": "JointState", "endpoint": "ipc://x", "publisher": "d", "subscribers": []}}}))
    assert main(["completion", "--list", "topics", str(run)]) == 0
    assert capsys.readouterr().out.split() == ["joint_state"]

    if shutil.which("bash") is None:
        pytest.skip("no bash to run the completion with")
    assert main(["completion", "bash"]) == 0
    script = capsys.readouterr().out
    env = {**os.environ, "PATH": os.path.dirname(sys.executable) + os.pathsep + os.environ.get("PATH", "")}

    def complete(*words):
        r = subprocess.run(["bash", "-c", f'source /dev/stdin; COMP_WORDS=({" ".join(words)}); COMP_CWORD={len(words) - 1}; '
                                          f'_shtab_phd; echo "${{COMPREPLY[@]}}"'],
                           input=script, capture_output=True, text=True, timeout=60, env=env, cwd=str(tmp_path))
        assert r.returncode == 0, r.stderr
        return r.stdout.split()

    assert complete("phd", "launch", "virtual_w") == ["virtual_wall"]
    assert complete("phd", "launch", "virtual_wall", "seed=3", "strat") == ["strategy=", "strategy=nearest_reference",
                                                                            "strategy=projection"]


def test_completion_of_a_command_line_from_the_parser_for_fish(capsys):
    """fish (shtab writes no script for it): every candidate from ``phd completion --list line TEXT``."""
    from passive_haptics.cli.main import FILES, line_candidates

    def words(text):
        return [c.split("\t")[0] for c in line_candidates(text)]

    assert words("phd la") == ["launch"] and "\t" in line_candidates("phd la")[0]  # with its help for fish
    assert {"virtual_wall", FILES} <= set(words("phd launch virt"))
    assert words("phd launch virtual_wall seed=3 strat") == ["strategy=", "strategy=nearest_reference",
                                                            "strategy=projection"]
    assert words("phd launch --run-dir runs/x virtual_wall --inproc strat")[0] == "strategy="  # options skipped
    assert words("phd log export x.mcap --format ") == ["csv", "json-mcap", "foxglove", "rosbag2"]
    assert words("phd log export x.mcap --fo") == ["--format"]
    assert words("phd launch virtual_wall --run-dir ") == [FILES] and words("phd log info ") == [FILES]
    assert words("phd log ")[:2] == ["info", "export"] and words("phd completion f") == ["fish"]
    assert main(["completion", "fish"]) == 0
    script = capsys.readouterr().out
    assert "complete -c phd" in script and "phd completion --list line (commandline -cp)" in script
    if shutil.which("fish") is None:
        pytest.skip("no fish to run the completion with")
    env = dict(os.environ, PATH=os.path.dirname(sys.executable) + os.pathsep + os.environ.get("PATH", ""))
    r = subprocess.run(["fish", "--no-config", "-c", "source; complete -C 'phd launch virtual_wall stra'"],
                       input=script, capture_output=True, text=True, timeout=60, env=env, cwd=REPO)  # source: stdin
    assert r.returncode == 0 and r.stdout.split() == ["strategy=", "strategy=nearest_reference",
                                                      "strategy=projection"], r.stdout + r.stderr
