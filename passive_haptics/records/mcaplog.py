"""MCAP logs of a graph run: the writer the logger uses, and a reader that survives a killed writer.

Layout of a log (see ``docs/records.md``):

- one channel per topic, message encoding ``msgpack`` (the wire payload of the
  bus, unchanged) or ``json`` (exports for Foxglove); channel metadata names
  the message type and its schema version;
- one schema per message type, schema encoding ``jsonschema``, generated from
  the type's fields with kinds, shapes and units (``json_schema``);
- schemas and channels at the top level before the first chunk that uses
  them, and again in the summary;
- per message, both times on the epoch clock: realtime ``log_time`` = receipt
  (the logger's ``time.monotonic_ns()`` + ``epoch_offset_ns`` of the ``clock``
  metadata) and ``publish_time`` = the header's ``stamp_ns`` + the same offset;
  lockstep both = ``run_start_ns`` + the experiment's time (``log_time_clock``
  ``simulated``); ``sequence`` = the header's ``seq``;
- attachments (``graph.json``, ``config/*.toml``) and metadata (``clock``,
  ``run``, ``log_drops`` drop records, ``log_counts``);
- zstd chunks, closed on every :meth:`LogWriter.flush`: what was flushed is a
  complete record on disk, so a SIGKILL loses at most the chunk in progress;
  :func:`repair` rewrites such a file complete, with summary and indexes.

The writer builds chunks itself (one struct pack per message, no record
objects) so that the logger can record frames as received at ≥ 50,000 msg/s;
:func:`frame_header` is the logger's framing check.

The reader parses top-level records itself (with ``mcap.records`` for the
record bodies) so that a file without footer or summary, or cut in the middle
of a record, reads up to its last complete record. It validates every payload
against the message schemas: a message that fails is counted and skipped.
"""

from __future__ import annotations

import heapq
import io
import json
import operator
import os
import queue
import socket
import struct
import threading
import time
import zlib
from collections import Counter
from dataclasses import dataclass, field
from typing import IO, Any, Iterable, Iterator, NamedTuple

import msgpack
from mcap.data_stream import ReadDataStream, RecordBuilder
from mcap.exceptions import McapError
from mcap.records import (Attachment, AttachmentIndex, Channel, Chunk, ChunkIndex, DataEnd, Footer, Header, Metadata,
                          MetadataIndex, Schema, Statistics, SummaryOffset)
from mcap.writer import LIBRARY_IDENTIFIER

from passive_haptics import __version__
from passive_haptics.errors import PassiveHapticsError
from passive_haptics.messages import HEADER, REGISTRY, MessageError, MessageType, encode, lookup

MAGIC = bytes((137, 77, 67, 65, 80, 48, 13, 10))
SCHEMA_ENCODING = "jsonschema"
ENCODINGS = ("msgpack", "json")
LIBRARY = f"passive-haptics {__version__} ({LIBRARY_IDENTIFIER})"
STATUS_TOPIC = "node_status"  # many publishers: sequence numbers are per node

_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE = 0x01, 0x02, 0x03, 0x04, 0x05
_OP_CHUNK, _OP_MESSAGE_INDEX, _OP_CHUNK_INDEX, _OP_ATTACHMENT = 0x06, 0x07, 0x08, 0x09
_OP_ATTACHMENT_INDEX, _OP_STATISTICS, _OP_METADATA, _OP_METADATA_INDEX, _OP_DATA_END = 0x0A, 0x0B, 0x0C, 0x0D, 0x0F
_RECORD_HEAD = struct.Struct("<BQ")
_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time


# A drop record (MCAP metadata, one per topic and flush period with losses): what the logger knows it lost.
DROPS_RECORD = "log_drops"
DROP_INT_FIELDS = frozenset(("lost", "gaps", "first_lost_seq", "last_lost_seq", "from_stamp_ns", "to_stamp_ns",
                             "from_log_time_ns", "to_log_time_ns"))


class LogFileError(PassiveHapticsError):
    """A file that cannot be read as a log at all: missing, unreadable, or not MCAP (``path``, ``reason``;
    ``key`` is '': the whole file)."""

    def __init__(self, path: str, reason: str):
        super().__init__(f"{path}: {reason}")
        self.path, self.reason = path, reason


# -- schemas --------------------------------------------------------------------
_ITEM = {"float": {"type": "number"}, "int": {"type": "integer"}, "bool": {"type": "boolean"}, "str": {"type": "string"}}


