"""``phd launch``, ``phd topic``, ``phd node``, ``phd msg``: running and inspecting graphs."""

from __future__ import annotations

import argparse
import glob
import json
import math
import os
import statistics
import sys
import time

import zmq

from passive_haptics.errors import CliError


# -- finding a running graph --------------------------------------------------
def _pid_alive(pid: int | None) -> bool:
    if not pid:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def load_manifest(run_dir: str | None, runs_root: str = "runs", need_running: bool = True) -> dict:
    """graph.json of ``run_dir``, or of the newest running graph under ``runs_root``."""
    if run_dir:
        path = os.path.join(run_dir, "graph.json")
        if not os.path.isfile(path):
            raise CliError(f"--run-dir {run_dir}: no graph.json there")
        with open(path) as fh:
            manifest = json.load(fh)
        if need_running and not _pid_alive(manifest.get("launcher_pid")):
            state = manifest.get("state")
            why = "its launcher died" if state in ("starting", "running", "stopping") else f"state '{state}'"
            raise CliError(f"--run-dir {run_dir}: that graph is not running ({why})")
        return manifest
    candidates = sorted(glob.glob(os.path.join(runs_root, "*", "graph.json")), key=os.path.getmtime, reverse=True)
    for path in candidates:
        try:
            with open(path) as fh:
                manifest = json.load(fh)
        except (OSError, json.JSONDecodeError):
            continue
        if manifest.get("state") in ("starting", "running") and _pid_alive(manifest.get("launcher_pid")):
            return manifest
    raise CliError(f"no running graph found under {runs_root}/ (start one with 'phd launch FILE' or give --run-dir)")


def topic_endpoints(manifest: dict, topic: str) -> tuple[str, list[str]]:
    """(type name, publisher endpoints) of a topic in a running graph."""
    from passive_haptics.graph.node import STATUS_TOPIC

    if topic == STATUS_TOPIC:
        return "NodeStatus", [n["endpoint"] for n in manifest["nodes"] if n.get("endpoint")]
    info = manifest["topics"].get(topic)
    if info is None:
        raise CliError(f"TOPIC {topic!r}: no such topic (topics: {', '.join(sorted(manifest['topics']))}, node_status)")
    return info["type"], [info["endpoint"]]


def _subscribe(manifest: dict, topic: str):
    """(message type, SUB socket wrapper, poller) for one topic of a running graph."""
    from passive_haptics.graph.bus import Subscriber
    from passive_haptics.messages import lookup

    type_name, endpoints = topic_endpoints(manifest, topic)
    sub = Subscriber(zmq.Context.instance())
    for ep in endpoints:
        sub.connect(ep)
    sub.subscribe(topic)
    poller = zmq.Poller()
    poller.register(sub.sock, zmq.POLLIN)
    return lookup(type_name), sub, poller


def _int_at_least(low: int):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer ≥ {low}, got {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"expected an integer ≥ {low}, got {value}")
        return value
    return parse


def _positive_seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds > 0, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a finite number of seconds > 0, got {text!r}")
    return value


def _add_run_dir(p: argparse.ArgumentParser) -> None:
    p.add_argument("--run-dir", help="run directory of the graph (default: the newest running graph under ./runs)")
    p.add_argument("--runs", default="runs", help="where to look for running graphs (default: ./runs)")


