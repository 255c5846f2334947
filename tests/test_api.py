"""passive_haptics.api: docs/api.md's code runs as it stands; a live graph stopped by Ctrl-C leaves no node behind;
a description built in code is checked as a file is."""

import os
import re
import signal
import sys
import threading
import time

import pytest

from graphutil import REPO, pid_alive
from passive_haptics import api

DOC = os.path.join(REPO, "docs", "api.md")


def code_blocks(path: str) -> list[str]:
    return re.findall(r"```python\n(.*?)```", open(path).read(), flags=re.S)


@pytest.mark.process
@pytest.mark.timeout(600)
def test_the_docs_walk_through_runs(tmp_path, monkeypatch):
    blocks = code_blocks(DOC)
    assert len(blocks) >= 8
    monkeypatch.chdir(tmp_path)
    scope: dict = {}
    for i, block in enumerate(blocks):
        try:
            exec(compile(block, f"docs/api.md block {i}", "exec"), scope)
        except Exception as exc:
            raise AssertionError(f"docs/api.md block {i} fails: {type(exc).__name__}: {exc}\n{block}") from exc
    assert os.path.getsize(tmp_path / "runs" / "theta1.png") > 0
    assert (tmp_path / "runs" / "wall-inproc" / "report.json").is_file()


def test_a_built_description_is_checked_as_a_file_and_names_its_key():
    with pytest.raises(api.LaunchError) as info:
        api.LaunchDescription.build("mine", [api.node("wall", name="w"), api.node("wall", name="w")])
    assert info.value.file == "<mine>" and "w" in str(info.value)
    with pytest.raises(api.LaunchError) as info:
        api.LaunchDescription.build("mine", [api.node("wall")], clock="sundial")
    assert (info.value.file, info.value.key) == ("<mine>", "launch.clock")
    desc = api.LaunchDescription.build("mine", [api.node("wall", params={"update_rate_hz": 50.0}, remap={"scene": "world"})])
    assert desc.nodes[0].params["update_rate_hz"] == 50.0 and desc.nodes[0].publishes["scene"]["topic"] == "world"
    assert desc.files == [] and desc.built


def test_a_node_class_must_be_its_modules_node():
    from passive_haptics.graph.node import Node

    class Stray(Node):
        pass

    with pytest.raises(TypeError, match="NODE"):
        api.node(Stray)


def test_a_run_directory_that_holds_a_run_is_refused(tmp_path):
    (tmp_path / "graph.json").write_text("{}")
    desc = api.LaunchDescription.load("virtual_wall", clock="lockstep")
    with pytest.raises(api.RunDirError, match="already holds a run"):
        api.run(desc, "inproc", str(tmp_path))


@pytest.mark.process
@pytest.mark.timeout(300)
def test_ctrl_c_while_waiting_stops_the_live_graph_and_leaves_no_node(tmp_path):
    graph = api.start(api.LaunchDescription.load("virtual_wall", sim_duration=60.0), run_dir=str(tmp_path / "run"))
    pids = [n["pid"] for n in graph.client.manifest["nodes"]]
    assert pids and all(pid_alive(p) for p in pids)

    main = threading.main_thread().ident

    def interrupt() -> None:  # once the main thread waits in wait(): Ctrl-C, as a notebook's interrupt
        assert graph.echo("joint_state", count=1)
        for _ in range(6000):
            frame = sys._current_frames().get(main)
            names = set()
            while frame is not None:
                names.add(frame.f_code.co_name)
                frame = frame.f_back
            if "wait" in names and "test_ctrl_c_while_waiting_stops_the_live_graph_and_leaves_no_node" in names:
                break
            time.sleep(0.01)
        os.kill(os.getpid(), signal.SIGINT)

    threading.Thread(target=interrupt, daemon=True).start()
    with pytest.raises(KeyboardInterrupt):
        graph.wait()
    assert not graph.running
    assert not [p for p in pids if pid_alive(p)]
    result = api.RunResult(graph.run_dir, 1)
    assert result.graph["state"] == "stopped" and "interrupted" in result.stop_reason
