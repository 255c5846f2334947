"""Launch files: TOML experiment descriptions, checked and wired before anything starts.

A launch file has the tables ``[launch]`` (name, description, duration_s,
startup_timeout_s, and the graph's clock: ``clock``, ``rate_hz``,
``lockstep_timeout_s``, read from the top file only), ``[args.NAME]`` (default, choices, doc), ``[params]``
(global parameters, given to every node that declares them), ``[[include]]``
(file, namespace, args), ``[[node]]``, ``[[external]]`` (topics published
outside this graph) and ``[[container]]`` (nodes composed into one process: :class:`ContainerSpec`). ``${name}`` substitutes an argument; a value that is
exactly ``"${name}"`` takes the argument's type. Built-ins: ``${run_dir}``,
``${launch_dir}``, ``${python}`` (this interpreter), ``${env:NAME}``,
``${free_port:NAME}`` (a free TCP port on 127.0.0.1, the same for every use of
NAME in one launch). A node or include with ``if = false`` (typically
``if = "${some_bool_arg}"``) is left out of the graph.

Every mistake raises :class:`LaunchError` naming the file, the key and what
was expected; :func:`load_launch` does all the checking and the wiring, so a
bad file is rejected before any process starts. Among the checks: a plain
executable's command must exist (a path to an executable file, or a name on
PATH); a global parameter must be declared by at least one node of the launch
(nodes and includes left out by ``if`` count); an include's ``args`` must be
arguments of the included file; times (``[launch]``, ``respawn_delay_s``) and
command-line numbers must be finite.
"""

from __future__ import annotations

import importlib
import math
import os
import re
import shutil
import socket
import sys
import tomllib
from dataclasses import dataclass, field
from typing import Any

from passive_haptics.errors import KeyedError, PassiveHapticsError
from passive_haptics.graph.auth import load_public, load_secret
from passive_haptics.graph.clock import CLOCKS, DEFAULT_LOCKSTEP_TIMEOUT_S, DEFAULT_OFFSET_WINDOW, DEFAULT_RATE_HZ, PEER_CLOCKS, make_clock
from passive_haptics.graph.node import STATUS_TOPIC, ParameterError, find_node_class
from passive_haptics.graph.runner import resolve_module
from passive_haptics.messages import REGISTRY, value_text
from passive_haptics.messages.schema import NAME_MAX_BYTES


class LaunchError(PassiveHapticsError):
    """A mistake in a launch file: ``file: key: what was expected`` (``file``, ``key``, ``expected``)."""

    def __init__(self, file: str, key: str, expected: str):
        self.file, self.key, self.expected = file, key, expected
        super().__init__(f"{file}: {key}: {expected}" if key else f"{file}: {expected}")


LAUNCH_KEYS = {"name": str, "description": str, "duration_s": (int, float), "startup_timeout_s": (int, float),
               "stop_timeout_s": (int, float), "report": bool, "post_run": list, "clock": str, "rate_hz": (int, float),
               "lockstep_timeout_s": (int, float), "curve_key": str, "allowed_keys": list, "insecure_plain_tcp": bool,
               "executor": str, "realtime_cpus": (str, list)}
# the graph's CURVE keys and its opt-out (graph/auth.py, docs/safety.md): the top file's only
CURVE_KEYS = ("curve_key", "allowed_keys", "insecure_plain_tcp")
# What `report = true` runs once the graph has stopped: the experiment report of the run (summary, plots).
REPORT_COMMAND = ("${python}", "-m", "passive_haptics.cli", "report", "${run_dir}")
EXECUTORS = ("processes", "inproc")  # one process per node (graph.launcher), or all in this one (graph.inproc)
CLOCK_KEYS = ("clock", "rate_hz", "lockstep_timeout_s")  # the graph's clock: the top file's, given to every node
MAX_RATE_HZ = 20000.0
ARG_KEYS = {"default", "choices", "doc"}
INCLUDE_KEYS = {"file", "namespace", "args", "if", "unless"}
NODE_KEYS = {"name", "module", "exec", "namespace", "params", "remap", "respawn", "respawn_delay_s",
             "respawn_max", "required", "env", "optional", "if", "unless", "realtime_priority", "realtime_cpus", "port"}
EXTERNAL_KEYS = {"topic", "type", "endpoint"}
EXTERNAL_OPTIONAL_KEYS = {"server_key", "clock", "clock_window"}
# how a subscriber judges the staleness of an external publisher's stamps (graph/clock.py PeerClock)
EXTERNAL_CLOCKS = PEER_CLOCKS
CONTAINER_KEYS = {"name", "nodes", "realtime_priority", "realtime_cpus", "stall_timeout_s", "if", "unless"}
DEFAULT_STALL_TIMEOUT_S = 2.0  # a container's node_status silent this long (realtime clock): stalled, killed
TOP_KEYS = {"launch", "args", "params", "include", "node", "external", "container"}
_SUBST = re.compile(r"\$\{([^}]*)\}")
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_TOPIC = re.compile(r"^[A-Za-z_][A-Za-z0-9_/]*$")
# A node's full name names its socket (ipc paths are ≤ 107 bytes) and its files; a topic name is a
# message's first frame, bounded like every name on the bus (messages/schema.py).
NODE_NAME_MAX = 64
MAX_DEPTH = 16  # tables and arrays in tables and arrays: deeper is no launch file


@dataclass
class NodeSpec:
    """One process of the graph after substitution, checks and wiring."""

    name: str  # full name: namespace/name
    file: str
    key: str
    module: str = ""  # node module (resolved dotted path), or '' for an executable
    exec: list = field(default_factory=list)
    params: dict = field(default_factory=dict)
    publishes: dict = field(default_factory=dict)  # port -> {"topic", "type"}
    subscribes: dict = field(default_factory=dict)  # port -> {"topic", "type", "optional"}
    respawn: bool = False
    respawn_delay_s: float = 1.0
    respawn_max: int = 3
    required: bool = False
    env: dict = field(default_factory=dict)
    subscribes_all: bool = False  # a recorder: wired to every topic
    realtime_priority: int = 0  # SCHED_FIFO priority 1-99 for a control-loop node (0: the normal scheduler)
    realtime_cpus: tuple | None = None  # its CPUs when the graph pins on the realtime clock (None: the graph's)
    port: int = 0  # its publisher's tcp port with --transport tcp (0: a free one); peers' [[external]] name it
    queue_hwm: int = 0  # a recorder's: the ZeroMQ queues toward it must hold this many messages per peer (0: default)
    sample_rate_hz: float = 0.0  # a viewer's: the sampled feed it reads, samples per second per topic (0: none)
    output_files: dict = field(default_factory=dict)  # parameter -> file in the run directory only this node writes
    # why it cannot share a process with other nodes ('' when it can; Node.composable_reason)
    separate: str = ""
    container: str = ""  # the [[container]] it runs in ('' : a process of its own)

    @property
    def is_exec(self) -> bool:
        return not self.module


@dataclass
class ContainerSpec:
    """One process that runs several nodes on the container executor (graph/container.py), as ROS 2's
    component container: the nodes' own names, topics and parameters, one loop, one SCHED_FIFO priority."""

    name: str
    file: str
    key: str
    nodes: list  # full names, in the graph's order
    realtime_priority: int = 0  # 0 in the file: the highest of its nodes'
    realtime_cpus: tuple | None = None  # None: its nodes' (node_cpus)
    stall_timeout_s: float = DEFAULT_STALL_TIMEOUT_S
    required: bool = False  # one of its nodes is: its death stops the run


