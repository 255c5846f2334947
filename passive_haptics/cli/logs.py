"""``phd log info|export|plot|cat|diff`` and ``phd report``: look into, convert and report the MCAP logs of runs.

Thin front end over :mod:`passive_haptics.records` (figures by :mod:`passive_haptics.plots`). Every mistake (no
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

from passive_haptics.cli.args import add_json, add_plot, count_at_least, nonnegative_seconds, plot_path, split_list
from passive_haptics.errors import CliError
from passive_haptics.records.compare import ALIGNMENTS, DETERMINISTIC_TOPICS, MERITS, compare_logs, differing_series, merits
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
    wanted = split_list(values)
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
        if value is not None:
            nonnegative_seconds(value, f"--{name}")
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


EPOCH_CLOCKS = ("epoch", "simulated")  # log_time_clock values whose log times are epoch ns (a lockstep log's: run start + simulated time)


def _wall_clock(summary: dict, mono_ns: int | None) -> str:
    clock = summary["metadata"].get("clock", {})
    try:
        # log times on the epoch clock are the date already; older logs' monotonic ones are mapped
        wall_ns = mono_ns if clock.get("log_time_clock") in EPOCH_CLOCKS else int(clock["wall_time_ns"]) + (mono_ns - int(clock["monotonic_ns"]))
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
        clock = s["metadata"].get("clock", {}).get("log_time_clock")
        label = {"epoch": "epoch", "simulated": "epoch, the experiment's time"}.get(clock, "monotonic")
        for name in ("start", "end"):
            ns = s[f"{name}_ns"]
            wall = _wall_clock(s, ns)
            lines.append(f"{name + ':':<12} {ns / 1e9:.6f} s ({label})" + (f"  {wall}" if wall else ""))
    lines.append(f"duration:    {s['duration_s']:.3f} s")
    lines.append(f"messages:    {s['message_count']}" + (f"  (skipped, failing the schema check: {s['bad_messages']})" if s["bad_messages"] else ""))
    for example in s["bad_examples"]:
        lines.append(f"             e.g. {example}")
    if s.get("lost_messages"):
        lines.append(f"LOST:        {s['lost_messages']} messages the logger knows it lost (seq gaps, in "
                     f"{len(s['drops'])} drop records); per topic below")
        for d in s["drops"][:5]:
            span = (d.get("to_stamp_ns", 0) - d.get("from_stamp_ns", 0)) / 1e9
            who = f" from {d['publisher']}" if d.get("publisher") else ""
            lines.append(f"             {d['topic']}{who}: {d['lost']} (seq {d.get('first_lost_seq', '?')}..{d.get('last_lost_seq', '?')}) "
                         f"in {span:.3f} s from {_wall_clock(s, d.get('from_log_time_ns')) or '-'}")
        if len(s["drops"]) > 5:
            lines.append(f"             ... {len(s['drops']) - 5} more drop records (--json lists them)")
    lines.append(f"channels:    {len(s['topics'])}")
    width = max([len(t) for t in s["topics"]] + [len(a["name"]) for a in s["attachments"]] + [5])
    lines.append(f"  {'topic':<{width}}  {'type':<20} {'count':>8} {'rate':>11}  {'seq gaps':>8}  {'lost':>6}  {'bad':>5}")
    for topic, t in s["topics"].items():
        lines.append(f"  {topic:<{width}}  {t['type']:<20} {t['count']:>8} {t['rate_hz']:>8.1f} Hz  {t['seq_gaps']:>8}  "
                     f"{t.get('lost', 0):>6}  {t['bad']:>5}" + (f"  ({t['seq_restarts']} restarts)" if t["seq_restarts"] else ""))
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
    if args.count is not None:
        count_at_least(args.count, "-n", 1)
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
            for topic, log_ns, pub_ns, msg in reader.timed_messages(topics, start_ns, end_ns):
                w.write(topic, msg, log_time_ns=log_ns, publish_time_ns=pub_ns)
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
    if args.format == "rosbag2":
        from passive_haptics.records.rosbag2 import export_rosbag2

        if os.path.exists(out):
            raise CliError(f"--out {out}: exists (a ROS 2 bag is a new directory)")
        try:
            result = {"format": "rosbag2", "out": out, **export_rosbag2(reader, out, topics, start_ns, end_ns)}
        except ImportError as exc:
            raise CliError(f"--format rosbag2: {exc}") from None
        messages = result["messages"]
    elif args.format == "csv":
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


def register_log(subparsers) -> None:
    """``log info|export|plot|cat|diff|repair``."""
    log = subparsers.add_parser("log", help="inspect, plot, export and repair MCAP logs of runs (info, export, plot, cat, diff, repair)",
                                description="Inspect and export the MCAP logs the logger node writes (see docs/records.md).")
    log.set_defaults(func=lambda args: (log.print_help(), 2)[1])
    sub = log.add_subparsers(dest="log_cmd", metavar="CMD")

    p = sub.add_parser("info", help="topics, types, counts, rates, time span, attachments, metadata",
                       description="Summary of a log: channels with message counts, rates and sequence gaps, "
                                   "time span, attachments, metadata, and whether the file was truncated "
                                   "(a killed writer). Every message is decoded and checked.")
    p.add_argument("log", metavar="LOG", help="MCAP file")
    add_json(p, "the summary as JSON")
    p.set_defaults(func=cmd_info)

    p = sub.add_parser("export", help="write CSV files (one per topic), a JSON-encoded MCAP (Foxglove) or a ROS 2 bag",
                       description="csv: one file per topic in the --out directory and meta.json (units, legends, the "
                                   "clock); columns t_s (s from the first message, log time), wall_time (ISO 8601 UTC), "
                                   "log_time_ns, stamp_ns, seq, source_stamp_ns, then the fields flattened (q_rad.0, "
                                   "q_rad.1, ...; booleans as 0/1). rosbag2: a ROS 2 bag directory (MCAP storage, CDR, "
                                   "sensor_msgs/JointState, geometry_msgs/WrenchStamped, tf2_msgs/TFMessage, "
                                   "visualization_msgs/MarkerArray, rcl_interfaces/Log; header stamps on the log's time "
                                   "axis; the ros2 extra). json-mcap: the same log with message encoding json and "
                                   "jsonschema schemas, which Foxglove opens. foxglove: json-mcap with wall-clock log times and "
                                   "the live view's scene, transforms, joint states and log lines (docs/visualization.md).")
    p.add_argument("log", metavar="LOG", help="MCAP file")
    p.add_argument("--format", required=True, choices=("csv", "json-mcap", "foxglove", "rosbag2"), help="output format (rosbag2: a ROS 2 bag directory, "
                   "MCAP storage, standard message types; needs the ros2 extra)")
    p.add_argument("--out", required=True, metavar="PATH", help="a directory (csv, rosbag2) or a file (json-mcap, foxglove)")
    _window_args(p)
    add_json(p, "what was written, as JSON")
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
    add_json(p, "one JSON object per line: {topic, log_time_ns, msg}")
    p.set_defaults(func=cmd_cat)

    p = sub.add_parser("diff", help="compare two logs message for message (header stamps aside)",
                       description="Align two logs per topic (by the sample each message was computed from, or by "
                                   "seq) and compare every field but the header stamps: per topic and field the pairs "
                                   "matched, the largest and RMS difference and the first that differs; the report's "
                                   "figures of merit side by side. Exit code 0 when the topics are identical, 1 when "
                                   "they differ. Two lockstep runs of one seed are identical on the default topics.")
    p.add_argument("log_a", metavar="A", help="MCAP file")
    p.add_argument("log_b", metavar="B", help="MCAP file")
    p.add_argument("--topics", nargs="+", metavar="TOPIC", help="topics to compare (default: the deterministic "
                   "control topics: " + ", ".join(DETERMINISTIC_TOPICS) + ")")
    p.add_argument("--align", choices=ALIGNMENTS, default="source",
                   help="source (default): by the sample a message was computed from (its source_stamp_ns, followed "
                        "to the root sample's position in its topic); seq: by the header seq")
    p.add_argument("--no-merits", action="store_true", help="leave out the report's figures of merit")
    add_plot(p)
    add_json(p, "the comparison as JSON")
    p.set_defaults(func=cmd_diff)

    p = sub.add_parser("repair", help="rewrite a truncated log (a killed logger's) into a complete, indexed MCAP file",
                       description="Copy everything up to the last complete record of LOG (schemas, channels, "
                                   "messages with their times and sequence numbers, attachments, metadata) into OUT "
                                   "with a summary, indexes and footer, so any MCAP tool opens it.")
    p.add_argument("log", metavar="LOG", help="MCAP file (truncated or not)")
    p.add_argument("-o", "--out", required=True, metavar="OUT", help="the repaired file to write (not LOG)")
    add_json(p, "what was done, as JSON")
    p.set_defaults(func=cmd_repair)


def cmd_repair(args) -> int:
    from passive_haptics.records.mcaplog import repair

    open_log(args.log)
    if os.path.abspath(args.out) == os.path.abspath(args.log):
        raise CliError(f"-o {args.out}: the repaired file must be a new file, not LOG")
    try:
        result = repair(args.log, args.out)
    except OSError as exc:
        raise CliError(f"-o {args.out}: {exc.strerror}") from None
    if args.json:
        print(json.dumps(result, indent=1))
    else:
        state = "truncated" if result["source_truncated"] else "complete"
        print(f"wrote {result['messages']} messages to {args.out} (from a {state} log, read up to byte "
              f"{result['source_bytes_read']} of {result['source_size']})"
              + (f"; left out {result['orphan_messages']} on undefined channels" if result["orphan_messages"] else ""))
    return 0


def _number_text(v) -> str:
    return "–" if v is None else f"{v:.6g}"


def _merit_text(v, scale: float, unit: str) -> str:
    if v is None:
        return "–"
    x = v * scale
    return f"{x:.0f}{' ' + unit if unit else ''}" if abs(x) >= 1000 else f"{x:.4g}{' ' + unit if unit else ''}"


def cmd_diff(args) -> int:
    png = plot_path(args.plot)
    topics = None
    for path in (args.log_a, args.log_b):
        reader = open_log(path)  # a clean error for a missing or foreign file
        if args.topics:
            topics = _topics_arg(reader, args.topics) if topics is None else topics
    diffs = compare_logs(args.log_a, args.log_b, topics or DETERMINISTIC_TOPICS, align=args.align)
    figures = None if args.no_merits else (merits(args.log_a), merits(args.log_b))
    identical = all(d.identical for d in diffs)
    if args.json:
        print(json.dumps({"identical": identical, "align": args.align, "a": args.log_a, "b": args.log_b,
                          "topics": [{**d._asdict(), "fields": [f._asdict() for f in d.fields], "identical": d.identical}
                                     for d in diffs],
                          "merits": None if figures is None else {k: {"a": figures[0][k], "b": figures[1][k]}
                                                                  for k, *_ in MERITS}},
                         indent=1, default=str))
    else:
        for d in diffs:
            verdict = "identical" if d.identical else (
                f"differ at message {d.first_index}" + (f", field {d.first_field}: {_short(repr(d.first_a))} vs "
                                                        f"{_short(repr(d.first_b))}" if d.first_field else " (one log ends)"))
            print(f"{d.topic:<22} {d.count_a:>7} vs {d.count_b:<7} {d.equal:>7} equal  {verdict}")
            if d.unmatched_a or d.unmatched_b:
                print(f"  {d.matched} aligned, {d.unmatched_a} only in A, {d.unmatched_b} only in B")
            for f in d.fields:
                print(f"  {f.field:<20} {f.differing:>7} of {f.matched:<7} differ  max {_number_text(f.max_abs):<11} "
                      f"rms {_number_text(f.rms):<11} first #{f.first_index}")
        if figures is not None:
            print(f"{'figure of merit':<30} {'A':>14} {'B':>14}")
            for key, label, scale, unit in MERITS:
                a, b = figures[0][key], figures[1][key]
                if a is None and b is None:
                    continue
                print(f"  {label:<28} {_merit_text(a, scale, unit):>14} {_merit_text(b, scale, unit):>14}"
                      + ("" if a == b else "  *"))
    if png:
        from passive_haptics.plots import log_diff_figure

        series = differing_series(args.log_a, args.log_b, diffs, args.align)
        if series:
            log_diff_figure(series, "A", "B", png)
            print(f"plot {png}: {len(series)} differing fields", file=sys.stderr)
        else:
            print(f"plot {png}: not written, no numeric field differs", file=sys.stderr)
    return 0 if identical else 1


def cmd_plot(args) -> int:
    import numpy as np

    from passive_haptics.plots import log_series_figure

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
    panels = []
    for topic, field in wanted:
        cols = columns[topic]
        if field not in cols:
            raise CliError(f"TOPIC.FIELD {topic}.{field}: no such field (fields: {', '.join(k for k in cols if k != 'log_time_ns')})")
        y = cols[field]
        if not isinstance(y, np.ndarray) or y.dtype.kind not in "biuf":
            raise CliError(f"TOPIC.FIELD {topic}.{field}: not numeric, nothing to plot")
        t = (cols["stamp_ns"] - t0) / 1e9
        panels.append((topic, field, t, y.astype(float).reshape(len(t), -1)))
    log_series_figure(panels, args.out)
    print(args.out)
    return 0


def cmd_report(args) -> int:
    from passive_haptics.records.report import ReportError, format_summary, reports

    if not os.path.isfile(os.path.join(args.run_dir, "log.mcap")):
        raise CliError(f"RUN_DIR {args.run_dir}: no log.mcap there (was a logger node in the launch file?)")
    try:
        done = reports(args.run_dir, plots=not args.no_plots)  # one per experiment: per namespace
    except ReportError as exc:
        raise CliError(f"RUN_DIR {args.run_dir}: cannot report on {exc}") from None
    except OSError as exc:  # report.json or a plot could not be written (a full disk, a read-only directory)
        raise CliError(f"RUN_DIR {args.run_dir}: cannot write the report: {exc.strerror or exc}") from None
    if args.json:  # one experiment: its summary; several: the list of them
        print(json.dumps(done[0][0] if len(done) == 1 else [s for s, _ in done], indent=1))
        return 0
    for summary, files in done:
        print(format_summary(summary))
        for f in files:
            print(f"  plot               {f}")
    return 0


def register_report(sub) -> None:
    p = sub.add_parser("report", help="summary and plots of an experiment run",
                       description="Figures of merit (penetration, brake power, displayability, modes, loop period, "
                                   "sensing-to-brake latency, lost messages) and plots from RUN_DIR/log.mcap; "
                                   "writes report.json and report_*.png into RUN_DIR. An experiment included under "
                                   "a namespace NS (its topics NS/joint_state, ...) is reported into RUN_DIR/NS/, "
                                   "one report per namespace.")
    p.add_argument("run_dir", help="run directory (holds log.mcap and graph.json)")
    add_json(p, "the summary as JSON")
    p.add_argument("--no-plots", action="store_true", help="only the summary")
    p.set_defaults(func=cmd_report)
