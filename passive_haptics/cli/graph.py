"""``phd launch``, ``topic``, ``node``, ``msg``, ``replay``, ``record``: running graphs and tools attached to them.

Tools that attach to a running graph (``topic``, ``node list``, ``record``) take ``--run-dir``/``--runs``
(``args.add_run_dir``) and go through ``passive_haptics.graph.client``: ``manifest_of`` finds the
graph, ``subscribe`` receives its checked messages; lookup failures become ``CliError`` here.
"""

from __future__ import annotations

import collections
import json
import os
import signal
import statistics
import sys
import time

from passive_haptics.cli import experiments
from passive_haptics.cli.args import add_json, add_run_dir, in_range, int_at_least, positive_seconds, split_list
from passive_haptics.errors import CliError
from passive_haptics.graph.client import GraphClient, GraphNotFound, Subscription, UnknownTopic, load_manifest, pid_alive


# -- attaching to a running graph ---------------------------------------------
def manifest_of(args) -> dict:
    """graph.json of ``--run-dir``, or of the newest running graph under ``--runs``."""
    try:
        return load_manifest(args.run_dir, args.runs)
    except GraphNotFound as exc:
        raise _graph_error(exc) from None


def _graph_error(exc: GraphNotFound) -> CliError:
    if exc.reason == "no_manifest":
        return CliError(f"--run-dir {exc.run_dir}: no graph.json there")
    if exc.reason in ("launcher_died", "not_running"):
        why = ("its graph.json says it runs, but its launcher is gone (killed?)" if exc.reason == "launcher_died"
               else f"state '{exc.state}'")
        return CliError(f"--run-dir {exc.run_dir}: that graph is not running ({why})")
    dead = (f"; {len(exc.dead)} graph(s) there say they run, but their launcher is gone (killed?): "
            f"{', '.join(exc.dead)}") if exc.dead else ""
    return CliError(f"no running graph found under {exc.runs_root}/{dead} (start one with 'phd launch FILE' or give --run-dir)")


def subscribe(manifest: dict, topics, key: str | None = None, **options) -> Subscription:
    """A subscription to ``topics`` of the graph of ``manifest`` (``GraphClient.subscribe``); on a CURVE graph
    with the run's key pair, or ``key`` (``--key``: a ``.key_secret`` the graph's allowed_keys admit)."""
    if key:
        from passive_haptics.graph.auth import load_secret

        if not (manifest.get("curve") or {}).get("config"):
            raise CliError(f"--key {key}: this graph runs without CURVE ({manifest.get('transport')}); "
                           f"subscribe without a key")
        try:
            load_secret(key)
        except (OSError, ValueError) as exc:
            raise CliError(f"--key {key}: not a CURVE key pair with its secret ({exc})") from None
        options["key_file"] = os.path.abspath(key)
    try:
        return GraphClient(manifest).subscribe(topics, **options)
    except UnknownTopic as exc:
        raise CliError(f"TOPIC {exc.topic!r}: no such topic (topics: {', '.join(exc.topics)}, node_status)") from None


def key_refused(key: str | None, key_file: str, what: str, hint: str = "") -> CliError:
    """The graph refused our CURVE key (``--key``, or the run's key pair): ``what`` failed, counted there."""
    who = "--key" if key else "the run's key pair"
    return CliError(f"{who} {key_file}: the graph refused this key: {what} (ZeroMQ gives no reason; the graph "
                    f"counts each in its nodes' refused_peers){hint}")


def refused_error(sub: Subscription, key: str | None, manifest: dict) -> CliError | None:
    """The error of a subscription that heard nothing because the graph refused its CURVE key, else None."""
    if not sub.refused:
        return None
    key_file = os.path.abspath(key) if key else manifest["curve"]["config"]["secret_file"]
    return key_refused(key, key_file, f"{sub.refused} CURVE handshakes with its publishers failed",
                       "; its publishers admit the keys of [launch] allowed_keys")


# -- phd launch ---------------------------------------------------------------
#: --plots: how the report's figures are drawn (api.run's ``plots``)
LAUNCH_PLOTS = {"background": "background", "wait": True, "none": False}


def cmd_launch(args) -> int:
    from passive_haptics import api
    from passive_haptics.graph.launch import LaunchError, parse_overrides

    if args.list:
        return _list_experiments(args.json)
    if args.file is None:
        raise CliError("FILE: give a launch file or the name of a packaged experiment ('phd launch --list' lists them)")
    args.file = experiments.resolve(args.file)
    if args.json and not args.dry_run:
        raise CliError("--json: only with --dry-run (it prints the wiring as JSON instead of starting the graph)")
    try:
        overrides = parse_overrides(args.arguments)
        if args.show_args:
            return _show_args(args.file, overrides)
        desc = api.LaunchDescription.load(args.file, run_dir=args.run_dir or "", **overrides)
        executor = "inproc" if args.inproc else "processes" if args.processes else desc.executor
        if args.dry_run:
            if executor == "inproc":
                from passive_haptics.graph.inproc import check_inproc

                check_inproc(desc)  # what cannot run in one process, by name
            _print_wiring(desc, args.json)
            return 0
        if args.bind is not None and args.transport != "tcp":
            raise CliError("--bind: only with --transport tcp (ipc sockets live in the run directory)")
        # the transport against the file's peers (CURVE keys), then the run directory, before anything is created
        return api.run(desc, executor, args.run_dir, runs=args.runs, report=not args.no_report, transport=args.transport,
                       quiet=args.quiet, console=False if args.no_console else None, bind=args.bind or "127.0.0.1",
                       plots=LAUNCH_PLOTS[args.plots]).exit_code
    except LaunchError as exc:
        print(f"phd launch: error: {exc}", file=sys.stderr)
        return 2
    except api.RunDirError as exc:
        raise CliError(f"--run-dir {exc.run_dir}: {exc.reason}") from None


