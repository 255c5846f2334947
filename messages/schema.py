"""Message schemas: fields with kinds, shapes and units, and a fast validator.

A message on the wire is one msgpack map. Its header keys are the same for
every type (see ``HEADER``); the rest are the type's fields. Arrays are msgpack
arrays of numbers. Decoding validates type, required fields, lengths and
finiteness (and that the header's ``stamp_ns``, ``seq`` and ``source_stamp_ns``
are integers ≥ 0) and raises :class:`MessageError`, the one error type of this package; it
names the field as data (``exc.key``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable

import msgpack

from passive_haptics.errors import KeyedError


class MessageError(KeyedError):
    """A message that does not match its schema (or is not a message at all).

    ``key``: the field or header name that is wrong (``q_rad``, ``stamp_ns``, ``type``), '' when the
    data is not a message at all; ``reason``: what was expected. ``where`` is what the text names
    before the reason: the message type (``JointState``) or its field (``JointState.q_rad``).
    ``MessageError(reason)`` alone is an error about no one field (key '').
    """

    def __init__(self, key: str, reason: str | None = None, where: str = ""):
        if reason is None:
            key, reason = "", key
        super().__init__(key, reason)
        self.where = where

    def __str__(self) -> str:
        return f"{self.where}: {self.reason}" if self.where else self.reason

    def under(self, prefix: str) -> "MessageError":
        return type(self)(f"{prefix}{self.key}", self.reason, self.where)


# Every kind of value the package checks, described once: kind -> (a message field of the kind, in
# decode errors and the message reference; a launch-file value or node parameter of the kind, in
# their errors: "expected a number ≥ 0 [N/m]"). The kinds with a message text are the field kinds.
KIND_TEXT = {
    "float": ("finite number", "a number"),
    "int": ("integer", "an integer"),
    "bool": ("boolean", "true or false"),
    "str": ("string", "a string"),
    "float[]": ("array of finite numbers", "a list of numbers"),
    "int[]": ("array of integers", "a list of integers"),
    "bool[]": ("array of booleans", "a list of booleans"),
    "str[]": ("array of strings", "a list of strings"),
    "float[][2]": ("array of [x, y] pairs of finite numbers", "a list of [x, y] pairs of numbers"),
    "map[str,float]": ("map from string to finite number", "a table of numbers"),
    "map[str,int]": ("map from string to integer", "a table of integers"),
    "list": ("", "a list"),
    "table": ("", "a table"),
    "list[]": ("", "a list of lists"),
    "table[]": ("", "a list of tables"),
}
KINDS = {kind: text for kind, (text, _) in KIND_TEXT.items() if text}  # the kinds of message fields
_KIND_OF_TYPE = {float: "float", int: "int", bool: "bool", str: "str", list: "list", dict: "table"}


def value_text(kind: type, item_kind: type = object) -> str:
    """How a launch-file value or node parameter of Python type ``kind`` (a list: of ``item_kind``,
    ``object`` for any) reads in an error: ``a number``, ``a list of strings``."""
    name = _KIND_OF_TYPE[kind]
    if kind is list and item_kind is not object:
        name = _KIND_OF_TYPE[item_kind] + "[]"
    return KIND_TEXT[name][1]


@dataclass(frozen=True)
class Field:
    """One field of a message type.

    ``length`` is for array kinds: an int for a fixed length (2 for a planar
    vector), a name such as ``"joints"`` for a length shared by every field of
    the message that names it, or None for any length.
    """

    name: str
    kind: str
    unit: str
    doc: str
    length: int | str | None = None
    default: Any = None  # a field with a default may be omitted on the wire

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"field {self.name}: unknown kind {self.kind!r}")

    @property
    def required(self) -> bool:
        return self.default is None

    def shape_text(self) -> str:
        if self.length is None:
            return "any length" if self.kind.endswith("]") else ""
        return f"length {self.length}"


HEADER = (
    Field("type", "str", "", "message type name"),
    Field("version", "int", "", "schema version of the type"),
    Field("stamp_ns", "int", "ns", "time.monotonic_ns() of the publishing host at publication"),
    Field("seq", "int", "", "per-publisher, per-topic sequence number, 0, 1, 2, ... with no gaps"),
    Field("source_stamp_ns", "int", "ns", "stamp_ns of the input this message was computed from (its own stamp_ns for a source)"),
)
HEADER_NAMES = frozenset(f.name for f in HEADER)

# The largest valid message of a type (``MessageType.max_size_bytes``) follows from these: a per-joint
# array has at most MAX_JOINTS elements, an array of any length at most MAX_ITEMS, a map at most
# MAP_MAX_ENTRIES entries; a string field holds at most TEXT_MAX_BYTES of UTF-8, a map key or an item
# of a string array (a name: a topic, a counter, a label) at most NAME_MAX_BYTES. A subscriber's
# socket refuses anything larger (ZeroMQ MAXMSGSIZE, graph/bus.py), and a publisher never sends it.
MAX_JOINTS = 8
MAX_ITEMS = 64
MAP_MAX_ENTRIES = 64
TEXT_MAX_BYTES = 4096
NAME_MAX_BYTES = 128
# msgpack's worst case per element: a 64-bit number is 9 bytes, a bool 1, a str/array/map header 5
_PACKED_BYTES = {"float": 9, "int": 9, "bool": 1, "str": 5 + NAME_MAX_BYTES, "float[2]": 5 + 2 * 9}


def _max_field_bytes(f: Field) -> int:
    """The largest msgpack encoding of one field (its key included) within the bounds above."""
    key = 5 + len(f.name.encode())
    kind = f.kind
    if kind == "str":
        return key + 5 + TEXT_MAX_BYTES
    if kind in _PACKED_BYTES:
        return key + _PACKED_BYTES[kind]
    if kind.startswith("map["):
        return key + 5 + MAP_MAX_ENTRIES * (5 + NAME_MAX_BYTES + 9)
    n = f.length if type(f.length) is int else MAX_JOINTS if f.length == "joints" else MAX_ITEMS
    item = _PACKED_BYTES["float[2]" if kind == "float[][2]" else kind[:-2]]
    return key + 5 + n * item


def clip_text(text: str, limit: int = TEXT_MAX_BYTES) -> str:
    """``text`` cut to at most ``limit`` bytes of UTF-8 (a string field's bound), never mid-character."""
    data = text.encode()
    return text if len(data) <= limit else data[:limit].decode(errors="ignore")


def _finite(x: Any) -> bool:
    return (type(x) is float and math.isfinite(x)) or (type(x) is int)


def _check_scalar(kind: str) -> Callable[[Any], bool]:
    if kind == "float":
        return _finite
    if kind == "int":
        return lambda x: type(x) is int
    if kind == "bool":
        return lambda x: type(x) is bool
    if kind == "str":
        return lambda x: type(x) is str
    raise AssertionError(kind)


@dataclass
class MessageType:
    """A message type: name, version, fields, and a doc string."""

    name: str
    version: int
    doc: str
    fields: tuple[Field, ...]
    _checks: list = field(default_factory=list, repr=False)
    # older version -> a function that turns such a message into the next version's (rosbag2's message
    # migration, in small): a record made by an older build is read, never dropped as invalid
    upgrades: dict = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        names = [f.name for f in self.fields]
        if len(set(names)) != len(names) or HEADER_NAMES & set(names):
            raise ValueError(f"{self.name}: duplicate or reserved field names")
        self._checks = [(f, self._compile(f)) for f in self.fields]
        self._fast = _generate_fast_check(self)
        self._known = frozenset(names) | HEADER_NAMES  # what make() accepts
        self._defaults = tuple((f.name, f.default) for f in self.fields if f.default is not None)
        # the largest valid message: a map header, 'type' (this name), the other header fields and the
        # fields, each at its bound
        type_bytes = 5 + len("type") + 5 + len(self.name.encode())
        self.max_size_bytes = 5 + type_bytes + sum(_max_field_bytes(f) for f in (*HEADER[1:], *self.fields))

    # -- validation -------------------------------------------------------
    @staticmethod
    def _compile(f: Field) -> Callable[[Any, dict], str | None]:
        """Return check(value, dims) -> error text or None; dims collects named lengths."""
        kind = f.kind
        if not kind.endswith("]"):
            ok = _check_scalar(kind)
            return lambda v, dims: None if ok(v) else f"expected {KINDS[kind]}, got {v!r:.60}"
        if kind.startswith("map["):
            vok = _finite if kind.endswith("float]") else (lambda x: type(x) is int)

            def check_map(v, dims):
                if type(v) is not dict:
                    return f"expected {KINDS[kind]}, got {type(v).__name__}"
                for k, x in v.items():
                    if type(k) is not str or not vok(x):
                        return f"expected {KINDS[kind]}, bad entry {k!r}: {x!r:.40}"
                return None

            return check_map
        if kind == "float[][2]":
            def item_ok(x):
                return type(x) in (list, tuple) and len(x) == 2 and _finite(x[0]) and _finite(x[1])
        else:
            item_ok = _check_scalar(kind[:-2])
        length = f.length

        def check_array(v, dims):
            if type(v) not in (list, tuple):
                return f"expected {KINDS[kind]}, got {type(v).__name__}"
            n = len(v)
            if type(length) is int:
                if n != length:
                    return f"expected length {length}, got {n}"
            elif length is not None:
                seen = dims.setdefault(length, n)
                if seen != n:
                    return f"expected length {seen} (the message's '{length}'), got {n}"
            for x in v:
                if not item_ok(x):
                    return f"expected {KINDS[kind]}, bad element {x!r:.40}"
            return None

        return check_array

    def validate(self, msg: Any) -> dict:
        """Check a decoded map against this type; return it (defaults filled in) or raise."""
        if type(msg) is dict and self._fast(msg):
            return msg
        return self._validate_slow(msg)

    def _validate_slow(self, msg: Any) -> dict:
        """The same checks one by one, so the error says exactly what was wrong."""
        if type(msg) is not dict:
            raise MessageError("", f"expected a map, got {type(msg).__name__}", self.name)
        for key in ("stamp_ns", "seq", "source_stamp_ns", "version"):
            if type(msg.get(key)) is not int:
                raise MessageError(key, f"header field '{key}' missing or not an integer", self.name)
        for key in ("stamp_ns", "seq", "source_stamp_ns"):
            if msg[key] < 0:
                raise MessageError(key, f"header field '{key}' must be an integer ≥ 0, got {msg[key]}", self.name)
        if msg["version"] != self.version:
            upgrade = self.upgrades.get(msg["version"])
            if upgrade is None:
                raise MessageError("version", f"schema version {msg['version']}, this build reads {self.version}", self.name)
            return self.validate(upgrade(dict(msg)))
        dims: dict = {}
        for f, check in self._checks:
            if f.name not in msg:
                if f.default is None:
                    raise MessageError(f.name, f"missing field '{f.name}'", self.name)
                msg[f.name] = f.default() if callable(f.default) else f.default
                continue
            err = check(msg[f.name], dims)
            if err is not None:
                raise MessageError(f.name, err, f"{self.name}.{f.name}")
        return msg

    def make(self, **values: Any) -> dict:
        """A message body with this type's name and version; header stamps are set on publish."""
        if not self._known.issuperset(values):
            unknown = sorted(set(values) - self._known)
            raise MessageError(unknown[0], f"unknown field(s) {unknown}", self.name)
        for name, default in self._defaults:
            if name not in values:
                values[name] = default() if callable(default) else default
        values["type"] = self.name
        values["version"] = self.version
        return values


_UNROLLED_MAX = 3  # arrays up to this length are checked element by element without a loop


def _unrolled(v: str, length: int, check: str, indent: str) -> list[str]:
    """The loop ``for x in v: if not check: return False`` over ``length`` elements, written out
    (``check`` a template of one value ``{x}``)."""
    names = [f"x{i}" for i in range(length)]
    out = [f"{indent}{', '.join(names)}{',' if length == 1 else ''} = {v}"]
    for name in names:
        out.append(f"{indent}if not ({check.replace('{x}', name)}): return False")
    return out


def _generate_fast_check(mtype: "MessageType") -> Callable[[dict], bool]:
    """A straight-line check for one type (true when valid and complete), generated once.

    Every message on the 1 kHz path goes through it; anything it rejects (or a
    field left to its default) is checked again by the slow path, which names
    the mistake. ``x - x == 0.0`` is false exactly for NaN and ±inf. The header
    integers must be ≥ 0: three comparisons with 0 (about 25 ns a message;
    cheaper than ``(s | q | r) < 0``, which builds a new int for nanosecond stamps).
    Fields are read by subscript (a missing one raises KeyError, caught once: not valid), cheaper than
    a ``get`` call per field.
    """
    lines = ["def fast(msg):", "  try:",
             "    s = msg['stamp_ns']; q = msg['seq']; r = msg['source_stamp_ns']",
             "    if type(s) is not int or type(q) is not int or type(r) is not int or s < 0 or q < 0 or r < 0: return False",
             f"    if msg['version'] != {mtype.version}: return False"]
    dims: dict = {}
    item = {  # the check of one value {x}
        "float": "(type({x}) is float and {x} - {x} == 0.0) or type({x}) is int",
        "int": "type({x}) is int", "bool": "type({x}) is bool", "str": "type({x}) is str",
        "float[][2]": "type({x}) in (list, tuple) and len({x}) == 2 and all((type(e) is float and e - e == 0.0) or type(e) is int for e in {x})",
    }
    item = {kind: check.replace("{x}", "x") for kind, check in item.items()} | {
        kind + "@": check for kind, check in item.items()}  # kind@: the template, for _unrolled
    for i, f in enumerate(mtype.fields):
        v = f"v{i}"
        lines.append(f"    {v} = msg[{f.name!r}]")
        if f.kind in ("float", "int", "bool", "str"):
            lines.append(f"    x = {v}")
            lines.append(f"    if not ({item[f.kind]}): return False")
            continue
        if f.kind.startswith("map["):
            vk = "float" if f.kind.endswith("float]") else "int"
            lines.append(f"    if type({v}) is not dict: return False")
            lines.append(f"    for k, x in {v}.items():")
            lines.append(f"        if type(k) is not str or not ({item[vk]}): return False")
            continue
        lines.append(f"    if type({v}) is not list and type({v}) is not tuple: return False")
        kind = "float[][2]" if f.kind == "float[][2]" else f.kind[:-2]
        loop = [f"    for x in {v}:", f"        if not ({item[kind]}): return False"]
        unroll = f.kind != "float[][2]"
        if type(f.length) is int:
            if unroll and 0 < f.length <= _UNROLLED_MAX:  # the same checks, no loop; a wrong length: ValueError
                lines.extend(_unrolled(v, f.length, item[kind + "@"], "    "))
                continue
            lines.append(f"    if len({v}) != {f.length}: return False")
        elif f.length is not None:
            first = f.length not in dims
            n = dims.setdefault(f.length, f"n_{len(dims)}")  # the length's name in the generated code
            if first:
                lines.append(f"    {n} = len({v})")
            if unroll:  # a shared length: the commonest ones (2 and 3 joints) unrolled
                for k in range(2, _UNROLLED_MAX + 1):
                    lines.append(f"    {'if' if k == 2 else 'elif'} {n} == {k}:")
                    lines.extend(_unrolled(v, k, item[kind + "@"], "        "))  # another length: ValueError
                lines.append("    else:")
                if not first:
                    lines.append(f"        if len({v}) != {n}: return False")
                lines.extend("    " + line for line in loop)
                continue
            if not first:
                lines.append(f"    if len({v}) != {n}: return False")
        lines.extend(loop)
    lines.append("    return True")
    lines.append("  except (KeyError, ValueError):  # a field missing; an array of another length than unpacked")
    lines.append("    return False")
    namespace: dict = {}
    exec("\n".join(lines), namespace)  # noqa: S102 - source built from our own schema only
    return namespace["fast"]


REGISTRY: dict[str, MessageType] = {}


def register(mtype: MessageType) -> MessageType:
    if mtype.name in REGISTRY:
        raise ValueError(f"message type {mtype.name} registered twice")
    REGISTRY[mtype.name] = mtype
    return mtype


def lookup(name: str) -> MessageType:
    try:
        return REGISTRY[name]
    except KeyError:
        raise MessageError("type", f"unknown message type {name!r}; known: {', '.join(sorted(REGISTRY))}") from None


_packer = msgpack.Packer(use_bin_type=True)
_unpackb = msgpack.unpackb


def encode(msg: dict) -> bytes:
    """Serialise a message map with msgpack."""
    try:
        return _packer.pack(msg)
    except (TypeError, ValueError, OverflowError) as exc:
        raise MessageError("", f"cannot encode: {exc}", str(msg.get('type', '?'))) from None


def decode(data: bytes, expected: MessageType | None = None) -> dict:
    """Parse and validate one message; ``expected`` fixes the type a topic carries."""
    try:
        msg = _unpackb(data)  # raw=False, strict_map_key=True: msgpack ≥ 1.0's defaults, no keywords to parse
    except Exception as exc:  # msgpack raises several types for garbage
        raise MessageError("", f"not a msgpack message ({type(exc).__name__}: {exc})") from None
    if type(msg) is not dict:
        raise MessageError("", f"expected a msgpack map, got {type(msg).__name__}")
    name = msg.get("type")
    if expected is not None:
        if name != expected.name:
            raise MessageError("type", f"expected type {expected.name}, got {name!r:.40}")
        return msg if expected._fast(msg) else expected._validate_slow(msg)  # validate(), on a map
    if type(name) is not str:
        raise MessageError("type", "header field 'type' missing or not a string")
    return lookup(name).validate(msg)
