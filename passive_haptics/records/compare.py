"""Two logs compared message for message: are two runs the same, and where do they part?

Lockstep runs of one seed must be identical on the control topics whatever the
machine's load; a refactoring must not change them. Header stamps
(``stamp_ns``, ``source_stamp_ns``) are wall-clock readings of the publishing
host and differ between any two runs, so they are left out; every other field,
the per-topic ``seq`` included, is compared exactly. Messages of a topic are
aligned by their order in the log (their ``seq``): in a lockstep run a topic's
n-th message is computed from the device's n-th sample.
"""

from __future__ import annotations

import math
from typing import Iterable, NamedTuple

from passive_haptics.records.mcaplog import LogReader

# The topics a lockstep run reproduces exactly (node_status carries wall-clock rates and uptimes).
DETERMINISTIC_TOPICS = ("joint_state", "wall_contact", "brake_command", "brake_drive", "device_truth",
                        "planner_diagnostics", "events")
STAMP_FIELDS = frozenset({"stamp_ns", "source_stamp_ns"})


class TopicDifference(NamedTuple):
    """How one topic compares: message counts, messages equal, and the first difference (index, field, a, b)."""

    topic: str
    count_a: int
    count_b: int
    equal: int
    first_index: int | None
    first_field: str | None
    first_a: object
    first_b: object

    @property
    def identical(self) -> bool:
        return self.count_a == self.count_b and self.first_index is None


def _same(a, b) -> bool:
    if type(a) is float and type(b) is float and math.isnan(a) and math.isnan(b):
        return True
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    return a == b


def _first_field(a: dict, b: dict, ignore: frozenset) -> str | None:
    for name in sorted(set(a) | set(b)):
        if name not in ignore and not _same(a.get(name), b.get(name)):
            return name
    return None


def compare_logs(path_a: str, path_b: str, topics: Iterable[str] = DETERMINISTIC_TOPICS,
                 ignore: frozenset = STAMP_FIELDS) -> list[TopicDifference]:
    """Each topic of ``topics`` in two logs, compared message by message in log order, ``ignore`` fields aside.

    Example: two lockstep runs of ``virtual_wall.toml seed=3`` give a
    ``TopicDifference`` per topic with ``identical`` True.
    """
    topics = list(topics)
    msgs_a = LogReader(path_a).by_topic(topics)
    msgs_b = LogReader(path_b).by_topic(topics)
    out = []
    for topic in topics:
        a = [m.msg for m in msgs_a.get(topic, [])]
        b = [m.msg for m in msgs_b.get(topic, [])]
        equal, first = 0, None
        for i, (ma, mb) in enumerate(zip(a, b)):
            name = _first_field(ma, mb, ignore)
            if name is None:
                equal += 1
            elif first is None:
                first = (i, name, ma.get(name), mb.get(name))
        if first is None and len(a) != len(b):
            n = min(len(a), len(b))
            first = (n, None, None, None)
        out.append(TopicDifference(topic, len(a), len(b), equal, *(first or (None, None, None, None))))
    return out