# -- phd launch ---------------------------------------------------------------
def cmd_launch(args) -> int:
    from passive_haptics.graph.launch import LaunchError, load_launch, parse_overrides
    from passive_haptics.graph.launcher import Launcher, default_run_dir

    if args.json and not args.dry_run:
        raise CliError("--json: only with --dry-run (it prints the wiring as JSON instead of starting the graph)")
    try:
        overrides = parse_overrides(args.arguments)
        if args.show_args:
            return _show_args(args.file, overrides)
        run_dir = args.run_dir
        desc = load_launch(args.file, overrides, run_dir=os.path.abspath(run_dir) if run_dir else "")
        if not run_dir:
            run_dir = default_run_dir(desc.name, args.runs)
            # ${run_dir} may be used in the file: load again with the path now known
            desc = load_launch(args.file, overrides, run_dir=os.path.abspath(run_dir))
    except LaunchError as exc:
        print(f"phd launch: error: {exc}", file=sys.stderr)
        return 2
    if args.dry_run:
        _print_wiring(desc, args.json)
        return 0
    if os.path.isdir(run_dir) and os.path.exists(os.path.join(run_dir, "graph.json")):
        raise CliError(f"--run-dir {run_dir}: already holds a run (graph.json); choose a new directory")
    try:
        os.makedirs(run_dir, exist_ok=True)
        if not os.access(run_dir, os.W_OK):
            raise PermissionError(f"not writable: {run_dir}")
    except OSError as exc:
        raise CliError(f"--run-dir {run_dir}: cannot create a run directory there ({exc})") from None
    launcher = Launcher(desc, run_dir, transport=args.transport, quiet=args.quiet,
                        console=False if args.no_console else None)
    return launcher.run()


def _show_args(path: str, overrides: dict) -> int:
    """Every argument of the file and of the files it includes (with these overrides), like ros2 launch --show-args."""
    from passive_haptics.graph.launch import load_launch

    desc = load_launch(path, overrides)
    if not desc.declared_args:
        print(f"{path}: no arguments")
    for name, a in desc.declared_args.items():
        choices = f"  (one of {a['choices']})" if a["choices"] else ""
        where = "" if os.path.abspath(a["file"]) == desc.file else f"  [{os.path.relpath(a['file'], os.path.dirname(desc.file))}]"
        print(f"{name} = {a['value']!r}{choices}{where}\n    {a['doc']}")
    return 0


def _print_wiring(desc, as_json: bool) -> None:
    if as_json:
        print(json.dumps({"name": desc.name, "args": desc.args, "duration_s": desc.duration_s,
                          "nodes": [{"name": n.name, "module": n.module or None, "exec": n.exec or None,
                                     "params": n.params, "publishes": n.publishes, "subscribes": n.subscribes,
                                     "subscribes_all": n.subscribes_all}
                                    for n in desc.nodes],
                          "topics": desc.topics}, indent=1))
        return
    print(f"{desc.name}: {len(desc.nodes)} nodes, duration {desc.duration_s:g} s (0: until Ctrl-C)")
    for n in desc.nodes:
        print(f"  {n.name}  ({n.module or ' '.join(n.exec)})")
        for port, p in n.publishes.items():
            print(f"    pub {port} -> {p['topic']} [{p['type']}]")
        for port, s in n.subscribes.items():
            print(f"    sub {port} <- {s['topic']} [{s['type']}]{' (optional)' if s['optional'] else ''}")
        if n.subscribes_all:
            every = sorted(t for t, info in desc.topics.items() if n.name in info["subscribers"])
            print(f"    sub * <- all topics: {', '.join(every) or '(none)'}")


# -- phd topic ----------------------------------------------------------------
def cmd_topic_list(args) -> int:
    manifest = load_manifest(args.run_dir, args.runs)
    rows = [{"topic": t, "type": i["type"], "publisher": i["publisher"], "subscribers": i["subscribers"],
             "endpoint": i["endpoint"]} for t, i in sorted(manifest["topics"].items())]
    if args.json:
        print(json.dumps(rows, indent=1))
    else:
        for r in rows:
            extra = f"  {r['publisher']} -> {', '.join(r['subscribers']) or '(no subscribers)'}" if args.verbose else ""
            print(f"{r['topic']}  [{r['type']}]{extra}")
    return 0