@dataclass
class LaunchDescription:
    name: str
    file: str
    description: str
    args: dict
    duration_s: float
    startup_timeout_s: float
    stop_timeout_s: float
    report: bool
    nodes: list[NodeSpec]
    topics: dict  # topic -> {"type", "publisher", "subscribers", "endpoint" (externals)}
    files: list[str]  # every launch file read
    declared_args: dict = field(default_factory=dict)  # name -> file, default, value, choices, doc
    post_run: list = field(default_factory=list)  # the command run after the graph stopped ([]: none)
    clock: str = "realtime"  # the graph's clock, rate and lockstep wait ([launch] of the top file)
    rate_hz: float = DEFAULT_RATE_HZ
    lockstep_timeout_s: float = DEFAULT_LOCKSTEP_TIMEOUT_S
    realtime_cpus: tuple = ()  # [launch] realtime_cpus: the realtime-priority nodes' CPUs on the realtime clock (): any
    # [launch] curve_key / allowed_keys / insecure_plain_tcp, checked: {"secret_file", "public_key", "where",
    # "allowed": [{"file", "public_key"}], "insecure_plain_tcp", "file"} (paths absolute, keys Z85 text)
    curve: dict = field(default_factory=dict)
    executor: str = "processes"  # [launch] executor of the top file; phd launch --inproc / --processes override it
    containers: list = field(default_factory=list)  # [[container]]: ContainerSpec, each node in at most one
    # what it was loaded from, to load it again once the run directory is known (``${run_dir}``):
    # {"path", "overrides", "document", "run_dir"} (document: the top file's tables when built in code, else None)
    source: dict = field(default_factory=dict)

    def node(self, name: str) -> NodeSpec:
        return next(n for n in self.nodes if n.name == name)

    def container(self, name: str) -> ContainerSpec:
        return next(c for c in self.containers if c.name == name)


def _type_name(kind) -> str:
    return value_text(float if isinstance(kind, tuple) else kind)  # a tuple: (int, float), a number


def _describe(value: Any) -> str:
    return f"{type(value).__name__} {value!r:.60}"


