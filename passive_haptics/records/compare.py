"""Two logs compared message for message: are two runs the same, and where do they part?

Lockstep runs of one seed must be identical on the control topics whatever the
machine's load; a refactoring must not change them; two planners re-run on one
recording differ where their decisions do. Header stamps (``stamp_ns``,
``source_stamp_ns``) are wall-clock readings of the publishing host and differ
between any two runs, so they are never compared; every other field, the
per-topic ``seq`` included, is compared exactly.

Alignment (which message of B is compared with which of A), per topic:

- ``source`` (the default): by the sample a message was computed from. A
  message whose ``source_stamp_ns`` is its own stamp is a root (a device's
  ``joint_state``, a watchdog's drive); the others follow their source stamp,
  through the log, to a root. A root is known by its topic and its position
  among that topic's roots, so the brake_command computed from the 900th state
  of A is compared with the one computed from the 900th state of B, whatever
  the stamps (each run, and each replay, stamps afresh: a replayed state's
  source stamps are the replay's, see docs/records.md), and a topic that skips
  a state in one log lines up again after it. Several messages computed from
  one sample are taken in order; a message whose source is not in the log (its
  topic was not recorded) by its order among such messages of its topic.
- ``seq``: by the header ``seq`` (a publisher's count of its messages on the
  topic): the n-th message of A with the n-th of B.

Per topic and field: the number of aligned pairs, how many differ, the largest
and the RMS difference of numeric fields (over every element of every pair),
and the first pair that differs.
"""

from __future__ import annotations

import math
from collections import defaultdict
from typing import Iterable, NamedTuple

from passive_haptics.records.mcaplog import LogReader

# The topics a lockstep run reproduces exactly (node_status carries wall-clock rates and uptimes).
DETERMINISTIC_TOPICS = ("joint_state", "wall_contact", "brake_command", "brake_drive", "device_truth",
                        "planner_diagnostics", "events")
STAMP_FIELDS = frozenset({"stamp_ns", "source_stamp_ns"})
ALIGNMENTS = ("source", "seq")


class FieldDifference(NamedTuple):
    """One field of one topic over the aligned pairs: ``max_abs``/``rms`` over every element of numeric
    fields (None for text or mismatched shapes); the first differing pair by its index in A's topic,
    its time in A (s from the first stamp of A's messages read) and the two values."""

    field: str
    matched: int
    differing: int
    max_abs: float | None
    rms: float | None
    first_index: int | None
    first_t_s: float | None
    first_a: object
    first_b: object


class TopicDifference(NamedTuple):
    """How one topic compares: message counts, pairs aligned, pairs equal, the first difference (index in
    A, field or None when only one log has the message, the two values), messages of A and of B left
    without a partner, and the per-field figures of the fields that differ."""

    topic: str
    count_a: int
    count_b: int
    equal: int
    first_index: int | None
    first_field: str | None
    first_a: object
    first_b: object
    matched: int = 0
    unmatched_a: int = 0
    unmatched_b: int = 0
    fields: tuple = ()

    @property
    def identical(self) -> bool:
        return self.count_a == self.count_b and self.first_index is None and not self.unmatched_a and not self.unmatched_b


def _same(a, b) -> bool:
    if type(a) is float and type(b) is float and math.isnan(a) and math.isnan(b):
        return True
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    return a == b


def _numbers(v) -> list[float] | None:
    """The numbers of a value (a number, or nested lists of numbers), flattened; None for anything else."""
    if isinstance(v, (bool, int, float)):
        return [float(v)]
    if isinstance(v, list):
        out: list[float] = []
        for x in v:
            xs = _numbers(x)
            if xs is None:
                return None
            out += xs
        return out
    return None


def _keys(msgs: list[dict], roots: dict, align: str) -> list:
    """The alignment key of each message of one topic (see the module's doc)."""
    seen: dict = defaultdict(int)
    keys = []
    unresolved = 0
    for m in msgs:
        base = m.get("seq") if align == "seq" else roots.get(m.get("source_stamp_ns"))
        if base is None:  # its source is not in the log (a topic not recorded): by its order among such
            base, unresolved = ("?", unresolved), unresolved + 1
        keys.append((base, seen[base]))
        seen[base] += 1
    return keys


