"""Tap: writes every message of the graph as one JSON line to a file in the run directory.

A plain-text recorder for debugging and tests (the MCAP logger is the record of
an experiment). ``topics`` limits what it takes; empty takes every topic.
"""

from __future__ import annotations

import json
import os

from passive_haptics.graph.node import STATUS_TOPIC, Node, NodeParams, param


class Tap(Node):
    description = "Writes every received message as a JSON line: {\"topic\": ..., \"msg\": {...}}."
    subscribes_all = True

    class Params(NodeParams):
        file: str = param("tap.jsonl", doc="output file, relative to the run directory")
        topics: list[str] = param([], doc="topics to take (empty: all)")
        include_status: bool = param(False, doc="also write node_status heartbeats")

    params: Params

    def wants_topic(self, topic: str) -> bool:
        if topic == STATUS_TOPIC:
            return self.params.include_status
        return not self.params.topics or topic in self.params.topics

    def setup(self) -> None:
        self.fh = open(os.path.join(self.run_dir, self.params.file), "a", buffering=1)

    def on_message(self, topic: str, msg: dict) -> None:
        self.fh.write(json.dumps({"topic": topic, "msg": msg}) + "\n")

    def teardown(self) -> None:
        self.fh.close()


NODE = Tap