class _Loader:
    def __init__(self, overrides: dict[str, str], run_dir: str, documents: dict[str, dict] | None = None):
        self.overrides = dict(overrides)
        self.documents = documents or {}  # path -> its tables, for a description built in code (no file)
        self.used_overrides: set[str] = set()
        self.run_dir = run_dir
        self.ports: dict[str, int] = {}
        self.files: list[str] = []
        self.stack: list[str] = []  # the include chain being read, for cycle detection
        self.realtime_cpus: tuple = ()
        self.nodes: list[NodeSpec] = []
        self.externals: list[tuple[str, str, dict]] = []
        self.containers: list[tuple[str, str, dict]] = []  # (file, key, table with full node names)
        self.global_params: dict[str, tuple[Any, str, str]] = {}  # name -> (value, file, key)
        self.global_raw: dict[str, Any] = {}  # name -> the value as written (before substitution)
        self.top_scope: dict[str, Any] = {}
        self.declared: dict[str, dict] = {}  # every argument of every file read, for --show-args
        # parameter names declared by the node modules of the launch; also those of nodes and includes
        # left out by `if = false`, so a global parameter shared with them is not taken for a typo
        self.declared_params: set[str] = set()
        self.scanned: set[str] = set()  # left-out files already scanned for declarations
        self.clock = make_clock()  # the graph's, from the top file's [launch]: what check_clock sees
        self.clock_where = ("", "launch.clock")  # (file, key) a clock error is reported at
        self.curve: dict = {}
        # parameters every node of the graph must resolve alike (a Params class's ``graph_wide``, e.g. the
        # design): name -> [(value, node, where it was set: (file, key), or None for the default)]
        self.graph_wide: dict[str, list] = {}
        # what several nodes say of the one device (a Params class's ``device_facts()``, e.g. the drive's
        # current limit): name -> [(value, node, parameter, (file, key), set explicitly)]
        self.device_facts: dict[str, list] = {}

    # -- substitution -----------------------------------------------------
    def subst(self, value: Any, scope: dict, file: str, key: str) -> Any:
        if isinstance(value, str):
            whole = _SUBST.fullmatch(value)
            if whole:
                return self._resolve(whole.group(1), scope, file, key)
            return _SUBST.sub(lambda m: str(self._resolve(m.group(1), scope, file, key)), value)
        if isinstance(value, list):
            return [self.subst(v, scope, file, f"{key}[{i}]") for i, v in enumerate(value)]
        if isinstance(value, dict):
            return {k: self.subst(v, scope, file, f"{key}.{k}") for k, v in value.items()}
        return value

    def _resolve(self, expr: str, scope: dict, file: str, key: str) -> Any:
        if expr == "run_dir":
            return self.run_dir
        if expr == "launch_dir":
            return os.path.dirname(os.path.abspath(file))
        if expr == "python":
            return sys.executable
        if expr.startswith("env:"):
            name = expr[4:]
            if name not in os.environ:
                raise LaunchError(file, key, f"${{{expr}}}: environment variable {name} is not set")
            return os.environ[name]
        if expr.startswith("free_port:"):
            name = expr[len("free_port:"):]
            if name not in self.ports:
                with socket.socket() as s:
                    s.bind(("127.0.0.1", 0))
                    self.ports[name] = s.getsockname()[1]
            return self.ports[name]
        if expr in scope:
            return scope[expr]
        known = ", ".join(sorted(scope)) or "none"
        raise LaunchError(file, key, f"unresolved ${{{expr}}}: no such argument (declared: {known}; built-ins: run_dir, launch_dir, python, env:NAME, free_port:NAME)")

    # -- files ------------------------------------------------------------
    def read(self, path: str, ref: str, ref_key: str) -> dict:
        if path in self.documents:  # built in code: checked as a file's tables, never copied to the run
            data = self.documents[path]
            _check_depth(data, path)
            for k in data:
                if k not in TOP_KEYS:
                    raise LaunchError(path, k, f"unknown key (expected one of: {', '.join(sorted(TOP_KEYS))})")
            return data
        if not os.path.isfile(path):
            raise LaunchError(ref, ref_key, f"launch file {path} does not exist")
        try:
            with open(path, "rb") as fh:
                data = tomllib.load(fh)
        except tomllib.TOMLDecodeError as exc:
            raise LaunchError(path, "", f"TOML syntax error: {exc}") from None
        except RecursionError:  # tomllib parses nested arrays recursively
            raise LaunchError(path, "", f"expected values nested at most {MAX_DEPTH} levels deep") from None
        _check_depth(data, path)
        if os.path.abspath(path) in self.stack:
            raise LaunchError(ref, ref_key, f"{path} includes itself (include cycle)")
        if os.path.abspath(path) not in self.files:
            self.files.append(os.path.abspath(path))
        for k in data:
            if k not in TOP_KEYS:
                raise LaunchError(path, k, f"unknown key (expected one of: {', '.join(sorted(TOP_KEYS))})")
        return data

    def args_scope(self, data: dict, file: str, given: dict, top: bool) -> dict:
        args = data.get("args", {})
        if not isinstance(args, dict):
            raise LaunchError(file, "args", "expected a table of [args.NAME] tables")
        scope = {}
        for name, decl in args.items():
            key = f"args.{name}"
            if not _NAME.match(name):
                raise LaunchError(file, key, "argument names are letters, digits and _")
            if not isinstance(decl, dict):
                raise LaunchError(file, key, "expected a table with 'default' (and optional 'choices', 'doc')")
            for k in decl:
                if k not in ARG_KEYS:
                    raise LaunchError(file, f"{key}.{k}", f"unknown key (expected one of: {', '.join(sorted(ARG_KEYS))})")
            default = decl.get("default")
            choices = decl.get("choices")
            if choices is not None and not isinstance(choices, list):
                raise LaunchError(file, f"{key}.choices", "expected a list")
            if name in self.overrides:  # the command line reaches every file's arguments, as in ROS 2
                value = _parse_override(self.overrides[name], default, file, key)
                self.used_overrides.add(name)
            elif name in given:
                value = given[name]
            elif default is not None:
                value = self.subst(default, scope, file, f"{key}.default")  # built-ins and earlier arguments
            else:
                raise LaunchError(file, key, f"argument '{name}' has no default: give it on the command line as {name}=VALUE")
            if choices is not None and value not in choices:
                raise LaunchError(file, key, f"expected one of {choices}, got {value!r}")
            scope[name] = value
            self.declared.setdefault(name, {"file": file, "default": default, "value": value,
                                            "choices": choices, "doc": decl.get("doc", "")})
        return scope

    def load(self, path: str, given: dict, namespace: str, top: bool, ref: str = "", ref_key: str = "",
             explicit: tuple = ()) -> dict:
        data = self.read(path, ref or path, ref_key)
        declared = data.get("args", {})
        for name in explicit:  # an include's `args = {...}`: each must be an argument of the included file
            if not isinstance(declared, dict) or name not in declared:
                known = ", ".join(sorted(declared)) if isinstance(declared, dict) and declared else "none"
                raise LaunchError(ref, f"{ref_key.rsplit('.', 1)[0]}.args.{name}",
                                  f"{os.path.relpath(path, os.path.dirname(ref) or '.')} declares no argument '{name}' "
                                  f"(its [args]: {known})")
        self.stack.append(os.path.abspath(path))
        try:
            return self._load(data, path, given, namespace, top)
        finally:
            self.stack.pop()

    def _load(self, data: dict, path: str, given: dict, namespace: str, top: bool) -> dict:
        scope = self.args_scope(data, path, given, top)
        if top:
            self.top_scope = dict(scope)
        launch = data.get("launch", {})
        if not isinstance(launch, dict):
            raise LaunchError(path, "launch", "expected a table")
        for k in launch:
            if k not in LAUNCH_KEYS:
                raise LaunchError(path, f"launch.{k}", f"unknown key (expected one of: {', '.join(sorted(LAUNCH_KEYS))})")
        launch = self.subst(launch, scope, path, "launch")
        if "post_run" in launch:
            if launch.get("report") is True:
                raise LaunchError(path, "launch.post_run", "expected either report = true (the experiment report) or "
                                                           "post_run (another command after the run), not both")
            launch["post_run"] = _command(launch["post_run"], {}, path, "launch.post_run")
        elif launch.get("report") is True:
            launch["post_run"] = _command(self.subst(list(REPORT_COMMAND), scope, path, "launch.report"), {}, path, "launch.report")
        for k, v in launch.items():
            kind = LAUNCH_KEYS[k]
            if k in CURVE_KEYS and not top:
                raise LaunchError(path, f"launch.{k}", "the graph's keys are the top launch file's: set them there")
            if kind is list:
                continue  # post_run, allowed_keys: checked apart
            if k == "realtime_cpus":
                cpus = cpu_set(v, path, "launch.realtime_cpus")
                if top:  # an included experiment's is checked, the top file's is the graph's
                    self.realtime_cpus = cpus
                continue
            if not isinstance(v, kind) or isinstance(v, bool) and kind is not bool:
                raise LaunchError(path, f"launch.{k}", f"expected {_type_name(kind)}, got {_describe(v)}")
            if k in CLOCK_KEYS and not top and v != getattr(self.clock, {"clock": "name"}.get(k, k)):
                # an included experiment may name the clock it runs on, as long as it is the graph's
                raise LaunchError(path, f"launch.{k}", f"the graph's clock is the top launch file's "
                                  f"({self.clock_where[0]}: {k} = {getattr(self.clock, {'clock': 'name'}.get(k, k))!r}); "
                                  f"this included file asks for {v!r}: pass it on as an argument")
            if k == "executor" and (not top or v not in EXECUTORS):
                raise LaunchError(path, "launch.executor", f"expected one of {list(EXECUTORS)}, got {v!r}" if top else
                                  "the executor is the top launch file's: not in an included file")
            if k == "clock" and v not in CLOCKS:
                raise LaunchError(path, "launch.clock", f"expected one of {list(CLOCKS)}, got {v!r}")
            if k == "rate_hz" and not (_finite(v) and 1.0 <= v <= MAX_RATE_HZ):
                raise LaunchError(path, "launch.rate_hz", f"expected a sample rate from 1 to {MAX_RATE_HZ:g} Hz, got {v!r}")
            if kind is not bool and kind is not str and not (_finite(v) and v >= 0):
                raise LaunchError(path, f"launch.{k}", f"expected a finite number of seconds ≥ 0, got {v!r}")
        if top:
            self.curve = _curve_keys(launch, path)
            self.clock = make_clock(launch.get("clock", "realtime"), float(launch.get("rate_hz", DEFAULT_RATE_HZ)),
                                    float(launch.get("lockstep_timeout_s", DEFAULT_LOCKSTEP_TIMEOUT_S)))
            self.clock_where = (path, "launch.clock")
        params = data.get("params", {})
        if not isinstance(params, dict):
            raise LaunchError(path, "params", "expected a table of global parameters")
        for k, v in self.subst(params, scope, path, "params").items():
            self.global_params.setdefault(k, (v, path, f"params.{k}"))  # the top file is read first: it wins
            self.global_raw.setdefault(k, params[k])
        for i, inc in enumerate(_table_list(data, "include", path)):
            key = f"include[{i}]"
            _check_keys(inc, INCLUDE_KEYS, path, key)
            if "file" not in inc:
                raise LaunchError(path, key, "missing 'file'")
            inc = self.subst(inc, scope, path, key)
            if not _condition(inc, path, key):
                if isinstance(inc["file"], str) and isinstance(inc.get("args", {}), dict):
                    self.scan_declarations(os.path.join(os.path.dirname(path), inc["file"]), {**scope, **inc.get("args", {})})
                continue
            if not isinstance(inc["file"], str):
                raise LaunchError(path, f"{key}.file", f"expected a string, got {_describe(inc['file'])}")
            sub_ns = _join_ns(namespace, _ns_value(inc.get("namespace", ""), path, f"{key}.namespace"))
            sub_args = inc.get("args", {})
            if not isinstance(sub_args, dict):
                raise LaunchError(path, f"{key}.args", "expected a table")
            inc_path = os.path.join(os.path.dirname(path), inc["file"])
            # the including file's arguments reach the included file implicitly; the ones given in
            # `args` explicitly must be arguments it declares
            self.load(inc_path, {**scope, **sub_args}, sub_ns, False, path, f"{key}.file", explicit=tuple(sub_args))
        for i, node in enumerate(_table_list(data, "node", path)):
            self.node(node, scope, path, f"node[{i}]", namespace)
        for i, ext in enumerate(_table_list(data, "external", path)):
            key = f"external[{i}]"
            _check_keys(ext, EXTERNAL_KEYS | EXTERNAL_OPTIONAL_KEYS, path, key)
            ext = self.subst(ext, scope, path, key)
            for k in EXTERNAL_KEYS:
                if not isinstance(ext.get(k), str):
                    raise LaunchError(path, f"{key}.{k}", "expected a string")
            _external_peer(ext, path, key)
            if ext["type"] not in REGISTRY:
                raise LaunchError(path, f"{key}.type", f"unknown message type {ext['type']!r} (known: {', '.join(sorted(REGISTRY))})")
            if not re.match(r"^(ipc|tcp)://", ext["endpoint"]):
                raise LaunchError(path, f"{key}.endpoint", "expected an ipc:// or tcp:// endpoint")
            self.externals.append((path, key, ext))
        for i, con in enumerate(_table_list(data, "container", path)):
            self.container(con, scope, path, f"container[{i}]", namespace)
        return launch

    def container(self, raw: dict, scope: dict, file: str, key: str, namespace: str) -> None:
        """A [[container]] table, substituted and checked on its own; its nodes are checked against the graph
        once every file is read (:func:`_containers`). Node names are relative to the file's namespace."""
        _check_keys(raw, CONTAINER_KEYS, file, key)
        con = self.subst(raw, scope, file, key)
        if not _condition(con, file, key):
            return
        name = con.get("name")
        if not isinstance(name, str) or not _NAME.match(name):
            raise LaunchError(file, f"{key}.name", f"expected a container name (letters, digits, _), got {name!r}")
        key = f"{key} ({name})"
        nodes = con.get("nodes")
        if not isinstance(nodes, list) or not nodes or not all(isinstance(n, str) and n for n in nodes):
            raise LaunchError(file, f"{key}.nodes", f"expected a non-empty list of node names, got {nodes!r}")
        con["name"] = _join_ns(namespace, name)
        con["nodes"] = [n.lstrip("/") if n.startswith("/") else _join_ns(namespace, n) for n in nodes]
        for k, kind in (("realtime_priority", int), ("stall_timeout_s", (int, float))):
            v = con.get(k)
            if v is not None and (not isinstance(v, kind) or isinstance(v, bool)):
                raise LaunchError(file, f"{key}.{k}", f"expected {_type_name(kind)}, got {_describe(v)}")
        if not 0 <= con.get("realtime_priority", 0) <= 99:
            raise LaunchError(file, f"{key}.realtime_priority", f"expected 0 (its nodes' highest) or a SCHED_FIFO "
                                                                f"priority 1-99, got {con['realtime_priority']}")
        if not (_finite(con.get("stall_timeout_s", 1.0)) and con.get("stall_timeout_s", 1.0) > 0):
            raise LaunchError(file, f"{key}.stall_timeout_s", f"expected a finite time > 0 s, got {con['stall_timeout_s']!r}")
        if "realtime_cpus" in con:
            con["realtime_cpus"] = cpu_set(con["realtime_cpus"], file, f"{key}.realtime_cpus")
        self.containers.append((file, key, con))

    def node(self, raw: dict, scope: dict, file: str, key: str, namespace: str) -> None:
        name = raw.get("name")
        if not isinstance(name, str) or not _NAME.match(name):
            raise LaunchError(file, f"{key}.name", f"expected a node name (letters, digits, _), got {name!r}")
        key = f"{key} ({name})"
        _check_keys(raw, NODE_KEYS, file, key)
        node = self.subst(raw, scope, file, key)
        if not _condition(node, file, key):
            self._declare_module(node.get("module"))
            return
        has_module, has_exec = "module" in node, "exec" in node
        if has_module == has_exec:
            raise LaunchError(file, key, "expected exactly one of 'module' (a node module) or 'exec' (a command list)")
        ns = _join_ns(namespace, _ns_value(node.get("namespace", ""), file, f"{key}.namespace"))
        spec = NodeSpec(name=_join_ns(ns, name), file=file, key=key)
        if len(spec.name) > NODE_NAME_MAX:
            raise LaunchError(file, f"{key}.name", f"expected a node name of at most {NODE_NAME_MAX} characters, namespace "
                                                   f"included (it names the node's socket), got {len(spec.name)}")
        for k, kind in (("respawn", bool), ("required", bool), ("respawn_delay_s", (int, float)), ("respawn_max", int),
                        ("realtime_priority", int), ("port", int)):
            if k in node:
                v = node[k]
                if not isinstance(v, kind) or (isinstance(v, bool) and kind is not bool):
                    raise LaunchError(file, f"{key}.{k}", f"expected {_type_name(kind)}, got {_describe(v)}")
                setattr(spec, k, v)
        if spec.respawn_max < 0:
            raise LaunchError(file, f"{key}.respawn_max", f"expected a count ≥ 0 (0: no limit), got {spec.respawn_max}")
        if not (_finite(spec.respawn_delay_s) and spec.respawn_delay_s >= 0):
            raise LaunchError(file, f"{key}.respawn_delay_s", f"expected a finite delay ≥ 0 s, got {spec.respawn_delay_s}")
        if not 0 <= spec.port <= 65535:
            raise LaunchError(file, f"{key}.port", f"expected a tcp port 1-65535 (0: a free one), got {spec.port}")
        if not 0 <= spec.realtime_priority <= 99:
            raise LaunchError(file, f"{key}.realtime_priority", f"expected 0 (normal) or a SCHED_FIFO priority 1-99, got {spec.realtime_priority}")
        if "realtime_cpus" in node:
            spec.realtime_cpus = cpu_set(node["realtime_cpus"], file, f"{key}.realtime_cpus")
        env = node.get("env", {})
        if not isinstance(env, dict) or not all(isinstance(v, str) for v in env.values()):
            raise LaunchError(file, f"{key}.env", "expected a table of strings")
        spec.env = env
        if has_exec:
            for k in ("params", "remap", "optional"):
                if k in node:
                    raise LaunchError(file, f"{key}.{k}", "only node modules take params, remaps and optional ports; this node is an 'exec' command")
            spec.exec = _command(node["exec"], env, file, f"{key}.exec")
            spec.separate = "a plain executable (a process of its own)"
            self.nodes.append(spec)
            return
        module_name = node["module"]
        if not isinstance(module_name, str):
            raise LaunchError(file, f"{key}.module", f"expected a module name, got {_describe(module_name)}")
        spec.module = resolve_module(module_name)
        try:
            cls = find_node_class(importlib.import_module(spec.module))
        except ModuleNotFoundError as exc:
            if exc.name and spec.module.startswith(exc.name):
                raise LaunchError(file, f"{key}.module", f"unknown node module {module_name!r} ({exc})") from None
            raise LaunchError(file, f"{key}.module", f"node module {module_name!r} cannot be imported: {exc}") from None
        except TypeError as exc:
            raise LaunchError(file, f"{key}.module", str(exc)) from None
        except Exception as exc:  # a broken node module: say which, and why
            raise LaunchError(file, f"{key}.module", f"node module {module_name!r} cannot be imported: "
                                                     f"{type(exc).__name__}: {exc}") from None
        params = node.get("params", {})
        if not isinstance(params, dict):
            raise LaunchError(file, f"{key}.params", "expected a table")
        self.declared_params.update(cls.parameters)
        values = {k: v for k, (v, _, _) in self.global_params.items() if k in cls.parameters}
        values.update(params)
        try:
            typed = cls.params_of(values, *self.path_bases(file, raw.get("params"), values, params))
        except ParameterError as exc:
            where = f"{key}.params.{exc.key}" if exc.key else f"{key}.params"
            if exc.key and exc.key not in params and exc.key in self.global_params:
                _, gfile, gkey = self.global_params[exc.key]
                raise LaunchError(gfile, gkey, f"{exc} (as given to node {spec.name})") from None
            raise LaunchError(file, where, str(exc)) from None
        spec.params = typed.as_dict()
        for name in getattr(type(typed), "graph_wide", ()):
            where = ((file, f"{key}.params.{name}") if name in params
                     else self.global_params[name][1:] if name in self.global_params else None)
            self.graph_wide.setdefault(name, []).append((spec.params[name], spec.name, where))
        for name, (value, param) in (typed.device_facts() if hasattr(typed, "device_facts") else {}).items():
            top = param.split(".")[0]
            where = ((file, f"{key}.params.{param}") if top in params
                     else (self.global_params[top][1], self.global_params[top][2] + param[len(top):])
                     if top in self.global_params else (file, f"{key}.params.{param}"))
            explicit = top in params or top in self.global_params
            self.device_facts.setdefault(name, []).append((value, spec.name, param, where, explicit))
        try:
            cls.check_clock(typed, self.clock)
        except KeyedError as exc:
            raise LaunchError(*self.clock_where, f"{exc.reason} (node {spec.name})") from None
        try:
            pubs, subs = cls.ports_for(typed)  # after the parameters: ports may follow from them
        except ParameterError as exc:
            raise LaunchError(file, f"{key}.params.{exc.key}" if exc.key else f"{key}.params", str(exc)) from None
        remap = node.get("remap", {})
        if not isinstance(remap, dict):
            raise LaunchError(file, f"{key}.remap", "expected a table port = \"topic\"")
        for port, topic in remap.items():
            if port not in pubs and port not in subs:
                raise LaunchError(file, f"{key}.remap.{port}", f"no such port (ports of {module_name}: {', '.join(sorted({**pubs, **subs}))})")
            if not isinstance(topic, str) or not _TOPIC.match(topic.lstrip("/")):
                raise LaunchError(file, f"{key}.remap.{port}", f"expected a topic name, got {topic!r}")
        optional = node.get("optional", [])
        if not isinstance(optional, list) or any(p not in subs for p in optional):
            raise LaunchError(file, f"{key}.optional", f"expected a list of subscribed ports (of: {', '.join(sorted(subs))})")

        def topic_of(port: str) -> str:
            t = remap.get(port, port)
            return t[1:] if t.startswith("/") else _join_ns(ns, t)

        spec.publishes = {p: {"topic": topic_of(p), "type": d.type.name} for p, d in pubs.items()}
        spec.subscribes = {p: {"topic": topic_of(p), "type": d.type.name, "optional": d.optional or p in optional}
                           for p, d in subs.items()}
        spec.subscribes_all = cls.subscribes_all
        # a recorder may size the queues toward it and name the files it writes (the logger does), a viewer
        # ask for the sampled feed (the Foxglove bridge)
        if callable(getattr(cls, "queue_hwm", None)):
            spec.queue_hwm = int(cls.queue_hwm(typed))
        if callable(getattr(cls, "sample_rate_hz", None)):
            spec.sample_rate_hz = float(cls.sample_rate_hz(typed))
        spec.output_files = {name: os.path.normpath(spec.params[name]) for name in getattr(cls, "output_params", ())}
        spec.separate = cls.composable_reason(typed)
        self.nodes.append(spec)

    def path_bases(self, file: str, raw_params: Any, values: dict, params: dict) -> tuple[str, dict[str, str]]:
        """Where a node's relative file parameters (``param(..., path=True)``) are resolved, for
        ``Node.params_of``: the directory of the launch file that sets each (its node table, or the
        ``[params]`` of a global one), as an include is; the directory ``phd launch`` runs in for a value that
        is exactly an argument given on the command line (``scene=my.toml``: the user's path)."""
        bases = {k: os.path.dirname(os.path.abspath(self.global_params[k][1]))
                 for k in values if k not in params and k in self.global_params}
        raw = raw_params if isinstance(raw_params, dict) else {}
        for k in values:
            given = raw.get(k) if k in params else self.global_raw.get(k)
            whole = _SUBST.fullmatch(given) if isinstance(given, str) else None
            if whole and whole.group(1) in self.overrides:
                bases[k] = os.getcwd()
        return os.path.dirname(os.path.abspath(file)), bases

    # -- declarations of left-out parts --------------------------------------
    def _declare_module(self, module_name: Any) -> None:
        """Note the parameters a node module declares (a node left out by ``if``); never fails."""
        if not isinstance(module_name, str) or "${" in module_name:
            return
        try:
            cls = find_node_class(importlib.import_module(resolve_module(module_name)))
        except Exception:  # a left-out node is not checked; its module only counts when it imports
            return
        self.declared_params.update(cls.parameters)

    def scan_declarations(self, path: str, given: dict) -> None:
        """The node modules of an include left out by ``if = false`` (and of its includes), best effort:
        their parameter names count as declared, nothing else of the file is checked or wired."""
        key = os.path.abspath(path)
        if key in self.scanned or key in self.stack:
            return
        self.scanned.add(key)
        try:
            with open(path, "rb") as fh:
                data = tomllib.load(fh)
        except (OSError, tomllib.TOMLDecodeError):
            return
        scope = dict(given)
        args = data.get("args")
        for name, decl in (args.items() if isinstance(args, dict) else ()):
            if not isinstance(decl, dict):
                continue
            try:
                if name in self.overrides:
                    scope[name] = _parse_override(self.overrides[name], decl.get("default"), path, name)
                elif name not in scope and "default" in decl:
                    scope[name] = self.subst(decl["default"], scope, path, name)
            except LaunchError:
                pass
        for raw in data.get("node", []) if isinstance(data.get("node"), list) else ():
            if isinstance(raw, dict):
                try:
                    self._declare_module(self.subst(raw.get("module"), scope, path, "module"))
                except LaunchError:
                    pass
        for inc in data.get("include", []) if isinstance(data.get("include"), list) else ():
            if not isinstance(inc, dict):
                continue
            try:
                file, sub_args = self.subst(inc.get("file"), scope, path, "file"), self.subst(inc.get("args", {}), scope, path, "args")
            except LaunchError:
                continue
            if isinstance(file, str) and isinstance(sub_args, dict):
                self.scan_declarations(os.path.join(os.path.dirname(path), file), {**scope, **sub_args})


