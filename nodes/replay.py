"""Replay: publishes a recorded MCAP log back into a graph.

Its ports are the log's topics (``topics`` picks some; ``node_status`` is never
replayed), with the log's message types, so a graph can take them as if the
device were there: re-run a new planner on recorded sensor data, look at a run
with ``phd topic echo``, record it again. Timing: the log's publish times
(the experiment's time in a lockstep log, the stamps in a realtime one), scaled by ``rate`` (2.0 plays twice as fast; 0 as fast as the node can
publish), from ``start_s`` into the log, for ``duration_s``, once or on a
``loop``. Every message gets a fresh header (stamp, seq) from this publisher;
its ``source_stamp_ns`` is mapped to the fresh stamp of the replayed message it
came from, so the chain of source stamps (and the planner's pairing of a
contact with its state, and its staleness checks) holds in the replay too.
The ports are the recorded topics; a launch file's ``remap`` (``phd replay
--remap old:=new``) publishes one under another name.

Paced (``answer`` names the port whose message answers a state, e.g.
``brake_drive``): the replay is a device of the graph's clock
(``Node.clock.pacer``) instead of following the recorded timing (``rate`` and
``burst`` do not apply): on the realtime clock a tick every 1/rate_hz, on the
lockstep clock a tick when the previous one was answered. Each tick publishes the
next message of ``paced_topic`` (``joint_state``) with the messages recorded
after it up to the next one (its ``device_truth``, ``events``), then waits for
(lockstep) the answer whose ``source_stamp_ns`` is that state's fresh stamp, however
late (without it only once its publisher is gone, counted ``lockstep_timeouts``),
as a lockstep device waits for the drive computed from its sample. So every recorded state
reaches the chain, one at a time, and two re-plans of one log are identical.
Counters: ``states_released``, ``states_answered``, ``unmatched_answers``.
"""

from __future__ import annotations

import os
import time
from functools import lru_cache

from passive_haptics.graph.bus import pack_body
from passive_haptics.graph.node import STATUS_TOPIC, Node, NodeParams, ParameterError, Pub, Sub, param
from passive_haptics.messages import BrakeCommand, BrakeDrive, lookup

ANSWERS = {"brake_drive": BrakeDrive, "brake_command": BrakeCommand}  # answer port -> its type


@lru_cache(maxsize=8)
def _log_topics(path: str, mtime: float) -> dict:
    from passive_haptics.records.mcaplog import LogFileError, LogReader

    try:
        return LogReader(path).topics()
    except LogFileError as exc:
        raise ParameterError("file", str(exc)) from None


