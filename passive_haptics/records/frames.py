"""A log as tables: flattened rows, the clock mapping, pandas data frames and the CSV sidecar.

Every table of a log has the same time columns: ``t_s``, seconds from the
log's first message (log time, the logger's receipt), the same origin for
every topic so that tables line up; ``wall_time``, the wall-clock time of the
receipt, from the log's ``clock`` metadata (the logger's ``monotonic_ns`` and
``wall_time_ns`` read at one instant: wall = wall_time_ns + (log_time_ns −
monotonic_ns)); then ``log_time_ns`` and the header, then the fields
flattened as the CSV export writes them (``q_rad.0``, ``counters.received``).

pandas is an optional extra (``pip install 'passive-haptics[analysis]'``);
nothing here imports it until :func:`to_dataframe` is called.
"""

from __future__ import annotations

import datetime
import os
import re
from typing import Any, NamedTuple

from passive_haptics.messages import HEADER, MODE_NAMES, lookup

TIME_COLUMNS = ("t_s", "wall_time")
HEADER_COLUMNS = ("log_time_ns", "stamp_ns", "seq", "source_stamp_ns")
# unit suffixes of field names (docs/messages.md), longest first so `_N_m` is not read as `_m`
UNIT_SUFFIXES = (("_rad_s", "rad/s"), ("_N_s_m", "N·s/m"), ("_N_m_A", "N·m/A"), ("_N_m", "N·m"), ("_rad", "rad"),
                 ("_ns", "ns"), ("_Hz", "Hz"), ("_N", "N"), ("_m", "m"), ("_s", "s"), ("_A", "A"))


def flatten(msg: dict) -> dict:
    """``{'q_rad': [1, 2]}`` -> ``{'q_rad.0': 1, 'q_rad.1': 2}``; maps by key, booleans as 0/1; header kept."""
    out: dict = {}

    def put(name, v):
        if type(v) in (list, tuple):
            for i, x in enumerate(v):
                put(f"{name}.{i}", x)
        elif type(v) is dict:
            for k, x in v.items():
                put(f"{name}.{k}", x)
        elif type(v) is bool:
            out[name] = int(v)
        else:
            out[name] = v

    for k, v in msg.items():
        if k not in ("type", "version"):
            put(k, v)
    return out


# -- time -------------------------------------------------------------------------
class Clock(NamedTuple):
    """Log time to wall time: wall_ns = log_ns + offset_ns (0 for the epoch log times the logger writes;
    for an older log of the logger's ``time.monotonic_ns()``, its wall − monotonic offset).

    ``source``: ``"clock metadata"``, or ``"file modification time"`` for a log without
    one (a recording from outside the graph): then the last message is taken to have
    been written when the file was, which is right to the flush period.
    """

    offset_ns: int
    start_ns: int  # log time of the first message: t_s = 0
    source: str
    stamp_offset_ns: int  # a message's stamp_ns (the publisher's time.monotonic_ns()) to wall time

    def wall_ns(self, log_ns: int) -> int:
        return log_ns + self.offset_ns

    def stamp_wall_ns(self, stamp_ns: int) -> int:
        return stamp_ns + self.stamp_offset_ns

    def t_s(self, log_ns: int) -> float:
        return (log_ns - self.start_ns) / 1e9


def clock_of(reader) -> Clock:
    """The clock mapping of a log (after or without a scan: this reads the file once)."""
    first = last = None
    for log_ns, *_ in reader.raw_messages():
        first = log_ns if first is None else first
        last = log_ns
    return _clock(reader, first, last)


def _clock(reader, first: int | None, last: int | None) -> Clock:
    """The clock mapping of a scanned log whose first and last log times are these."""
    meta = reader.metadata.get("clock", {})
    try:
        if meta.get("log_time_clock") in ("epoch", "simulated"):  # the logger put its log times on the epoch already
            return Clock(0, first or 0, "clock metadata", int(meta["epoch_offset_ns"]))
        offset_ns = int(meta["wall_time_ns"]) - int(meta["monotonic_ns"])
        return Clock(offset_ns, first or 0, "clock metadata", offset_ns)
    except (KeyError, TypeError, ValueError):
        pass
    mtime_ns = os.stat(reader.path).st_mtime_ns if reader.path else 0
    return Clock(mtime_ns - (last or 0), first or 0, "file modification time", mtime_ns - (last or 0))