def _command(cmd: Any, env: dict, file: str, key: str) -> list[str]:
    """A command list (a plain executable node's ``exec``, ``post_run``): strings, its program checked."""
    if not isinstance(cmd, list) or not cmd or not all(isinstance(c, (str, int, float)) for c in cmd):
        raise LaunchError(file, key, "expected a non-empty list of strings (the command and its arguments)")
    out = [str(c) for c in cmd]
    out[0] = _check_executable(out[0], env, file, key)
    return out


def _check_executable(cmd: str, env: dict, file: str, key: str) -> str:
    """exec[0] of a plain executable, checked now rather than failing at start: a path (absolute, or
    relative to the directory phd launch runs in) must be an executable file and becomes absolute; a bare
    name must be found on PATH (the node's env PATH if it sets one)."""
    if os.sep in cmd or (os.altsep and os.altsep in cmd):
        path = os.path.abspath(cmd)
        if not os.path.exists(path):
            raise LaunchError(file, key, f"expected an executable as the command, but {cmd} does not exist")
        if not os.path.isfile(path) or not os.access(path, os.X_OK):
            raise LaunchError(file, key, f"expected an executable as the command, but {cmd} is not an executable file")
        return path
    search = env.get("PATH", os.environ.get("PATH", os.defpath))
    if not cmd or shutil.which(cmd, path=search) is None:
        raise LaunchError(file, key, f"expected an executable as the command, but {cmd!r} is not found on PATH "
                                     f"(give a path, e.g. \"${{launch_dir}}/{cmd}\", or fix PATH)")
    return cmd


