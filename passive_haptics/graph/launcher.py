"""Run a launch description: processes, run directory, manifest, watch, stop.

The launcher is not in the data path. It binds one control socket (the start
signal), subscribes to every node's ``node_status`` for the console and the
summary, restarts ``respawn`` nodes, stops the graph when a ``required`` node
exits or ``duration_s`` has passed, and on Ctrl-C stops every child it started:
SIGINT, then SIGTERM, then SIGKILL, each after a timeout, by process group.
Once the graph has stopped it runs the launch file's post-run step, if any
(``post_run``, or ``report = true``: ``phd report`` on the run), as a child.

Exit code: 0 when the graph ran to its end (duration, Ctrl-C, a required node
exiting with 0, or every node exiting with 0); 1 when a node could not be
started, a required node exited with a non-zero code (or was killed), the
graph ended because every node exited and one of them failed, a node that is
not required died with a failure and was not respawned (the graph goes on
without it: it is named in the summary and in graph.json's ``lost_nodes``), or
graph.json could not be written (a full disk: it is then rewritten in place).
"""

from __future__ import annotations

import glob
import ipaddress
import json
import math
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from datetime import datetime

import zmq

from passive_haptics.graph.auth import GraphCurve, create_keypair, load_secret, stop_authenticator, write_public
from passive_haptics.graph.bus import Publisher, Subscriber, ipc_endpoint, split_topic
from passive_haptics.graph.client import dead_graphs, launcher_alive, process_start_ticks
from passive_haptics.graph.clock import clock_class
from passive_haptics.graph.launch import ContainerSpec, LaunchDescription, LaunchError, NodeSpec, container_cpus, node_cpus
from passive_haptics.graph.node import CONTROL_TOPIC, STATUS_TOPIC, NodeConfig
from passive_haptics.graph.runsecret import child_env, given_secret, secret_pipe
from passive_haptics.graph.rtbudget import RealtimeBudget, demote, is_fifo, kernel_budget_cores, process_cpu_s
from passive_haptics.messages import Event, MessageError, NodeStatus, decode


IPC_PREFIX = "phd-ipc-"  # a private short directory for the sockets when the run directory's path is too long
IPC_OWNER = "launcher.json"  # in it: the launcher's pid and start time, so a later launch knows it is stale
SAMPLE_SUFFIX = ".sample"  # a node's sampled feed on ipc: <node>.sample.sock beside <node>.sock
MANIFEST_RESERVE = 4096  # trailing blanks in graph.json: room to write its final state on a full disk


def catch_signals(handler) -> dict:
    """SIGINT and SIGTERM to ``handler``; the handlers they had (restore them after). Only the main thread
    may set them: elsewhere (a graph started from a notebook's thread, a Dask worker) none, and {}."""
    if threading.current_thread() is not threading.main_thread():
        return {}
    return {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}


def clean_dead_graphs(runs_root: str) -> list[str]:
    """Remove what a killed launcher left: the socket directories of graphs under ``runs_root`` whose
    launcher is gone, and the /tmp/phd-ipc-* directories of such launchers. Returns what was removed."""
    removed = []
    for m in dead_graphs(runs_root):
        ipc = m.get("ipc_dir") or ""
        mine = ipc == os.path.join(m.get("run_dir", ""), "ipc") or os.path.basename(ipc).startswith(IPC_PREFIX)
        if ipc and mine and os.path.isdir(ipc):
            shutil.rmtree(ipc, ignore_errors=True)
            removed.append(ipc)
    for ipc in glob.glob(os.path.join(tempfile.gettempdir(), IPC_PREFIX + "*")):
        try:
            if os.stat(ipc).st_uid != os.getuid():
                continue
            with open(os.path.join(ipc, IPC_OWNER)) as fh:
                owner = json.load(fh)
        except (OSError, ValueError):
            continue  # not ours, or not one of these
        if not launcher_alive(owner):
            shutil.rmtree(ipc, ignore_errors=True)
            removed.append(ipc)
    return removed


def default_run_dir(name: str, root: str = "runs") -> str:
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    path = os.path.join(root, f"{stamp}-{name}")
    n = 1
    while os.path.exists(path):
        n += 1
        path = os.path.join(root, f"{stamp}-{name}-{n}")
    return path


def _free_tcp_endpoint(host: str = "127.0.0.1") -> str:
    with socket.socket() as s:
        s.bind((host, 0))
        return f"tcp://{host}:{s.getsockname()[1]}"


WILDCARD_ADDRESSES = ("0.0.0.0", "*")


def is_loopback(address: str) -> bool:
    """A bind address that only this host reaches (127.0.0.0/8, localhost)."""
    if address == "localhost":
        return True
    try:
        return ipaddress.ip_address(address).is_loopback
    except ValueError:
        return False


def _exec_setup(priority: int, cpus: tuple = ()):
    """In a plain executable's child before exec: die with the launcher, and its scheduling."""
    def setup() -> None:
        from passive_haptics.graph.runner import die_with_parent, set_cpus, set_realtime_priority

        die_with_parent()
        set_cpus(cpus)
        set_realtime_priority(priority)
    return setup


def _on_cpus(cpus: tuple) -> str:
    return f" on CPU {','.join(map(str, cpus))}" if cpus else ""


def console_mode(stream, environ=os.environ) -> tuple[bool, bool]:
    """(live status lines, colour) for ``stream``: live lines on a terminal that can move the cursor (not
    ``TERM=dumb``); colour on top of that unless ``NO_COLOR`` is set to anything (https://no-color.org)."""
    live = stream.isatty() and environ.get("TERM", "") != "dumb"
    return live, live and not environ.get("NO_COLOR")


# the state column of the live console: running green, on the way yellow, gone red (ANSI SGR colours)
_STATE_COLOURS = {"running": "32", "ready": "33", "starting": "33", "respawning": "33", "alive": "32",
                  "exited": "31", "silent": "31", "stopping": "33"}


@dataclass
class Child:
    spec: NodeSpec
    proc: subprocess.Popen | None = None
    restarts: int = 0
    respawn_at: float | None = None
    exit_codes: list = field(default_factory=list)
    status: dict | None = None  # the latest NodeStatus
    status_at: float = 0.0
    started_at: float = 0.0
    start_error: str = ""  # why the last start failed (the process never ran)

    @property
    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None