def _roots(by_topic: dict) -> dict:
    """source stamp -> (root topic, position among that topic's roots), over every message of a log."""
    where: dict[int, tuple] = {}  # stamp -> root key of the message so stamped
    count: dict[str, int] = defaultdict(int)
    pending = []
    for topic, msgs in by_topic.items():
        for m in msgs:
            if m.get("source_stamp_ns") == m.get("stamp_ns"):
                where.setdefault(m["stamp_ns"], (topic, count[topic]))
                count[topic] += 1
            else:
                pending.append(m)
    for _ in range(8):  # chains are short (state -> contact -> command -> drive); a loop never resolves
        left = []
        for m in pending:
            root = where.get(m.get("source_stamp_ns"))
            if root is None:
                left.append(m)
            else:
                where.setdefault(m["stamp_ns"], root)
        if len(left) == len(pending):
            break
        pending = left
    return where


def _t0(by_topic: dict) -> int:
    """The first stamp of a log's messages read: times of the comparison count from it."""
    return min((ms[0]["stamp_ns"] for ms in by_topic.values() if ms), default=0)


def _compare_topic(topic: str, a: list[dict], b: list[dict], keys_a: list, keys_b: list, ignore: frozenset,
                   t0: int) -> TopicDifference:
    index_b = {k: i for i, k in enumerate(keys_b)}
    stats: dict[str, dict] = {}
    matched = equal = 0
    paired_b = set()
    first_unmatched_a = None
    for i, (ka, ma) in enumerate(zip(keys_a, a)):
        j = index_b.get(ka)
        if j is None:
            if first_unmatched_a is None:
                first_unmatched_a = i
            continue
        paired_b.add(j)
        mb = b[j]
        matched += 1
        same = True
        for name in sorted((set(ma) | set(mb)) - ignore):
            va, vb = ma.get(name), mb.get(name)
            s = stats.setdefault(name, {"matched": 0, "differing": 0, "max": 0.0, "sq": 0.0, "n": 0, "numeric": True,
                                        "first": None})
            s["matched"] += 1
            xa, xb = _numbers(va), _numbers(vb)
            if xa is not None and xb is not None and len(xa) == len(xb):
                for x, y in zip(xa, xb):
                    if math.isnan(x) or math.isnan(y):
                        continue  # NaN against NaN is equal; against a number it differs (below), without a size
                    d = abs(x - y)
                    s["max"] = max(s["max"], d)
                    s["sq"] += d * d
                    s["n"] += 1
            else:
                s["numeric"] = s["numeric"] and va is None and vb is None
            if not _same(va, vb):
                same = False
                s["differing"] += 1
                if s["first"] is None:
                    s["first"] = (i, (ma["stamp_ns"] - t0) / 1e9, va, vb)
        equal += same
    fields = tuple(
        FieldDifference(name, s["matched"], s["differing"], s["max"] if s["numeric"] else None,
                        math.sqrt(s["sq"] / s["n"]) if s["numeric"] and s["n"] else (0.0 if s["numeric"] else None),
                        *(s["first"] or (None, None, None, None)))
        for name, s in stats.items() if s["differing"])
    first = min(((f.first_index, f.field, f.first_a, f.first_b) for f in fields), default=None, key=lambda x: (x[0], x[1]))
    unmatched_b = len(b) - len(paired_b)
    if first is None and (first_unmatched_a is not None or unmatched_b):
        first = (first_unmatched_a if first_unmatched_a is not None else min(len(a), len(b)), None, None, None)
    return TopicDifference(topic, len(a), len(b), equal, *(first or (None, None, None, None)), matched=matched,
                           unmatched_a=len(a) - matched, unmatched_b=unmatched_b,
                           fields=tuple(sorted(fields, key=lambda f: (f.first_index, f.field))))


def _read(path: str, topics: list[str], align: str) -> tuple[dict, dict]:
    reader = LogReader(path)
    wanted = [t for t in reader.topics() if t != "node_status"] if align == "source" else topics
    by_topic = {t: [m.msg for m in ms] for t, ms in reader.by_topic(list(dict.fromkeys([*topics, *wanted]))).items()}
    return by_topic, (_roots({t: ms for t, ms in by_topic.items() if t in wanted}) if align == "source" else {})