def _finite(v: int | float) -> bool:
    """Not ±inf or NaN, nor an int beyond float range (10**400: ``math.isfinite`` raises OverflowError)."""
    try:
        return math.isfinite(v)
    except OverflowError:
        return False


def _check_topic_length(topic: str, file: str, key: str) -> None:
    if len(topic.encode()) > NAME_MAX_BYTES:
        raise LaunchError(file, key, f"expected a topic name of at most {NAME_MAX_BYTES} characters, namespace included, "
                                     f"got {len(topic.encode())}")


def _check_depth(data: dict, file: str) -> None:
    """Tables and arrays nested at most MAX_DEPTH levels; the key of the first that is deeper."""
    stack = [(data, "", 0)]
    while stack:
        value, key, depth = stack.pop()
        if depth > MAX_DEPTH:
            raise LaunchError(file, key, f"expected values nested at most {MAX_DEPTH} levels deep")
        items = value.items() if isinstance(value, dict) else enumerate(value) if isinstance(value, list) else ()
        for k, v in items:
            if isinstance(v, (dict, list)):
                stack.append((v, f"{key}[{k}]" if isinstance(k, int) else f"{key}.{k}" if key else k, depth + 1))


def _condition(table: dict, file: str, key: str) -> bool:
    """``if = "${arg}"`` / ``unless = "${arg}"`` (ROS 2 launch's IfCondition and UnlessCondition): the node or
    include is part of the graph only when ``if`` is true and ``unless`` is false."""
    keep = True
    for cond, when in (("if", True), ("unless", False)):
        value = table.get(cond, when)
        if not isinstance(value, bool):
            raise LaunchError(file, f"{key}.{cond}", f"expected true or false (e.g. \"${{emulator}}\" of a bool argument), got {value!r}")
        keep = keep and value == when
    return keep


