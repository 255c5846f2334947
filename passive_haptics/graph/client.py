"""A tool's connection to a running graph, from outside it (``phd topic echo|hz``, ``phd record``).

``load_manifest`` finds the graph: the ``graph.json`` of a run directory, or of
the newest graph under a runs directory whose launcher is alive.
``GraphClient(manifest).subscribe(topics)`` connects one SUB socket to the
publishers of the topics and iterates over ``(topic, msg)``, every message
checked by ``messages.decode``; malformed frames and rejected messages are
counted (``Subscription.rejected``), never yielded. The iteration ends after
``duration_s``, on ``Subscription.stop()`` (from a signal handler) or when the
caller stops iterating; Ctrl-C raises ``KeyboardInterrupt`` to the caller.
"""

from __future__ import annotations

import glob
import json
import os
import time
from typing import Callable, Iterable, Iterator

import zmq

from passive_haptics.errors import PassiveHapticsError
from passive_haptics.graph.auth import GraphCurve, SocketWatch
from passive_haptics.graph.bus import Subscriber, process_start_ticks, split_topic
from passive_haptics.graph.node import STATUS_TOPIC
from passive_haptics.messages import MessageError, decode, lookup

ACTIVE_STATES = ("starting", "running")


class GraphNotFound(PassiveHapticsError, LookupError):
    """No running graph where one was asked for.

    ``reason``: ``"no_manifest"`` (``run_dir`` has no graph.json), ``"launcher_died"`` (its state says it
    runs, its launcher pid is gone), ``"not_running"`` (its state, ``state``, says it ended),
    ``"none_running"`` (no running graph under ``runs_root``; ``run_dir`` is None; ``dead``: the run
    directories there whose graph.json says running although their launcher is gone).
    """

    def __init__(self, reason: str, run_dir: str | None = None, runs_root: str | None = None,
                 state: str | None = None, dead: list[str] | None = None):
        super().__init__(reason, run_dir or runs_root)
        self.reason, self.run_dir, self.runs_root, self.state = reason, run_dir, runs_root, state
        self.key = run_dir or runs_root or ""
        self.dead = dead or []


class UnknownTopic(PassiveHapticsError, LookupError):
    """``topic`` (also ``key``) is not a topic of the graph; ``topics``: the ones it has (sorted; ``node_status``
    aside)."""

    def __init__(self, topic: str, topics: list[str]):
        super().__init__(topic)
        self.topic, self.topics, self.key = topic, topics, topic


def pid_alive(pid: int | None) -> bool:
    if not pid:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def launcher_alive(manifest: dict) -> bool:
    """The launcher that wrote ``manifest`` still runs: its pid is alive and, when graph.json records it, the
    process of that pid started when the launcher did (not a later process that reused the pid)."""
    pid = manifest.get("launcher_pid")
    if not pid_alive(pid):
        return False
    ticks = manifest.get("launcher_start_ticks")
    return ticks is None or process_start_ticks(pid) in (ticks, None)


def graph_ended(manifest: dict) -> bool:
    """The graph of ``manifest`` has ended: its launcher is gone, or its graph.json now says "stopped" (a
    launcher that lives on after its graph, such as a Python session's ``api.start``)."""
    if not launcher_alive(manifest):
        return True
    try:
        with open(os.path.join(manifest["run_dir"], "graph.json")) as fh:
            return json.load(fh).get("state") == "stopped"
    except (KeyError, TypeError, OSError, ValueError):  # no run_dir, or graph.json mid-replace: not a verdict
        return False


def dead_graphs(runs_root: str) -> list[dict]:
    """Manifests under ``runs_root`` that say their graph runs although its launcher is gone (killed)."""
    out = []
    for path in glob.glob(os.path.join(runs_root, "*", "graph.json")):
        try:
            with open(path) as fh:
                manifest = json.load(fh)
        except (OSError, json.JSONDecodeError):
            continue
        if manifest.get("state") in (*ACTIVE_STATES, "stopping") and not launcher_alive(manifest):
            out.append(manifest)
    return out


def load_manifest(run_dir: str | None, runs_root: str = "runs", need_running: bool = True) -> dict:
    """graph.json of ``run_dir`` (running, unless ``need_running`` is false), or of the newest running
    graph under ``runs_root``; ``GraphNotFound`` otherwise."""
    if run_dir:
        path = os.path.join(run_dir, "graph.json")
        if not os.path.isfile(path):
            raise GraphNotFound("no_manifest", run_dir=run_dir)
        with open(path) as fh:
            manifest = json.load(fh)
        state = manifest.get("state")
        if need_running and (state == "stopped" or not launcher_alive(manifest)):
            raise GraphNotFound("launcher_died" if state in (*ACTIVE_STATES, "stopping") else "not_running",
                                run_dir=run_dir, state=state)
        return manifest
    candidates = sorted(glob.glob(os.path.join(runs_root, "*", "graph.json")), key=os.path.getmtime, reverse=True)
    for path in candidates:
        try:
            with open(path) as fh:
                manifest = json.load(fh)
        except (OSError, json.JSONDecodeError):
            continue
        if manifest.get("state") in ACTIVE_STATES and launcher_alive(manifest):
            return manifest
    dead = sorted(m.get("run_dir", "") for m in dead_graphs(runs_root))
    raise GraphNotFound("none_running", runs_root=runs_root, dead=dead)


def topic_endpoints(manifest: dict, topic: str) -> tuple[str, list[str]]:
    """(type name, publisher endpoints) of a topic in a running graph; ``UnknownTopic`` if it has none."""
    if topic == STATUS_TOPIC:
        return "NodeStatus", [n["endpoint"] for n in manifest["nodes"] if n.get("endpoint")]
    info = manifest["topics"].get(topic)
    if info is None:
        raise UnknownTopic(topic, sorted(manifest["topics"]))
    return info["type"], [info["endpoint"]]