def compare_logs(path_a: str, path_b: str, topics: Iterable[str] = DETERMINISTIC_TOPICS,
                 ignore: frozenset = STAMP_FIELDS, align: str = "source") -> list[TopicDifference]:
    """Each topic of ``topics`` in two logs, aligned by ``align`` (one of :data:`ALIGNMENTS`) and
    compared field by field, ``ignore`` fields aside.

    Example: two lockstep runs of ``virtual_wall.toml seed=3`` give a ``TopicDifference`` per topic
    with ``identical`` True; two strategies re-planned on one recording differ on ``brake_command``.
    """
    if align not in ALIGNMENTS:
        raise ValueError(f"unknown alignment {align!r} (one of: {', '.join(ALIGNMENTS)})")
    topics = list(topics)
    msgs_a, roots_a = _read(path_a, topics, align)
    msgs_b, roots_b = _read(path_b, topics, align)
    out = []
    for topic in topics:
        a, b = msgs_a.get(topic, []), msgs_b.get(topic, [])
        out.append(_compare_topic(topic, a, b, _keys(a, roots_a, align), _keys(b, roots_b, align), ignore, _t0(msgs_a)))
    return out


# The report's figures of merit shown side by side (passive_haptics.records.report.run_summary keys).
MERITS = (
    ("ticks", "samples", 1.0, ""),
    ("penetration_max_m", "penetration max", 1e3, "mm"),
    ("penetration_mean_in_contact_m", "penetration mean in contact", 1e3, "mm"),
    ("displayable_fraction_in_contact", "displayable in contact", 100.0, "%"),
    ("angle_error_mean_deg", "angle error mean", 1.0, "°"),
    ("longest_lock_s", "longest lock", 1.0, "s"),
    ("slide_m", "slide along the wall", 1e3, "mm"),
    ("guard_activations", "guard activations", 1.0, ""),
    ("mode_switches_max_hz", "mode switches (worst brake, phase)", 1.0, "/s"),
    ("torque_ripple_max_N_m", "torque ripple > 20 Hz (worst)", 1e3, "mN·m"),
    ("penetration_ripple_p2p_max_m", "penetration ripple p-p (worst)", 1e3, "mm"),
    ("penetration_ripple_std_max_m", "penetration ripple std (worst)", 1e3, "mm"),
    ("penetration_ripple_true_p2p_max_m", "true penetration ripple p-p (worst)", 1e3, "mm"),
    ("sensing_to_brake.p50_us", "sensing → brake p50", 1.0, "µs"),
    ("sensing_to_brake.p99_us", "sensing → brake p99", 1.0, "µs"),
    ("lockstep_timeouts", "lockstep timeouts", 1.0, ""),
)


def merits(path: str) -> dict:
    """The figures of :data:`MERITS` of the run a log belongs to (the report's ``run_summary``; the run
    directory is the log's, its ``graph.json`` if there is one)."""
    import os

    from passive_haptics.records.report import load_run, run_summary

    run_dir = os.path.dirname(os.path.abspath(path))
    s = run_summary(run_dir, load_run(run_dir, os.path.basename(path)))
    out = {}
    for key, *_ in MERITS:
        v = s
        for part in key.split("."):
            v = v.get(part) if isinstance(v, dict) else None
        out[key] = v
    return out


def differing_series(path_a: str, path_b: str, diffs: list[TopicDifference], align: str = "source",
                     limit: int = 8) -> list[tuple]:
    """(topic, field, t_s, values A, values B) of the first ``limit`` differing numeric fields, the pairs aligned
    as in ``diffs``; t_s from the first stamp of A's messages read. For ``phd log diff --plot``."""
    wanted = [(d.topic, f.field) for d in diffs for f in d.fields if f.max_abs is not None][:limit]
    topics = list(dict.fromkeys(t for t, _ in wanted))
    if not topics:
        return []
    msgs_a, roots_a = _read(path_a, topics, align)
    msgs_b, roots_b = _read(path_b, topics, align)
    out = []
    t0 = _t0(msgs_a)
    for topic, name in wanted:
        a, b = msgs_a.get(topic, []), msgs_b.get(topic, [])
        index_b = {k: i for i, k in enumerate(_keys(b, roots_b, align))}
        rows = [((ma["stamp_ns"] - t0) / 1e9, _numbers(ma.get(name)), _numbers(b[index_b[k]].get(name)))
                for k, ma in zip(_keys(a, roots_a, align), a) if k in index_b]
        rows = [r for r in rows if r[1] is not None and r[2] is not None and len(r[1]) == len(r[2])]
        if rows:
            width = min(len(r[1]) for r in rows)
            out.append((topic, name, [r[0] for r in rows], [r[1][:width] for r in rows], [r[2][:width] for r in rows]))
    return out
