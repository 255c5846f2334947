"""``phd log info|export|cat``: look into and convert the MCAP logs of runs.

Thin front end over :mod:`passive_haptics.records.mcaplog`. Every mistake (no
such file, not an MCAP file, a topic the log does not have) is a ``CliError``
naming the argument (exit code 2); ``--json`` prints machine-readable output.
"""

from __future__ import annotations

import argparse
import csv
import datetime
import json
import os
import sys

from passive_haptics.errors import CliError
from passive_haptics.records.compare import DETERMINISTIC_TOPICS, compare_logs
from passive_haptics.records.frames import clock_of, flatten, iso_time, write_sidecar  # noqa: F401 (flatten: cli API)
from passive_haptics.records.mcaplog import LogFileError, LogReader, LogWriter
from passive_haptics.messages import HEADER

CSV_HEADER = ("t_s", "wall_time", "log_time_ns", "stamp_ns", "seq", "source_stamp_ns")  # the first columns of every CSV file
_SKIPPED = frozenset(("type", "version", *CSV_HEADER))  # in the file name / schema, or a column already


def open_log(path: str) -> LogReader:
    try:
        return LogReader(path)
    except LogFileError as exc:
        raise CliError(f"LOG {exc}") from None


def _topics_arg(reader: LogReader, values: list[str] | None) -> list[str] | None:
    """The --topics values (space- or comma-separated), each checked against the log."""
    if not values:
        return None
    wanted = [t for v in values for t in v.split(",") if t]
    known = reader.topics()
    for t in wanted:
        if t not in known:
            raise CliError(f"--topics {t}: not a topic of {reader.path} (topics: {', '.join(sorted(known)) or 'none'})")
    return wanted


def _window(reader: LogReader, args) -> tuple[int | None, int | None]:
    """--start/--end (s from the first message) as absolute log times in ns."""
    if args.start is None and args.end is None:
        return None, None
    first = next(iter(reader.raw_messages()), None)
    t0 = first[0] if first else 0
    for name in ("start", "end"):
        value = getattr(args, name)
        if value is not None and not value >= 0:
            raise CliError(f"--{name} {value}: expected seconds ≥ 0 from the start of the log")
    if args.start is not None and args.end is not None and args.end <= args.start:
        raise CliError(f"--end {args.end}: must be after --start {args.start}")
    return (None if args.start is None else t0 + int(args.start * 1e9),
            None if args.end is None else t0 + int(args.end * 1e9))


def _size_text(n: int) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return ""


def _short(text: str, limit: int = 60) -> str:
    return text if len(text) <= limit else text[:limit - 1] + "…"


def _wall_clock(summary: dict, mono_ns: int | None) -> str:
    clock = summary["metadata"].get("clock", {})
    try:
        wall_ns = int(clock["wall_time_ns"]) + (mono_ns - int(clock["monotonic_ns"]))
    except (KeyError, TypeError, ValueError):
        return ""
    return datetime.datetime.fromtimestamp(wall_ns / 1e9).isoformat(sep=" ", timespec="milliseconds")


# -- info ------------------------------------------------------------------------
def cmd_info(args) -> int:
    reader = open_log(args.log)
    s = reader.summary()
    if args.json:
        print(json.dumps(s, indent=1))
        return 0
    print("\n".join(info_lines(s)))
    return 0