def _table_list(data: dict, key: str, file: str) -> list:
    value = data.get(key, [])
    if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
        raise LaunchError(file, key, f"expected an array of tables ([[{key}]])")
    return value


def _check_keys(table: dict, allowed: set, file: str, key: str) -> None:
    for k in table:
        if k not in allowed:
            raise LaunchError(file, f"{key}.{k}", f"unknown key (expected one of: {', '.join(sorted(allowed))})")


def _ns_value(value: Any, file: str, key: str) -> str:
    if not isinstance(value, str) or (value and not _TOPIC.match(value.strip("/"))):
        raise LaunchError(file, key, f"expected a namespace (letters, digits, _, /), got {value!r}")
    return value.strip("/")


def _join_ns(ns: str, name: str) -> str:
    return f"{ns}/{name}" if ns and name else ns or name


def _parse_override(text: str, default: Any, file: str, key: str) -> Any:
    """A command-line ``name=value`` as the type of the argument's default."""
    try:
        if isinstance(default, bool):
            if text.lower() in ("true", "1", "yes", "on"):
                return True
            if text.lower() in ("false", "0", "no", "off"):
                return False
            raise ValueError
        if isinstance(default, int):
            return int(text)
        if isinstance(default, float):
            value = float(text)
            if not math.isfinite(value):
                raise LaunchError(file, key, f"command-line value {text!r}: expected a finite number like the default {default!r}")
            return value
    except ValueError:
        raise LaunchError(file, key, f"command-line value {text!r}: expected {_type_name(type(default))} like the default {default!r}") from None
    return text


def parse_overrides(items: list[str]) -> dict[str, str]:
    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not _NAME.match(name):
            raise LaunchError("command line", item, "expected an argument as name=value")
        out[name] = value
    return out


class _ArgsLoader(_Loader):
    """Reads the arguments of a file and of the files it includes, and no node: what the arguments are does not
    depend on the nodes' parameters holding (a replayed log that exists, a scene file); the launch checks those."""

    def node(self, raw: dict, scope: dict, file: str, key: str, namespace: str) -> None:
        pass


def _check_overrides_used(loader: _Loader, path: str) -> None:
    unused = set(loader.overrides) - loader.used_overrides
    if unused:
        raise LaunchError(path, f"args.{sorted(unused)[0]}", f"no such argument to override in {path} or the files it includes "
                                                               f"(see 'phd launch {path} --show-args')")


def declared_args(path: str, overrides: dict[str, str] | None = None) -> dict[str, dict]:
    """Every argument of a launch file and of the files it includes, with these overrides: name -> file, default,
    value, choices, doc (``phd launch FILE --show-args``). Raises LaunchError on a bad file or override; reads
    no node, so a default naming a file that does not exist yet is listed, not refused."""
    loader = _ArgsLoader(overrides or {}, "")
    loader.load(path, {}, "", True)
    _check_overrides_used(loader, path)
    return loader.declared


def load_launch(path: str, overrides: dict[str, str] | None = None, run_dir: str = "",
                document: dict | None = None) -> LaunchDescription:
    """Read, substitute, check and wire a launch file (or ``document``, the tables of one built in code, named
    ``path`` in errors; its includes are relative to ``path``'s directory). Raises LaunchError; starts nothing."""
    loader = _Loader(overrides or {}, run_dir, {path: document} if document is not None else None)
    launch = loader.load(path, {}, "", True)
    _check_overrides_used(loader, path)
    for name, (_, gfile, gkey) in loader.global_params.items():
        if name not in loader.declared_params:
            raise LaunchError(gfile, gkey, "no node declares this parameter (a global parameter goes to the nodes that "
                                           "declare it; 'phd node info MODULE' lists a node's parameters)")
    if not loader.nodes:
        raise LaunchError(path, "node", "expected at least one [[node]] in the graph (none is there, or every one is "
                                        "left out by 'if')")
    _check_graph_wide(loader)
    _check_device_facts(loader)
    topics = _wire(loader)
    containers = _containers(loader)
    duration = float(launch.get("duration_s", 0.0))  # finite and ≥ 0: checked with the [launch] table
    return LaunchDescription(
        name=launch.get("name") or os.path.splitext(os.path.basename(path))[0],
        file=path if document is not None else os.path.abspath(path),
        description=launch.get("description", ""),
        args=loader.top_scope,
        duration_s=duration,
        startup_timeout_s=float(launch.get("startup_timeout_s", 15.0)),
        stop_timeout_s=float(launch.get("stop_timeout_s", 3.0)),
        report=bool(launch.get("report", False)),
        nodes=loader.nodes,
        topics=topics,
        files=loader.files,
        declared_args=loader.declared,
        post_run=launch.get("post_run", []),
        clock=loader.clock.name,
        rate_hz=loader.clock.rate_hz,
        lockstep_timeout_s=loader.clock.lockstep_timeout_s,
        curve=loader.curve,
        executor=launch.get("executor", "processes"),
        realtime_cpus=loader.realtime_cpus,
        containers=containers,
        source={"path": path, "overrides": dict(overrides or {}), "document": document, "run_dir": run_dir},
    )


