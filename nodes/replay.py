"""Replay: publishes a recorded MCAP log back into a graph.

Its ports are the log's topics (``topics`` picks some; ``node_status`` is never
replayed), with the log's message types, so a graph can take them as if the
device were there: re-run a new planner on recorded sensor data, look at a run
with ``phd topic echo``, record it again. Timing: the recorded publication
stamps, scaled by ``rate`` (2.0 plays twice as fast; 0 as fast as the node can
publish), from ``start_s`` into the log, for ``duration_s``, once or on a
``loop``. Every message gets a fresh header (stamp, seq) from this publisher;
its ``source_stamp_ns`` is mapped to the fresh stamp of the replayed message it
came from, so the chain of source stamps (and the planner's pairing of a
contact with its state, and its staleness checks) holds in the replay too.
"""

from __future__ import annotations

import os
import time
from functools import lru_cache

from passive_haptics.graph.node import STATUS_TOPIC, Node, NodeParams, ParameterError, Pub, param
from passive_haptics.messages import HEADER, lookup

_HEADER = {f.name for f in HEADER}


@lru_cache(maxsize=8)
def _log_topics(path: str, mtime: float) -> dict:
    from passive_haptics.records.mcaplog import LogFileError, LogReader

    try:
        return LogReader(path).topics()
    except LogFileError as exc:
        raise ParameterError("file", str(exc)) from None


class Replay(Node):
    description = "Publishes a recorded MCAP log back into the graph at recorded timing (rate, start, duration, loop)."

    class Params(NodeParams):
        file: str = param("", doc="the MCAP log to play (e.g. runs/<run>/log.mcap)")
        topics: list[str] = param([], doc="topics to play (empty: every topic of the log but node_status)")
        rate: float = param(1.0, doc="speed factor on the recorded timing (0: as fast as possible)", minimum=0.0)
        start_s: float = param(0.0, unit="s", doc="start this far into the log", minimum=0.0)
        duration_s: float = param(0.0, unit="s", doc="play this much of the log (0: to the end)", minimum=0.0)
        loop: bool = param(False, doc="start again at the end")
        burst: int = param(200, doc="with rate 0: messages per loop pass (the rest of the graph must keep up)", minimum=1)

    params: Params

    @staticmethod
    def log_path(p: Params) -> str:
        """The ``file`` parameter; a relative path is relative to where ``phd launch`` was run."""
        return os.path.join(os.environ.get("PHD_LAUNCH_CWD", os.getcwd()), p.file)

    @classmethod
    def ports_for(cls, p: Params) -> tuple[dict, dict]:
        if not p.file:
            raise ParameterError("file", "the log to replay is required")
        path = cls.log_path(p)
        if not os.path.isfile(path):
            raise ParameterError("file", f"no such file {path}")
        topics = _log_topics(os.path.abspath(path), os.path.getmtime(path))
        wanted = list(p.topics) or [t for t in topics if t != STATUS_TOPIC]
        for t in wanted:
            if t not in topics:
                raise ParameterError("topics", f"{t!r} is not in {p.file} (topics: {', '.join(sorted(topics))})")
            if t == STATUS_TOPIC:
                raise ParameterError("topics", "node_status is not replayed (every node publishes its own)")
        return {t: Pub(lookup(topics[t]), f"replayed from {os.path.basename(p.file)}") for t in wanted}, {}

    def setup(self) -> None:
        from passive_haptics.records.mcaplog import LogReader

        p = self.params
        rows = [(m["stamp_ns"], topic, m) for topic, _, m in LogReader(self.log_path(p)).messages(list(self.publishes))]
        rows.sort(key=lambda r: r[0])  # recorded publication order, across publishers
        if rows:
            t0 = rows[0][0] + int(p.start_s * 1e9)
            t1 = t0 + int(p.duration_s * 1e9) if p.duration_s else None
            rows = [r for r in rows if r[0] >= t0 and (t1 is None or r[0] < t1)]
        if not rows:
            self.warn(f"nothing to replay in {self.log_path(p)} for start_s={p.start_s}, duration_s={p.duration_s}")
        self.rows = rows
        self.i = 0
        self.stamp_map: dict[int, int] = {}
        self.plays = 0

    def on_start(self) -> None:
        self.begin()
        self.add_timer(0.001, self.tick, precise=True)

    def begin(self) -> None:
        self.i = 0
        self.stamp_map.clear()
        self.t_log0 = self.rows[0][0] if self.rows else 0
        self.t_wall0 = time.monotonic_ns()
        self.plays += 1

    def tick(self) -> None:
        p = self.params
        n = len(self.rows)
        if self.i >= n:
            if p.loop and n:
                self.count("loops")
                self.begin()
            else:
                self.request_stop()  # mark the node required to end the graph with the log
                return
        now = time.monotonic_ns()
        budget = p.burst if p.rate == 0 else n
        while self.i < n and budget:
            stamp, topic, msg = self.rows[self.i]
            if p.rate and self.t_wall0 + (stamp - self.t_log0) / p.rate > now:
                break
            body = {k: v for k, v in msg.items() if k not in _HEADER}
            src = msg["source_stamp_ns"]
            out = self.publish(topic, body, source_stamp_ns=self.stamp_map.get(src) if src != stamp else None)
            self.stamp_map[stamp] = out["stamp_ns"]
            self.i += 1
            budget -= 1


NODE = Replay