def info_lines(s: dict) -> list[str]:
    lines = [f"file:        {s['file']}  ({_size_text(s['file_size'])})",
             f"library:     {s['library'] or '-'}"]
    if s["truncated"]:
        lines.append(f"state:       TRUNCATED (no footer: the writer was killed or the file cut); "
                     f"read up to the last complete record, byte {s['bytes_read']} of {s['file_size']}")
    else:
        lines.append("state:       complete (summary and footer written)")
    run = s["metadata"].get("run")
    if run:
        lines.append(f"run:         {run.get('name') or '-'}  launch file {run.get('launch_file') or '-'}  args {run.get('args', '{}')}")
    if s["start_ns"] is not None:
        for name in ("start", "end"):
            ns = s[f"{name}_ns"]
            wall = _wall_clock(s, ns)
            lines.append(f"{name + ':':<12} {ns / 1e9:.6f} s (monotonic)" + (f"  {wall}" if wall else ""))
    lines.append(f"duration:    {s['duration_s']:.3f} s")
    lines.append(f"messages:    {s['message_count']}" + (f"  (skipped, failing the schema check: {s['bad_messages']})" if s["bad_messages"] else ""))
    for example in s["bad_examples"]:
        lines.append(f"             e.g. {example}")
    lines.append(f"channels:    {len(s['topics'])}")
    width = max([len(t) for t in s["topics"]] + [len(a["name"]) for a in s["attachments"]] + [5])
    lines.append(f"  {'topic':<{width}}  {'type':<20} {'count':>8} {'rate':>11}  {'seq gaps':>8}  {'bad':>5}")
    for topic, t in s["topics"].items():
        lines.append(f"  {topic:<{width}}  {t['type']:<20} {t['count']:>8} {t['rate_hz']:>8.1f} Hz  {t['seq_gaps']:>8}  {t['bad']:>5}"
                     + (f"  ({t['seq_restarts']} restarts)" if t["seq_restarts"] else ""))
    lines.append(f"attachments: {len(s['attachments'])}")
    for a in s["attachments"]:
        lines.append(f"  {a['name']:<{width}}  {a['media_type']:<20} {_size_text(a['size']):>10}")
    lines.append(f"metadata:    {len(s['metadata'])}")
    for name, values in s["metadata"].items():
        lines.append(f"  {name}: " + ", ".join(f"{k}={_short(v)}" for k, v in values.items()))
    return lines


# -- cat -------------------------------------------------------------------------
def cmd_cat(args) -> int:
    reader = open_log(args.log)
    topics = _topics_arg(reader, args.topics)
    start_ns, end_ns = _window(reader, args)
    if args.count is not None and args.count < 1:
        raise CliError(f"-n {args.count}: expected a count ≥ 1")
    t0 = None
    n = 0
    for topic, log_ns, msg in reader.messages(topics, start_ns, end_ns):
        if args.json:
            print(json.dumps({"topic": topic, "log_time_ns": log_ns, "msg": msg}))
        else:
            t0 = log_ns if t0 is None else t0
            fields = " ".join(f"{k}={v}" for k, v in msg.items() if k not in _SKIPPED)
            print(f"{(log_ns - t0) / 1e9:10.6f} {topic} #{msg['seq']} stamp {msg['stamp_ns']} {fields}")
        n += 1
        if args.count is not None and n >= args.count:
            break
    if reader.bad and not args.json:
        print(f"# skipped {sum(reader.bad.values())} message(s) failing the schema check", file=sys.stderr)
    return 0


# -- export ----------------------------------------------------------------------
def csv_name(topic: str) -> str:
    return topic.strip("/").replace("/", ".") + ".csv"


def _progress(total: int, desc: str):
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="msg", file=sys.stderr, disable=not sys.stderr.isatty(), leave=False)


def export_csv(reader: LogReader, out_dir: str, topics=None, start_ns=None, end_ns=None) -> dict:
    """One CSV per topic in ``out_dir`` and their ``meta.json``; returns {topic: {"file", "rows", "columns"}}."""
    clock = clock_of(reader)
    columns: dict[str, dict[str, dict]] = {}  # topic -> field -> flattened names (ordered sets)
    counts: dict[str, int] = {}
    for topic, _, msg in reader.messages(topics, start_ns, end_ns):  # pass 1: the columns
        fields = columns.setdefault(topic, {})
        for name in flatten(msg):
            fields.setdefault(name.split(".", 1)[0], {})[name] = None
        counts[topic] = counts.get(topic, 0) + 1
    header_names = [f.name for f in HEADER]
    types = {c.topic: c.mtype for c in reader.channels.values()}
    order: dict[str, list[str]] = {}
    for topic, fields in columns.items():
        names = list(CSV_HEADER)
        field_order = [f.name for f in types[topic].fields] + [f for f in fields if f not in header_names]
        for f in dict.fromkeys(field_order):
            names += [n for n in fields.get(f, ()) if n not in CSV_HEADER]
        order[topic] = names
    os.makedirs(out_dir, exist_ok=True)
    files, writers = {}, {}
    result = {}
    try:
        for topic in order:
            path = os.path.join(out_dir, csv_name(topic))
            files[topic] = open(path, "w", newline="")
            writers[topic] = csv.DictWriter(files[topic], fieldnames=order[topic], restval="")
            writers[topic].writeheader()
            result[topic] = {"file": path, "rows": counts[topic], "columns": len(order[topic])}
        with _progress(sum(counts.values()), "phd log export") as bar:
            for topic, log_ns, msg in reader.messages(topics, start_ns, end_ns):  # pass 2: the rows
                row = flatten(msg)
                row["log_time_ns"] = log_ns
                row["t_s"], row["wall_time"] = clock.t_s(log_ns), iso_time(clock.wall_ns(log_ns))
                writers[topic].writerow(row)
                bar.update()
    finally:
        for fh in files.values():
            fh.close()
    write_sidecar(out_dir, reader, result, order, clock)
    return result