def _list_experiments(as_json: bool) -> int:
    rows = [{"name": name, "file": path, "description": experiments.description(path)}
            for name, path in experiments.experiments().items()]
    if as_json:
        print(json.dumps(rows, indent=1))
    else:
        width = max((len(r["name"]) for r in rows), default=0)
        for r in rows:
            print(f"{r['name']:<{width}}  {r['description']}")
    return 0


def cmd_init(args) -> int:
    """Copy the packaged experiments into a directory a lab edits and launches from."""
    written = experiments.copy_to(args.dir, force=args.force)
    if not args.quiet:
        print(f"{len(written)} launch files copied into {args.dir}/ (from {experiments.packaged_dir()})")
        print(f"run one with: phd launch {os.path.join(args.dir, 'virtual_wall.toml')}")
    return 0


def _show_args(path: str, overrides: dict) -> int:
    """Every argument of the file and of the files it includes (with these overrides), like ros2 launch --show-args."""
    from passive_haptics.graph.launch import declared_args

    declared, top = declared_args(path, overrides), os.path.abspath(path)
    if not declared:
        print(f"{path}: no arguments")
    for name, a in declared.items():
        choices = f"  (one of {a['choices']})" if a["choices"] else ""
        where = "" if os.path.abspath(a["file"]) == top else f"  [{os.path.relpath(a['file'], os.path.dirname(top))}]"
        print(f"{name} = {a['value']!r}{choices}{where}\n    {a['doc']}")
    return 0


def _print_wiring(desc, as_json: bool) -> None:
    if as_json:
        print(json.dumps({"name": desc.name, "args": desc.args, "duration_s": desc.duration_s,
                          "nodes": [{"name": n.name, "module": n.module or None, "exec": n.exec or None,
                                     "params": n.params, "publishes": n.publishes, "subscribes": n.subscribes,
                                     "subscribes_all": n.subscribes_all, "container": n.container or None}
                                    for n in desc.nodes],
                          "containers": [{"name": c.name, "nodes": c.nodes, "realtime_priority": c.realtime_priority,
                                          "required": c.required} for c in desc.containers],
                          "topics": desc.topics}, indent=1))
        return
    print(f"{desc.name}: {len(desc.nodes)} nodes, duration {desc.duration_s:g} s (0: until Ctrl-C)")
    for c in desc.containers:
        print(f"  container {c.name}: {', '.join(c.nodes)} in one process (SCHED_FIFO {c.realtime_priority})")
    for n in desc.nodes:
        print(f"  {n.name}  ({n.module or ' '.join(n.exec)})" + (f"  [container {n.container}]" if n.container else ""))
        for port, p in n.publishes.items():
            print(f"    pub {port} -> {p['topic']} [{p['type']}]")
        for port, s in n.subscribes.items():
            print(f"    sub {port} <- {s['topic']} [{s['type']}]{' (optional)' if s['optional'] else ''}")
        if n.subscribes_all:
            every = sorted(t for t, info in desc.topics.items() if n.name in info["subscribers"])
            print(f"    sub * <- all topics: {', '.join(every) or '(none)'}")


# -- phd topic ----------------------------------------------------------------
def cmd_topic_list(args) -> int:
    manifest = manifest_of(args)
    rows = [{"topic": t, "type": i["type"], "publisher": i["publisher"], "subscribers": i["subscribers"],
             "endpoint": i["endpoint"]} for t, i in sorted(manifest["topics"].items())]
    if args.json:
        print(json.dumps(rows, indent=1))
    else:
        for r in rows:
            publisher = r["publisher"] or "(outside the graph: [[external]])"
            extra = f"  {publisher} -> {', '.join(r['subscribers']) or '(no subscribers)'}" if args.verbose else ""
            print(f"{r['topic']}  [{r['type']}]{extra}")
    return 0


def cmd_topic_echo(args) -> int:
    def rejected(topic, exc):
        if exc is not None:
            print(f"# rejected: {exc}", file=sys.stderr)

    manifest = manifest_of(args)
    sub = subscribe(manifest, [args.topic], args.key, duration_s=args.timeout, poll_ms=100, on_rejected=rejected)
    count = 0
    try:
        for _, msg in sub:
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
    if not count and refused_error(sub, args.key, manifest):
        raise refused_error(sub, args.key, manifest)
    if sub.graph_stopped:
        print(graph_stopped_text(manifest, f"{count} message(s) on {args.topic!r}"), file=sys.stderr)
        return 0 if count and args.count is None else 1
    return 0 if count or args.count is None else 1