GRAPH_LOOK_S = 0.5  # how often a quiet subscription looks whether its graph's launcher still runs


class Subscription:
    """Messages of some topics of a running graph; iterate for ``(topic, msg)``, or ``None`` every
    ``tick_s`` (when given) so that a caller can report or flush while no message comes."""

    def __init__(self, manifest: dict, topics: Iterable[str], *, duration_s: float | None = None,
                 tick_s: float | None = None, poll_ms: int = 50, batch: int = 1000,
                 on_rejected: Callable[[str, MessageError | None], None] | None = None,
                 context: zmq.Context | None = None, key_file: str | None = None):
        self.types = {}
        ctx = context or zmq.Context.instance()
        # a CURVE graph admits its own key pair: a tool of the run's user takes it from graph.json's paths
        # (``key_file``: another pair, one of the graph's allowed_keys)
        config = dict((manifest.get("curve") or {}).get("config") or {})
        if config and key_file:
            config.update(secret_file=key_file, graph_public=manifest["curve"]["public_key"])
        sub = Subscriber(ctx, curve=GraphCurve.from_config(ctx, config))
        self._watch = SocketWatch()  # CURVE handshakes the graph refused (a key it does not admit), from the start
        self._monitor = self._watch.watch(sub.sock, subscribing=True) if sub.curve is not None else None
        try:
            for t in topics:
                type_name, endpoints = topic_endpoints(manifest, t)
                self.types[t] = lookup(type_name)
                for ep in endpoints:
                    sub.connect(ep)
                sub.subscribe(t)
        except BaseException:
            self._watch.close()
            sub.close()
            raise
        self._sub = sub
        self._poller = zmq.Poller()
        self._poller.register(sub.sock, zmq.POLLIN)
        if self._monitor is not None:
            self._poller.register(self._monitor, zmq.POLLIN)
        self.duration_s, self.tick_s, self.poll_ms, self.batch = duration_s, tick_s, poll_ms, batch
        self.on_rejected = on_rejected
        self.rejected = 0  # malformed frames, messages failing their schema, topics not asked for
        self._stopped = False
        # the graph's end ends the iteration: nothing more can come (a manifest without a launcher: not watched)
        self._manifest = manifest if manifest.get("launcher_pid") else None
        self.graph_stopped = False

    @property
    def refused(self) -> int:
        """Failed CURVE handshakes with the graph's publishers (ZeroMQ gives no reason: a key they refuse)."""
        return self._watch.counts["refused_peers"]

    def stop(self) -> None:
        """End the iteration at its next poll (safe from a signal handler)."""
        self._stopped = True

    def __iter__(self) -> Iterator[tuple[str, dict] | None]:
        now = time.monotonic
        end = None if self.duration_s is None else now() + self.duration_s
        next_tick = None if self.tick_s is None else now() + self.tick_s
        next_look = now() + GRAPH_LOOK_S
        while not self._stopped and (end is None or now() < end):
            ready = dict(self._poller.poll(self.poll_ms))
            if self._manifest is not None and not ready and now() >= next_look:
                next_look = now() + GRAPH_LOOK_S
                if graph_ended(self._manifest):
                    self.graph_stopped = True
                    return
            if self._monitor is not None and self._monitor in ready:
                self._watch.read(self._monitor, True)
            if self._sub.sock in ready:
                for frame, payload in self._sub.recv_pending(self.batch):
                    topic = split_topic(frame)
                    error = None
                    try:
                        mtype = self.types.get(topic)
                        msg = decode(payload, mtype) if payload is not None and mtype is not None else None
                    except MessageError as exc:
                        msg, error = None, exc
                    if msg is None:
                        self.rejected += 1
                        if self.on_rejected is not None:
                            self.on_rejected(topic, error)
                        continue
                    yield topic, msg
            if next_tick is not None and now() >= next_tick:
                next_tick += self.tick_s
                yield None

    def close(self) -> None:
        self._watch.close()
        self._sub.close()

    def __enter__(self) -> "Subscription":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class GraphClient:
    """A running graph seen from outside: its manifest and subscriptions to its topics."""

    def __init__(self, manifest: dict):
        self.manifest = manifest

    @classmethod
    def attach(cls, run_dir: str | None = None, runs_root: str = "runs") -> "GraphClient":
        """The graph of ``run_dir``, or the newest running one under ``runs_root`` (``load_manifest``)."""
        return cls(load_manifest(run_dir, runs_root))

    @property
    def name(self) -> str:
        return self.manifest["name"]

    @property
    def run_dir(self) -> str:
        return self.manifest["run_dir"]

    @property
    def topics(self) -> list[str]:
        """Every topic of the graph but ``node_status``, sorted."""
        return sorted(self.manifest["topics"])

    def subscribe(self, topics: Iterable[str], **options) -> Subscription:
        """A ``Subscription`` to ``topics`` (``UnknownTopic`` for one the graph lacks); ``options``:
        ``duration_s``, ``tick_s``, ``poll_ms``, ``batch``, ``on_rejected``, ``key_file`` (a CURVE graph:
        another key pair than the run's)."""
        return Subscription(self.manifest, topics, **options)


__all__ = ["ACTIVE_STATES", "GraphClient", "GraphNotFound", "Subscription", "UnknownTopic", "dead_graphs",
           "graph_ended", "launcher_alive", "load_manifest", "pid_alive", "process_start_ticks", "topic_endpoints"]