def export_json_mcap(reader: LogReader, out_path: str, topics=None, start_ns=None, end_ns=None) -> dict:
    """The log re-encoded with message encoding ``json`` (jsonschema schemas): what Foxglove opens."""
    total = sum(1 for _ in reader.raw_messages())
    n = 0
    with LogWriter(out_path, encoding="json") as w:
        for topic in reader.topics():  # channels also for topics without messages
            ch = next(c for c in reader.channels.values() if c.topic == topic)
            if ch.mtype is not None and (topics is None or topic in topics):
                w.add_channel(topic, ch.mtype)
        with _progress(total, "phd log export") as bar:
            for topic, log_ns, msg in reader.messages(topics, start_ns, end_ns):
                w.write(topic, msg, log_time_ns=log_ns)
                n += 1
                bar.update()
        for a in reader.attachments:
            w.attach(a.name, a.data, a.media_type, a.log_time_ns, a.create_time_ns)
        for name, values in reader.metadata.items():
            w.add_metadata(name, values)
    return {"file": out_path, "messages": n}


def cmd_export(args) -> int:
    reader = open_log(args.log)
    topics = _topics_arg(reader, args.topics)
    start_ns, end_ns = _window(reader, args)
    out = args.out
    if os.path.abspath(out) == os.path.abspath(args.log):
        raise CliError(f"--out {out}: is the log itself")
    if args.format == "csv":
        if os.path.exists(out) and not os.path.isdir(out):
            raise CliError(f"--out {out}: exists and is not a directory (CSV export writes one file per topic)")
        result = {"format": "csv", "out": out, "topics": export_csv(reader, out, topics, start_ns, end_ns)}
        messages = sum(t["rows"] for t in result["topics"].values())
    else:
        if os.path.isdir(out):
            raise CliError(f"--out {out}: is a directory (json-mcap export writes one file)")
        parent = os.path.dirname(os.path.abspath(out))
        if not os.path.isdir(parent):
            raise CliError(f"--out {out}: no directory {parent}")
        if args.format == "foxglove":  # the live view's scene, transforms, joint states and log lines too
            from passive_haptics.records.foxglove import export_foxglove
            result = {"format": "foxglove", "out": out, **export_foxglove(reader, out, topics, start_ns, end_ns)}
        else:
            result = {"format": "json-mcap", "out": out, **export_json_mcap(reader, out, topics, start_ns, end_ns)}
        messages = result["messages"]
    result["skipped"] = sum(reader.bad.values())
    result["truncated_input"] = reader.truncated
    if args.json:
        print(json.dumps(result, indent=1))
    else:
        print(f"wrote {messages} messages to {out}" + (f" ({len(result['topics'])} CSV files)" if args.format == "csv" else "")
              + (f"; skipped {result['skipped']} failing the schema check" if result["skipped"] else ""))
        for t in result.get("topics", {}).values():
            print(f"  {t['file']}  {t['rows']} rows, {t['columns']} columns")
    return 0


# -- parser ----------------------------------------------------------------------
def _window_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--topics", nargs="+", metavar="TOPIC", help="only these topics (space- or comma-separated)")
    p.add_argument("--start", type=float, metavar="S", help="from S seconds after the first message")
    p.add_argument("--end", type=float, metavar="S", help="up to S seconds after the first message")