def _field_schema(f) -> dict:
    kind = f.kind
    if kind in _ITEM:
        out = dict(_ITEM[kind])
    elif kind.startswith("map["):
        out = {"type": "object", "additionalProperties": _ITEM["float" if kind.endswith("float]") else "int"]}
    elif kind == "float[][2]":
        out = {"type": "array", "items": {"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2}}
    else:
        out = {"type": "array", "items": _ITEM[kind[:-2]]}
        if type(f.length) is int:
            out["minItems"] = out["maxItems"] = f.length
    text = f.doc
    if f.unit:
        text += f" [{f.unit}]"
    if isinstance(f.length, str):
        text += f" (length '{f.length}', shared by the message's per-{f.length[:-1]} arrays)"
    out["description"] = text
    return out


def json_schema(mtype: MessageType) -> dict:
    """A JSON Schema (draft 2020-12) for one message type: header and fields, units in the descriptions."""
    props = {f.name: _field_schema(f) for f in (*HEADER, *mtype.fields)}
    props["type"]["const"] = mtype.name
    props["version"]["const"] = mtype.version
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": mtype.name,
        "description": f"{mtype.doc} (passive_haptics message type {mtype.name}, version {mtype.version})",
        "type": "object",
        "properties": props,
        "required": [f.name for f in HEADER] + [f.name for f in mtype.fields if f.required],
    }


# -- writing --------------------------------------------------------------------
_COMPRESSION = ("zstd", "lz4", "none")
_MESSAGE_RECORD = struct.Struct("<BQHIQQ")  # opcode, length, then the message head: one pack per message
_MESSAGE_RECORD_SIZE = _MESSAGE_RECORD.size
_CHUNK_HEAD = struct.Struct("<QQQI")  # start time, end time, uncompressed size, uncompressed CRC


def epoch_offset_ns() -> int:
    """``time.time_ns() - time.monotonic_ns()`` now: log times are monotonic readings moved onto the epoch
    by this one offset, so they never step back (an NTP step changes no log time) and stay comparable with
    the stamps (``log_time_ns - offset`` is the receiving host's ``time.monotonic_ns()``)."""
    return time.time_ns() - time.monotonic_ns()


class LogWriter:
    """Writes one MCAP log. Use as a context manager, or call :meth:`close`.

    ``encoding``: ``msgpack`` (the wire format) or ``json``. Messages are kept
    in the chunk in progress until :meth:`flush`, which closes the chunk and
    writes it out (the logger calls it every ``flush_period_s``); a chunk is
    also closed when it exceeds ``chunk_size`` bytes. ``fsync`` makes every
    flush durable against power loss too (a killed process loses nothing the
    OS has already been given).

    Schemas and channels are written at the top level when they are added,
    before any chunk that uses them, and again in the summary. The default
    ``log_time`` is the epoch clock (:func:`epoch_offset_ns`); ``clock_offset_ns``
    is the offset in use. With ``background``, chunks are built, compressed and
    written by a thread of the writer's own (compression and file writes
    release the GIL): :meth:`write_raw` only appends to the chunk in progress,
    and every record reaches the file in the order it was given.
    """

    def __init__(self, output: str | IO[bytes], encoding: str = "msgpack", compression: str = "zstd",
                 chunk_size: int = 1 << 20, fsync: bool = False, library: str = LIBRARY, background: bool = False):
        if encoding not in ENCODINGS:
            raise ValueError(f"encoding must be one of {ENCODINGS}, got {encoding!r}")
        if compression not in _COMPRESSION:
            raise ValueError(f"compression must be one of {_COMPRESSION}, got {compression!r}")
        self._own = isinstance(output, (str, os.PathLike))
        self._fh = open(output, "wb") if self._own else output
        self.path = os.fspath(output) if self._own else getattr(output, "name", "")
        self.encoding = encoding
        self.compression = compression
        self.chunk_size = chunk_size
        self.fsync = fsync
        self.clock_offset_ns = epoch_offset_ns()
        self._encode = encode if encoding == "msgpack" else _json_bytes
        self._compress = _compressor(compression)
        self._pos = 0
        self._schemas: dict[str, int] = {}
        self._schema_records: list[Schema] = []
        self._channels: dict[str, tuple[int, str]] = {}  # topic -> (channel id, type name)
        self._channel_records: list[Channel] = []
        self._rows: list = []  # the chunk in progress: (channel id, sequence, log time, publish time, payload)
        self._rows_size = 0
        # the summary's chunk indexes, each serialised when its chunk is written: ~230 bytes a chunk rather than a
        # ChunkIndex and its dict (~1.2 KB): at 10 chunks/s, 0.13 instead of 0.7 MiB per minute of a run
        self._chunk_indexes: list[bytes] = []
        self._attachment_indexes: list[AttachmentIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._channel_counts: Counter = Counter()
        self._time_span: list[int] = []  # [first, last] log time written
        self.written = 0
        self.closed = False
        self.error: BaseException | None = None  # the writer thread's, raised again on the next call
        self._jobs: queue.Queue | None = None
        self._thread: threading.Thread | None = None
        if background:
            self._jobs = queue.Queue()
            self._thread = threading.Thread(target=self._work, name="log-writer", daemon=True)
            self._thread.start()
        self._out(MAGIC)
        self._record(Header(profile="", library=library))

    # -- output, in order (here or in the writer thread) --------------------------
    def _do(self, job, *args) -> None:
        if self._jobs is None:
            job(*args)
            return
        if self.error is not None:
            raise LogWriterError(self.path, f"the writer thread failed: {self.error!r}") from self.error
        self._jobs.put((job, args))

    def _work(self) -> None:
        while True:
            job, args = self._jobs.get()
            try:
                if job is None:
                    return
                if self.error is None:
                    job(*args)
            except BaseException as exc:  # kept for the caller; later jobs are skipped
                self.error = exc
            finally:
                self._jobs.task_done()

    def sync(self) -> None:
        """Wait until the writer thread has done everything asked of it so far (a flush: on disk)."""
        if self._jobs is not None:
            self._jobs.join()
        if self.error is not None:
            raise LogWriterError(self.path, f"the writer thread failed: {self.error!r}") from self.error

    def _out(self, data: bytes) -> None:
        self._fh.write(data)
        self._pos += len(data)

    def _record(self, record) -> int:
        """Write one mcap.records record at the top level; returns its offset."""
        builder = RecordBuilder()
        record.write(builder)
        offset = self._pos
        self._out(builder.end())
        return offset

    # -- channels -----------------------------------------------------------------
    def schema_id(self, mtype: MessageType) -> int:
        sid = self._schemas.get(mtype.name)
        if sid is None:
            data = json.dumps(json_schema(mtype), ensure_ascii=False).encode()
            sid = self.add_schema(mtype.name, SCHEMA_ENCODING, data)
        return sid

    def add_schema(self, name: str, encoding: str, data: bytes) -> int:
        """A schema record as given (``repair`` copies a log's own); ``schema_id`` makes ours."""
        sid = self._schemas[name] = len(self._schema_records) + 1
        schema = Schema(id=sid, data=data, encoding=encoding, name=name)
        self._schema_records.append(schema)
        self._do(self._record, schema)
        return sid

    def add_channel(self, topic: str, mtype: MessageType, metadata: dict[str, str] | None = None) -> int:
        """The channel of ``topic`` (created on first use); one topic carries one type."""
        known = self._channels.get(topic)
        if known is not None:
            if known[1] != mtype.name:
                raise MessageError(f"topic '{topic}' carries {known[1]} in this log, not {mtype.name}")
            return known[0]
        meta = {"type": mtype.name, "version": str(mtype.version), **(metadata or {})}
        return self.add_channel_as(topic, self.encoding, self.schema_id(mtype), mtype.name, meta)

    def add_channel_as(self, topic: str, encoding: str, schema_id: int, type_name: str, metadata: dict[str, str]) -> int:
        """A channel record as given (``repair`` copies a log's own)."""
        cid = len(self._channel_records) + 1
        channel = Channel(id=cid, topic=topic, message_encoding=encoding, schema_id=schema_id, metadata=dict(metadata))
        self._channel_records.append(channel)
        self._channels[topic] = (cid, type_name)
        self._do(self._record, channel)
        return cid

    def add_clock_metadata(self, receipt: str, timeline=None, sample_topic: str = "") -> None:
        """The ``clock`` metadata record: which clock the log times and publish times are on
        (``log_time_clock``): ``epoch`` (``receipt``: whose ``time.monotonic_ns()`` at receipt, moved by
        ``epoch_offset_ns``; publish times the stamps moved by the same offset) or, with a lockstep
        ``timeline`` (``graph.clock.SampleTimeline``), ``simulated`` (both times ``run_start_ns`` + the
        experiment's time, counted in samples of ``sample_topic``); :meth:`LogReader.epoch_offset_ns` reads
        it back to compare log times with stamps."""
        simulated = timeline is not None and timeline.clock == "simulated"
        values = {
            "log_time": (f"run_start_ns + the experiment's time ({sample_topic} samples x period_ns) of the message: "
                         "the epoch clock, simulated" if simulated else
                         f"time.monotonic_ns() of {receipt} at receipt + epoch_offset_ns: the epoch clock"),
            "log_time_clock": "simulated" if simulated else "epoch",
            "publish_time": ("the same as log_time" if simulated else
                             "stamp_ns of the message + epoch_offset_ns (the epoch clock)"),
            "publish_time_clock": "simulated" if simulated else "epoch",
            "stamp_ns": "time.monotonic_ns() of the publishing host (the messages' header stamps, as published)",
            "epoch_offset_ns": self.clock_offset_ns,
            "monotonic_ns": time.monotonic_ns(), "wall_time_ns": time.time_ns(), "host": socket.gethostname(),
        }
        if simulated:
            values.update({"run_start_ns": timeline.start_epoch_ns, "period_ns": timeline.period_ns,
                           "sample_topic": sample_topic})
        self.add_metadata("clock", values)

    # -- messages -----------------------------------------------------------------
    def now_ns(self) -> int:
        """The log time of a message received now (epoch clock)."""
        return time.monotonic_ns() + self.clock_offset_ns

    def write(self, topic: str, msg: dict, log_time_ns: int | None = None, publish_time_ns: int | None = None) -> None:
        """One validated message (a map with its header), received at ``log_time_ns`` (default: now), published
        at ``publish_time_ns`` (default: its ``stamp_ns`` as it is; a recorder that wrote :meth:`add_clock_metadata`
        gives the stamp + ``clock_offset_ns``)."""
        known = self._channels.get(topic)
        cid = known[0] if known is not None and known[1] == msg["type"] else self.add_channel(topic, lookup(msg["type"]))
        self.write_raw(cid, self._encode(msg), msg["stamp_ns"] if publish_time_ns is None else publish_time_ns,
                       msg["seq"], log_time_ns)

    def write_raw(self, channel_id: int, payload: bytes, publish_time_ns: int, seq: int, log_time_ns: int | None = None) -> None:
        """A payload as it is, on a channel from :meth:`add_channel` (the logger's frames, replay, repair)."""
        self._rows.append((channel_id, seq & 0xFFFFFFFF, self.now_ns() if log_time_ns is None else log_time_ns,
                           publish_time_ns, payload))
        self._rows_size += _MESSAGE_RECORD_SIZE + len(payload)
        self.written += 1
        if self._rows_size > self.chunk_size:
            self._seal()

    def write_rows(self, rows: list, payload_bytes: int) -> None:
        """Many payloads at once, each ``(channel id, sequence & 0xFFFFFFFF, log time, publish time, payload)``
        (what :meth:`write_raw` makes of its arguments), ``payload_bytes`` their payloads' total length: a
        recorder's batch in one call."""
        self._rows.extend(rows)
        self._rows_size += _MESSAGE_RECORD_SIZE * len(rows) + payload_bytes
        self.written += len(rows)
        if self._rows_size > self.chunk_size:
            self._seal()

    def _seal(self) -> None:
        if self._rows:
            rows, self._rows, self._rows_size = self._rows, [], 0
            self._do(self._write_chunk, rows)

    def _write_chunk(self, rows: list) -> None:
        """One chunk record and its message indexes (MCAP's layout: the indexes follow their chunk)."""
        parts = []
        index: dict[int, list] = {}
        pack = _MESSAGE_RECORD.pack
        offset = 0
        for cid, seq, log_ns, pub_ns, payload in rows:
            n = len(payload)
            parts.append(pack(_OP_MESSAGE, _MESSAGE_HEAD.size + n, cid, seq, log_ns, pub_ns))
            parts.append(payload)
            entries = index.get(cid)
            if entries is None:
                entries = index[cid] = []
            entries.append(log_ns)
            entries.append(offset)
            offset += _MESSAGE_RECORD_SIZE + n
        data = b"".join(parts)
        start = min(min(e[0::2]) for e in index.values())
        end = max(max(e[0::2]) for e in index.values())
        packed, name = self._compress(data)
        name_bytes = name.encode()
        head = (_CHUNK_HEAD.pack(start, end, len(data), zlib.crc32(data)) + struct.pack("<I", len(name_bytes))
                + name_bytes + struct.pack("<Q", len(packed)))
        chunk_offset = self._pos
        self._out(_RECORD_HEAD.pack(_OP_CHUNK, len(head) + len(packed)) + head)
        self._out(packed)
        chunk_length = self._pos - chunk_offset
        index_offsets = {}
        index_start = self._pos
        for cid, entries in index.items():
            index_offsets[cid] = self._pos
            body = struct.pack(f"<HI{len(entries)}Q", cid, 8 * len(entries), *entries)
            self._out(_RECORD_HEAD.pack(_OP_MESSAGE_INDEX, len(body)) + body)
            self._channel_counts[cid] += len(entries) // 2
        record = RecordBuilder()
        ChunkIndex(message_start_time=start, message_end_time=end, chunk_start_offset=chunk_offset,
                   chunk_length=chunk_length, message_index_offsets=index_offsets,
                   message_index_length=self._pos - index_start, compression=name, compressed_size=len(packed),
                   uncompressed_size=len(data)).write(record)
        self._chunk_indexes.append(bytes(record.end()))
        if self._time_span:
            self._time_span = [min(self._time_span[0], start), max(self._time_span[1], end)]
        else:
            self._time_span = [start, end]

    # -- attachments and metadata ---------------------------------------------------
    def attach(self, name: str, data: bytes, media_type: str = "application/octet-stream",
               log_time_ns: int | None = None, create_time_ns: int = 0) -> None:
        record = Attachment(create_time=create_time_ns, log_time=self.now_ns() if log_time_ns is None else log_time_ns,
                            name=name, media_type=media_type, data=data)
        self._do(self._write_attachment, record)

    def _write_attachment(self, a: Attachment) -> None:
        offset = self._record(a)
        self._attachment_indexes.append(AttachmentIndex(
            offset=offset, length=self._pos - offset, log_time=a.log_time, create_time=a.create_time,
            data_size=len(a.data), name=a.name, media_type=a.media_type))
        self._fh.flush()

    def add_metadata(self, name: str, values: dict[str, Any]) -> None:
        """A metadata record; values that are not strings are stored as JSON. Names may repeat (``log_drops``)."""
        record = Metadata(name=name, metadata={k: v if isinstance(v, str) else json.dumps(v) for k, v in values.items()})
        self._do(self._write_metadata, record)

    def _write_metadata(self, m: Metadata) -> None:
        offset = self._record(m)
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=self._pos - offset, name=m.name))
        self._fh.flush()

    # -- flush and close ------------------------------------------------------------
    def flush(self) -> None:
        """Close the chunk in progress and hand everything to the OS: it is now readable and survives a kill.

        With ``background``, this happens in the writer thread, soon after the call."""
        self._seal()
        self._do(self._flush_file)

    def _flush_file(self) -> None:
        self._fh.flush()
        if self.fsync and hasattr(self._fh, "fileno"):
            os.fsync(self._fh.fileno())

    def close(self) -> None:
        """Write the summary (schemas, channels, statistics, indexes) and the footer; waits for the writer thread."""
        if self.closed:
            return
        self.closed = True
        self._seal()
        self._do(self._finish)
        if self._thread is not None:
            self._jobs.put((None, ()))
            self._thread.join()
        if self._own:
            self._fh.close()
        if self.error is not None:
            raise LogWriterError(self.path, f"writing failed: {self.error!r}") from self.error

    def _finish(self) -> None:
        self._record(DataEnd(data_section_crc=0))
        summary_start = self._pos
        builder = RecordBuilder()
        offsets = []
        start, end = self._time_span or (0, 0)
        stats = Statistics(
            message_count=sum(self._channel_counts.values()), schema_count=len(self._schema_records),
            channel_count=len(self._channel_records), attachment_count=len(self._attachment_indexes),
            metadata_count=len(self._metadata_indexes), chunk_count=len(self._chunk_indexes),
            message_start_time=start, message_end_time=end, channel_message_counts=dict(self._channel_counts))
        for opcode, records in ((_OP_SCHEMA, self._schema_records), (_OP_CHANNEL, self._channel_records),
                                (_OP_STATISTICS, [stats]), (_OP_CHUNK_INDEX, self._chunk_indexes),
                                (_OP_ATTACHMENT_INDEX, self._attachment_indexes), (_OP_METADATA_INDEX, self._metadata_indexes)):
            group_start = builder.count
            for r in records:
                if type(r) is bytes:  # serialised already (the chunk indexes)
                    builder.write(r)
                else:
                    r.write(builder)
            if builder.count > group_start:
                offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + group_start,
                                             group_length=builder.count - group_start))
        offsets_start = summary_start + builder.count
        for o in offsets:
            o.write(builder)
        summary = builder.end()
        crc = zlib.crc32(struct.pack("<BQQQ", _OP_FOOTER, 20, summary_start, offsets_start), zlib.crc32(summary))
        self._out(summary)
        self._record(Footer(summary_start=summary_start, summary_offset_start=offsets_start, summary_crc=crc))
        self._out(MAGIC)
        self._fh.flush()

    def __enter__(self) -> "LogWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class LogWriterError(PassiveHapticsError):
    """Writing a log failed (in the writer thread: disk full, file closed under it): ``path``, ``reason``."""

    def __init__(self, path: str, reason: str):
        super().__init__(f"{path}: {reason}")
        self.path, self.reason = path, reason