def available_cpus() -> list[int]:
    """The CPUs this process may run on (what a node started from it may be pinned to)."""
    return sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else list(range(os.cpu_count() or 1))


def cpu_set(value: Any, path: str, key: str, cpus: list[int] | None = None) -> tuple:
    """A ``realtime_cpus`` value: a list of CPU numbers, or a string: ``"first"`` or ``"last"`` of the CPUs this
    launcher may use (portable between machines), a CPU list as taskset writes it (``"1"``, ``"0,2-3"``), or
    ``""`` (any CPU: not pinned). The CPUs, sorted; LaunchError naming the key when one is not available here."""
    avail = available_cpus() if cpus is None else cpus
    listed = f"{avail[0]}-{avail[-1]}" if avail == list(range(avail[0], avail[-1] + 1)) else ",".join(map(str, avail))
    expected = (f"expected CPUs of this machine ({listed}) as a list of numbers, a CPU list such as \"1\" or \"0,2-3\", "
                f"\"first\", \"last\", or \"\" (any CPU)")
    if isinstance(value, list):
        if not all(isinstance(c, int) and not isinstance(c, bool) for c in value):
            raise LaunchError(path, key, f"{expected}, got {_describe(value)}")
        out = set(value)
    elif isinstance(value, str):
        text = value.strip()
        if text in ("", "first", "last"):
            return () if not text else ((avail[0],) if text == "first" else (avail[-1],))
        out = set()
        for part in text.split(","):
            lo, _, hi = part.strip().partition("-")
            if not lo.isdigit() or (hi and not hi.isdigit()) or (hi and int(hi) < int(lo)):
                raise LaunchError(path, key, f"{expected}, got {value!r}")
            out.update(range(int(lo), int(hi or lo) + 1))
    else:
        raise LaunchError(path, key, f"{expected}, got {_describe(value)}")
    missing = sorted(out - set(avail))
    if missing:
        raise LaunchError(path, key, f"{expected}, got {value!r} (not available here: {','.join(map(str, missing))})")
    return tuple(sorted(out))


def _containers(loader: _Loader) -> list[ContainerSpec]:
    """The [[container]] tables against the graph: each names nodes of the graph, none twice, none that must keep
    a process of its own (a plain executable, a recorder, a respawned node, a device of its own); LaunchError at
    the container's entry otherwise."""
    names = {n.name: n for n in loader.nodes}
    out: list[ContainerSpec] = []
    held: dict[str, tuple[str, str, str]] = {}  # node -> (container, file, key)
    for file, key, con in loader.containers:
        if con["name"] in names or any(c.name == con["name"] for c in out):
            raise LaunchError(file, f"{key}.name", f"expected a name of its own: {con['name']!r} already names a "
                                                   f"{'node' if con['name'] in names else 'container'} of the graph")
        for i, name in enumerate(con["nodes"]):
            where = f"{key}.nodes[{i}]"
            spec = names.get(name)
            if spec is None:
                raise LaunchError(file, where, f"no node {name!r} in the graph (its nodes: {', '.join(sorted(names))})")
            if name in held:
                other, ofile, okey = held[name]
                raise LaunchError(file, where, f"node {name!r} is already in container {other!r} ({ofile}: {okey}); "
                                               f"a node runs in one process")
            reason = spec.separate or ("respawn = true (a container is not restarted node by node)" if spec.respawn else "")
            if reason:
                raise LaunchError(file, where, f"node {name!r} must run in a process of its own: {reason}")
            held[name] = (con["name"], file, key)
        members = [n for n in loader.nodes if n.name in con["nodes"]]  # the graph's order
        spec = ContainerSpec(name=con["name"], file=file, key=key, nodes=[n.name for n in members],
                             realtime_priority=con.get("realtime_priority", 0) or max(n.realtime_priority for n in members),
                             realtime_cpus=con.get("realtime_cpus"),
                             stall_timeout_s=float(con.get("stall_timeout_s", DEFAULT_STALL_TIMEOUT_S)),
                             required=any(n.required for n in members))
        for n in members:
            n.container = spec.name
        out.append(spec)
    return out


def node_cpus(desc: "LaunchDescription", spec: NodeSpec) -> tuple:
    """The CPUs a node runs on: on the realtime clock with ``[launch] realtime_cpus`` set, a node's own
    ``realtime_cpus``, else the graph's for a node with a realtime priority; otherwise () (any CPU). A lockstep
    graph has no latency to keep, and lockstep graphs run side by side (sweeps, tests) share the CPUs better
    unpinned."""
    if desc.clock != "realtime" or not desc.realtime_cpus:
        return ()
    if spec.realtime_cpus is not None:
        return spec.realtime_cpus
    return desc.realtime_cpus if spec.realtime_priority > 0 else ()


def container_cpus(desc: "LaunchDescription", con: ContainerSpec) -> tuple:
    """The CPUs a container runs on: its own ``realtime_cpus``, else those of its first node that has CPUs
    (node_cpus), else () (any CPU)."""
    if desc.clock != "realtime" or not desc.realtime_cpus and con.realtime_cpus is None:
        return ()
    if con.realtime_cpus is not None:
        return con.realtime_cpus
    return next((cpus for n in desc.nodes if n.name in con.nodes for cpus in (node_cpus(desc, n),) if cpus), ())


def _key_file(value: Any, path: str, key: str, secret: bool) -> tuple[str, str]:
    """(absolute path, Z85 public key) of a key file made by ``phd keys create`` (relative to the launch
    file's directory); LaunchError naming the file and the key when it is missing or holds no key."""
    if not isinstance(value, str) or not value:
        raise LaunchError(path, key, f"expected the path of a {'.key_secret' if secret else '.key'} file "
                                     f"(phd keys create NAME), got {_describe(value)}")
    f = os.path.join(os.path.dirname(os.path.abspath(path)), os.path.expanduser(value))
    try:
        public = (load_secret(f)[0] if secret else load_public(f)).decode()
    except (OSError, ValueError) as exc:  # missing, unreadable, or not a ZeroMQ certificate
        what = "a key pair's secret file" if secret else "a public key file"
        raise LaunchError(path, key, f"expected {what} made by 'phd keys create', but {f}: {exc}") from None
    if secret and os.stat(f).st_mode & 0o077:
        raise LaunchError(path, key, f"{f}: a secret key readable by others (mode {os.stat(f).st_mode & 0o777:o}); "
                                     f"expected mode 600")
    return f, public