def register(subparsers) -> None:
    """Add ``log info|export|cat`` and ``report`` to the ``phd`` subcommands."""
    register_report(subparsers)
    register_replay(subparsers)
    register_record(subparsers)
    log = subparsers.add_parser("log", help="inspect, plot and export MCAP logs of runs (info, export, plot, cat)",
                                description="Inspect and export the MCAP logs the logger node writes (see docs/records.md).")
    log.set_defaults(func=lambda args: (log.print_help(), 2)[1])
    sub = log.add_subparsers(dest="log_cmd", metavar="CMD")

    p = sub.add_parser("info", help="topics, types, counts, rates, time span, attachments, metadata",
                       description="Summary of a log: channels with message counts, rates and sequence gaps, "
                                   "time span, attachments, metadata, and whether the file was truncated "
                                   "(a killed writer). Every message is decoded and checked.")
    p.add_argument("log", metavar="LOG", help="MCAP file")
    p.add_argument("--json", action="store_true", help="the summary as JSON")
    p.set_defaults(func=cmd_info)

    p = sub.add_parser("export", help="write CSV files (one per topic) or a JSON-encoded MCAP (Foxglove)",
                       description="csv: one file per topic in the --out directory; columns log_time_ns, stamp_ns, "
                                   "seq, source_stamp_ns, then the fields flattened (q_rad.0, q_rad.1, ...; "
                                   "booleans as 0/1). json-mcap: the same log with message encoding json and "
                                   "jsonschema schemas, which Foxglove opens. foxglove: json-mcap with wall-clock log times and "
                                   "the live view's scene, transforms, joint states and log lines (docs/visualization.md).")
    p.add_argument("log", metavar="LOG", help="MCAP file")
    p.add_argument("--format", required=True, choices=("csv", "json-mcap", "foxglove"), help="output format")
    p.add_argument("--out", required=True, metavar="PATH", help="a directory (csv) or a file (json-mcap)")
    _window_args(p)
    p.add_argument("--json", action="store_true", help="what was written, as JSON")
    p.set_defaults(func=cmd_export)

    p = sub.add_parser("plot", help="plot fields of topics over time into a PNG",
                       description="One panel per FIELD, each TOPIC.FIELD over time from the first message "
                                   "(s); array fields draw one line per element. E.g. "
                                   "`phd log plot LOG wall_contact.penetration_m brake_command.torque_N_m --out p.png`.")
    p.add_argument("log", metavar="LOG", help="MCAP file")
    p.add_argument("series", nargs="+", metavar="TOPIC.FIELD", help="what to plot")
    p.add_argument("--out", required=True, metavar="FILE.png", help="the PNG to write")
    _window_args(p)
    p.set_defaults(func=cmd_plot)

    p = sub.add_parser("cat", help="print the messages of a log",
                       description="Print messages in log-time order: one line each (time from the first "
                                   "printed message, topic, #seq, stamp, fields), or JSON lines with --json.")
    p.add_argument("log", metavar="LOG", help="MCAP file")
    _window_args(p)
    p.add_argument("-n", "--count", type=int, metavar="N", help="stop after N messages")
    p.add_argument("--json", action="store_true", help="one JSON object per line: {topic, log_time_ns, msg}")
    p.set_defaults(func=cmd_cat)

    p = sub.add_parser("diff", help="compare two logs message for message (header stamps aside)",
                       description="Align two logs per topic by message order (seq) and compare every field but "
                                   "the header stamps. Exit code 0 when the topics are identical, 1 when they differ. "
                                   "Two lockstep runs of one seed are identical on the default topics.")
    p.add_argument("log_a", metavar="A", help="MCAP file")
    p.add_argument("log_b", metavar="B", help="MCAP file")
    p.add_argument("--topics", nargs="+", metavar="TOPIC", help="topics to compare (default: the deterministic "
                   "control topics: " + ", ".join(DETERMINISTIC_TOPICS) + ")")
    p.add_argument("--json", action="store_true", help="the comparison as JSON")
    p.set_defaults(func=cmd_diff)


def cmd_diff(args) -> int:
    open_log(args.log_a), open_log(args.log_b)  # a clean error for a missing or foreign file
    diffs = compare_logs(args.log_a, args.log_b, args.topics or DETERMINISTIC_TOPICS)
    if args.json:
        print(json.dumps([{**d._asdict(), "identical": d.identical} for d in diffs], indent=1, default=str))
    else:
        for d in diffs:
            verdict = "identical" if d.identical else (
                f"differ at message {d.first_index}" + (f", field {d.first_field}: {_short(repr(d.first_a))} vs "
                                                        f"{_short(repr(d.first_b))}" if d.first_field else " (one log ends)"))
            print(f"{d.topic:<22} {d.count_a:>7} vs {d.count_b:<7} {d.equal:>7} equal  {verdict}")
    return 0 if all(d.identical for d in diffs) else 1