def _compressor(name: str):
    """compress(data) -> (bytes, the chunk's compression name)."""
    if name == "zstd":
        import zstandard

        ctx = zstandard.ZstdCompressor(level=1)  # one context, reused: no set-up per chunk
        return lambda data: (ctx.compress(data), "zstd")
    if name == "lz4":
        import lz4.frame

        return lambda data: (lz4.frame.compress(data), "lz4")
    return lambda data: (data, "")


def _json_bytes(msg: dict) -> bytes:
    return json.dumps(msg, separators=(",", ":"), ensure_ascii=False).encode()


# -- the framing check of a recorder ---------------------------------------------------
_MAP_HEADS = frozenset(range(0x80, 0x90)) | {0xDE, 0xDF}
_SEQ_KEY = b"\xa3seq"
_STAMP_KEY = b"\xa8stamp_ns"
_UINT = {0xCC: struct.Struct(">B"), 0xCD: struct.Struct(">H"), 0xCE: struct.Struct(">I"), 0xCF: struct.Struct(">Q")}


def type_key(type_name: str) -> bytes:
    """The bytes a payload of this type carries for its ``type`` header field (key and value)."""
    return b"\xa4type" + msgpack.packb(type_name)


_SOURCE_KEY = b"\xafsource_stamp_ns"  # the last key of a payload of our publishers
_VERSION_KEY = b"\xa7version"
_U64 = _UINT[0xCF]
_U32 = _UINT[0xCE]