def cmd_topic_echo(args) -> int:
    from passive_haptics.messages import MessageError, decode

    mtype, sub, poller = _subscribe(load_manifest(args.run_dir, args.runs), args.topic)
    count, errors = 0, 0
    end = time.monotonic() + args.timeout if args.timeout is not None else None
    try:
        while args.count is None or count < args.count:
            if end is not None and time.monotonic() > end:
                break
            if not poller.poll(100):
                continue
            for _, payload in sub.recv_pending():
                try:
                    msg = decode(payload, mtype) if payload is not None else None
                except MessageError as exc:
                    errors += 1
                    print(f"# rejected: {exc}", file=sys.stderr)
                    continue
                if msg is None:
                    errors += 1
                    continue
                if args.json:
                    print(json.dumps(msg), flush=True)
                else:
                    print("---")
                    for k, v in msg.items():
                        print(f"{k}: {v}")
                    sys.stdout.flush()
                count += 1
                if args.count and count >= args.count:
                    break
    except KeyboardInterrupt:
        pass
    finally:
        sub.close()
    return 0 if count or args.count is None else 1


def cmd_topic_hz(args) -> int:
    from passive_haptics.messages import MessageError, decode

    mtype, sub, poller = _subscribe(load_manifest(args.run_dir, args.runs), args.topic)
    stamps: list[int] = []
    seqs: list[int] = []
    reports = []
    end = time.monotonic() + args.duration if args.duration is not None else None
    next_report = time.monotonic() + args.every
    try:
        while end is None or time.monotonic() < end:
            if poller.poll(50):
                for _, payload in sub.recv_pending(100000):
                    try:
                        msg = decode(payload, mtype) if payload is not None else None
                    except MessageError:
                        continue
                    if msg is not None:
                        stamps.append(msg["stamp_ns"])
                        seqs.append(msg["seq"])
                stamps, seqs = stamps[-args.window:], seqs[-args.window:]
            if time.monotonic() >= next_report:
                next_report += args.every
                rep = _rate_report(stamps, seqs)
                if rep:
                    reports.append(rep)
                    if not args.json:
                        print(f"average rate: {rep['rate_hz']:.3f} Hz\n\tmin: {rep['min_period_s']:.6f} s max: {rep['max_period_s']:.6f} s "
                              f"std dev: {rep['std_period_s']:.6f} s window: {rep['window']} lost: {rep['lost']}", flush=True)
                elif not args.json:
                    print("no new messages", flush=True)
    except KeyboardInterrupt:
        pass
    finally:
        sub.close()
    if args.json:
        print(json.dumps(reports[-1] if reports else {"rate_hz": 0.0, "window": 0}))
    return 0 if reports else 1


def _rate_report(stamps: list[int], seqs: list[int]) -> dict | None:
    if len(stamps) < 2:
        return None
    periods = [(b - a) / 1e9 for a, b in zip(stamps, stamps[1:])]
    mean = sum(periods) / len(periods)
    lost = sum(max(0, b - a - 1) for a, b in zip(seqs, seqs[1:]))
    return {"rate_hz": 1.0 / mean if mean > 0 else 0.0, "min_period_s": min(periods), "max_period_s": max(periods),
            "std_period_s": statistics.pstdev(periods), "window": len(stamps), "lost": lost}


# -- phd node -----------------------------------------------------------------
def _node_subscriptions(manifest: dict, n: dict) -> list[str]:
    """Every topic a node is wired to: its ports' topics and, for a recorder (subscribes_all), each topic
    that lists it as a subscriber, the same answer as ``phd topic list -v``."""
    topics = {s["topic"] for s in n["subscribes"].values()}
    topics.update(t for t, info in manifest["topics"].items() if n["name"] in info["subscribers"])
    return sorted(topics)