def cmd_plot(args) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    reader = open_log(args.log)
    start, end = _window(reader, args)
    wanted = []
    for item in args.series:
        topic, dot, field = item.rpartition(".")
        if not dot or not topic:
            raise CliError(f"TOPIC.FIELD {item!r}: expected a topic and a field, e.g. joint_state.q_rad")
        wanted.append((topic, field))
    _topics_arg(reader, [t for t, _ in wanted])
    columns = {t: reader.arrays(t, start, end) for t in {t for t, _ in wanted}}
    t0 = min((int(c["stamp_ns"][0]) for c in columns.values() if len(c["stamp_ns"])), default=0)
    fig, axes = plt.subplots(len(wanted), 1, figsize=(10, 2.6 * len(wanted)), sharex=True, squeeze=False)
    for ax, (topic, field) in zip(axes[:, 0], wanted):
        cols = columns[topic]
        if field not in cols:
            raise CliError(f"TOPIC.FIELD {topic}.{field}: no such field (fields: {', '.join(k for k in cols if k != 'log_time_ns')})")
        y = cols[field]
        if not isinstance(y, np.ndarray) or y.dtype.kind not in "biuf":
            raise CliError(f"TOPIC.FIELD {topic}.{field}: not numeric, nothing to plot")
        t = (cols["stamp_ns"] - t0) / 1e9
        y = y.astype(float).reshape(len(t), -1)
        for k in range(y.shape[1]):
            ax.plot(t, y[:, k], lw=1, label=f"{field}[{k}]" if y.shape[1] > 1 else field)
        ax.set_ylabel(f"{topic}\n{field}", fontsize=8)
        ax.legend(fontsize=7, loc="upper right")
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("t (s, from the first message; stamp_ns)")
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    plt.close(fig)
    print(args.out)
    return 0


def cmd_report(args) -> int:
    from passive_haptics.records.report import format_summary, report

    if not os.path.isfile(os.path.join(args.run_dir, "log.mcap")):
        raise CliError(f"RUN_DIR {args.run_dir}: no log.mcap there (was a logger node in the launch file?)")
    summary, files = report(args.run_dir, plots=not args.no_plots)
    if args.json:
        print(json.dumps(summary, indent=1))
    else:
        print(format_summary(summary))
        for f in files:
            print(f"  plot               {f}")
    return 0


def register_report(sub) -> None:
    p = sub.add_parser("report", help="summary and plots of an experiment run",
                       description="Figures of merit (penetration, brake power, displayability, modes, loop period, "
                                   "sensing-to-brake latency, lost messages) and plots from RUN_DIR/log.mcap; "
                                   "writes report.json and report_*.png into RUN_DIR.")
    p.add_argument("run_dir", help="run directory (holds log.mcap and graph.json)")
    p.add_argument("--json", action="store_true", help="the summary as JSON")
    p.add_argument("--no-plots", action="store_true", help="only the summary")
    p.set_defaults(func=cmd_report)


def cmd_replay(args) -> int:
    """A graph of one replay node (and a logger with --record), run like any launch file."""
    import tempfile

    from passive_haptics.graph.launch import LaunchError, load_launch
    from passive_haptics.graph.launcher import Launcher, default_run_dir

    if not os.path.isfile(args.log):
        raise CliError(f"LOG {args.log}: no such file")
    topics = [t for v in (args.topics or []) for t in v.split(",") if t]
    params = {"file": os.path.abspath(args.log), "topics": topics, "rate": args.rate, "start_s": args.start,
              "duration_s": args.duration, "loop": args.loop}
    text = ['[launch]', 'name = "replay"', f'description = "replay of {os.path.abspath(args.log)}"', "",
            "[[node]]", 'name = "replay"', 'module = "replay"', "required = true",
            "params = " + _toml_inline(params)]
    if args.record:
        text += ["", "[[node]]", 'name = "logger"', 'module = "logger"']
    with tempfile.TemporaryDirectory(prefix="phd-replay-") as tmp:
        path = os.path.join(tmp, "replay.toml")
        with open(path, "w") as fh:
            fh.write("\n".join(text) + "\n")
        try:
            desc = load_launch(path)
        except LaunchError as exc:
            raise CliError(str(exc).replace(path + ": ", "")) from None
        run_dir = args.run_dir or default_run_dir("replay", args.runs)
        return Launcher(desc, run_dir, transport=args.transport, quiet=args.quiet).run()


def _toml_inline(d: dict) -> str:
    # a TOML inline table from JSON: keys become bare keys (they are identifiers), values are valid TOML
    return "{ " + ", ".join(f"{k} = {json.dumps(v)}" for k, v in d.items()) + " }"