def _tail_header(payload: bytes, type_bytes: bytes) -> tuple[int, int] | None:
    """(seq, stamp_ns) read from the end of a payload laid out as our publishers write it: ``type``,
    ``version``, ``seq``, ``stamp_ns``, ``source_stamp_ns`` the last five fields, the stamps uint64, or uint32
    below 2³² ns (the in-process executor's simulated time starts at 1 s: its first 3.3 s) (``Publisher.publish``,
    ``publish_packed``); None for any other layout. Reads at fixed offsets, no search: a valid string cannot
    hold these bytes (``type_bytes`` puts a name's str header, 0xA1-0xBF or 0xD9 and a length below 0x80,
    after the ASCII 'e' of ``type``: no UTF-8; and 0xCF then 0x00 is none either)."""
    n = len(payload)
    mark = payload[n - 9]  # source_stamp_ns: uint64, or uint32
    if mark == 0xCF:
        k = n - 9
    elif payload[n - 5] == 0xCE:
        k = n - 5
    else:
        return None
    if payload[k - 16:k] != _SOURCE_KEY:
        return None
    k -= 16  # where the stamp's value ends
    if payload[k - 9] == 0xCF:
        stamp, end = _U64.unpack_from(payload, k - 8)[0], k - 18
    elif payload[k - 5] == 0xCE:
        stamp, end = _U32.unpack_from(payload, k - 4)[0], k - 14
    else:
        return None
    if payload[end:end + 9] != _STAMP_KEY:
        return None
    # where the seq value ends; its encodings, commonest first: uint16, fixint, uint32, uint8, uint64
    if payload[end - 3] == 0xCD and payload[end - 7:end - 3] == _SEQ_KEY:
        seq, k = (payload[end - 2] << 8) | payload[end - 1], end - 7
    elif payload[end - 5:end - 1] == _SEQ_KEY and payload[end - 1] < 0x80:
        seq, k = payload[end - 1], end - 5
    elif payload[end - 5] == 0xCE and payload[end - 9:end - 5] == _SEQ_KEY:
        seq, k = _U32.unpack_from(payload, end - 4)[0], end - 9
    elif payload[end - 2] == 0xCC and payload[end - 6:end - 2] == _SEQ_KEY:
        seq, k = payload[end - 1], end - 6
    elif payload[end - 9] == 0xCF and payload[end - 13:end - 9] == _SEQ_KEY:
        seq, k = _U64.unpack_from(payload, end - 8)[0], end - 13
    else:
        return None
    k -= 1  # the version, one fixint byte, before the seq key
    if payload[k - 8:k] != _VERSION_KEY or payload[k] >= 0x80 or payload[k - 8 - len(type_bytes):k - 8] != type_bytes:
        return None
    return seq, stamp