def cmd_node_list(args) -> int:
    manifest = load_manifest(args.run_dir, args.runs)
    rows = [{"name": n["name"], "pid": n["pid"], "alive": _pid_alive(n["pid"]), "module": n["module"], "exec": n["exec"],
             "restarts": n["restarts"], "endpoint": n["endpoint"],
             "publishes": sorted(p["topic"] for p in n["publishes"].values()),
             "subscribes": _node_subscriptions(manifest, n),
             "subscribes_all": bool(n.get("subscribes_all"))} for n in manifest["nodes"]]
    if args.json:
        print(json.dumps(rows, indent=1))
    else:
        for r in rows:
            what = r["module"] or " ".join(r["exec"])
            print(f"{r['name']:<22} pid {r['pid']!s:<8} {'alive' if r['alive'] else 'dead':<6} {what}")
            if args.verbose:
                subs = ", ".join(r["subscribes"]) or "-"
                if r["subscribes_all"]:
                    subs = f"* (all topics): {', '.join(r['subscribes']) or '(none yet)'}"
                print(f"    publishes: {', '.join(r['publishes']) or '-'}\n    subscribes: {subs}")
    return 0


def cmd_node_info(args) -> int:
    """Ports and parameters of a node module (no graph needed)."""
    import importlib

    from passive_haptics.graph.node import find_node_class
    from passive_haptics.graph.runner import resolve_module

    try:
        cls = find_node_class(importlib.import_module(resolve_module(args.module)))
    except (ModuleNotFoundError, TypeError) as exc:
        raise CliError(f"MODULE {args.module!r}: {exc}") from None
    info = {
        "module": resolve_module(args.module),
        "description": cls.description,
        "publishes": {p: {"type": d.type.name, "doc": d.doc} for p, d in cls.publishes.items()},
        "subscribes": {p: {"type": d.type.name, "doc": d.doc, "latest": d.latest, "optional": d.optional} for p, d in cls.subscribes.items()},
        "subscribes_all": cls.subscribes_all,
        "parameters": {n: {"default": d.default, "unit": d.unit, "doc": d.doc, "expects": d.describe()} for n, d in cls.parameters.items()},
    }
    if args.json:
        print(json.dumps(info, indent=1))
        return 0
    print(f"{info['module']}: {cls.description}")
    for p, d in info["publishes"].items():
        print(f"  pub {p} [{d['type']}] {d['doc']}")
    for p, d in info["subscribes"].items():
        print(f"  sub {p} [{d['type']}] {d['doc']}")
    if cls.subscribes_all:
        print("  sub * (every topic of the graph)")
    for n, d in info["parameters"].items():
        print(f"  param {n} = {d['default']!r}: {d['expects']}. {d['doc']}")
    return 0


# -- phd msg ------------------------------------------------------------------
def cmd_msg_list(args) -> int:
    from passive_haptics.messages import REGISTRY

    if args.json:
        print(json.dumps(sorted(REGISTRY)))
    else:
        for name, t in sorted(REGISTRY.items()):
            print(f"{name} (v{t.version}): {t.doc}")
    return 0


def cmd_msg_show(args) -> int:
    from passive_haptics.messages import MessageError, lookup

    try:
        t = lookup(args.type)
    except MessageError as exc:
        raise CliError(f"TYPE: {exc}") from None
    fields = [{"name": f.name, "kind": f.kind, "unit": f.unit, "length": f.length, "doc": f.doc,
               "required": f.required} for f in t.fields]
    if args.json:
        print(json.dumps({"name": t.name, "version": t.version, "doc": t.doc, "fields": fields}, indent=1))
    else:
        print(f"{t.name} (version {t.version}): {t.doc}")
        for f in fields:
            unit = f" [{f['unit']}]" if f["unit"] else ""
            shape = f" length {f['length']}" if f["length"] is not None else ""
            print(f"  {f['name']}: {f['kind']}{shape}{unit}  {f['doc']}")
    return 0


def cmd_msg_doc(args) -> int:
    from passive_haptics.messages.doc import render_markdown

    text = render_markdown()
    if args.output:
        try:
            with open(args.output, "w") as fh:
                fh.write(text)
        except OSError as exc:
            raise CliError(f"--output {args.output}: {exc.strerror}") from None
    else:
        sys.stdout.write(text)
    return 0