class Replay(Node):
    description = "Publishes a recorded MCAP log back into the graph at recorded timing (rate, start, duration, loop)."
    in_process = False  # paced on the wall clock
    composable = False
    separate_because = "it sends recorded bodies packed once (publish_packed): no checked map to hand over"

    class Params(NodeParams):
        file: str = param("", doc="the MCAP log to play (e.g. runs/<run>/log.mcap); a relative path is relative to the "
                          "launch file that sets it", path=True)
        topics: list[str] = param([], doc="topics to play (empty: every topic of the log but node_status)")
        rate: float = param(1.0, doc="speed factor on the recorded timing (0: as fast as possible)", minimum=0.0)
        start_s: float = param(0.0, unit="s", doc="start this far into the log", minimum=0.0)
        duration_s: float = param(0.0, unit="s", doc="play this much of the log (0: to the end)", minimum=0.0)
        loop: bool = param(False, doc="start again at the end")
        burst: int = param(1000, doc="with rate 0: messages per loop pass (the rest of the graph must keep up)", minimum=1)
        answer: str = param("", doc="lockstep clock: the port whose message (source stamp = a replayed state's stamp) "
                            "answers a state, the next one released then ('': not paced by answers)", choices=("", *ANSWERS))
        paced_topic: str = param("joint_state", doc="lockstep clock: the recorded topic released one message per tick")

    params: Params

    @classmethod
    def ports_for(cls, p: Params) -> tuple[dict, dict]:
        if not p.file:
            raise ParameterError("file", "the log to replay is required")
        path = p.file  # resolved (Node.params_of)
        if not os.path.isfile(path):
            raise ParameterError("file", f"no such file {path}")
        topics = _log_topics(os.path.abspath(path), os.path.getmtime(path))
        wanted = list(p.topics) or [t for t in topics if t != STATUS_TOPIC]
        for t in wanted:
            if t not in topics:
                raise ParameterError("topics", f"{t!r} is not in {p.file} (topics: {', '.join(sorted(topics))})")
            if t == STATUS_TOPIC:
                raise ParameterError("topics", "node_status is not replayed (every node publishes its own)")
        if p.answer and p.paced_topic not in wanted:
            raise ParameterError("paced_topic", f"{p.paced_topic!r} is not among the replayed topics ({', '.join(wanted)})")
        subs = {p.answer: Sub(ANSWERS[p.answer], "the chain's answer to a replayed state (lockstep)", latest=False)} if p.answer else {}
        return {t: Pub(lookup(topics[t]), f"replayed from {os.path.basename(p.file)}") for t in wanted}, subs

    def publisher_options(self) -> dict:
        # rate 0: as fast as the graph takes it, not faster. A full queue toward a subscriber (the logger of
        # --record) makes the next send wait rather than drop, and a short queue (1,000 messages) is all that
        # is left on this side when the replay ends: the rest is in the subscribers' queues, which outlive it
        return {"hwm": 1000, "nodrop": True} if self.params.rate == 0 and not self.params.answer else {}

    def setup(self) -> None:
        from passive_haptics.records.mcaplog import LogReader

        p = self.params
        # (stamp, topic, body packed once, source stamp): read and checked here, so that publishing one is a
        # fresh header on bytes (graph.bus.pack_body), no encode and no check per message
        timed = [(pub, m["stamp_ns"], topic, pack_body(self.publishes[topic].type, m), m["source_stamp_ns"])
                 for topic, _, pub, m in LogReader(p.file).timed_messages(list(self.publishes))]
        # on the log's time axis (a lockstep log's is the experiment's, not the machine's), recorded publication
        # order within one instant, across publishers
        timed.sort(key=lambda r: (r[0], r[1]))
        if timed:
            t0 = timed[0][0] + int(p.start_s * 1e9)
            t1 = t0 + int(p.duration_s * 1e9) if p.duration_s else None
            timed = [r for r in timed if r[0] >= t0 and (t1 is None or r[0] < t1)]
        if not timed:
            self.warn(f"nothing to replay in {p.file} for start_s={p.start_s}, duration_s={p.duration_s}")
        self.times = [r[0] for r in timed]
        self.rows = [r[1:] for r in timed]
        self.i = 0
        self.stamp_map: dict[int, int] = {}
        self.plays = 0
        self.pacer = self.clock.pacer(self.release) if p.answer else None  # a device of the graph's clock

    def on_start(self) -> None:
        self.begin()
        if self.pacer is None:
            self.add_timer(0.001, self.tick, precise=True)
            return
        self.release()  # the first state goes out before the pacer runs
        self.pacer.start()

    def begin(self) -> None:
        self.i = 0
        self.stamp_map.clear()
        self.t_log0 = self.times[0] if self.times else 0
        self.t_wall0 = time.monotonic_ns()
        self.plays += 1

    def at_end(self) -> bool:
        """At the end of the rows: start again (loop) or stop; True when there is nothing to play now."""
        if self.i < len(self.rows):
            return False
        if self.params.loop and self.rows:
            self.count("loops")
            self.begin()
            return False
        self.request_stop()  # mark the node required to end the graph with the log
        return True

    def play(self, stamp: int, topic: str, packed: bytes, src: int) -> int:
        """One recorded message with a fresh header; its fresh stamp."""
        out = self.stamp_map[stamp] = self.publish_packed(topic, packed, self.stamp_map.get(src) if src != stamp else None)
        self.i += 1
        return out

    def release(self) -> None:
        """Lockstep tick: the next paced state and what was recorded after it, then wait for its answer."""
        if self.at_end():
            return
        rows, paced, awaited = self.rows, self.params.paced_topic, []
        while self.i < len(rows) and not (awaited and rows[self.i][1] == paced):
            row = rows[self.i]
            out = self.play(*row)
            if row[1] == paced:
                awaited.append(out)
                self.count("states_released")
        self.pacer.wait_for(awaited)  # nothing paced left: a silent tick, one period

    def on_answer(self, msg: dict) -> None:
        if self.pacer is None:
            return
        if not self.pacer.expects(msg["source_stamp_ns"]):
            self.count("unmatched_answers")  # a second answer to a state (a watchdog release), or a late one
            return
        self.count("states_answered")
        self.pacer.answered(msg["source_stamp_ns"])

    on_brake_drive = on_brake_command = on_answer

    def on_publisher_lost(self, endpoint: str) -> None:
        if self.pacer is not None and endpoint in self.publisher_endpoints(self.params.answer):
            self.pacer.peer_lost()  # lockstep: its answers cannot come, the ticks go on without them

    def tick(self) -> None:
        p = self.params
        n = len(self.rows)
        if self.at_end():
            return
        rows, times, play = self.rows, self.times, self.play
        if p.rate == 0:  # as fast as it goes, a burst per loop pass
            for row in rows[self.i:self.i + p.burst]:
                play(*row)
            return
        now = time.monotonic_ns()
        while self.i < n:
            if self.t_wall0 + (times[self.i] - self.t_log0) / p.rate > now:
                break
            play(*rows[self.i])


NODE = Replay