def graph_stopped_text(manifest: dict, what: str) -> str:
    pid = manifest.get("launcher_pid")
    why = f"its launcher, pid {pid}, has ended" if not pid_alive(pid) else "its graph.json says stopped"
    return f"# graph {manifest.get('name', '')!r} stopped ({why}): {what}; nothing more will come"


def cmd_topic_hz(args) -> int:
    manifest = manifest_of(args)
    sub = subscribe(manifest, [args.topic], args.key, duration_s=args.duration, tick_s=args.every, batch=100000)
    stamps: collections.deque = collections.deque(maxlen=args.window)
    seqs: collections.deque = collections.deque(maxlen=args.window)
    reports = []
    try:
        for item in sub:
            if item is not None:
                stamps.append(item[1]["stamp_ns"])
                seqs.append(item[1]["seq"])
                continue
            rep = _rate_report(list(stamps), list(seqs))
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
    if not stamps and refused_error(sub, args.key, manifest):
        raise refused_error(sub, args.key, manifest)
    if sub.graph_stopped:
        print(graph_stopped_text(manifest, f"{len(reports)} rate report(s) on {args.topic!r}"), file=sys.stderr)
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


def _topic_info(manifest: dict, topic: str) -> dict:
    info = manifest["topics"].get(topic)
    if info is None:
        raise CliError(f"TOPIC {topic!r}: no such topic (topics: {', '.join(sorted(manifest['topics']))})")
    return info


def cmd_topic_info(args) -> int:
    """Type, publisher, subscribers and the measured rate of one topic, like ``ros2 topic info -v``."""
    in_range(args.duration, "--duration", 0.0, 3600.0, "s (0: no rate)")
    manifest = manifest_of(args)
    info = _topic_info(manifest, args.topic)
    stamps, seqs = [], []
    if args.duration:
        with subscribe(manifest, [args.topic], args.key, duration_s=args.duration, batch=100000) as sub:
            for _, msg in sub:
                stamps.append(msg["stamp_ns"])
                seqs.append(msg["seq"])
        if not stamps and refused_error(sub, args.key, manifest):
            raise refused_error(sub, args.key, manifest)
    rate = _rate_report(stamps, seqs)
    row = {"topic": args.topic, "type": info["type"], "publisher": info["publisher"],
           "external": info["publisher"] is None, "endpoint": info["endpoint"], "subscribers": info["subscribers"],
           "measured_s": args.duration, "messages": len(stamps), "rate_hz": rate["rate_hz"] if rate else 0.0}
    if args.json:
        print(json.dumps(row, indent=1))
        return 0
    print(f"Topic: {row['topic']}\nType: {row['type']}")
    print(f"Publisher: {row['publisher'] or '(external: phd topic pub, or a process outside the graph)'}"
          f"  at {row['endpoint']}")
    print(f"Subscription count: {len(row['subscribers'])}" + "".join(f"\n  {s}" for s in row["subscribers"]))
    if args.duration:
        print(f"Rate: {row['rate_hz']:.3f} Hz ({row['messages']} messages in {args.duration:g} s)")
    return 0


def _message_from_text(text: str, mtype) -> dict:
    """The body of a message of ``mtype`` from YAML or JSON (``'{q_rad: [0.1, 0.2], ...}'``), checked."""
    import yaml

    from passive_haptics.messages import MessageError
    from passive_haptics.messages.schema import HEADER_NAMES

    try:
        values = yaml.safe_load(text) if text.strip() else {}
    except yaml.YAMLError as exc:
        raise CliError(f"VALUES: not YAML or JSON ({str(exc).splitlines()[0]})") from None
    if values is None:
        values = {}
    if not isinstance(values, dict):
        raise CliError(f"VALUES: expected a map of field: value, got {type(values).__name__}")
    body = {k: v for k, v in values.items() if k not in HEADER_NAMES}  # the header is stamped on publish
    try:
        msg = mtype.make(**body)
        mtype.validate({**msg, "seq": 0, "stamp_ns": 0, "source_stamp_ns": 0})
    except MessageError as exc:
        raise CliError(f"VALUES: {mtype.name}: {exc}") from None
    return msg


def _pub_curve(ctx, manifest: dict, key: str | None):
    """(GraphCurve or None, key file, its public key) for ``phd topic pub``: on a CURVE graph the bound endpoint is
    a CURVE server with ``--key`` (a ``.key_secret``) or the run's key pair, admitting the graph's own key (the
    run's allow-list: the graph's subscribers connect with the graph's key pair)."""
    from passive_haptics.graph.auth import GraphCurve

    config = (manifest.get("curve") or {}).get("config") or {}
    if not config:
        if key:
            raise CliError(f"--key {key}: this graph runs without CURVE ({manifest.get('transport')}); "
                           f"publish without a key")
        return None, "", b""
    key_file = os.path.abspath(key) if key else config["secret_file"]
    try:
        curve = GraphCurve(ctx, key_file, config["allowed_dir"])
    except (OSError, ValueError) as exc:
        what = "--key" if key else "the run's key pair"
        raise CliError(f"{what} {key_file}: not a CURVE key pair with its secret ({exc}); make one with "
                       f"'phd keys create NAME'") from None
    return curve, key_file, curve.public