def _curve_keys(launch: dict, path: str) -> dict:
    """The top file's [launch] curve_key, allowed_keys and insecure_plain_tcp, each key file read and checked."""
    out: dict = {"insecure_plain_tcp": bool(launch.get("insecure_plain_tcp", False)), "file": os.path.abspath(path)}
    if out["insecure_plain_tcp"] and "curve_key" in launch:
        raise LaunchError(path, "launch.insecure_plain_tcp", "expected either a key pair (curve_key) or plain tcp, not both")
    if "curve_key" in launch:
        out["secret_file"], out["public_key"] = _key_file(launch["curve_key"], path, "launch.curve_key", True)
    allowed = launch.get("allowed_keys", [])
    if not isinstance(allowed, list):
        raise LaunchError(path, "launch.allowed_keys", f"expected a list of public key files, got {_describe(allowed)}")
    if allowed and "curve_key" not in launch:
        raise LaunchError(path, "launch.allowed_keys", "peers are admitted to a graph with a key pair: set curve_key too")
    out["allowed"] = [dict(zip(("file", "public_key"), _key_file(v, path, f"launch.allowed_keys[{i}]", False)))
                      for i, v in enumerate(allowed)]
    return out


def _external_peer(ext: dict, path: str, key: str) -> None:
    """An [[external]]'s server_key (read: the Z85 key replaces the path) and clock, checked in place."""
    if "server_key" in ext:
        ext["server_key_file"], ext["server_key"] = _key_file(ext["server_key"], path, f"{key}.server_key", False)
    else:
        ext["server_key"] = None
    clock = ext.setdefault("clock", "same_host")
    if clock not in EXTERNAL_CLOCKS:
        raise LaunchError(path, f"{key}.clock", f"expected one of {list(EXTERNAL_CLOCKS)} (how its stamps are judged "
                                                f"stale), got {clock!r}")
    if clock != "offset" and "clock_window" in ext:
        raise LaunchError(path, f"{key}.clock_window", "only an 'offset' peer has a window")
    window = ext.setdefault("clock_window", DEFAULT_OFFSET_WINDOW)
    if not isinstance(window, int) or isinstance(window, bool) or not 1 <= window <= 100000:
        raise LaunchError(path, f"{key}.clock_window", f"expected a number of messages 1-100000, got {_describe(window)}")


def _check_graph_wide(loader: _Loader) -> None:
    """Every node resolved the graph-wide parameters alike; else a LaunchError at the node-level setting
    that departs from the rest (the nodes serve one device: one design, one CVT)."""
    for name, seen in loader.graph_wide.items():
        values = [v for v, _, _ in seen]
        if all(v == values[0] for v in values):
            continue
        # the common value: the global one if set, else the one most nodes took
        common = loader.global_params[name][0] if name in loader.global_params else max(values, key=values.count)
        value, node, where = next(((v, n, w) for v, n, w in seen if v != common and w is not None),
                                  next((v, n, w) for v, n, w in seen if v != common))
        others = sorted({n for v, n, _ in seen if v == common})
        file, key = where if where is not None else (loader.files[0] if loader.files else "", name)
        raise LaunchError(file, key, f"node {node} resolves {name} = {value!r}, but {', '.join(others)} "
                                     f"{'resolves' if len(others) == 1 else 'resolve'} {common!r}: every node of the "
                                     f"graph serves one device; set {name} once, globally ([params] or the launch argument)")


def _check_device_facts(loader: _Loader) -> None:
    """What several nodes say of the one device agrees (the drive's current limit: the brake node's
    max_current_A, the simulated device's device.max_current_A); else a LaunchError at the setting that
    departs (the one set explicitly when the other is a default)."""
    for name, seen in loader.device_facts.items():
        first = seen[0]
        for other in seen[1:]:
            if other[0] == first[0]:
                continue
            bad, good = (first, other) if first[4] and not other[4] else (other, first)
            raise LaunchError(*bad[3], f"node {bad[1]} resolves {bad[2]} = {list(bad[0])}, but node {good[1]} "
                                       f"resolves {good[2]} = {list(good[0])}: the two say one limit of the device "
                                       f"({name}); give them the same value")


def _wire(loader: _Loader) -> dict:
    """topic -> publisher, subscribers and type; the graph's consistency checks."""
    names: dict[str, NodeSpec] = {}
    for n in loader.nodes:
        if n.name in names:
            other = names[n.name]
            raise LaunchError(n.file, f"{n.key}.name", f"duplicate node name {n.name!r} (also {other.file}: {other.key})")
        names[n.name] = n
    writers: dict[str, tuple[NodeSpec, str]] = {}  # file in the run directory -> the node that writes it
    for n in loader.nodes:
        for param, path in n.output_files.items():
            if path in writers:
                other, other_param = writers[path]
                raise LaunchError(n.file, f"{n.key}.params.{param}",
                                  f"expected a file of its own in the run directory, but '{path}' is also written by "
                                  f"node {other.name!r} ({other.file}: {other.key}.params.{other_param})")
            writers[path] = (n, param)
    topics: dict[str, dict] = {}
    for file, key, ext in loader.externals:
        _check_topic_length(ext["topic"], file, f"{key}.topic")
        topics[ext["topic"]] = {"type": ext["type"], "publisher": None, "endpoint": ext["endpoint"],
                                "subscribers": [], "where": (file, key), **{k: ext[k] for k in EXTERNAL_OPTIONAL_KEYS}, "declared": [file, key]}
    for n in loader.nodes:
        for port, p in n.publishes.items():
            t = p["topic"]
            _check_topic_length(t, n.file, f"{n.key}.publishes.{port}")
            if t == STATUS_TOPIC:
                raise LaunchError(n.file, f"{n.key}.remap.{port}", f"'{STATUS_TOPIC}' is reserved for node heartbeats")
            if t in topics:
                prev = topics[t]
                who = prev["publisher"] or f"external endpoint {prev['endpoint']}"
                raise LaunchError(n.file, f"{n.key}.publishes.{port}", f"topic '{t}' has two publishers: {who} and {n.name}")
            topics[t] = {"type": p["type"], "publisher": n.name, "endpoint": None, "subscribers": [], "where": (n.file, n.key)}
    for n in loader.nodes:
        for port, s in n.subscribes.items():
            t = s["topic"]
            _check_topic_length(t, n.file, f"{n.key}.subscribes.{port}")
            if t == STATUS_TOPIC:
                continue
            if t not in topics:
                if s["optional"]:
                    continue
                raise LaunchError(n.file, f"{n.key}.subscribes.{port}",
                                  f"topic '{t}' ({s['type']}) has no publisher; publish it, remap the port, or mark it optional")
            if topics[t]["type"] != s["type"]:
                pub = topics[t]["publisher"] or "an external endpoint"
                raise LaunchError(n.file, f"{n.key}.subscribes.{port}",
                                  f"topic '{t}' carries {topics[t]['type']} (from {pub}) but this port expects {s['type']}")
            topics[t]["subscribers"].append(n.name)
    for n in loader.nodes:
        if n.subscribes_all:
            for t in topics.values():
                if n.name not in t["subscribers"]:
                    t["subscribers"].append(n.name)
    for t in topics.values():
        t.pop("where", None)
    return topics
