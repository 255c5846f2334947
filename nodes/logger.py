"""Logger: records every topic of the graph into an MCAP file in the run directory.

One channel per topic (message encoding ``msgpack``, a JSON Schema per message
type), ``log_time`` = receipt time (``time.monotonic_ns()``), ``publish_time``
= ``stamp_ns``, ``sequence`` = ``seq``. The run's ``graph.json`` and launch
files are attached and its name and arguments stored as metadata when the
graph starts. The chunk in progress is written out every ``flush_period_s``,
so a killed logger loses at most that much; a clean stop writes the summary.
See ``docs/records.md``.
"""

from __future__ import annotations

import glob
import json
import os
import socket
import time

from passive_haptics.records.mcaplog import LogWriter
from passive_haptics.graph.node import STATUS_TOPIC, Node, NodeParams, ParameterError, param
from passive_haptics.messages import lookup


class Logger(Node):
    description = "Records every topic (or a selection) into an MCAP file, flushed every flush_period_s."
    subscribes_all = True
    drain_on_stop_s = 2.0  # write out the backlog of a busy moment before closing

    class Params(NodeParams):
        file: str = param("log.mcap", doc="output file, relative to the run directory")
        topics: list[str] = param([], doc="topics to record (empty: all)")
        exclude: list[str] = param([], doc="topics not to record")
        flush_period_s: float = param(0.1, unit="s", doc="write the chunk in progress out at least this often",
                                      minimum=0.001, maximum=10.0)
        include_status: bool = param(True, doc="also record node_status heartbeats")

    params: Params

    @classmethod
    def check_params(cls, p: Params) -> None:
        norm = os.path.normpath(p.file)
        if not p.file or os.path.isabs(p.file) or norm.startswith(".."):
            raise ParameterError("file", f"expected a path inside the run directory, got {p.file!r}")

    def wants_topic(self, topic: str) -> bool:
        p = self.params
        if topic in p.exclude:
            return False
        if topic == STATUS_TOPIC:
            return p.include_status
        return not p.topics or topic in p.topics

    def setup(self) -> None:
        path = os.path.join(self.run_dir, self.params.file)
        os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
        self.path = path
        self.writer = LogWriter(path)
        # channels for every recorded topic up front: a topic that never carried a message still shows
        for topic, type_name in sorted(self.config.all_topics.items()):
            if self.wants_topic(topic):
                self.writer.add_channel(topic, lookup(type_name))
        self.writer.add_metadata("clock", {
            "log_time": "time.monotonic_ns() of the logger at receipt",
            "publish_time": "stamp_ns of the message (time.monotonic_ns() of the publishing host)",
            "monotonic_ns": time.monotonic_ns(), "wall_time_ns": time.time_ns(), "host": socket.gethostname(),
        })
        self.add_timer(self.params.flush_period_s, self.flush, gated=False)
        self.counters["written"] = 0

    def on_start(self) -> None:
        manifest_path = os.path.join(self.run_dir, "graph.json")
        manifest = {}
        try:
            with open(manifest_path, "rb") as fh:
                data = fh.read()
            self.writer.attach("graph.json", data, "application/json")
            manifest = json.loads(data)
        except (OSError, ValueError) as exc:
            self.warn(f"no graph.json to attach: {exc}")
        for path in sorted(glob.glob(os.path.join(self.run_dir, "config", "*.toml"))):
            with open(path, "rb") as fh:
                self.writer.attach("config/" + os.path.basename(path), fh.read(), "application/toml")
        self.writer.add_metadata("run", {
            "name": manifest.get("name", ""), "launch_file": manifest.get("launch_file", ""),
            "description": manifest.get("description", ""), "args": manifest.get("args", {}),
            "duration_s": manifest.get("duration_s", 0), "run_dir": self.run_dir,
            "logger": self.name, "logger_params": self.params.as_dict(),
        })

    def on_message(self, topic: str, msg: dict) -> None:
        self.writer.write(topic, msg)
        self.counters["written"] += 1

    def flush(self) -> None:
        self.writer.flush()

    def teardown(self) -> None:
        writer = getattr(self, "writer", None)
        if writer is not None:
            writer.close()
            self.info = f"{writer.written} messages in {self.path}"


NODE = Logger