def cmd_topic_pub(args) -> int:
    """Publish messages on a topic the graph declares ``[[external]]``: bind its endpoint, wait for the graph's
    subscribers, then publish (once, or at ``--rate`` until ``-n`` or Ctrl-C). On a CURVE graph the endpoint is a
    CURVE server with ``--key`` or the run's key pair; a refused handshake is an error naming the key."""
    import zmq

    from passive_haptics.graph.auth import SocketWatch, stop_authenticator
    from passive_haptics.graph.bus import Publisher
    from passive_haptics.messages import MessageError, lookup

    in_range(args.rate, "--rate", 0.0, 1e5, "Hz (0: once)")
    in_range(args.wait, "--wait", 0.0, 3600.0, "s")
    manifest = manifest_of(args)
    info = _topic_info(manifest, args.topic)
    if info["publisher"] is not None:
        raise CliError(f"TOPIC {args.topic!r}: published by node {info['publisher']} inside the graph; phd topic pub "
                       f"publishes only topics the launch file declares [[external]] (docs/launch.md)")
    try:
        mtype = lookup(args.type)
    except MessageError as exc:
        raise CliError(f"TYPE: {exc}") from None
    if mtype.name != info["type"]:
        raise CliError(f"TYPE {args.type!r}: topic {args.topic!r} carries {info['type']}")
    body = _message_from_text(args.values, mtype)
    count = args.count if args.count is not None else (None if args.rate else 1)
    ctx = zmq.Context()
    watch = SocketWatch()
    pub = None
    stop = {"now": False}
    old = signal.signal(signal.SIGINT, lambda *a: stop.update(now=True))
    sent = 0
    try:
        curve, key_file, public = _pub_curve(ctx, manifest, args.key)
        try:
            pub = Publisher(ctx, info["endpoint"], validate=True, curve=curve)
        except zmq.ZMQError as exc:
            raise CliError(f"TOPIC {args.topic!r}: cannot bind its endpoint {info['endpoint']} ({exc}); "
                           f"is another publisher on it?") from None
        monitor = watch.watch(pub.sock, subscribing=False)  # failed handshakes: the graph refused our key
        poller = zmq.Poller()
        poller.register(pub.sock, zmq.POLLIN)
        poller.register(monitor, zmq.POLLIN)
        wanted = len(info["subscribers"])
        end = time.monotonic() + args.wait
        while pub.subscriptions[args.topic] < wanted and time.monotonic() < end and not stop["now"]:
            if poller.poll(50):
                pub.drain_subscriptions()
                watch.read(monitor, False)
        refused = watch.counts["refused_peers"]
        if curve is not None and refused and pub.subscriptions[args.topic] < wanted:
            expected = (manifest["curve"]["config"].get("server_keys") or {}).get(info["endpoint"])
            hint = f"; its [[external]] {args.topic!r} expects the server key {expected}" if expected else ""
            raise key_refused(args.key, key_file, f"public key {public.decode()}: {refused} CURVE handshakes with "
                              f"its subscribers failed and {pub.subscriptions[args.topic]} of {wanted} connected",
                              hint + ("" if args.key else " (give the key pair of that key with --key FILE.key_secret)"))
        if pub.subscriptions[args.topic] < wanted and not args.quiet:
            print(f"# {pub.subscriptions[args.topic]} of {wanted} subscribers connected within {args.wait:g} s; "
                  f"publishing anyway", file=sys.stderr)
        period = 1.0 / args.rate if args.rate else 0.0
        next_at = time.monotonic()
        while not stop["now"] and (count is None or sent < count):
            msg = pub.publish(args.topic, mtype, dict(body))
            sent += 1
            if not args.quiet and (sent == 1 if args.print is None else args.print and sent % args.print == 0):
                print(f"publishing #{sent}: {json.dumps({k: v for k, v in msg.items() if k != 'type'})}", flush=True)
            if count is not None and sent >= count:
                break
            next_at += period
            while not stop["now"] and time.monotonic() < next_at:
                time.sleep(min(0.05, max(0.0, next_at - time.monotonic())))
    finally:
        signal.signal(signal.SIGINT, old)
        watch.close()
        if pub is not None:
            pub.close()  # lingers 200 ms: the last message still goes out
        stop_authenticator(ctx)
        ctx.term()
    if not args.quiet and sent > 1:
        shown = " (the first shown; -p 1: each)" if args.print is None else ""
        print(f"published {sent} messages on {args.topic!r}{shown}", flush=True)
    return 0