def frame_header(payload: bytes | None, type_bytes: bytes) -> tuple[int, int] | None:
    """(seq, stamp_ns) of a wire payload without decoding it, or None when it fails the framing check.

    The check: a msgpack map, carrying ``type_bytes`` (:func:`type_key` of the
    topic's type), with non-negative integer ``seq`` and ``stamp_ns`` header
    fields. Not a parse: messages are validated where they are published, and
    readers validate every message again on read. A payload of our publishers'
    layout is read at fixed offsets from its end (:func:`_tail_header`); any
    other by byte searches, and one in which a header key's bytes occur more
    than once (inside a string or as a key of a map field) is parsed instead.
    """
    if not payload or payload[0] not in _MAP_HEADS:
        return None
    if len(payload) > 64:
        head = _tail_header(payload, type_bytes)
        if head is not None:
            return head
    if type_bytes not in payload:
        return None
    i = payload.rfind(_SEQ_KEY) + 4
    j = payload.rfind(_STAMP_KEY) + 9
    if i < 4 or j < 9:
        return None
    if payload.find(_SEQ_KEY) != i - 4 or payload.find(_STAMP_KEY) != j - 9:
        return _decoded_header(payload, type_bytes)  # the key's bytes occur twice (a string, a map key): parse
    try:  # a positive fixint, or uint 8/16/32/64 (msgpack packs every integer ≥ 0 as one of them)
        b = payload[i]
        seq = b if b < 0x80 else _UINT[b].unpack_from(payload, i + 1)[0]
        b = payload[j]
        stamp = b if b < 0x80 else _UINT[b].unpack_from(payload, j + 1)[0]
    except (IndexError, KeyError, struct.error):
        return None
    return seq, stamp


def _decoded_header(payload: bytes, type_bytes: bytes) -> tuple[int, int] | None:
    try:
        msg = msgpack.unpackb(payload, raw=False, strict_map_key=True)
    except Exception:
        return None
    if type(msg) is not dict or type(msg.get("type")) is not str or type_key(msg["type"]) != type_bytes:
        return None
    seq, stamp = msg.get("seq"), msg.get("stamp_ns")
    if type(seq) is not int or type(stamp) is not int or seq < 0 or stamp < 0:
        return None
    return seq, stamp


# -- reading --------------------------------------------------------------------
class LogMessage(NamedTuple):
    topic: str
    log_time_ns: int
    msg: dict


@dataclass
class ChannelInfo:
    id: int
    topic: str
    encoding: str
    schema_name: str
    schema_encoding: str
    metadata: dict
    mtype: MessageType | None = None  # None: a type this build does not know
    schema_id: int = 0


@dataclass
class AttachmentInfo:
    name: str
    media_type: str
    log_time_ns: int
    create_time_ns: int
    data: bytes = field(repr=False)