def check_transport(desc: LaunchDescription, transport: str, bind: str, curve_on: bool) -> None:
    """The launch file's peers against the transport, before anything starts: LaunchError(file, key)."""
    for topic, t in desc.topics.items():
        if t["publisher"] is not None:
            continue
        file, key = t["declared"]
        if curve_on and not t.get("server_key"):
            raise LaunchError(file, f"{key}.server_key", f"expected the public key file of the graph that publishes "
                              f"'{topic}': this graph runs CURVE on tcp ({bind}), and connects to CURVE peers only")
        if t.get("server_key") and not curve_on:
            raise LaunchError(file, f"{key}.server_key", "a peer's key needs CURVE: --transport tcp and [launch] "
                              f"curve_key (this graph runs {transport}" + (" with insecure_plain_tcp" if
                              desc.curve.get("insecure_plain_tcp") else "") + ")")


class Launcher:
    executor = "processes"  # graph.json's record of how the graph ran (graph.inproc: "inproc")

    def __init__(self, desc: LaunchDescription, run_dir: str, transport: str = "ipc", console: bool | None = None,
                 quiet: bool = False, bind: str = "127.0.0.1"):
        self.desc = desc
        self.run_dir = os.path.abspath(run_dir)
        self.transport = transport
        self.bind = "0.0.0.0" if bind == "*" else bind
        # CURVE on every socket: tcp with the graph's key pair, or tcp that leaves loopback (unless opted out)
        self.curve_on = transport == "tcp" and not desc.curve.get("insecure_plain_tcp") and (
            bool(desc.curve.get("secret_file")) or not is_loopback(self.bind))
        self.curve: dict = {}  # the nodes' config table (GraphCurve.from_config), once the keys are in place
        check_transport(desc, transport, self.bind, self.curve_on)
        live, self.colour = console_mode(sys.stdout)
        self.console = live if console is None else console
        self.colour = self.colour and self.console
        self.quiet = quiet
        self.children = [Child(n) for n in desc.nodes]
        # [[container]]s: one process for several nodes (graph/container.py); one process per node in graph.inproc
        self.containers: dict[str, ContainerSpec] = {c.name: c for c in desc.containers} if transport != "inproc" else {}
        self.ctx = zmq.Context()
        self.ipc_dir = ""
        self.endpoints: dict[str, str] = {}  # node -> where its publisher is reached
        self.sample_endpoints: dict[str, str] = {}  # node -> where its sampled feed is reached (a graph with a viewer)
        self.sample_binds: dict[str, str] = {}
        self.bind_endpoints: dict[str, str] = {}  # node -> what it binds, when not that (tcp on a wildcard address)
        self.control_endpoint = ""
        self._stop_reason = ""
        self._exit_code = 0
        self.waits_for_graph = clock_class(self.desc.clock).waits_for_graph  # lockstep: see _required, _loop
        self._ending: list[Child] = []  # required nodes that said they were stopping (the reason the run ended)
        self._lines_drawn = 0
        self._t0 = time.monotonic()
        self.lost: list[dict] = []  # nodes that exited while the graph ran: name, exit_code, at_s, respawned
        self.errors: list[str] = []  # the launcher's own failures (graph.json not written: a full disk)
        # the kernel budgets each CPU: one watch per set of CPUs the FIFO nodes are pinned to (): unpinned, every CPU
        self.rt_budgets: dict[tuple, RealtimeBudget] = {}
        for c in self.children:
            if self._priority(c) > 0:
                cpus = self._cpus(c)
                if cpus not in self.rt_budgets:
                    self.rt_budgets[cpus] = RealtimeBudget(kernel_budget_cores(cpus=len(cpus) if cpus else None))
        self.stalled: dict[str, float] = {}  # container -> how long it was silent when the launcher killed it
        self.graph_started_at = 0.0  # time.monotonic() when the graph was started (0: not yet)
        self.demoted: list[dict] = []  # FIFO nodes moved to the normal scheduler to stay within the budget
        self.over_budget = False  # over the limit with only the top-priority nodes left (reported once)
        # given to every child through an inherited pipe (graph/runsecret.py): the emulated CAN bus serves only
        # this run; a parent that gave the launcher one (a test playing a member of the bus) shares it
        self.run_secret = given_secret() or secrets.token_urlsafe(24)
        self._stop_request = {"sig": None}  # set by SIGINT/SIGTERM, or by request_stop from another thread

    def container_of(self, c: Child) -> ContainerSpec | None:
        """The container a node runs in (None: a process of its own)."""
        return self.containers.get(c.spec.container) if self.containers else None

    def _priority(self, c: Child) -> int:
        con = self.container_of(c)
        return c.spec.realtime_priority if con is None else con.realtime_priority

    def _cpus(self, c: Child) -> tuple:
        con = self.container_of(c)
        return node_cpus(self.desc, c.spec) if con is None else container_cpus(self.desc, con)

    def _process_name(self, c: Child) -> str:
        con = self.container_of(c)
        return c.spec.name if con is None else con.name

    def _required(self, c: Child) -> bool:
        """A required node, or one in a container with one: the container's death is a required node's. On
        a clock that waits for the graph (lockstep) every node: a tick may wait for any of them (the device
        for the brake's drive, the brake for the planner's command), so a lost one ends the run, as a
        required node's loss does (the brake releases at its teardown), instead of a run that waits forever or
        goes on without it, differing from every other."""
        return self._declared_required(c) or self.waits_for_graph

    def _declared_required(self, c: Child) -> bool:
        con = self.container_of(c)
        return c.spec.required or (con is not None and con.required)

    def request_stop(self, sig: int = signal.SIGTERM) -> None:
        """Stop the graph as SIGTERM (SIGINT) would: from another thread than the one in ``run`` (api.start)."""
        self._stop_request["sig"] = sig

    # -- set-up -----------------------------------------------------------
    def _prepare(self) -> None:
        os.makedirs(self.run_dir, exist_ok=True)
        os.chmod(self.run_dir, 0o700)
        for sub in ("logs", "config"):
            os.makedirs(os.path.join(self.run_dir, sub), exist_ok=True)
        if self.transport == "inproc":  # every node in this process (graph.inproc): endpoints only name publishers
            self.control_endpoint = "inproc://_launcher"
            self.endpoints = {c.spec.name: f"inproc://{c.spec.name}" for c in self.children if not c.spec.is_exec}
        elif self.transport == "ipc":
            candidate = os.path.join(self.run_dir, "ipc")
            longest = max([len(c.spec.name) for c in self.children] + [8]) + len(SAMPLE_SUFFIX)
            if len(candidate) + longest + 8 <= 100:
                os.makedirs(candidate, mode=0o700, exist_ok=True)
                self.ipc_dir = candidate
            else:  # ipc paths are limited to ~107 bytes; keep the sockets in a private short dir
                self.ipc_dir = tempfile.mkdtemp(prefix=IPC_PREFIX)
                with open(os.path.join(self.ipc_dir, IPC_OWNER), "w") as fh:  # whose it is, for clean_dead_graphs
                    json.dump({"launcher_pid": os.getpid(), "launcher_start_ticks": process_start_ticks(os.getpid()),
                               "run_dir": self.run_dir}, fh)
            os.chmod(self.ipc_dir, 0o700)
            self.control_endpoint = ipc_endpoint(self.ipc_dir, "_launcher")
            for c in self.children:
                if not c.spec.is_exec:
                    self.endpoints[c.spec.name] = ipc_endpoint(self.ipc_dir, c.spec.name)
        else:
            host = "127.0.0.1" if self.bind in WILDCARD_ADDRESSES else self.bind  # where this host connects
            self.control_endpoint = _free_tcp_endpoint(host)
            for c in self.children:
                if not c.spec.is_exec:
                    port = c.spec.port or int(_free_tcp_endpoint(self.bind).rsplit(":", 1)[1])
                    self.endpoints[c.spec.name] = f"tcp://{host}:{port}"
                    self.bind_endpoints[c.spec.name] = f"tcp://{self.bind}:{port}"
            if self.curve_on:
                self._prepare_keys()
        for _topic, t in self.desc.topics.items():
            t["endpoint"] = t["endpoint"] or self.endpoints[t["publisher"]]
        sample_hz = max([c.spec.sample_rate_hz for c in self.children], default=0.0)
        if sample_hz > 0 and self.transport != "inproc":
            self._prepare_samples()
        status_subs = [c.spec.name for c in self.children
                       if c.spec.subscribes_all or any(s["topic"] == STATUS_TOPIC for s in c.spec.subscribes.values())]
        # every queue of the graph holds what its recorders ask for (a publisher cannot tell its recorder pipes apart)
        queue_hwm = max([c.spec.queue_hwm for c in self.children], default=0)
        for c in self.children:
            if c.spec.is_exec:
                continue
            expected = {STATUS_TOPIC: 1 + len([n for n in status_subs if n != c.spec.name])}
            for p in c.spec.publishes.values():
                subs = self.desc.topics[p["topic"]]["subscribers"]
                if subs:
                    expected[p["topic"]] = len(subs)
            connect = {}
            all_topics = {}
            if c.spec.subscribes_all:
                all_topics = {t: info["type"] for t, info in self.desc.topics.items() if info["publisher"] != c.spec.name}
                all_topics[STATUS_TOPIC] = "NodeStatus"
                connect = {t: [self.desc.topics[t]["endpoint"]] for t in all_topics if t != STATUS_TOPIC}
                connect[STATUS_TOPIC] = [self.endpoints[n] for n in self.endpoints if n != c.spec.name]
            for s in c.spec.subscribes.values():
                if s["topic"] == STATUS_TOPIC:
                    connect[STATUS_TOPIC] = [self.endpoints[n] for n in self.endpoints if n != c.spec.name]
                elif s["topic"] in self.desc.topics:
                    connect[s["topic"]] = [self.desc.topics[s["topic"]]["endpoint"]]
            samples = {}
            if c.spec.sample_rate_hz > 0:  # a viewer: the sampled feed of every topic a graph node publishes
                samples = {t: [self.sample_endpoints[info["publisher"]]] for t, info in self.desc.topics.items()
                           if info["publisher"] in self.sample_endpoints and info["publisher"] != c.spec.name}
            config = NodeConfig(
                name=c.spec.name, module=c.spec.module, params=c.spec.params,
                sample_endpoint=self.sample_binds.get(c.spec.name, self.sample_endpoints.get(c.spec.name, "")),
                sample_period_s=1.0 / sample_hz if c.spec.name in self.sample_endpoints else 0.0, samples=samples,
                pub_endpoint=self.bind_endpoints.get(c.spec.name, self.endpoints[c.spec.name]), curve=self.curve,
                topics={**{p: v["topic"] for p, v in c.spec.publishes.items()},
                        **{p: v["topic"] for p, v in c.spec.subscribes.items()}},
                connect=connect, expected_subscribers=expected, all_topics=all_topics,
                control_endpoint=self.control_endpoint, run_dir=self.run_dir, queue_hwm=queue_hwm,
                clock=self.desc.clock, rate_hz=self.desc.rate_hz, lockstep_timeout_s=self.desc.lockstep_timeout_s,
                peer_clocks={t: {"clock": self.desc.topics[t]["clock"], "window": self.desc.topics[t]["clock_window"]}
                             for t in connect if self.desc.topics.get(t, {}).get("clock", "same_host") != "same_host"},
            )
            with open(self._config_path(c), "w") as fh:
                json.dump(config.__dict__, fh, indent=1)
        for con in self.containers.values():  # the container process's own config: its nodes' configs, their endpoints
            members = [c for c in self.children if c.spec.container == con.name]
            with open(self._container_path(con), "w") as fh:
                json.dump({"name": con.name, "configs": [self._config_path(c) for c in members],
                           "reached_at": {c.spec.name: self.endpoints[c.spec.name] for c in members}}, fh, indent=1)
        for f in self.desc.files:
            shutil.copy(f, os.path.join(self.run_dir, "config", os.path.basename(f)))

    def _prepare_samples(self) -> None:
        """An endpoint for each node's sampled feed (graph/bus.py), beside its publisher's."""
        for c in self.children:
            if c.spec.is_exec:
                continue
            if self.transport == "ipc":
                self.sample_endpoints[c.spec.name] = ipc_endpoint(self.ipc_dir, c.spec.name + SAMPLE_SUFFIX)
            else:
                host = self.endpoints[c.spec.name].rsplit(":", 1)[0]
                port = int(_free_tcp_endpoint(self.bind).rsplit(":", 1)[1])
                self.sample_endpoints[c.spec.name] = f"{host}:{port}"
                self.sample_binds[c.spec.name] = f"tcp://{self.bind}:{port}"

    def _prepare_keys(self) -> None:
        """The graph's key pair (the launch file's, or one made for this run in ``keys/``) and its allow-list
        (``keys/allowed``: the graph's own public key and the admitted peers'), for every node's config."""
        keys = os.path.join(self.run_dir, "keys")
        os.makedirs(keys, mode=0o700, exist_ok=True)
        secret_file = self.desc.curve.get("secret_file") or create_keypair(keys, "graph").secret_file
        public, _ = load_secret(secret_file)
        allowed = os.path.join(keys, "allowed")
        os.makedirs(allowed, mode=0o700, exist_ok=True)
        write_public(os.path.join(allowed, "graph.key"), public)
        for i, peer in enumerate(self.desc.curve.get("allowed", [])):
            write_public(os.path.join(allowed, f"peer{i}.key"), peer["public_key"].encode())
        server_keys = {t["endpoint"]: t["server_key"] for t in self.desc.topics.values() if t.get("server_key")}
        self.curve = {"secret_file": secret_file, "allowed_dir": allowed, "server_keys": server_keys}
        self.curve_public = public.decode()

    def _config_path(self, c: Child) -> str:
        return os.path.join(self.run_dir, "config", c.spec.name.replace("/", ".") + ".json")

    def _container_path(self, con: ContainerSpec) -> str:
        return os.path.join(self.run_dir, "config", con.name.replace("/", ".") + ".container.json")

    def _log_path(self, c: Child, stream: str) -> str:
        con = self.container_of(c)  # a container's nodes write to its one stdout and stderr
        return os.path.join(self.run_dir, "logs", f"{(c.spec.name if con is None else con.name).replace('/', '.')}.{stream}")

    def manifest(self, state: str) -> dict:
        return {
            "name": self.desc.name,
            "launch_file": self.desc.file,
            "description": self.desc.description,
            "args": self.desc.args,
            "state": state,
            "launcher_pid": os.getpid(),
            "launcher_start_ticks": process_start_ticks(os.getpid()),  # with the pid: this launcher, not a reuse
            "run_dir": self.run_dir,
            "ipc_dir": self.ipc_dir,
            "transport": self.transport,
            "bind": self.bind if self.transport == "tcp" else None,
            "curve": {"on": self.curve_on, "public_key": getattr(self, "curve_public", None),
                      "allowed": [p["public_key"] for p in self.desc.curve.get("allowed", [])],
                      "insecure_plain_tcp": bool(self.desc.curve.get("insecure_plain_tcp")),
                      "config": self.curve},  # paths only (graph.json is in the 0700 run directory): for phd's tools
            "executor": self.executor,
            "control_endpoint": self.control_endpoint,
            "duration_s": self.desc.duration_s,
            "clock": {"clock": self.desc.clock, "rate_hz": self.desc.rate_hz,
                      "lockstep_timeout_s": self.desc.lockstep_timeout_s},
            "written_at": datetime.now().isoformat(timespec="milliseconds"),
            "stop_reason": self._stop_reason,
            "lost_nodes": self.lost,
            "stalled_containers": self.stalled,
            "errors": self.errors,
            "realtime": self._realtime_record(),
            "containers": [
                {"name": con.name, "nodes": con.nodes, "required": con.required,
                 "realtime_priority": con.realtime_priority, "cpus": list(container_cpus(self.desc, con)),
                 "stall_timeout_s": con.stall_timeout_s,
                 "pid": next((c.proc.pid for c in self.children if c.spec.container == con.name and c.proc), None),
                 "config": self._container_path(con)}
                for con in self.containers.values()
            ],
            "nodes": [
                {
                    "name": c.spec.name,
                    "module": c.spec.module or None,
                    "exec": c.spec.exec or None,
                    "pid": c.proc.pid if c.proc else None,
                    "alive": c.alive,
                    "endpoint": self.endpoints.get(c.spec.name),
                    "sample_endpoint": self.sample_endpoints.get(c.spec.name),
                    "publishes": c.spec.publishes,
                    "subscribes": self._subscriptions(c.spec),
                    "subscribes_all": c.spec.subscribes_all,
                    "params": c.spec.params,
                    "respawn": c.spec.respawn,
                    "required": self._declared_required(c),
                    "container": c.spec.container if self.container_of(c) else None,
                    "realtime_priority": self._priority(c),
                    "cpus": list(self._cpus(c)),
                    "restarts": c.restarts,
                    "exit_codes": c.exit_codes,
                    "stdout": self._log_path(c, "stdout"),
                    "stderr": self._log_path(c, "stderr"),
                }
                for c in self.children
            ],
            "topics": {t: {k: v for k, v in info.items()} for t, info in self.desc.topics.items()},
        }

    def _subscriptions(self, spec: NodeSpec) -> dict:
        """port -> topic of a node; a recorder (subscribes_all) is wired to every topic of the graph, and
        each of those appears under its topic name, marked ``"all_topics": true``."""
        subs = dict(spec.subscribes)
        if spec.subscribes_all:
            for t, info in sorted(self.desc.topics.items()):
                if spec.name in info["subscribers"] and t not in subs:
                    subs[t] = {"topic": t, "type": info["type"], "optional": True, "all_topics": True}
        return subs

    def write_manifest(self, state: str) -> None:
        """graph.json, replaced whole (readers never see a half-written one). It carries MANIFEST_RESERVE
        bytes of trailing blanks: on a full disk the file is overwritten in place, in the space it has, so
        that its last state ("stopped", with the error) is still written. A failure is in ``errors``."""
        path = os.path.join(self.run_dir, "graph.json")
        tmp = path + ".tmp"
        text = json.dumps(self.manifest(state), indent=1) + "\n"
        try:
            with open(tmp, "w") as fh:
                fh.write(text + " " * MANIFEST_RESERVE)
            os.replace(tmp, path)
            return
        except OSError as exc:
            error = f"graph.json not written: {exc.strerror or exc}"
            try:
                os.unlink(tmp)
            except OSError:
                pass
        if error not in self.errors:
            self.errors.append(error)
            print(f"[launch] {error} ({path}); writing it in place", file=sys.stderr)
            text = json.dumps(self.manifest(state), indent=1) + "\n"
        try:
            with open(path, "r+") as fh:  # the blocks it has: no new space needed
                room = os.fstat(fh.fileno()).st_size
                if len(text.encode()) > room:
                    raise OSError(28, f"graph.json needs {len(text.encode())} bytes, has {room}")
                fh.write(text + " " * (room - len(text.encode())))
        except OSError as exc:
            print(f"[launch] cannot write {path} ({exc}): it is out of date", file=sys.stderr)

    # -- processes --------------------------------------------------------
    def _spawn(self, c: Child) -> bool:
        cpus = self._cpus(c)
        con = self.container_of(c)
        if con is not None:
            shared = next((o for o in self.children if o is not c and o.spec.container == con.name and o.alive), None)
            if shared is not None:  # its container runs already: the node is in that process
                c.proc, c.start_error, c.started_at, c.respawn_at, c.status = shared.proc, "", time.monotonic(), None, None
                return True
            argv = [sys.executable, "-m", "passive_haptics.graph.container", self._container_path(con)]
        elif c.spec.is_exec:
            argv = c.spec.exec
        else:
            argv = [sys.executable, "-m", "passive_haptics.graph.runner", self._config_path(c)]
        env = {**os.environ, **c.spec.env, "PHD_RUN_DIR": self.run_dir, "PHD_NODE": c.spec.name if con is None else con.name,
               "PYTHONUNBUFFERED": "1",
               "PHD_REALTIME_PRIORITY": str(self._priority(c)), "PHD_CPUS": ",".join(map(str, cpus)),
               "PHD_LAUNCH_CWD": os.getcwd()}  # nodes run in the run directory; user paths are relative to here
        out = open(self._log_path(c, "stdout"), "ab")
        err = open(self._log_path(c, "stderr"), "ab")
        secret_fd = secret_pipe(self.run_secret)
        try:
            c.proc = subprocess.Popen(argv, stdout=out, stderr=err, stdin=subprocess.DEVNULL, cwd=self.run_dir,
                                      env=child_env(env, secret_fd), pass_fds=(secret_fd,), start_new_session=True,
                                      preexec_fn=_exec_setup(c.spec.realtime_priority, cpus) if c.spec.is_exec else None)
        except (OSError, subprocess.SubprocessError) as exc:
            err.write(f"cannot start {argv[0]}: {exc}\n".encode())
            c.proc = None
            c.start_error = f"cannot start {argv[0]}: {exc}"
            self._say(f"[launch] {c.spec.name}: {c.start_error}")
        else:
            c.start_error = ""
        finally:
            os.close(secret_fd)
            out.close()
            err.close()
        c.started_at = time.monotonic()
        c.respawn_at = None
        c.status = None
        return not c.start_error

    def _signal(self, c: Child, sig: int) -> None:
        if c.alive:
            try:
                os.killpg(c.proc.pid, sig)  # its own session: the node and what it started, nothing else
            except ProcessLookupError:
                pass

    # -- main -------------------------------------------------------------
    def run(self) -> int:
        self._t0 = time.monotonic()
        for gone in clean_dead_graphs(os.path.dirname(self.run_dir)):
            self._say(f"[launch] removed the sockets of a graph whose launcher is gone: {gone}")
        self._prepare()
        if self.transport == "tcp" and not self.curve_on and not is_loopback(self.bind):
            print(f"[launch] WARNING: insecure_plain_tcp = true: the graph listens on plain tcp at {self.bind}; anyone "
                  f"who reaches these ports reads every topic and can publish into the graph", file=sys.stderr)
        curve = GraphCurve.from_config(self.ctx, self.curve)
        control = Publisher(self.ctx, self.control_endpoint, validate=True, curve=curve)
        status = Subscriber(self.ctx, curve=curve)
        status.limit_message_size(NodeStatus.max_size_bytes)
        for ep in self.endpoints.values():
            status.connect(ep)
        status.subscribe(STATUS_TOPIC)
        stop = self._stop_request

        def on_signal(signum, frame):
            stop["sig"] = signum

        old = catch_signals(on_signal)
        failed = []
        try:
            failed = [c for c in self.children if not self._spawn(c)]
            self.write_manifest("starting")
            if failed:  # an incomplete graph is not run: stop what did start, and report the failure
                for c in failed:
                    c.exit_codes.append(127)
                self._stop_reason = f"node {failed[0].spec.name} could not be started ({failed[0].start_error})"
                self._exit_code = 1
            else:
                self._say(f"[launch] {self.desc.name}: {len(self.children)} nodes, run directory {self.run_dir}")
                self._loop(control, status, stop)
        finally:
            try:
                if old:
                    signal.signal(signal.SIGINT, lambda *a: None)  # a second Ctrl-C must not leave orphans
                self._stop_all()
                time.sleep(0.05)
                self._read_status(status)  # the final counters, for the summary
                control.close()
                status.close()
                stop_authenticator(self.ctx)
                self.ctx.term()
            finally:  # whatever failed above: Ctrl-C is the caller's again (a launch from Python, a notebook)
                for s, h in old.items():
                    signal.signal(s, h)
            self._cleanup_sockets()
            for c in self._ending:  # a required node that ended the run: its exit code is the run's, as when seen exiting
                code = c.exit_codes[-1] if c.exit_codes else None
                if c is self._ending[0]:
                    self._stop_reason = f"required node {c.spec.name} exited with code {code}"
                if code != 0:
                    self.lost.append({"name": c.spec.name, "exit_code": code, "at_s": round(time.monotonic() - self._t0, 3),
                                      "respawned": False, "required": True, "info": (c.status or {}).get("info", "")})
                    self._exit_code = 1
            for n in self.lost:  # a node's last words come in its final heartbeat, maybe after its exit was seen
                c = next(c for c in self.children if c.spec.name == n["name"])
                if not n["respawned"]:
                    n["info"] = self._last_words(c) or n["info"]
            self.write_manifest("stopped")
        failures = [n for n in self.lost if n["exit_code"] != 0 and not n["respawned"]]
        if (failures or self.errors) and self._exit_code == 0:
            self._exit_code = 1  # the graph went on without a node, or the run's records are incomplete
        self._summary()
        if self.desc.post_run and not failed:
            self._post_run()
        return self._exit_code

    def _loop(self, control: Publisher, status: Subscriber, stop: dict) -> None:
        """Start the graph once every node is ready, then watch it until a reason to stop."""
        t0 = time.monotonic()
        started = False
        # lockstep: a run never starts with a node not ready (its first samples would go unheard), however loaded
        waits, said_late = self.waits_for_graph, False
        deadline = None
        last_start_sent = 0.0
        last_draw = 0.0
        while True:
            now = time.monotonic()
            self._read_status(status)
            if stop["sig"] is not None:
                self._stop_reason = "interrupted (SIGINT)" if stop["sig"] == signal.SIGINT else "terminated (SIGTERM)"
                return
            if not started:
                late = [c.spec.name for c in self.children if not c.spec.is_exec
                        and not (c.status and c.status["state"] in ("ready", "running"))
                        and (c.alive or not waits)]  # lockstep: a node that ended unready is the watch's (below)
                overdue = late and now - t0 > self.desc.startup_timeout_s
                if overdue and waits and not said_late:
                    said_late = True
                    self._say(f"[launch] not every node reported ready within {self.desc.startup_timeout_s:g} s: "
                              f"{', '.join(late)}; the {self.desc.clock} clock waits for them (a run started without "
                              f"them would differ)")
                if not late or (overdue and not waits):
                    if late:
                        self._say(f"[launch] not every node reported ready within {self.desc.startup_timeout_s:g} s: {', '.join(late)}; starting anyway")
                    started = True
                    self.graph_started_at = now
                    if self.desc.duration_s > 0:
                        deadline = now + self.desc.duration_s
                    self.write_manifest("running")
                    self._say(f"[launch] graph started after {now - t0:.2f} s" + (f", running for {self.desc.duration_s:g} s" if deadline else ", Ctrl-C to stop"))
                    for cpus, budget in self.rt_budgets.items():
                        fifo = len({self._process_name(c) for c in self.children if self._priority(c) > 0 and self._cpus(c) == cpus})
                        if fifo > budget.budget_cores:  # each could take a core: only their measured share is watched
                            self._say(f"[launch] {fifo} SCHED_FIFO nodes on {budget.budget_cores:.2f} cores of realtime "
                                      f"budget{_on_cpus(cpus)}: past {budget.limit_cores:.2f} cores the lower priorities go "
                                      f"to the normal scheduler")
            if started and now - last_start_sent > 0.1:
                # repeated so that respawned nodes start too; nodes ignore it once running
                control.publish(CONTROL_TOPIC, Event, Event.make(name="start"))
                last_start_sent = now
            if deadline is not None and now >= deadline:
                self._stop_reason = f"duration {self.desc.duration_s:g} s reached"
                return
            if self._watch_children(now):
                return
            ending = [c for c in self.children if self._required(c) and c.alive and c.status
                      and c.status["state"] == "stopping"]
            if ending:  # it ends the run on its own and says so before its teardown: the rest stop beside it
                self._ending = ending
                self._stop_reason = f"required node {ending[0].spec.name} is ending the run"
                self.write_manifest("stopping")
                return
            if started:
                self._check_realtime_budget(now)
                self._check_stalls(now)
            if self.console and now - last_draw > 0.5:
                self._draw()
                last_draw = now
            time.sleep(0.02)

    def _check_stalls(self, now: float) -> None:
        """A container none of whose nodes said a word (node_status, every status period) for its ``stall_timeout_s``
        is stalled: it is killed (SIGKILL), and its end is a required node's death, seen by the next watch. Its brake
        cannot release from a stalled loop: the device's driver timeout is the backstop meanwhile (docs/safety.md).
        On the realtime clock only, silence counted from the graph's start: a lockstep node's heartbeats run on
        simulated time, which stands still before the start and whenever any node of the graph is late."""
        if self.desc.clock != "realtime":
            return
        for con in self.containers.values():
            members = [c for c in self.children if c.spec.container == con.name and c.alive]
            if not members or con.name in self.stalled:
                continue
            silent_s = now - max(self.graph_started_at, *(max(c.status_at, c.started_at) for c in members))
            if silent_s > con.stall_timeout_s:
                self.stalled[con.name] = round(silent_s, 3)
                self._say(f"[launch] container {con.name}: no node_status from its nodes for {silent_s:.2f} s "
                          f"(stall_timeout_s = {con.stall_timeout_s:g}): stalled, killed")
                self._signal(members[0], signal.SIGKILL)
                self.write_manifest("running")

    def _post_run(self) -> None:
        """The launch file's post-run step (``report = true``: ``phd report`` on the run): a child process,
        in the directory ``phd launch`` runs in, its stderr shown and its stdout too unless quiet. Its
        failure never changes the exit code: the run itself is complete and logged."""
        cmd = self.desc.post_run
        sys.stdout.flush()  # the summary comes first
        try:
            code = subprocess.run(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL if self.quiet else None,
                                  env={**os.environ, "PHD_RUN_DIR": self.run_dir}).returncode
        except OSError as exc:
            code = f"not started: {exc}"
        except KeyboardInterrupt:  # Ctrl-C ends the step (subprocess.run kills it); the launcher returns as usual
            code = "interrupted"
        if code != 0:
            print(f"[launch] post-run step failed ({f'exit code {code}' if isinstance(code, int) else code}): "
                  f"{' '.join(cmd)}", file=sys.stderr)

    def _read_status(self, sub: Subscriber) -> None:
        by_name = {c.spec.name: c for c in self.children}
        for frame, payload in sub.recv_pending():
            if payload is None or split_topic(frame) != STATUS_TOPIC:
                continue
            try:
                msg = decode(payload, NodeStatus)
            except MessageError:
                continue
            c = by_name.get(msg["node"])
            if c is not None and c.proc is not None and msg["pid"] == c.proc.pid:
                c.status = msg
                c.status_at = time.monotonic()

    def _watch_children(self, now: float) -> bool:
        """Handle exits: respawn, or stop the graph for a required node. True to stop."""
        changed = False
        stop_for = []  # required nodes gone in this pass: every exit of the pass is recorded before stopping
        for c in self.children:
            if c.respawn_at is not None:
                if now < c.respawn_at:
                    continue
                c.restarts += 1
                changed = True
                if self._spawn(c):
                    self._say(f"[launch] {c.spec.name}: respawned (restart {c.restarts}), pid {c.proc.pid}")
                    continue
            if c.proc is None and c.start_error:  # a respawn that could not start: an exit with 127, now
                code, what = 127, c.start_error
            elif c.proc is None or c.proc.poll() is None:
                continue
            else:
                code, what = c.proc.returncode, f"exited with code {c.proc.returncode}"
            if len(c.exit_codes) == c.restarts:
                self._record_exit(c, code, what, now)
                changed = True
                if self._required(c):
                    stop_for.append((c, code, what))
                    continue
                if c.spec.respawn and (c.spec.respawn_max <= 0 or c.restarts < c.spec.respawn_max):
                    c.respawn_at = now + c.spec.respawn_delay_s
                elif c.spec.respawn:
                    self._say(f"[launch] {c.spec.name}: not respawned again (respawn_max = {c.spec.respawn_max})")
        if stop_for:
            c, code, what = stop_for[0]
            self._stop_reason = f"required node {c.spec.name} {what}" + "".join(
                f" (and {o.spec.name} {w})" for o, _, w in stop_for[1:])
            self._exit_code = 1 if any(code for _, code, _ in stop_for) else 0
            self.write_manifest("stopping")
            return True
        if changed:
            self.write_manifest("running")
        # every exit recorded, by this pass or an earlier one: a node that exited after its poll above (while
        # graph.json was written) is not alive now, but its code is not yet in exit_codes; the next pass has it
        if all(len(c.exit_codes) > c.restarts and c.respawn_at is None for c in self.children):
            failed = [c.spec.name for c in self.children if c.exit_codes and c.exit_codes[-1] != 0]
            self._stop_reason = "all nodes exited" + (f" ({', '.join(failed)} with an error)" if failed else "")
            self._exit_code = 1 if failed else 0
            return True
        return False

    def _record_exit(self, c: Child, code: int, what: str, now: float) -> None:
        """A node's exit, seen: its code, and in ``lost`` unless a required node ended with 0."""
        c.exit_codes.append(code)
        self._say(f"[launch] {c.spec.name}: {what}")
        required = self._required(c)
        if not required or code != 0:  # a required node's failure too: it is what ended the run
            respawn = not required and c.spec.respawn and (c.spec.respawn_max <= 0 or c.restarts < c.spec.respawn_max)
            self.lost.append({"name": c.spec.name, "exit_code": code, "at_s": round(now - self._t0, 3),
                              "respawned": respawn, "required": required, "info": (c.status or {}).get("info", "")})

    def _record_unseen_exits(self) -> None:
        """The nodes that exited on their own after the last watch, before the graph is stopped (the pass that
        decided to stop polled them still running): recorded as a watch would have; only the exits of the
        launcher's signals are left to ``_stop_all``."""
        now = time.monotonic()
        for c in self.children:
            if (c.proc is not None and not c.alive and len(c.exit_codes) == c.restarts and c.respawn_at is None
                    and c not in self._ending):  # a required node ending the run: its exit is the run's (run)
                self._record_exit(c, c.proc.returncode, f"exited with code {c.proc.returncode}", now)

    def _stop_all(self) -> None:
        self._record_unseen_exits()
        # node modules first, then plain executables: those are often the infrastructure the
        # nodes use (a CAN bus server), and a node's teardown still needs it (zero brake current);
        # the recorders (subscribes_all: the logger, the live view) after the other modules, so that
        # they take the others' last words (the brakes' final zero current, every final node_status),
        # as the in-process executor does
        modules = [c for c in self.children if not c.spec.is_exec]
        for group in ([c for c in modules if not c.spec.subscribes_all], [c for c in modules if c.spec.subscribes_all],
                      [c for c in self.children if c.spec.is_exec]):
            self._stop_group(group)
        for c in self.children:
            if c.proc is not None:
                c.proc.wait()
                if len(c.exit_codes) == c.restarts:
                    c.exit_codes.append(c.proc.returncode)

    def _stop_group(self, group: list) -> None:
        timeout = self.desc.stop_timeout_s
        for sig, wait in ((signal.SIGINT, timeout), (signal.SIGTERM, 2.0), (signal.SIGKILL, 2.0)):
            alive = [c for c in group if c.alive]
            if not alive:
                break
            for c in alive:
                if sig != signal.SIGINT or c not in self._ending:  # those stop already: they get the time, not a signal
                    self._signal(c, sig)
            end = time.monotonic() + wait
            while time.monotonic() < end and any(c.alive for c in alive):
                time.sleep(0.01)
            if sig != signal.SIGINT:
                for c in alive:
                    if not c.alive:
                        self._say(f"[launch] {c.spec.name}: stopped by {signal.Signals(sig).name}")

    def _last_words(self, c: Child) -> str:
        """The last line a node said: its final heartbeat's info (it arrives even when its stderr is on a
        full disk), else the last line of its stderr file (a node that died before its heartbeat was heard)."""
        info = ((c.status or {}).get("info") or "").strip()
        if info:
            return info.splitlines()[-1]
        try:
            with open(self._log_path(c, "stderr"), "rb") as fh:
                fh.seek(max(0, os.fstat(fh.fileno()).st_size - 4096))
                lines = fh.read().decode(errors="replace").strip().splitlines()
        except OSError:
            return ""
        return lines[-1] if lines else ""

    def _cleanup_sockets(self) -> None:
        if self.ipc_dir and os.path.isdir(self.ipc_dir):
            shutil.rmtree(self.ipc_dir, ignore_errors=True)

    # -- console ----------------------------------------------------------
    def _realtime_record(self) -> dict:
        groups = [{"cpus": list(cpus), "budget_cores": b.budget_cores if math.isfinite(b.budget_cores) else None,
                   "limit_cores": b.limit_cores if math.isfinite(b.budget_cores) else None, "peak_fifo_cores": b.peak_cores}
                  for cpus, b in self.rt_budgets.items()]
        finite = [g for g in groups if g["budget_cores"] is not None]
        return {"budget_cores": sum(g["budget_cores"] for g in finite) if finite else None,
                "limit_cores": sum(g["limit_cores"] for g in finite) if finite else None,
                "peak_fifo_cores": max((g["peak_fifo_cores"] for g in groups), default=0.0), "groups": groups,
                "demoted": list(self.demoted), "over_budget": self.over_budget}

    def _check_realtime_budget(self, now: float) -> None:
        """Once per window: the FIFO nodes' CPU share of each pinned set of CPUs; past its limit the lowest-priority
        one goes to the normal scheduler (see ``graph/rtbudget.py``)."""
        for cpus, budget in self.rt_budgets.items():
            if not math.isfinite(budget.budget_cores):
                continue
            if budget.start_s is not None and now - budget.start_s < budget.window_s:
                continue  # no /proc reads between windows
            fifo, pids = {}, {}
            for c in self.children:
                name = self._process_name(c)  # a container once, under its own name
                if (c.alive and name not in fifo and self._priority(c) > 0 and self._cpus(c) == cpus
                        and is_fifo(c.proc.pid)):
                    cpu = process_cpu_s(c.proc.pid)
                    if cpu is not None:
                        fifo[name], pids[name] = (self._priority(c), cpu), c.proc.pid
            share = budget.sample(time.monotonic(), fifo)  # the time of the reads: a loaded launcher lags its loop
            if share is None or not share.over:
                continue
            if share.demote is None:
                if not self.over_budget:
                    self.over_budget = True
                    self._say(f"[launch] realtime budget{_on_cpus(cpus)}: the SCHED_FIFO nodes used {share.cores:.2f} "
                              f"cores, over {budget.limit_cores:.2f} of the kernel's {budget.budget_cores:.2f}, with only "
                              f"the control chain left at FIFO: expect throttling stalls")
                    self.write_manifest("running")
                continue
            if demote(pids[share.demote]):
                self.demoted.append({"node": share.demote, "fifo_cores": round(share.cores, 3)})
                self._say(f"[launch] realtime budget{_on_cpus(cpus)}: the SCHED_FIFO nodes used {share.cores:.2f} cores, "
                          f"over {budget.limit_cores:.2f} of the kernel's {budget.budget_cores:.2f}: "
                          f"{share.demote} moved to the normal scheduler")
                self.write_manifest("running")

    def _say(self, text: str) -> None:
        if self.quiet:
            return
        if self.console and self._lines_drawn:
            sys.stdout.write(f"\x1b[{self._lines_drawn}F\x1b[J")
            self._lines_drawn = 0
        print(text, flush=True)

    def status_lines(self) -> list[str]:
        lines = []
        now = time.monotonic()
        for c in self.children:
            st = c.status
            if c.spec.is_exec:
                state = "alive" if c.alive else "exited"
                lines.append(f"  {c.spec.name:<22} {state:<9} pid {c.proc.pid if c.proc else '-':<8} (executable)")
                continue
            state = st["state"] if st and c.alive else ("respawning" if c.respawn_at else ("alive" if c.alive else "exited"))
            if st and now - c.status_at > 3 * 0.5 + 1.0 and c.alive:
                state = "silent"
            rate = ""
            if st and st["rates_hz"]:
                topic, hz = max(st["rates_hz"].items(), key=lambda kv: kv[1])
                rate = f"{topic} {hz:8.1f} Hz"
            cnt = st["counters"] if st else {}
            errs = cnt.get("decode_errors", 0) + cnt.get("handler_errors", 0)
            shown = f"\x1b[{_STATE_COLOURS[state]}m{state:<9}\x1b[0m" if self.colour and state in _STATE_COLOURS else f"{state:<9}"
            lines.append(f"  {c.spec.name:<22} {shown} pid {c.proc.pid if c.proc else '-':<8} {rate:<32} rx {cnt.get('received', 0):>8} err {errs}")
        return lines

    def _draw(self) -> None:
        if self._lines_drawn:
            sys.stdout.write(f"\x1b[{self._lines_drawn}F\x1b[J")
        lines = self.status_lines()
        sys.stdout.write("\n".join(lines) + "\n")
        sys.stdout.flush()
        self._lines_drawn = len(lines)

    def _summary(self) -> None:
        if self.quiet:
            return
        if self.console and self._lines_drawn:
            sys.stdout.write(f"\x1b[{self._lines_drawn}F\x1b[J")
            self._lines_drawn = 0
        print(f"[launch] stopped: {self._stop_reason or 'all nodes exited'}")
        print(f"  {'node':<22} {'exit':>5} {'restarts':>8} {'received':>9} {'published':>9} {'dropped':>8} {'decode_err':>10}")
        for c in self.children:
            cnt = (c.status or {}).get("counters", {})
            code = c.exit_codes[-1] if c.exit_codes else "-"
            print(f"  {c.spec.name:<22} {code!s:>5} {c.restarts:>8} {cnt.get('received', 0):>9} {cnt.get('published', 0):>9} "
                  f"{cnt.get('dropped', 0):>8} {cnt.get('decode_errors', 0):>10}")
        for c in self.children:  # a recorder that knows it lost messages (seq gaps) says so
            cnt = (c.status or {}).get("counters", {})
            if cnt.get("lost"):
                by_topic = ", ".join(f"{k[5:]} {v}" for k, v in sorted(cnt.items()) if k.startswith("lost:"))
                print(f"  {c.spec.name} LOST {cnt['lost']} messages (seq gaps): {by_topic}; see 'phd log info'")
        for c in self.children:  # peers turned away: a failed CURVE or ZAP handshake, plain tcp on CURVE
            refused = (c.status or {}).get("counters", {}).get("refused_peers", 0)
            if refused:
                print(f"  {c.spec.name} refused {refused} peers (failed CURVE/ZAP handshakes: unknown key or plain tcp)")
        for n in self.lost:
            then = ("required: the graph stopped" if n.get("required") else
                    "respawned" if n["respawned"] else "the graph went on without it")
            print(f"  lost {n['name']}: exit code {n['exit_code']} at {n['at_s']:.2f} s ({then})"
                  + (f": {n['info']}" if n["info"] and n["exit_code"] != 0 else ""))
        for c in self.children:  # what a failed node said last
            info = self._last_words(c)
            if c.exit_codes and c.exit_codes[-1] != 0 and info and not any(n["name"] == c.spec.name for n in self.lost):
                print(f"  {c.spec.name}: {info}")
        for e in self.errors:
            print(f"  launcher error: {e}")
        print(f"  run directory: {self.run_dir}")