# -- phd node -----------------------------------------------------------------
def _node_subscriptions(manifest: dict, n: dict) -> list[str]:
    """Every topic a node is wired to: its ports' topics and, for a recorder (subscribes_all), each topic
    that lists it as a subscriber, the same answer as ``phd topic list -v``."""
    topics = {s["topic"] for s in n["subscribes"].values()}
    topics.update(t for t, info in manifest["topics"].items() if n["name"] in info["subscribers"])
    return sorted(topics)


def cmd_node_list(args) -> int:
    manifest = manifest_of(args)
    rows = [{"name": n["name"], "pid": n["pid"], "alive": pid_alive(n["pid"]), "module": n["module"], "exec": n["exec"],
             "restarts": n["restarts"], "endpoint": n["endpoint"],
             "publishes": sorted(p["topic"] for p in n["publishes"].values()),
             "subscribes": _node_subscriptions(manifest, n),
             "subscribes_all": bool(n.get("subscribes_all")), "container": n.get("container")} for n in manifest["nodes"]]
    if args.json:
        print(json.dumps(rows, indent=1))
    else:
        for r in rows:
            what = r["module"] or " ".join(r["exec"])
            where = f"  (container {r['container']})" if r["container"] else ""  # composed: its process is the container's
            print(f"{r['name']:<22} pid {r['pid']!s:<8} {'alive' if r['alive'] else 'dead':<6} {what}{where}")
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


def add_key(p, what: str = "the key pair to connect with, one of the graph's allowed_keys") -> None:
    """``--key FILE.key_secret``: on a CURVE graph, another key pair than the run's (graph.json's paths)."""
    p.add_argument("--key", metavar="FILE.key_secret",
                   help=f"on a CURVE graph: {what} (default: the run's key pair, from graph.json)")