def register_replay(sub) -> None:
    p = sub.add_parser("replay", help="publish a recorded log back into a graph",
                       description="Publish the topics of LOG at recorded timing (or faster) from a replay node, as a "
                                   "graph of its own: `phd topic echo` and `phd topic hz` see it. To feed recorded data "
                                   "into other nodes (a new planner), put the replay node in a launch file: see "
                                   "launch/replan.toml.")
    p.add_argument("log", help="MCAP log (runs/<run>/log.mcap)")
    p.add_argument("--topics", nargs="*", help="topics to play (default: all but node_status)")
    p.add_argument("--rate", type=float, default=1.0, help="speed factor (0: as fast as possible); default 1")
    p.add_argument("--start", type=float, default=0.0, help="start this many seconds into the log")
    p.add_argument("--duration", type=float, default=0.0, help="play this many seconds (0: to the end)")
    p.add_argument("--loop", action="store_true", help="start again at the end (Ctrl-C to stop)")
    p.add_argument("--record", action="store_true", help="also record the replay into the run directory")
    p.add_argument("--run-dir", help="run directory (default: runs/<time>-replay/)")
    p.add_argument("--runs", default="runs", help="parent of default run directories")
    p.add_argument("--transport", choices=("ipc", "tcp"), default="ipc")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_replay)


def cmd_record(args) -> int:
    """Record topics of a running graph from outside it (like `ros2 bag record`), into one MCAP file."""
    import signal
    import time

    import zmq

    from passive_haptics.graph.bus import Subscriber, split_topic
    from passive_haptics.cli.graph import load_manifest, topic_endpoints
    from passive_haptics.messages import MessageError, decode, lookup

    manifest = load_manifest(args.run_dir, args.runs)
    topics = [t for v in (args.topics or []) for t in v.split(",") if t] or sorted(manifest["topics"])
    sub = Subscriber(zmq.Context.instance())
    types = {}
    for t in topics:
        type_name, endpoints = topic_endpoints(manifest, t)  # CliError for a topic the graph does not have
        types[t] = lookup(type_name)
        for ep in endpoints:
            sub.connect(ep)
        sub.subscribe(t)
    out = args.output or os.path.join(manifest["run_dir"], f"record-{time.strftime('%Y%m%d-%H%M%S')}.mcap")
    try:
        writer = LogWriter(out)
    except OSError as exc:
        raise CliError(f"--output {out}: {exc.strerror}") from None
    for t in topics:
        writer.add_channel(t, types[t])
    gj = os.path.join(manifest["run_dir"], "graph.json")
    with open(gj, "rb") as fh:
        writer.attach("graph.json", fh.read(), "application/json")
    writer.add_metadata("record", {"graph": manifest["name"], "run_dir": manifest["run_dir"], "topics": ",".join(topics)})
    stop = {"flag": False}
    old = signal.signal(signal.SIGINT, lambda *a: stop.update(flag=True))
    poller = zmq.Poller()
    poller.register(sub.sock, zmq.POLLIN)
    counts = {t: 0 for t in topics}
    bad = 0
    end = time.monotonic() + args.duration if args.duration else None
    last_flush = time.monotonic()
    print(f"recording {len(topics)} topics of {manifest['name']} into {out} (Ctrl-C to stop)", file=sys.stderr)
    try:
        while not stop["flag"] and (end is None or time.monotonic() < end):
            if poller.poll(50):
                for frame, payload in sub.recv_pending():
                    topic = split_topic(frame)
                    try:
                        msg = decode(payload, types[topic]) if payload is not None and topic in types else None
                    except MessageError:
                        msg = None
                    if msg is None:
                        bad += 1
                        continue
                    writer.write(topic, msg, time.monotonic_ns())
                    counts[topic] += 1
            if time.monotonic() - last_flush > 0.1:
                writer.flush()
                last_flush = time.monotonic()
    finally:
        signal.signal(signal.SIGINT, old)
        writer.close()
        sub.close()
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
                                   "this records from outside, e.g. a graph launched without one.")
    p.add_argument("--topics", nargs="*", help="topics to record (default: every topic of the graph)")
    p.add_argument("-o", "--output", help="MCAP file (default: record-<time>.mcap in the graph's run directory)")
    p.add_argument("--duration", type=float, default=0.0, help="stop after this many seconds")
    p.add_argument("--run-dir", help="run directory of the graph (default: the newest running graph under ./runs)")
    p.add_argument("--runs", default="runs", help="where to look for running graphs")
    p.add_argument("--json", action="store_true", help="what was recorded, as JSON")
    p.set_defaults(func=cmd_record)
