"""Logger: records every topic of the graph into an MCAP file in the run directory.

One channel per topic (message encoding ``msgpack``, a JSON Schema per message
type). Frames are recorded as received, never decoded and packed again: a
cheap framing check (a msgpack map with the topic's type name and integer
``seq`` and ``stamp_ns``; ``records.mcaplog.frame_header``) gives the MCAP
record its ``sequence`` = ``seq`` and its times; a frame that fails it is
counted (``bad_frames``), not written. Both times are on one clock, the
epoch, and where they lie is the graph clock's (``Clock.timeline``): realtime,
``log_time`` = receipt (``time.monotonic_ns()`` + the offset in the ``clock``
metadata) and ``publish_time`` = ``stamp_ns`` + the same offset; lockstep,
both = the run's start + the experiment's time, counted in the device's
samples on ``sample_topic``, recorded or not (a graph without it: receipt times; the ``clock`` metadata
says which). The run's ``graph.json`` and launch files are attached
and its name and arguments stored as metadata when the graph starts.

Nothing is lost silently: the queues toward the logger hold ``buffer_s`` of
traffic (the launcher sizes every publisher's send queue and the logger's
receive queue from it); a seq gap of a publisher's topic is counted in
``node_status`` (``lost``, ``lost:<topic>``), and written into the log as a
``log_drops`` metadata record (which topic, how many, from when to when). The
chunk in progress is written out every ``flush_period_s``, by a writer thread
(``writer_thread``) so that compression and file I/O never hold up receiving;
a killed logger loses at most that much; a clean stop writes the summary.
See ``docs/records.md``.
"""

from __future__ import annotations

import glob
import json
import os
import time

import msgpack

from passive_haptics.records.mcaplog import DROPS_RECORD, LogWriter, frame_header, type_key
from passive_haptics.graph.bus import buffer_hwm
from passive_haptics.graph.node import STATUS_TOPIC, Node, NodeParams, ParameterError, param
from passive_haptics.messages import lookup

BACKLOG_FRAMES = 1000  # a batch this long (Subscriber.recv_pending's limit) is a backlog: drained without a pause