def register(sub) -> None:
    """``launch``, ``topic``, ``node``, ``msg``."""
    p = sub.add_parser("launch", help="run a graph from a launch file or a packaged experiment",
                       description="Run the graph of a launch file, or of a packaged experiment by name "
                                   "(phd launch virtual_wall; a path that exists wins). Arguments of the file "
                                   "are given as name=value.")
    p.add_argument("file", nargs="?", help="launch file (TOML), or the name of a packaged experiment"
                   ).complete = {"bash": "_shtab_compgen_files", "zsh": "_files", "tcsh": "f"}  # shtab.FILE
    p.add_argument("arguments", nargs="*", metavar="name=value", help="launch-file arguments")
    p.add_argument("--run-dir", help="run directory (default: runs/<time>-<name>/)")
    p.add_argument("--runs", default="runs", help="parent of default run directories (default: ./runs)")
    p.add_argument("--transport", choices=("ipc", "tcp"), default="ipc", help="ipc sockets in the run directory, or tcp "
                   "(on --bind; CURVE-authenticated when it leaves loopback or the file names a key pair)")
    p.add_argument("--bind", metavar="ADDRESS", help="with --transport tcp: the address the nodes' publishers bind "
                   "(default 127.0.0.1; another host's peers need this host's address; 0.0.0.0 for every interface)")
    executor = p.add_mutually_exclusive_group()
    executor.add_argument("--inproc", action="store_true",
                          help="every node in this process on simulated lockstep time (fast, reproducible; docs/launch.md)")
    executor.add_argument("--processes", action="store_true",
                          help="one process per node, whatever the file's [launch] executor says (the default)")
    p.add_argument("--dry-run", action="store_true", help="check the file and print the wiring; start nothing")
    p.add_argument("--show-args", action="store_true", help="print the file's arguments and exit")
    p.add_argument("--list", action="store_true", help="list the packaged experiments with their descriptions")
    add_json(p, "with --dry-run: the wiring as JSON; with --list: the experiments")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.add_argument("--no-console", action="store_true", help="no live status lines, even on a terminal")
    p.add_argument("--no-report", action="store_true",
                   help="skip the file's post-run step ([launch] report or post_run): a quick check; "
                        "'phd report RUN_DIR' reports the run later")
    p.add_argument("--plots", choices=tuple(LAUNCH_PLOTS), default="background",
                   help="the report's figures (report = true): 'background' (the default) drawn by a process of "
                        "their own after the summary and report.json, each file there once whole; 'wait' drawn "
                        "before the command ends (a script that opens them next); 'none' not drawn "
                        "('phd report RUN_DIR' draws them)")
    p.set_defaults(func=cmd_launch)

    i = sub.add_parser("init", help="copy the packaged experiments into a directory to edit",
                       description="Copy every packaged launch file (experiments, devices, faults, Fig. 7 cases, "
                                   "viz) into DIR, keeping the tree so the includes resolve; then edit them and "
                                   "run 'phd launch DIR/virtual_wall.toml'.")
    i.add_argument("dir", metavar="DIR", help="directory to copy into (created if missing)")
    i.add_argument("--force", action="store_true", help="overwrite launch files already in DIR")
    i.add_argument("--quiet", action="store_true", help="print nothing but errors")
    i.set_defaults(func=cmd_init)

    t = sub.add_parser("topic", help="inspect the topics of a running graph").add_subparsers(dest="topic_cmd", metavar="CMD")
    tl = t.add_parser("list", help="topics with their types")
    add_run_dir(tl)
    tl.add_argument("-v", "--verbose", action="store_true", help="show publisher and subscribers")
    add_json(tl)
    tl.set_defaults(func=cmd_topic_list)
    te = t.add_parser("echo", help="print the messages of a topic")
    te.add_argument("topic")
    add_run_dir(te)
    te.add_argument("-n", "--count", type=int_at_least(1), default=None,
                    help="stop after N ≥ 1 messages; exit 1 if fewer came (default: until Ctrl-C)")
    te.add_argument("--timeout", type=positive_seconds, default=None,
                    help="stop after this many seconds, > 0 (default: no limit)")
    add_json(te, "one JSON object per line")
    add_key(te)
    te.set_defaults(func=cmd_topic_echo)
    th = t.add_parser("hz", help="publication rate of a topic, from the message stamps")
    th.add_argument("topic")
    add_run_dir(th)
    th.add_argument("--window", type=int_at_least(2), default=10000,
                    help="messages in the rate window, ≥ 2 (a rate needs two stamps; default: 10000)")
    th.add_argument("--every", type=positive_seconds, default=1.0, help="seconds between reports, > 0 (default: 1)")
    th.add_argument("--duration", type=positive_seconds, default=None,
                    help="stop after this many seconds, > 0 (default: until Ctrl-C)")
    add_json(th, "print the last report as JSON at the end")
    add_key(th)
    th.set_defaults(func=cmd_topic_hz)

    ti = t.add_parser("info", help="type, publisher, subscribers and rate of a topic")
    ti.add_argument("topic")
    add_run_dir(ti)
    ti.add_argument("--duration", type=float, default=1.0,
                    help="seconds to measure the rate over (0: do not measure; default: 1)")
    add_json(ti)
    add_key(ti)
    ti.set_defaults(func=cmd_topic_info)
    tp = t.add_parser("pub", help="publish messages on a topic the launch file declares [[external]]",
                      description="Bind the endpoint of a topic the launch file declares [[external]], wait for the "
                                  "graph's subscribers to connect, and publish VALUES (YAML or JSON: the message's "
                                  "fields; the header is stamped) once, or at --rate until -n or Ctrl-C. A topic a "
                                  "node of the graph publishes is refused: its subscribers listen to that node only.")
    tp.add_argument("topic")
    tp.add_argument("type", help="message type (phd msg list), checked against the topic's")
    tp.add_argument("values", nargs="?", default="{}", help="the fields as YAML or JSON, e.g. '{q_rad: [0.1, 0.2]}'")
    add_run_dir(tp)
    tp.add_argument("-r", "--rate", type=float, default=0.0, help="publish at this many Hz (default: once)")
    tp.add_argument("-n", "--count", type=int_at_least(1), default=None,
                    help="publish N ≥ 1 messages (default: 1, or until Ctrl-C with --rate)")
    tp.add_argument("-p", "--print", type=int_at_least(0), default=None, metavar="N",
                    help="print every N-th message sent (0: none; default: the first, then a count at the end)")
    tp.add_argument("--wait", type=float, default=5.0,
                    help="seconds to wait for the topic's subscribers to connect (default: 5)")
    add_key(tp, "the key pair to serve the endpoint with, the one whose public key the [[external]]'s "
                "server_key names")
    tp.add_argument("--quiet", action="store_true", help="print nothing but errors")
    tp.set_defaults(func=cmd_topic_pub)

    n = sub.add_parser("node", help="nodes of a running graph, or a node module's declarations").add_subparsers(dest="node_cmd", metavar="CMD")
    nl = n.add_parser("list", help="nodes with pids and state")
    add_run_dir(nl)
    nl.add_argument("-v", "--verbose", action="store_true")
    add_json(nl)
    nl.set_defaults(func=cmd_node_list)
    ni = n.add_parser("info", help="ports and parameters of a node module")
    ni.add_argument("module", help="node module, e.g. 'wall' or 'mypkg.mynode'")
    add_json(ni)
    ni.set_defaults(func=cmd_node_info)

    m = sub.add_parser("msg", help="message types").add_subparsers(dest="msg_cmd", metavar="CMD")
    ml = m.add_parser("list", help="every message type")
    add_json(ml)
    ml.set_defaults(func=cmd_msg_list)
    ms = m.add_parser("show", help="fields, units and shapes of a type")
    ms.add_argument("type")
    add_json(ms)
    ms.set_defaults(func=cmd_msg_show)
    md = m.add_parser("doc", help="the message reference as Markdown (docs/messages.md)")
    md.add_argument("-o", "--output", help="write to this file")
    md.set_defaults(func=cmd_msg_doc)


REPLAN_LAUNCH = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))),
                             "launch", "replan.toml")