def iso_time(wall_ns: int) -> str:
    """ISO 8601 UTC with nanoseconds: ``2026-12-15T01:55:10.446205109Z``."""
    sec, ns = divmod(int(wall_ns), 1_000_000_000)
    day = datetime.datetime.fromtimestamp(sec, datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%S")
    return f"{day}.{ns:09d}Z"


# -- rows and columns ---------------------------------------------------------------
def rows(reader, topic: str, clock: Clock | None = None, start_ns=None, end_ns=None):
    """(column order, list of flattened rows with the time columns) of one topic."""
    clock = clock or clock_of(reader)
    out, names = [], {}
    for _, log_ns, msg in reader.messages([topic], start_ns, end_ns):
        row = {"t_s": clock.t_s(log_ns), "wall_time": clock.wall_ns(log_ns), "log_time_ns": log_ns, **flatten(msg)}
        out.append(row)
        for name in row:
            names.setdefault(name.split(".", 1)[0], {})[name] = None
    return column_order(reader, topic, names), out


def column_order(reader, topic: str, names: dict[str, dict]) -> list[str]:
    """Time columns, the header, then the fields in the order of the message definition.

    ``names``: field -> its flattened column names (an ordered set), as they occur.
    """
    mtype = next((c.mtype for c in reader.channels.values() if c.topic == topic), None)
    order = list(TIME_COLUMNS + HEADER_COLUMNS)
    fields = [f.name for f in mtype.fields] if mtype is not None else []
    header = {f.name for f in HEADER}
    for f in dict.fromkeys(fields + [f for f in names if f not in header]):
        order += [n for n in names.get(f, ()) if n not in order]
    return order


def to_dataframe(reader, topic: str, start_ns=None, end_ns=None, clock: Clock | None = None):
    """One topic of a log as a pandas DataFrame (:func:`to_dataframes`)."""
    reader = _reader(reader)
    if topic not in reader.topics():
        raise KeyError(topic)
    return to_dataframes(reader, [topic], start_ns, end_ns)[topic]


def publish_on_axis(reader) -> bool:
    """True when the log's MCAP publish times are its time axis already (the clock metadata's
    ``publish_time_clock``: the stamps on the epoch, or a lockstep run's simulated time)."""
    return reader.metadata.get("clock", {}).get("publish_time_clock") in ("epoch", "simulated")


def time_axis(reader, cols: dict, clock: Clock):
    """The sample times of a topic's columns on the log's time axis (epoch ns, numpy int64): the MCAP
    publish times of a log that has them on the epoch (the stamps, or a lockstep log's experiment time:
    ``publish_time_clock`` in the clock metadata), else the stamps moved onto the epoch by the clock."""
    if publish_on_axis(reader):
        return cols["publish_time_ns"]
    return cols["stamp_ns"] + clock.stamp_offset_ns


def to_dataframes(reader, topics=None, start_ns=None, end_ns=None) -> dict:
    """Every topic (or ``topics``) of a log as {topic: DataFrame}, from one scan of the log's columns
    (:meth:`LogReader.columns`).

    Index ``time`` (UTC): when the sample was taken, on the log's time axis (:func:`time_axis`: the
    stamp on the epoch clock, or a lockstep run's simulated time). Columns: ``t_s`` (seconds of that axis
    from the log's first message, one origin for every topic), ``receipt_time`` (UTC, the logger's
    receipt), ``log_time_ns``, the header, the fields flattened (``q_rad.0``; booleans stay booleans, maps
    by key). ``df.attrs``: ``topic``, ``type``, ``units`` (column -> unit, as the CSV sidecar's), ``time``
    (what the index is). ``reader``: a :class:`~passive_haptics.records.mcaplog.LogReader` or a path.
    """
    pd = _pandas()
    import numpy as np

    reader = _reader(reader)
    columns = reader.columns(topics, start_ns, end_ns)
    first_log, first_pub, last_log = reader.first_times
    clock = _clock(reader, first_log, last_log)
    origin = {"publish_time_ns": np.array([first_pub or 0], dtype=np.int64),
              "stamp_ns": np.array([first_pub or 0], dtype=np.int64)}
    t0 = int(time_axis(reader, origin, clock)[0])
    types = {c.topic: c.schema_name for c in reader.channels.values()}
    meta = reader.metadata.get("clock", {})
    what = ("simulated time of a lockstep run (run start + the experiment's time)" if meta.get("publish_time_clock") == "simulated"
            else "the sample's stamp on the epoch clock")
    out = {}
    for topic, cols in columns.items():
        t_ns = time_axis(reader, cols, clock)
        data = {"t_s": (t_ns - t0) / 1e9,
                "receipt_time": pd.to_datetime(cols["log_time_ns"] + clock.offset_ns, unit="ns", utc=True),
                "log_time_ns": cols["log_time_ns"]}
        for name, values in cols.items():
            if name in ("log_time_ns", "publish_time_ns"):
                continue
            if isinstance(values, np.ndarray):
                if values.ndim == 1:
                    data[name] = values
                else:  # per joint, a vector, pairs: one column per element, named as flatten names them
                    for idx in np.ndindex(values.shape[1:]):
                        data[".".join((name, *map(str, idx)))] = values[(slice(None), *idx)]
            else:
                flat = pd.DataFrame.from_records([flatten({name: v}) for v in values]) if values else None
                if flat is not None:
                    for c in flat.columns:
                        data[c] = flat[c].to_numpy()
        frame = pd.DataFrame(data, index=pd.DatetimeIndex(pd.to_datetime(t_ns, unit="ns", utc=True), name="time"))
        type_name = types.get(topic, "")
        frame.attrs.update({"topic": topic, "type": type_name, "time": what,
                            "units": {c: column_unit(type_name, c) for c in frame.columns}})
        frame.attrs["units"]["receipt_time"] = "UTC"
        out[topic] = frame
    return out


def _reader(source):
    from passive_haptics.records.mcaplog import LogReader

    return source if isinstance(source, LogReader) else LogReader(source)


def _pandas():
    try:
        import pandas
    except ImportError:
        raise ImportError("to_dataframe needs pandas: pip install 'passive-haptics[analysis]'") from None
    return pandas


# -- the CSV sidecar ------------------------------------------------------------------
def unit_of_name(name: str) -> str:
    """The unit a field name's suffix says (``tau_h_N_m`` -> ``N·m``), '' when it says none."""
    for suffix, unit in UNIT_SUFFIXES:
        if name.endswith(suffix):
            return unit
    return ""


def column_unit(type_name: str, column: str) -> str:
    """Unit of a flattened column: the message definition's, else the name's suffix (map keys carry theirs)."""
    if column == "t_s":
        return "s"
    if column == "wall_time":
        return "ISO 8601, UTC"
    base, _, rest = column.partition(".")
    try:
        fields = {f.name: f for f in (*HEADER, *lookup(type_name).fields)}
    except Exception:
        fields = {}
    f = fields.get(base)
    if f is not None and f.kind.startswith("map[") and rest:
        return unit_of_name(rest.rsplit(".", 1)[-1]) or f.unit
    if f is not None and f.unit:
        return f.unit
    return unit_of_name(base)


def legends(type_name: str) -> dict[str, dict[str, str]]:
    """Enum values and bit flags of a type's coded fields: {field: {value or bit: name}}."""
    if type_name == "BrakeCommand":
        return {"mode": {str(k): v for k, v in MODE_NAMES.items()}}
    if type_name == "BrakeStatus":
        from passive_haptics.can.codec import BrakeFault

        return {"fault": {f"0x{int(b):02x}": b.name.lower() for b in BrakeFault}}
    return {}


def sidecar(reader, files: dict[str, dict], columns: dict[str, list[str]], clock: Clock) -> dict[str, Any]:
    """What ``meta.json`` beside the CSV files holds: the clock mapping, the run, units and legends per file.

    ``files``: topic -> {"file", "rows"}; ``columns``: topic -> its column names.
    """
    run = {k: _json_value(v) for k, v in reader.metadata.get("run", {}).items()}
    types = {c.topic: c.schema_name for c in reader.channels.values()}
    topics = {}
    for topic, info in files.items():
        type_name = types.get(topic, "")
        legend = legends(type_name)
        topics[topic] = {
            "file": os.path.basename(info["file"]), "type": type_name, "rows": info["rows"],
            "units": {c: column_unit(type_name, c) for c in columns[topic]},
            "legends": {c: legend[c.split(".", 1)[0]] for c in columns[topic] if c.split(".", 1)[0] in legend},
        }
    return {
        "clock": {"t_s": "seconds from the log's first message (log time)",
                  "wall_time": "log time mapped to wall-clock time, ISO 8601 UTC",
                  "offset_ns": clock.offset_ns, "start_log_time_ns": clock.start_ns,
                  "start_wall_time": iso_time(clock.wall_ns(clock.start_ns)), "source": clock.source,
                  **{k: _json_value(v) for k, v in reader.metadata.get("clock", {}).items()}},
        "run": run,
        "topics": topics,
    }


def write_sidecar(out_dir: str, reader, files: dict[str, dict], columns: dict[str, list[str]], clock: Clock) -> str:
    """``meta.json`` in ``out_dir`` (see :func:`sidecar`); returns its path."""
    import json

    path = os.path.join(out_dir, "meta.json")
    with open(path, "w") as fh:
        json.dump(sidecar(reader, files, columns, clock), fh, indent=1, ensure_ascii=False)
        fh.write("\n")
    return path


def _json_value(text):
    import json

    if not isinstance(text, str):
        return text
    try:
        return json.loads(text) if re.match(r"^\s*[\[{\"0-9tfn-]", text) else text
    except ValueError:
        return text
