"""The live view of a graph on tcp with CURVE: the bridge reads the sampled feed as a CURVE client like every
other socket of the graph (a lab's multi-host graph with viz=foxglove), so the viewer gets the arm's states."""

from __future__ import annotations

import os
import time

import pytest

from graphutil import REPO, Graph, write
from passive_haptics.graph.auth import create_keypair

pytest.importorskip("websockets.sync.client")
pytest.importorskip("foxglove")
from test_foxglove_process import free_port, read_live  # noqa: E402

pytestmark = pytest.mark.process

GRAPH = """
[launch]
name = "viz_curve"
curve_key = "keys/g.key_secret"

[[node]]
name = "source"
module = "signal_source"
params = {{ rate_hz = 200.0, joints = 2 }}

[args.port]   # the WebSocket's
default = 0

[[include]]
file = "{viz}"
args = {{ viz_port = "${{port}}" }}
"""


def test_a_curve_graph_on_tcp_shows_its_states_live(tmp_path):
    create_keypair(str(tmp_path / "keys"), "g")
    launch = write(str(tmp_path / "viz_curve.toml"), GRAPH.format(viz=os.path.join(REPO, "launch", "viz", "foxglove.toml")))
    port = free_port()
    with Graph(launch, str(tmp_path / "run"), f"port={port}", transport="tcp") as g:
        channels, got, _ = read_live(port, {"joint_state", "/joint_states"}, time.monotonic() + 30)
        manifest = g.wait_running()
        g.interrupt()
    assert manifest["curve"]["on"]
    assert len(got.get("joint_state", ())) >= 5 and len(got.get("/joint_states", ())) >= 5, {t: len(v) for t, v in got.items()}
    source = next(n for n in manifest["nodes"] if n["name"] == "source")
    assert source["sample_endpoint"].startswith("tcp://127.0.0.1:")