class Logger(Node):
    description = "Records every topic (or a selection) into an MCAP file, flushed every flush_period_s."
    subscribes_all = True
    records_raw = True
    output_params = ("file",)  # files in the run directory only this node may write (the launch checks)
    drain_on_stop_s = 2.0  # write out the backlog of a busy moment before closing

    class Params(NodeParams):
        file: str = param("log.mcap", doc="output file, relative to the run directory")
        topics: list[str] = param([], doc="topics to record (empty: all)")
        exclude: list[str] = param([], doc="topics not to record")
        flush_period_s: float = param(0.1, unit="s", doc="write the chunk in progress out at least this often",
                                      minimum=0.001, maximum=10.0)
        include_status: bool = param(True, doc="also record node_status heartbeats")
        buffer_s: float = param(20.0, unit="s", doc="seconds of traffic the queues toward the logger hold: a logger "
                                "stalled this long loses nothing", minimum=0.001, maximum=600.0)
        buffer_rate_hz: float = param(5000.0, unit="msg/s", doc="one publisher's message rate the buffer is sized for",
                                      minimum=1.0, maximum=1e6)
        writer_thread: bool = param(True, doc="compress and write chunks in a thread of their own")
        compression: str = param("zstd", doc="chunk compression", choices=("zstd", "lz4", "none"))
        batch_period_s: float = param(0.005, unit="s", doc="take frames off the socket at most this often while no "
                                      "backlog waits (one wake-up per period, not per message; log times are "
                                      "receipt times of the batch, this late at most; 0: every message)",
                                      minimum=0.0, maximum=0.1)
        sample_topic: str = param("joint_state", doc="the device's samples: on the lockstep clock the log's time "
                                  "counts them (one period each)")

    params: Params

    @classmethod
    def check_params(cls, p: Params) -> None:
        norm = os.path.normpath(p.file)
        if not p.file or os.path.isabs(p.file) or norm.startswith(".."):
            raise ParameterError("file", f"expected a path inside the run directory, got {p.file!r}")

    @classmethod
    def queue_hwm(cls, p) -> int:
        """The high-water mark of the queues toward this logger (the launcher applies it to every node)."""
        return buffer_hwm(p.buffer_s, p.buffer_rate_hz)

    def wants_topic(self, topic: str) -> bool:
        p = self.params
        if topic in p.exclude:
            return False
        if topic == STATUS_TOPIC:
            return p.include_status
        return not p.topics or topic in p.topics

    def setup(self) -> None:
        p = self.params
        path = os.path.join(self.run_dir, p.file)
        os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
        self.path = path
        self.writer = LogWriter(path, compression=p.compression, background=p.writer_thread)
        # frame -> [channel id, type bytes, topic, next seq, last stamp, last log time] or None (not recorded);
        # channels for every recorded topic up front: a topic that never carried a message still shows
        self.routes: dict[bytes, list | None] = {}
        for topic, type_name in sorted(self.config.all_topics.items()):
            frame = topic.encode() + b"\0"
            if self.wants_topic(topic):
                cid = self.writer.add_channel(topic, lookup(type_name))
                self.routes[frame] = [cid, type_key(type_name), topic, None, 0, 0]
            else:
                self.routes[frame] = None
        self.status_seq: dict[str, list] = {}  # node_status: one seq per publishing node
        self.status_frame = STATUS_TOPIC.encode() + b"\0"
        self.pending_drops: dict[tuple, dict] = {}  # (topic, publishing node on node_status) -> this flush period's losses
        self.timeline = self.clock.timeline(self.writer.clock_offset_ns, self.writer.now_ns())
        sample_type = self.config.all_topics.get(p.sample_topic)
        self.sample_frame = p.sample_topic.encode() + b"\0" if sample_type and self.timeline.counts_samples else None
        self.sample_type = type_key(sample_type) if sample_type else b""
        # no samples to count (a graph without sample_topic): receipt times, and the metadata says so
        counted = self.sample_frame is not None or not self.timeline.counts_samples
        self.writer.add_clock_metadata("the logger", self.timeline if counted else None, p.sample_topic)
        self.add_timer(p.flush_period_s, self.flush, gated=False)
        # on simulated time nothing gathers (Node.let_gather): no pause to compute per batch
        self.batch_ns = 0 if self.clock.simulated else int(p.batch_period_s * 1e9)
        for name in ("written", "lost", "bad_frames"):
            self.counters[name] = 0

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

    def on_raw(self, frames: list) -> None:
        now_ns = time.monotonic_ns()
        log_ns = now_ns + self.writer.clock_offset_ns  # one receipt time for the batch: taken off the socket together
        routes, status_frame = self.routes, self.status_frame
        sample_frame, timeline = self.sample_frame, self.timeline
        offset = self.writer.clock_offset_ns
        rows = []  # as LogWriter.write_rows takes them
        add = rows.append
        size = 0
        for frame, payload in frames:
            route = routes.get(frame, False)
            if route is None:
                if frame == sample_frame:  # not recorded, yet the samples are the log's clock
                    head = frame_header(payload, self.sample_type)
                    if head is not None:
                        timeline.sample(head[1])
                continue  # a topic this logger does not record
            if route is False:
                self.counters["dropped"] += 1  # a frame of no topic of the graph
                continue
            head = frame_header(payload, route[1])
            if head is None:
                self.bad_frame(route[2])
                continue
            seq, stamp = head
            state = self.publisher_state(payload, route) if frame == status_frame else route
            expected = state[3]
            if frame == sample_frame:
                timeline.sample(stamp)
            if expected is not None and seq != expected:
                if seq > expected:
                    self.lost(route[2], state, seq, stamp, log_ns)
                else:
                    self.count("seq_restarts")  # a respawned publisher counts from 0 again
            state[3], state[4], state[5] = seq + 1, stamp, log_ns
            # realtime: receipt and stamp on the epoch clock; lockstep: the timeline places them below
            add((route[0], seq & 0xFFFFFFFF, log_ns, stamp + offset, payload))
            size += len(payload)
        self.counters["received"] += len(rows)
        if sample_frame is not None:
            rows = self.placed(timeline.place([(r[3] - offset, r) for r in rows], now_ns))
            size = sum(len(r[4]) for r in rows)
        if rows:
            self.writer.write_rows(rows, size)
            self.counters["written"] += len(rows)
        if self.batch_ns and len(frames) < BACKLOG_FRAMES and self.state == "running":
            # no backlog: let the next period's frames gather before the next wake-up (a logger has no
            # deadline; it costs per wake-up far more than per message)
            self.let_gather((now_ns + self.batch_ns - time.monotonic_ns()) / 1e9)

    @staticmethod
    def placed(placed: list) -> list:
        return [(r[0], r[1], log_t, pub_t, r[4]) for log_t, pub_t, (_, r) in placed]

    def publisher_state(self, payload: bytes, route: list) -> list:
        """node_status has a publisher per node, each with its own seq (a few messages a second: decoded)."""
        try:
            node = msgpack.unpackb(payload).get("node", "")
        except Exception:
            node = ""
        state = self.status_seq.get(node)
        if state is None:
            state = self.status_seq[node] = [None, None, node, None, 0, 0]  # [2]: the publishing node
        return state

    def bad_frame(self, topic: str) -> None:
        self.counters["bad_frames"] += 1
        self.count("bad_frames:" + topic)
        self.warn(f"frames on '{topic}' fail the framing check (not msgpack maps of the topic's type with a header)",
                  key="frames:" + topic)

    def lost(self, topic: str, state: list, seq: int, stamp: int, log_ns: int) -> None:
        """A seq gap: messages the publisher sent that never came (a queue toward the logger overflowed)."""
        n = seq - state[3]
        self.counters["lost"] += n
        self.count("lost:" + topic, n)
        publisher = state[2] if topic == STATUS_TOPIC else ""
        d = self.pending_drops.get((topic, publisher))
        if d is None:
            d = self.pending_drops[(topic, publisher)] = {
                "topic": topic, "publisher": publisher, "lost": 0, "gaps": 0, "first_lost_seq": state[3],
                "from_stamp_ns": state[4], "from_log_time_ns": state[5]}
        d["lost"] += n
        d["gaps"] += 1
        d["last_lost_seq"] = seq - 1
        d["to_stamp_ns"], d["to_log_time_ns"] = stamp, log_ns
        self.warn(f"lost {n} message(s) on '{topic}' (seq {state[3]}..{seq - 1}); counted and recorded in the log",
                  key="lost:" + topic)

    def write_drops(self) -> None:
        for d in self.pending_drops.values():
            self.writer.add_metadata(DROPS_RECORD, {k: str(v) for k, v in d.items()})
        self.pending_drops.clear()

    def flush(self) -> None:
        self.write_drops()
        self.writer.flush()

    def teardown(self) -> None:
        writer = getattr(self, "writer", None)
        if writer is not None:
            rest = self.placed(self.timeline.finish())
            if rest:
                writer.write_rows(rest, sum(len(r[4]) for r in rest))
                self.counters["written"] += len(rest)
            self.write_drops()
            c = self.counters
            writer.add_metadata("log_counts", {
                "written": c["written"], "lost": c["lost"], "bad_frames": c["bad_frames"],
                "lost_by_topic": {k[5:]: v for k, v in c.items() if k.startswith("lost:")},
                "bad_frames_by_topic": {k[11:]: v for k, v in c.items() if k.startswith("bad_frames:")},
            })
            writer.close()
            self.info = f"{writer.written} messages in {self.path}" + (f"; LOST {c['lost']} (seq gaps)" if c["lost"] else "")


NODE = Logger