class LogReader:
    """Reads a log written by :class:`LogWriter` (or any MCAP file with our message types).

    ``source``: a path, or the bytes of a file. Opening checks the magic
    (:class:`LogFileError` when missing or not MCAP); every read scans the file
    from the start, so a file still being written reads up to its last flush.

    After a scan: ``truncated`` (no footer: the writer was killed, or the file
    was cut), ``bad`` (topic -> messages skipped because they failed the
    schema check), ``bad_examples`` (the first few reasons), ``channels``,
    ``attachments``, ``metadata``, ``library``, ``bytes_read``.
    """

    def __init__(self, source: str | os.PathLike | bytes, validate: bool = True):
        self.source = source
        self.validate = validate
        self.path = "" if isinstance(source, (bytes, bytearray)) else os.fspath(source)
        if self.path:
            if not os.path.exists(self.path):
                raise LogFileError(self.path, "no such file")
            if os.path.isdir(self.path):
                raise LogFileError(self.path, "is a directory, not an MCAP file")
        with self._open() as fh:
            head = fh.read(len(MAGIC))
        if head != MAGIC and not (len(head) < len(MAGIC) and MAGIC.startswith(head)):
            raise LogFileError(self.path or "<bytes>", f"not an MCAP file (bad magic {head[:8]!r})")
        self._reset()

    def _open(self) -> IO[bytes]:
        if self.path:
            try:
                return open(self.path, "rb")
            except OSError as exc:
                raise LogFileError(self.path, exc.strerror) from None
        return io.BytesIO(self.source)

    def _reset(self) -> None:
        self.channels: dict[int, ChannelInfo] = {}
        self._schemas: dict[int, Schema] = {}
        self.attachments: list[AttachmentInfo] = []
        self.metadata: dict[str, dict] = {}
        self.metadata_records: list[tuple[str, dict]] = []  # every metadata record, in file order
        self.library = ""
        self.profile = ""
        self.truncated = False
        self.has_footer = False
        self.corrupt_chunks = 0
        self.bytes_read = 0
        self.file_size = 0
        self.bad: Counter = Counter()
        self.bad_examples: list[str] = []

    # -- record level -----------------------------------------------------
    def _top_records(self) -> Iterator[tuple[int, bytes]]:
        """(opcode, body) of each complete top-level record; stops at the footer or the first incomplete record."""
        self._reset()
        with self._open() as fh:
            size = _size(fh)
            self.file_size = size
            if fh.read(len(MAGIC)) != MAGIC:
                self.truncated = True
                return
            self._summary_channels(fh, size)
            pos = self.bytes_read = len(MAGIC)
            while True:
                head = fh.read(_RECORD_HEAD.size)
                if len(head) < _RECORD_HEAD.size:
                    self.truncated = True
                    return
                opcode, length = _RECORD_HEAD.unpack(head)
                if length > size - pos - _RECORD_HEAD.size:
                    size = self.file_size = _size(fh)  # the file may be growing
                    if length > size - pos - _RECORD_HEAD.size:
                        self.truncated = True
                        return
                body = fh.read(length)
                pos += _RECORD_HEAD.size + length
                self.bytes_read = pos
                if opcode == _OP_FOOTER:
                    self.has_footer = fh.read(len(MAGIC)) == MAGIC
                    self.truncated = not self.has_footer
                    if self.has_footer:
                        self.bytes_read += len(MAGIC)
                    return
                yield opcode, body

    def _summary_channels(self, fh, size: int) -> None:
        """Schemas and channels from the summary of a complete file, first: a damaged chunk cannot hide them.

        (In the data section, the writer puts them in the first chunk that has a message of the channel.)
        """
        tail = _RECORD_HEAD.size + 20 + len(MAGIC)
        if size < len(MAGIC) + tail:
            return
        fh.seek(size - tail)
        data = fh.read(tail)
        opcode, length = _RECORD_HEAD.unpack_from(data)
        if data[-len(MAGIC):] != MAGIC or opcode != _OP_FOOTER or length != 20:
            fh.seek(len(MAGIC))
            return
        start, offsets_start = struct.unpack_from("<QQ", data, _RECORD_HEAD.size)
        end = offsets_start or size - tail
        if len(MAGIC) < start < end:
            fh.seek(start)
            pos = start
            while pos + _RECORD_HEAD.size <= end:
                opcode, length = _RECORD_HEAD.unpack(fh.read(_RECORD_HEAD.size))
                if opcode not in (_OP_SCHEMA, _OP_CHANNEL) or pos + _RECORD_HEAD.size + length > end:
                    break
                self._meta_record(opcode, fh.read(length))
                pos += _RECORD_HEAD.size + length
        fh.seek(len(MAGIC))

    def _meta_record(self, opcode: int, body: bytes) -> None:
        """Schema, channel, header, attachment and metadata records (top level or in a chunk)."""
        try:
            stream = ReadDataStream(io.BytesIO(body))
            if opcode == _OP_SCHEMA:
                s = Schema.read(stream)
                self._schemas[s.id] = s
            elif opcode == _OP_CHANNEL:
                c = Channel.read(stream)
                schema = self._schemas.get(c.schema_id)
                name = schema.name if schema else c.metadata.get("type", "")
                mtype = REGISTRY.get(name)
                self.channels[c.id] = ChannelInfo(c.id, c.topic, c.message_encoding, name,
                                                  schema.encoding if schema else "", dict(c.metadata), mtype, c.schema_id)
            elif opcode == _OP_HEADER:
                h = Header.read(stream)
                self.library, self.profile = h.library, h.profile
            elif opcode == _OP_ATTACHMENT:
                a = Attachment.read(stream)
                self.attachments.append(AttachmentInfo(a.name, a.media_type, a.log_time, a.create_time, a.data))
            elif opcode == _OP_METADATA:
                m = Metadata.read(stream)
                self.metadata[m.name] = dict(m.metadata)  # the last of a name
                self.metadata_records.append((m.name, dict(m.metadata)))
        except (McapError, UnicodeDecodeError, struct.error):
            self._bad_record(f"unreadable record (opcode 0x{opcode:02x})")

    def _bad_record(self, why: str, topic: str = "") -> None:
        self.bad[topic] += 1
        if len(self.bad_examples) < 5:
            self.bad_examples.append(f"{topic}: {why}" if topic else why)

    def _chunk_messages(self, body: bytes) -> list[tuple[int, int, int, int, bytes]]:
        """(log time, channel id, sequence, publish time, payload) of the messages of one chunk."""
        try:
            chunk = Chunk.read(ReadDataStream(io.BytesIO(body)))
            data = _decompress(chunk)
        except Exception as exc:  # unknown compression, bad zstd frame, short record
            self.corrupt_chunks += 1
            self._bad_record(f"unreadable chunk ({type(exc).__name__})")
            return []
        if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
            self.corrupt_chunks += 1
            self._bad_record("chunk CRC mismatch")
            return []
        out = []
        off, n = 0, len(data)
        while off + _RECORD_HEAD.size <= n:
            opcode, length = _RECORD_HEAD.unpack_from(data, off)
            off += _RECORD_HEAD.size
            if off + length > n:
                self._bad_record("record runs past the end of its chunk")
                break
            if opcode == _OP_MESSAGE and length >= _MESSAGE_HEAD.size:
                cid, seq, log_ns, pub_ns = _MESSAGE_HEAD.unpack_from(data, off)
                out.append((log_ns, cid, seq, pub_ns, data[off + _MESSAGE_HEAD.size:off + length]))
            elif opcode != _OP_MESSAGE:
                self._meta_record(opcode, data[off:off + length])
            off += length
        out.sort(key=lambda m: m[0])  # stable: file order among equal times
        return out

    def raw_messages(self) -> Iterator[tuple[int, int, int, int, bytes]]:
        """(log time, channel id, sequence, publish time, payload) in log-time order, undecoded.

        Order: each chunk is sorted; across chunks, messages are merged on the
        assumption (true of every writer that writes as it receives) that a
        chunk starts no earlier than the chunk before it started.
        """
        pending: list = []
        counter = 0
        for opcode, body in self._top_records():
            if opcode == _OP_CHUNK:
                batch = self._chunk_messages(body)
            elif opcode == _OP_MESSAGE:
                if len(body) < _MESSAGE_HEAD.size:
                    continue
                cid, seq, log_ns, pub_ns = _MESSAGE_HEAD.unpack_from(body)
                batch = [(log_ns, cid, seq, pub_ns, body[_MESSAGE_HEAD.size:])]
            else:
                if opcode != _OP_DATA_END:
                    self._meta_record(opcode, body)
                continue
            if not batch:
                continue
            watermark = batch[0][0]
            while pending and pending[0][0] <= watermark:
                yield heapq.heappop(pending)[2]
            for m in batch:
                heapq.heappush(pending, (m[0], counter, m))
                counter += 1
        while pending:
            yield heapq.heappop(pending)[2]

    # -- message level ----------------------------------------------------
    def messages(self, topics: Iterable[str] | None = None, start_ns: int | None = None,
                 end_ns: int | None = None) -> Iterator[LogMessage]:
        """(topic, log_time_ns, msg) in log-time order; ``topics`` limits the topics, the window is [start_ns, end_ns)."""
        for topic, log_ns, _pub, msg in self.timed_messages(topics, start_ns, end_ns):
            yield LogMessage(topic, log_ns, msg)

    def timed_messages(self, topics: Iterable[str] | None = None, start_ns: int | None = None,
                       end_ns: int | None = None) -> Iterator[tuple[str, int, int, dict]]:
        """(topic, log_time_ns, publish_time_ns, msg): :meth:`messages` with the records' publish times."""
        wanted = set(topics) if topics is not None else None
        decoders: dict[int, Any] = {}
        for log_ns, cid, _seq, pub_ns, payload in self.raw_messages():
            if (start_ns is not None and log_ns < start_ns) or (end_ns is not None and log_ns >= end_ns):
                continue
            ch = self.channels.get(cid)
            if ch is None:
                self._bad_record(f"message on unknown channel {cid}")
                continue
            if wanted is not None and ch.topic not in wanted:
                continue
            decode = decoders.get(cid)
            if decode is None:
                decode = decoders[cid] = self._decoder(ch)
            try:
                msg = decode(payload)
            except MessageError as exc:
                self._bad_record(str(exc), ch.topic)
                continue
            yield ch.topic, log_ns, pub_ns, msg

    def _decoder(self, ch: ChannelInfo):
        if ch.encoding == "msgpack":
            def parse(data):
                try:
                    return msgpack.unpackb(data, raw=False, strict_map_key=True)
                except Exception as exc:
                    raise MessageError(f"not a msgpack message ({type(exc).__name__})") from None
        elif ch.encoding == "json":
            def parse(data):
                try:
                    return json.loads(data)
                except ValueError as exc:
                    raise MessageError(f"not a JSON message ({exc})") from None
        else:
            def parse(data):
                raise MessageError(f"message encoding '{ch.encoding}' is not one this reader decodes")
        mtype = ch.mtype
        if not self.validate:
            return parse

        def decode(data):
            msg = parse(data)
            if mtype is None:
                raise MessageError(f"unknown message type '{ch.schema_name}'")
            if type(msg) is not dict or msg.get("type") != mtype.name:
                raise MessageError(f"expected type {mtype.name}, got {(msg.get('type') if type(msg) is dict else type(msg).__name__)!r:.40}")
            return mtype.validate(msg)

        return decode

    def by_topic(self, topics: Iterable[str] | None = None, start_ns: int | None = None,
                 end_ns: int | None = None) -> dict[str, list[LogMessage]]:
        """Every message, grouped by topic (each list in log-time order)."""
        out: dict[str, list[LogMessage]] = {}
        for m in self.messages(topics, start_ns, end_ns):
            out.setdefault(m.topic, []).append(m)
        return out

    def arrays(self, topic: str, start_ns: int | None = None, end_ns: int | None = None) -> dict[str, Any]:
        """One topic as columns (:meth:`columns`)."""
        return self.columns([topic], start_ns, end_ns)[topic]

    def columns(self, topics: Iterable[str] | None = None, start_ns: int | None = None,
                end_ns: int | None = None) -> dict[str, dict[str, Any]]:
        """Topics (default: every topic of the log) as columns, in one scan: per topic ``log_time_ns``,
        ``publish_time_ns``, the header and every field, in log-time order.

        Numbers and booleans become numpy arrays (shape (n,) or (n, k) for
        per-joint and vector fields); strings, maps and ragged arrays stay lists.
        After it, ``first_times`` = (log time, publish time) of the log's first message and its last log
        time (every topic).
        """
        import numpy as np

        wanted = set(topics) if topics is not None else None
        got: dict[int, list] = {}
        decoders: dict[int, Any] = {}
        first_log = first_pub = last_log = None
        for log_ns, cid, _seq, pub_ns, payload in self.raw_messages():
            last_log = log_ns
            if first_log is None:
                first_log, first_pub = log_ns, pub_ns
            if (start_ns is not None and log_ns < start_ns) or (end_ns is not None and log_ns >= end_ns):
                continue
            decode = decoders.get(cid)
            if decode is None:
                ch = self.channels.get(cid)
                if ch is None:
                    self._bad_record(f"message on unknown channel {cid}")
                    continue
                if wanted is not None and ch.topic not in wanted:
                    decoders[cid] = False
                    continue
                decode = decoders[cid] = self._decoder(ch)
                got[cid] = []
            elif decode is False:
                continue
            try:
                got[cid].append((log_ns, pub_ns, decode(payload)))
            except MessageError as exc:
                self._bad_record(str(exc), self.channels[cid].topic)
        self.first_times = (first_log, first_pub, last_log)
        by_topic = {c.topic: c for c in self.channels.values()}
        out: dict[str, dict[str, Any]] = {}
        dtypes = {"float": np.float64, "int": np.int64, "bool": np.bool_}
        for topic in (sorted(by_topic) if topics is None else topics):
            ch = by_topic.get(topic)
            rows = got.get(ch.id, []) if ch is not None else []
            names = [f.name for f in HEADER if f.name not in ("type", "version")]
            kinds = {f.name: f.kind for f in HEADER}
            if ch is not None and ch.mtype is not None:
                names += [f.name for f in ch.mtype.fields]
                kinds.update({f.name: f.kind for f in ch.mtype.fields})
            cols: dict[str, Any] = {"log_time_ns": np.array([r[0] for r in rows], dtype=np.int64),
                                    "publish_time_ns": np.array([r[1] for r in rows], dtype=np.int64)}
            try:  # one pass over the messages for every field (validated messages carry them all)
                fields = list(zip(*map(operator.itemgetter(*names), [r[2] for r in rows]))) if rows else [()] * len(names)
            except KeyError:
                fields = [[r[2].get(name) for r in rows] for name in names]
            for name, values in zip(names, fields):
                kind = kinds[name]
                base = kind.split("[")[0]
                cols[name] = list(values)
                if base in dtypes and not kind.startswith("map"):
                    try:  # ragged per-message arrays (a string field's, a None) stay lists
                        cols[name] = np.array(values, dtype=dtypes[base]) if values else np.zeros(0, dtype=dtypes[base])
                    except (ValueError, TypeError):
                        pass
            out[topic] = cols
        return out

    def topics(self) -> dict[str, str]:
        """topic -> type name (scans the file)."""
        for _ in self.raw_messages():
            pass
        return {c.topic: c.schema_name for c in self.channels.values()}

    def summary(self) -> dict:
        """What ``phd log info`` shows: one scan that decodes and checks every message."""
        per: dict[str, dict] = {}
        last_seq: dict[tuple, int] = {}
        first_ns = last_ns = None
        for topic, log_ns, msg in self.messages():
            s = per.get(topic)
            if s is None:
                s = per[topic] = {"count": 0, "first_ns": log_ns, "last_ns": log_ns, "seq_gaps": 0, "seq_restarts": 0}
            s["count"] += 1
            s["last_ns"] = log_ns
            first_ns = log_ns if first_ns is None else first_ns
            last_ns = log_ns
            key = (topic, msg.get("node")) if topic == STATUS_TOPIC else (topic,)
            prev = last_seq.get(key)
            seq = msg["seq"]
            if prev is not None:
                if seq > prev + 1:
                    s["seq_gaps"] += seq - prev - 1
                elif seq <= prev:
                    s["seq_restarts"] += 1  # a respawned publisher counts from 0 again
            last_seq[key] = seq
        drops = self.drops()
        lost = Counter()
        for d in drops:
            lost[d["topic"]] += d["lost"]
        topics = {}
        for ch in sorted(self.channels.values(), key=lambda c: c.topic):
            s = per.get(ch.topic, {"count": 0, "first_ns": None, "last_ns": None, "seq_gaps": 0, "seq_restarts": 0})
            span = (s["last_ns"] - s["first_ns"]) / 1e9 if s["count"] > 1 else 0.0
            topics[ch.topic] = {
                "type": ch.schema_name, "encoding": ch.encoding, "schema_encoding": ch.schema_encoding,
                **s, "rate_hz": (s["count"] - 1) / span if span > 0 else 0.0, "bad": self.bad.get(ch.topic, 0),
                "lost": lost.get(ch.topic, 0),
            }
        return {
            "file": self.path, "file_size": self.file_size, "bytes_read": self.bytes_read,
            "truncated": self.truncated, "library": self.library,
            "message_count": sum(s["count"] for s in per.values()),
            "bad_messages": sum(self.bad.values()), "bad_examples": list(self.bad_examples),
            "corrupt_chunks": self.corrupt_chunks,
            "lost_messages": sum(lost.values()), "drops": drops,
            "start_ns": first_ns, "end_ns": last_ns,
            "duration_s": (last_ns - first_ns) / 1e9 if first_ns is not None else 0.0,
            "topics": topics,
            "attachments": [{"name": a.name, "media_type": a.media_type, "size": len(a.data), "log_time_ns": a.log_time_ns}
                            for a in self.attachments],
            "metadata": self.metadata,
        }

    def epoch_offset_ns(self) -> int:
        """What a log time minus is the receiving host's ``time.monotonic_ns()`` (the ``clock`` metadata; after a
        scan): the logger's epoch offset, 0 for a log of monotonic log times (written before log times were epoch)."""
        clock = self.metadata.get("clock", {})
        try:
            return int(clock["epoch_offset_ns"]) if clock.get("log_time_clock") == "epoch" else 0
        except (KeyError, ValueError):
            return 0

    def drops(self) -> list[dict]:
        """The logger's drop records (after a scan): messages it knows it lost, per topic and stretch of time."""
        out = []
        for name, values in self.metadata_records:
            if name != DROPS_RECORD:
                continue
            d = {}
            for k, v in values.items():
                try:
                    d[k] = int(v) if k in DROP_INT_FIELDS else v
                except ValueError:
                    d[k] = v
            if type(d.get("lost")) is int and d.get("topic"):
                out.append(d)
        return out

    def attachment(self, name: str) -> bytes | None:
        """The data of the attachment called ``name`` (after a scan; scans if none was made)."""
        if not self.bytes_read:
            self.topics()
        for a in self.attachments:
            if a.name == name:
                return a.data
        return None