def parse_remaps(items: list[str] | None) -> dict[str, str]:
    """``--remap old:=new`` (ROS style), repeatable: recorded topic -> the topic it is published on."""
    out: dict[str, str] = {}
    for item in items or []:
        old, sep, new = item.partition(":=")
        if not sep or not old or not new:
            raise CliError(f"--remap {item}: expected OLD:=NEW (a recorded topic and the topic to publish it on)")
        if old in out:
            raise CliError(f"--remap {item}: {old} is remapped twice")
        out[old] = new
    return out


def cmd_replay(args) -> int:
    """A graph of one replay node (and a logger with --record), built in code and run like any launch file; with
    --replan, launch/replan.toml on the log, with the recording's settings."""
    from passive_haptics import api
    from passive_haptics.graph.launch import LaunchError

    if not os.path.isfile(args.log):
        raise CliError(f"LOG {args.log}: no such file")
    remap = parse_remaps(args.remap)
    if args.replan is not None:
        return _replan(args)
    topics = split_list(args.topics)
    params = {"file": os.path.abspath(args.log), "topics": topics, "rate": args.rate, "start_s": args.start,
              "duration_s": args.duration, "loop": args.loop}
    nodes = [api.node("replay", params=params, remap=remap, required=True)]
    if args.record:
        nodes.append(api.node("logger"))
    try:
        desc = api.LaunchDescription.build("replay", nodes, description=f"replay of {os.path.abspath(args.log)}")
        return api.run(desc, "processes", args.run_dir, runs=args.runs, transport=args.transport, quiet=args.quiet,
                       console=None).exit_code
    except LaunchError as exc:
        raise CliError(f"{exc.key}: {exc.expected}" if exc.key else exc.expected) from None  # the description is ours
    except api.RunDirError as exc:
        raise CliError(f"--run-dir {exc.run_dir}: {exc.reason}") from None


def _replan(args) -> int:
    """``--replan ARG=VALUE ...``: the re-plan launch file on LOG, every other setting from the recording."""
    from passive_haptics import api
    from passive_haptics.graph.launch import LaunchError, parse_overrides
    from passive_haptics.graph.launcher import default_run_dir
    from passive_haptics.records.replan import ReplanError, apply_recording, recorded_manifest

    for option in ("topics", "remap"):
        if getattr(args, option):
            raise CliError(f"--{option}: not with --replan (the re-plan launch file names the replayed topics)")
    if args.record or args.loop:
        raise CliError("--record/--loop: not with --replan (a re-plan is logged, and ends with the log)")
    if args.rate != 1.0 or args.start or args.duration:
        raise CliError("--rate/--start/--duration: not with --replan (the clock paces a re-plan, over the whole log)")
    try:
        recorded_manifest(args.log)  # before the launch file: its replay node would name a missing topic first
    except ReplanError as exc:
        raise CliError(f"LOG {exc.reason}") from None
    try:
        overrides = {**parse_overrides(args.replan), "log": os.path.abspath(args.log)}
        desc = api.LaunchDescription.load(args.launch, **overrides)
        run_dir = os.path.abspath(args.run_dir or default_run_dir(desc.name, args.runs))
        desc = desc.with_run_dir(run_dir)
    except LaunchError as exc:
        print(f"phd replay: error: {exc}", file=sys.stderr)
        return 2
    if os.path.exists(os.path.join(run_dir, "graph.json")):
        raise CliError(f"--run-dir {run_dir}: already holds a run (graph.json); choose a new directory")
    try:
        taken = apply_recording(desc, args.launch, args.log)
    except ReplanError as exc:
        raise CliError(f"LOG {exc.reason}") from None
    if not args.quiet:
        for node, names in taken["nodes"].items():
            print(f"[replan] {node}: {len(names)} parameters from the recording", file=sys.stderr)
    try:
        return api.run(desc, "processes", run_dir, report=True, transport=args.transport, quiet=args.quiet).exit_code
    except LaunchError as exc:
        print(f"phd replay: error: {exc}", file=sys.stderr)
        return 2
    except api.RunDirError as exc:
        raise CliError(f"--run-dir {exc.run_dir}: {exc.reason}") from None


def register_replay(sub) -> None:
    p = sub.add_parser("replay", help="publish a recorded log back into a graph, or re-plan it",
                       description="Publish the topics of LOG at recorded timing (or faster) from a replay node, as a "
                                   "graph of its own: `phd topic echo` and `phd topic hz` see it. With --replan, run "
                                   "launch/replan.toml on LOG (a new planner on the recorded states, lockstep: every "
                                   "state planned, reproducible), the wall, planner and brake settings taken from the "
                                   "recording. See docs/records.md.")
    p.add_argument("log", help="MCAP log (runs/<run>/log.mcap)")
    p.add_argument("--topics", nargs="*", help="topics to play (default: all but node_status)")
    p.add_argument("--remap", action="append", metavar="OLD:=NEW",
                   help="publish the recorded topic OLD as NEW (repeatable)")
    p.add_argument("--rate", type=float, default=1.0, help="speed factor (0: as fast as possible); default 1")
    p.add_argument("--start", type=float, default=0.0, help="start this many seconds into the log")
    p.add_argument("--duration", type=float, default=0.0, help="play this many seconds (0: to the end)")
    p.add_argument("--loop", action="store_true", help="start again at the end (Ctrl-C to stop)")
    p.add_argument("--record", action="store_true", help="also record the replay into the run directory")
    p.add_argument("--replan", nargs="*", metavar="ARG=VALUE",
                   help="re-plan LOG with the re-plan launch file and these arguments (strategy=projection guard=false ...)")
    p.add_argument("--launch", default=REPLAN_LAUNCH, help="the re-plan launch file (default: launch/replan.toml)")
    p.add_argument("--run-dir", help="run directory (default: runs/<time>-replay/)")
    p.add_argument("--runs", default="runs", help="parent of default run directories")
    p.add_argument("--transport", choices=("ipc", "tcp"), default="ipc")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_replay)