def register(sub) -> None:
    p = sub.add_parser("launch", help="run a graph from a launch file",
                       description="Run the graph of a launch file. Arguments of the file are given as name=value.")
    p.add_argument("file", help="launch file (TOML)")
    p.add_argument("arguments", nargs="*", metavar="name=value", help="launch-file arguments")
    p.add_argument("--run-dir", help="run directory (default: runs/<time>-<name>/)")
    p.add_argument("--runs", default="runs", help="parent of default run directories (default: ./runs)")
    p.add_argument("--transport", choices=("ipc", "tcp"), default="ipc", help="ipc sockets in the run directory, or tcp on 127.0.0.1")
    p.add_argument("--dry-run", action="store_true", help="check the file and print the wiring; start nothing")
    p.add_argument("--show-args", action="store_true", help="print the file's arguments and exit")
    p.add_argument("--json", action="store_true", help="with --dry-run: the wiring as JSON")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.add_argument("--no-console", action="store_true", help="no live status lines, even on a terminal")
    p.set_defaults(func=cmd_launch)

    t = sub.add_parser("topic", help="inspect the topics of a running graph").add_subparsers(dest="topic_cmd", metavar="CMD")
    tl = t.add_parser("list", help="topics with their types")
    _add_run_dir(tl)
    tl.add_argument("-v", "--verbose", action="store_true", help="show publisher and subscribers")
    tl.add_argument("--json", action="store_true")
    tl.set_defaults(func=cmd_topic_list)
    te = t.add_parser("echo", help="print the messages of a topic")
    te.add_argument("topic")
    _add_run_dir(te)
    te.add_argument("-n", "--count", type=_int_at_least(1), default=None,
                    help="stop after N ≥ 1 messages; exit 1 if fewer came (default: until Ctrl-C)")
    te.add_argument("--timeout", type=_positive_seconds, default=None,
                    help="stop after this many seconds, > 0 (default: no limit)")
    te.add_argument("--json", action="store_true", help="one JSON object per line")
    te.set_defaults(func=cmd_topic_echo)
    th = t.add_parser("hz", help="publication rate of a topic, from the message stamps")
    th.add_argument("topic")
    _add_run_dir(th)
    th.add_argument("--window", type=_int_at_least(2), default=10000,
                    help="messages in the rate window, ≥ 2 (a rate needs two stamps; default: 10000)")
    th.add_argument("--every", type=_positive_seconds, default=1.0, help="seconds between reports, > 0 (default: 1)")
    th.add_argument("--duration", type=_positive_seconds, default=None,
                    help="stop after this many seconds, > 0 (default: until Ctrl-C)")
    th.add_argument("--json", action="store_true", help="print the last report as JSON at the end")
    th.set_defaults(func=cmd_topic_hz)

    n = sub.add_parser("node", help="nodes of a running graph, or a node module's declarations").add_subparsers(dest="node_cmd", metavar="CMD")
    nl = n.add_parser("list", help="nodes with pids and state")
    _add_run_dir(nl)
    nl.add_argument("-v", "--verbose", action="store_true")
    nl.add_argument("--json", action="store_true")
    nl.set_defaults(func=cmd_node_list)
    ni = n.add_parser("info", help="ports and parameters of a node module")
    ni.add_argument("module", help="node module, e.g. 'wall' or 'mypkg.mynode'")
    ni.add_argument("--json", action="store_true")
    ni.set_defaults(func=cmd_node_info)

    m = sub.add_parser("msg", help="message types").add_subparsers(dest="msg_cmd", metavar="CMD")
    ml = m.add_parser("list", help="every message type")
    ml.add_argument("--json", action="store_true")
    ml.set_defaults(func=cmd_msg_list)
    ms = m.add_parser("show", help="fields, units and shapes of a type")
    ms.add_argument("type")
    ms.add_argument("--json", action="store_true")
    ms.set_defaults(func=cmd_msg_show)
    md = m.add_parser("doc", help="the message reference as Markdown (docs/messages.md)")
    md.add_argument("-o", "--output", help="write to this file")
    md.set_defaults(func=cmd_msg_doc)