def _size(fh) -> int:
    try:
        return os.fstat(fh.fileno()).st_size
    except (AttributeError, OSError, io.UnsupportedOperation):
        return len(fh.getbuffer())


def _decompress(chunk: Chunk) -> bytes:
    if chunk.compression == "":
        return chunk.data
    if chunk.compression == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompress(chunk.data, max_output_size=chunk.uncompressed_size)
    if chunk.compression == "lz4":
        import lz4.frame

        return lz4.frame.decompress(chunk.data)
    raise ValueError(f"unknown chunk compression {chunk.compression!r}")


def repair(source: str | os.PathLike, output: str | os.PathLike, compression: str = "zstd") -> dict:
    """Rewrite a log (truncated by a killed writer, or cut) into a complete, indexed MCAP file.

    Everything up to the source's last complete record is kept as it was:
    schemas, channels, every message (payload, log time, publish time,
    sequence), attachments and metadata records; a ``repair`` metadata record
    says where it came from. Messages on a channel the file never defined
    are left out and counted. Returns what was done.
    """
    if os.path.abspath(source) == os.path.abspath(output):
        raise ValueError("repair writes a new file: the output must not be the input")
    reader = LogReader(source, validate=False)
    channel_ids: dict[int, int] = {}
    schema_ids: dict[int, int] = {}
    kept = orphans = 0
    with LogWriter(output, compression=compression) as out:
        for log_ns, cid, seq, pub_ns, payload in reader.raw_messages():
            new = channel_ids.get(cid)
            if new is None:
                ch = reader.channels.get(cid)
                if ch is None:
                    orphans += 1
                    continue
                sid = schema_ids.get(ch.schema_id, 0)
                schema = reader._schemas.get(ch.schema_id)
                if schema is not None and ch.schema_id not in schema_ids:
                    sid = schema_ids[ch.schema_id] = out.add_schema(schema.name, schema.encoding, schema.data)
                new = channel_ids[cid] = out.add_channel_as(ch.topic, ch.encoding, sid, ch.schema_name, ch.metadata)
            out.write_raw(new, payload, pub_ns, seq, log_ns)
            kept += 1
        for a in reader.attachments:
            out.attach(a.name, a.data, a.media_type, a.log_time_ns, a.create_time_ns)
        for name, values in reader.metadata_records:
            out.add_metadata(name, values)
        done = {"source": os.fspath(source), "source_truncated": reader.truncated, "source_library": reader.library,
                "source_bytes_read": reader.bytes_read, "source_size": reader.file_size, "messages": kept,
                "orphan_messages": orphans, "corrupt_chunks": reader.corrupt_chunks}
        out.add_metadata("repair", done)
    return {**done, "output": os.fspath(output)}


def read_log(path: str | os.PathLike, topics: Iterable[str] | None = None) -> dict[str, list[LogMessage]]:
    """Every (validated) message of a log grouped by topic: the one call a report needs."""
    return LogReader(path).by_topic(topics)