SAMPLE_TOPIC = "joint_state"  # the device's samples: the logger's default sample_topic


def cmd_record(args) -> int:
    """Record topics of a running graph from outside it (like `ros2 bag record`), into one MCAP file, on the
    graph's time as its logger would (a lockstep graph: the experiment's, counted in its device's samples)."""
    from passive_haptics.graph.clock import make_clock
    from passive_haptics.records.mcaplog import LogWriter

    manifest = manifest_of(args)
    topics = split_list(args.topics) or sorted(manifest["topics"])
    spec = manifest.get("clock") or {}
    clock = make_clock(spec.get("clock", "realtime"), spec.get("rate_hz", 1000.0))
    # the device's samples, counted (recorded or not) when they are the log's time
    counted = SAMPLE_TOPIC if clock.timeline(0, 0).counts_samples and SAMPLE_TOPIC in manifest["topics"] else None
    sub = subscribe(manifest, topics + ([counted] if counted and counted not in topics else []),
                    duration_s=args.duration or None, tick_s=0.1)
    out = args.output or os.path.join(manifest["run_dir"], f"record-{time.strftime('%Y%m%d-%H%M%S')}.mcap")
    try:
        writer = LogWriter(out)
    except OSError as exc:
        sub.close()
        raise CliError(f"--output {out}: {exc.strerror}") from None
    for t in topics:
        writer.add_channel(t, sub.types[t])
    gj = os.path.join(manifest["run_dir"], "graph.json")
    with open(gj, "rb") as fh:
        writer.attach("graph.json", fh.read(), "application/json")
    writer.add_metadata("record", {"graph": manifest["name"], "run_dir": manifest["run_dir"], "topics": ",".join(topics)})
    # realtime: receipt and stamp on the epoch clock; lockstep: the experiment's time (no samples: receipt)
    timeline = (clock if counted else make_clock("realtime")).timeline(writer.clock_offset_ns, writer.now_ns())
    writer.add_clock_metadata("phd record", timeline, counted or "")
    old = signal.signal(signal.SIGINT, lambda *a: sub.stop())
    counts = {t: 0 for t in topics}
    wanted = set(topics)

    def write(placed) -> None:
        for log_ns, pub_ns, (_, topic, msg) in placed:
            writer.write(topic, msg, log_time_ns=log_ns, publish_time_ns=pub_ns)
            counts[topic] += 1

    print(f"recording {len(topics)} topics of {manifest['name']} into {out} (Ctrl-C to stop)", file=sys.stderr)
    try:
        for item in sub:
            if item is None:  # every 100 ms
                writer.flush()
                continue
            topic, msg = item
            if topic == counted:
                timeline.sample(msg["stamp_ns"])
            write(timeline.place([(msg["stamp_ns"], topic, msg)] if topic in wanted else [], time.monotonic_ns()))
        write(timeline.finish())
    finally:
        signal.signal(signal.SIGINT, old)
        writer.close()
        sub.close()
    bad = sub.rejected
    summary = {"file": out, "messages": counts, "rejected": bad}
    if args.json:
        print(json.dumps(summary, indent=1))
    else:
        print(f"{out}: " + ", ".join(f"{t} {n}" for t, n in counts.items()) + (f"; {bad} rejected" if bad else ""))
    return 0


def register_record(sub) -> None:
    p = sub.add_parser("record", help="record topics of a running graph into an MCAP file",
                       description="Attach to the newest running graph (or --run-dir), record its topics "
                                   "(all, or --topics) into one MCAP file until Ctrl-C or --duration; flushed "
                                   "every 100 ms. The experiments' own logger node records from inside the graph; "
                                   "this records from outside, e.g. a graph launched without one. Log times as the "
                                   "logger's: receipt on the epoch clock, on a lockstep graph the experiment's time.")
    p.add_argument("--topics", nargs="*", help="topics to record (default: every topic of the graph)")
    p.add_argument("-o", "--output", help="MCAP file (default: record-<time>.mcap in the graph's run directory)")
    p.add_argument("--duration", type=float, default=0.0, help="stop after this many seconds")
    add_run_dir(p, runs_help="where to look for running graphs")
    add_json(p, "what was recorded, as JSON")
    p.set_defaults(func=cmd_record)
