"""The schema machinery itself, on message types built here: every field kind, fixed, named and free lengths,
defaults. Each check is against an independent statement of the rule (``expected_error``, ``worst_case_bytes``),
so a wrong comparison, kind or bound in the validator, its generated fast path or the size bound fails here
(`make mutate` found these untested: the shipped types are compiled at import time, before any test runs)."""

import copy
import math

import msgpack
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from passive_haptics.messages import schema as s
from passive_haptics.messages.schema import Field, MessageError, MessageType

FIELDS = (
    Field("f", "float", "m", "a number"),
    Field("i", "int", "", "an integer"),
    Field("b", "bool", "", "a flag"),
    Field("t", "str", "", "a text"),
    Field("fa", "float[]", "rad", "per joint", length="joints"),
    Field("ia", "int[]", "", "per joint too", length="joints"),
    Field("ba", "bool[]", "", "a pair", length=2),
    Field("sa", "str[]", "", "names, any length"),
    Field("pairs", "float[][2]", "m", "points"),
    Field("mf", "map[str,float]", "", "rates"),
    Field("mi", "map[str,int]", "", "counts"),
    Field("opt", "float", "", "with a default", default=0.5),
    Field("optl", "int[]", "", "a list by default", default=list),
)


def probe() -> MessageType:
    """Built in each test, not at import: the schema's compile steps run inside the test (so a mutation run
    tries each mutant of them here; the shipped types were compiled before any test started)."""
    return MessageType("Probe", 3, "every kind of field", FIELDS)


HEADER = {"type": "Probe", "version": 3, "stamp_ns": 10, "seq": 2, "source_stamp_ns": 7}


def finite(x) -> bool:
    return type(x) is int or (type(x) is float and math.isfinite(x))


ITEM_OK = {"float": finite, "int": lambda x: type(x) is int, "bool": lambda x: type(x) is bool,
           "str": lambda x: type(x) is str,
           "float[2]": lambda x: type(x) in (list, tuple) and len(x) == 2 and finite(x[0]) and finite(x[1])}


def field_error(f: Field, v, dims: dict) -> str | None:
    """The rule for one field's value, written out: the error text, or None."""
    text = s.KINDS[f.kind]
    if f.kind in ITEM_OK:
        return None if ITEM_OK[f.kind](v) else f"expected {text}, got {v!r:.60}"
    if f.kind.startswith("map["):
        if type(v) is not dict:
            return f"expected {text}, got {type(v).__name__}"
        ok = finite if f.kind == "map[str,float]" else ITEM_OK["int"]
        bad = [(k, x) for k, x in v.items() if type(k) is not str or not ok(x)]
        return f"expected {text}, bad entry {bad[0][0]!r}: {bad[0][1]!r:.40}" if bad else None
    if type(v) not in (list, tuple):
        return f"expected {text}, got {type(v).__name__}"
    if type(f.length) is int and len(v) != f.length:
        return f"expected length {f.length}, got {len(v)}"
    if type(f.length) is str:
        seen = dims.setdefault(f.length, len(v))
        if seen != len(v):
            return f"expected length {seen} (the message's '{f.length}'), got {len(v)}"
    ok = ITEM_OK["float[2]" if f.kind == "float[][2]" else f.kind[:-2]]
    bad = [x for x in v if not ok(x)]
    return f"expected {text}, bad element {bad[0]!r:.40}" if bad else None


def expected_error(mtype: MessageType, msg: dict) -> tuple[str, str] | None:
    """(key, text) of the first thing wrong with ``msg`` in the validator's order, or None."""
    for key in ("stamp_ns", "seq", "source_stamp_ns", "version"):
        if type(msg.get(key)) is not int:
            return key, f"{mtype.name}: header field '{key}' missing or not an integer"
    for key in ("stamp_ns", "seq", "source_stamp_ns"):
        if msg[key] < 0:
            return key, f"{mtype.name}: header field '{key}' must be an integer ≥ 0, got {msg[key]}"
    if msg["version"] != mtype.version:
        return "version", f"{mtype.name}: schema version {msg['version']}, this build reads {mtype.version}"
    dims: dict = {}
    for f in mtype.fields:
        if f.name not in msg:
            if f.required:
                return f.name, f"{mtype.name}: missing field '{f.name}'"
            continue
        err = field_error(f, msg[f.name], dims)
        if err is not None:
            return f.name, f"{mtype.name}.{f.name}: {err}"
    return None


VALID = {**HEADER, "f": 0.5, "i": 1, "b": True, "t": "x", "fa": [1.0], "ia": [2], "ba": [True, False], "sa": ["a"],
         "pairs": [[0.0, 1.0]], "mf": {"a": 1.5}, "mi": {"b": 2}, "opt": 1.0, "optl": [3]}


# -- values: a valid one of a field's kind, or anything msgpack carries ----------------------------------
SCALARS = st.one_of(st.integers(-3, 3), st.sampled_from([2**63 - 1, 1.5, -0.0]), st.floats(), st.booleans(),
                    st.text(max_size=3), st.none())
ANY = st.recursive(SCALARS, lambda inner: st.one_of(
    st.lists(inner, max_size=3), st.lists(inner, max_size=3).map(tuple),
    st.dictionaries(st.one_of(st.text(max_size=2), st.integers(0, 2)), inner, max_size=3)), max_leaves=6)
VALID_ITEM = {"float": st.one_of(st.floats(allow_nan=False, allow_infinity=False), st.integers(-5, 5)),
              "int": st.integers(-5, 2**63 - 1), "bool": st.booleans(), "str": st.text(max_size=3)}
VALID_ITEM["float[2]"] = st.lists(VALID_ITEM["float"], min_size=2, max_size=2)


def valid_value(f: Field, joints: int):
    if f.kind in VALID_ITEM:
        return VALID_ITEM[f.kind]
    if f.kind.startswith("map["):
        return st.dictionaries(st.text(max_size=3), VALID_ITEM[f.kind[4:-1].split(",")[1]], max_size=3)
    item = VALID_ITEM["float[2]" if f.kind == "float[][2]" else f.kind[:-2]]
    n = f.length if type(f.length) is int else joints if f.length else None
    sizes = dict(min_size=n, max_size=n) if n is not None else dict(max_size=3)
    return st.lists(item, **sizes)


@st.composite
def messages(draw):
    joints = draw(st.integers(0, 3))
    msg = dict(HEADER)
    if draw(st.integers(0, 5)) == 0:  # now and then a wrong header
        msg[draw(st.sampled_from(["stamp_ns", "seq", "source_stamp_ns", "version"]))] = draw(
            st.one_of(st.integers(-2, 4), SCALARS))
    for f in FIELDS:
        pick = draw(st.integers(0, 29))  # mostly valid fields, so that many whole messages are valid
        if pick == 0:
            continue  # left out
        msg[f.name] = draw(ANY if pick == 1 else valid_value(f, joints))
    return msg


@settings(max_examples=250, deadline=None)
@given(messages())
@example({**HEADER, "f": True, "i": 1, "b": True, "t": "", "fa": [], "ia": [], "ba": [True, False], "sa": [],
          "pairs": [], "mf": {}, "mi": {}})  # a bool is not a number
@example({**HEADER, "f": 1, "i": 1.0, "b": True, "t": "", "fa": [], "ia": [], "ba": [True, False], "sa": [],
          "pairs": [], "mf": {}, "mi": {}})  # an integer is a number, a float is no integer
@example({**HEADER, "f": 0.0, "i": 1, "b": 1, "t": "", "fa": [1.0], "ia": [2], "ba": (True, False), "sa": ("a",),
          "pairs": ((0, 1.0),), "mf": {"a": 1}, "mi": {"b": 2}, "opt": math.inf})
@example({**VALID, "mi": {"b": 1.5}})  # a float in an int map
@example({**VALID, "mi": {1: 2}})  # a key that is no string
@example({**VALID, "pairs": [[math.nan, 1.0]]})
@example({**VALID, "pairs": [[1.0, 2.0, 3.0]]})
@example({**VALID, "pairs": [[1.0]]})
@example({**VALID, "ba": [True]})  # a fixed length
@example(VALID)
def test_the_validator_and_its_fast_path_follow_the_rules(msg):
    mt = probe()
    want = expected_error(mt, msg)
    complete = all(f.name in msg for f in FIELDS)
    assert mt._fast(msg) is (want is None and complete)
    got = copy.deepcopy(msg)
    if want is None:
        out = mt.validate(got)
        filled = {f.name: f.default() if callable(f.default) else f.default for f in FIELDS if f.name not in msg}
        assert out == {**msg, **filled}
        wire = msgpack.packb(out)
        assert s.decode(wire, mt) == msgpack.unpackb(wire)  # tuples arrive as lists
    else:
        with pytest.raises(MessageError) as info:
            mt.validate(got)
        assert (info.value.key, str(info.value)) == want


def test_a_message_that_is_no_map_is_refused_by_both_paths():
    for value in ([1], "x", None, 3):
        with pytest.raises(MessageError) as info:
            probe().validate(value)
        assert info.value.key == "" and str(info.value) == f"Probe: expected a map, got {type(value).__name__}"


# -- the size bound ----------------------------------------------------------------------------------
def biggest(mtype: MessageType) -> dict:
    """A valid message with every field at its bound (docs: MAX_JOINTS, MAX_ITEMS, ... in schema.py)."""
    name = "n" * s.NAME_MAX_BYTES
    item = {"float": 1.5, "int": 2**63 - 1, "bool": True, "str": name, "float[2]": [1.5, 1.5]}
    msg = {"type": mtype.name, "version": mtype.version, "stamp_ns": 2**63 - 1, "seq": 2**63 - 1, "source_stamp_ns": 2**63 - 1}
    for f in mtype.fields:
        if f.kind == "str":
            msg[f.name] = "t" * s.TEXT_MAX_BYTES
        elif f.kind in item:
            msg[f.name] = item[f.kind]
        elif f.kind.startswith("map["):
            value = 1.5 if f.kind == "map[str,float]" else 2**63 - 1
            msg[f.name] = {f"{k:0{s.NAME_MAX_BYTES}d}": value for k in range(s.MAP_MAX_ENTRIES)}
        else:
            n = f.length if type(f.length) is int else s.MAX_JOINTS if f.length == "joints" else s.MAX_ITEMS
            msg[f.name] = [item["float[2]" if f.kind == "float[][2]" else f.kind[:-2]]] * n
    return msg


def worst_case_bytes(value) -> int:
    """msgpack's largest encoding of ``value``: 9 bytes a number, 1 a bool, a 5-byte header per string, array, map."""
    if type(value) is bool:
        return 1
    if type(value) in (int, float):
        return 9
    if type(value) is str:
        return 5 + len(value.encode())
    if type(value) is list:
        return 5 + sum(worst_case_bytes(x) for x in value)
    return 5 + sum(worst_case_bytes(k) + worst_case_bytes(x) for k, x in value.items())


@pytest.mark.parametrize("name", ["Probe", *sorted(s.REGISTRY)])
def test_the_size_bound_is_the_largest_valid_message(name):
    shipped = s.REGISTRY.get(name) or probe()
    mtype = MessageType(shipped.name, shipped.version, shipped.doc, shipped.fields)  # compiled here
    assert mtype.max_size_bytes == shipped.max_size_bytes
    msg = biggest(mtype)
    assert mtype.validate(copy.deepcopy(msg))
    assert mtype.max_size_bytes == worst_case_bytes(msg)
    assert len(s.encode(msg)) <= mtype.max_size_bytes


# -- the small pieces --------------------------------------------------------------------------------
def test_clip_text_cuts_at_the_byte_bound_never_mid_character():
    assert s.clip_text("a" * 5000) == "a" * s.TEXT_MAX_BYTES
    assert s.clip_text("a" * s.TEXT_MAX_BYTES) == "a" * s.TEXT_MAX_BYTES
    assert s.clip_text("é" * 3, limit=5) == "éé"  # 6 bytes: the third character would be cut in two
    assert s.clip_text("é" * 3, limit=6) == "ééé"
    assert s.clip_text("abé", limit=3) == "ab"


def test_message_errors_name_the_field_as_data():
    e = MessageError("q_rad", "bad", "JointState.q_rad")
    assert (e.key, e.reason, e.where, str(e)) == ("q_rad", "bad", "JointState.q_rad", "JointState.q_rad: bad")
    nested = e.under("walls.")
    assert type(nested) is MessageError and (nested.key, nested.reason, nested.where) == ("walls.q_rad", "bad", "JointState.q_rad")
    alone = MessageError("no field")
    assert (alone.key, alone.reason, str(alone)) == ("", "no field", "no field")


def test_fields_and_types_refuse_what_cannot_be_checked():
    with pytest.raises(ValueError, match="field x: unknown kind 'complex'"):
        Field("x", "complex", "", "")
    with pytest.raises(ValueError, match="Dup: duplicate or reserved field names"):
        MessageType("Dup", 1, "", (Field("a", "int", "", ""), Field("a", "int", "", "")))
    with pytest.raises(ValueError, match="Res: duplicate or reserved field names"):
        MessageType("Res", 1, "", (Field("seq", "int", "", ""),))
    assert [f.shape_text() for f in FIELDS[:9]] == ["", "", "", "", "length joints", "length joints", "length 2",
                                                    "any length", "any length"]
    assert [f.required for f in FIELDS[-3:]] == [True, False, False]


def test_a_type_registers_once_and_is_found_by_name():
    mtype = MessageType("ProbeRegistered", 1, "", (Field("a", "int", "", ""),))
    try:
        assert s.register(mtype) is mtype and s.lookup("ProbeRegistered") is mtype
        with pytest.raises(ValueError, match="message type ProbeRegistered registered twice"):
            s.register(MessageType("ProbeRegistered", 2, "", ()))
        assert s.REGISTRY["ProbeRegistered"] is mtype
    finally:
        s.REGISTRY.pop("ProbeRegistered", None)
    with pytest.raises(MessageError) as info:
        s.lookup("ProbeRegistered")
    assert info.value.key == "type"


def test_make_fills_defaults_and_stamps_the_type():
    mt = probe()
    msg = mt.make(f=1.0)
    assert msg == {"f": 1.0, "opt": 0.5, "optl": [], "type": "Probe", "version": 3}
    assert mt.make(optl=[1])["optl"] == [1] and mt.make()["optl"] is not mt.make()["optl"]


def test_a_message_that_cannot_be_encoded_names_its_type():
    with pytest.raises(MessageError) as info:
        s.encode({"type": "Probe", "x": object()})
    e = info.value
    assert (e.key, e.where) == ("", "Probe") and e.reason.startswith("cannot encode: ") and str(e).startswith("Probe: cannot")
    with pytest.raises(MessageError) as info:
        s.encode({"x": 2**64})
    assert info.value.where == "?" and str(info.value).startswith("?: cannot encode: ")


def test_an_unknown_type_lists_the_known_ones():
    with pytest.raises(MessageError) as info:
        s.lookup("Nope")
    assert info.value.key == "type"
    assert str(info.value) == "unknown message type 'Nope'; known: " + ", ".join(sorted(s.REGISTRY))


def test_each_named_length_is_its_own():
    mt = MessageType("TwoDims", 1, "", (Field("a", "float[]", "", "", length="joints"),
                                        Field("b", "float[]", "", "", length="links"),
                                        Field("c", "float[]", "", "", length="links")))
    ok = {**HEADER, "type": "TwoDims", "version": 1, "a": [1.0, 2.0], "b": [1.0, 2.0, 3.0], "c": [0.0, 0.0, 0.0]}
    assert mt.validate(copy.deepcopy(ok)) == ok and mt._fast(ok)
    bad = {**ok, "c": [0.0, 0.0]}
    with pytest.raises(MessageError) as info:
        mt.validate(bad)
    assert info.value.key == "c" and str(info.value) == "TwoDims.c: expected length 3 (the message's 'links'), got 2"


def test_decode_refuses_keys_that_are_no_strings_and_a_missing_type():
    with pytest.raises(MessageError) as info:
        s.decode(msgpack.packb({"type": "JointState", 1: 2}))  # msgpack's strict map keys
    assert info.value.key == "" and str(info.value).startswith("not a msgpack message (ValueError: ")
    with pytest.raises(MessageError) as info:
        s.decode(msgpack.packb({"version": 1}))
    assert (info.value.key, str(info.value)) == ("type", "header field 'type' missing or not a string")


def test_an_older_version_is_upgraded_then_validated():
    """A message of a version the type knows how to upgrade is upgraded (on a copy: the caller's map is left
    as it came) and validated as the current version; one of a version it does not know is refused."""
    fields = (Field("a", "float", "", ""), Field("b", "float", "", ""))
    mt = MessageType("Upgraded", 2, "", fields, upgrades={1: lambda m: {**m, "version": 2, "b": 0.0}})
    old = {**HEADER, "type": "Upgraded", "version": 1, "a": 1.5}
    assert mt.validate(old) == {**old, "version": 2, "b": 0.0}
    assert old["version"] == 1 and "b" not in old
    with pytest.raises(MessageError) as info:
        mt.validate({**old, "version": 0})
    assert info.value.key == "version"


def test_a_field_of_fixed_length_one_takes_the_fast_path():
    """A fixed length of 1 unrolls to a one-element unpacking (``x0, = v``): the fast path accepts a valid
    value, and both paths refuse a non-finite one."""
    mt = MessageType("One", 1, "", (Field("a", "float[]", "", "", length=1),))
    ok = {**HEADER, "type": "One", "version": 1, "a": [0.25]}
    assert mt._fast(ok) and mt.validate(copy.deepcopy(ok)) == ok
    bad = {**ok, "a": [math.nan]}
    assert not mt._fast(bad)
    with pytest.raises(MessageError) as info:
        mt.validate(bad)
    assert info.value.key == "a"


def test_the_fast_path_of_lengths_beyond_the_unrolled_ones():
    """The fast path where it does not unroll: a fixed length of 0 or 4, a shared length of 4 joints, and
    pairs sharing a named length; a second array of the shared name with another length is refused by both
    paths (the fast path must not pass what the slow one refuses)."""
    mt = MessageType("Long", 1, "", (Field("z", "float[]", "", "", length=0), Field("four", "int[]", "", "", length=4),
                                     Field("a", "float[]", "", "", length="joints"),
                                     Field("b", "float[]", "", "", length="joints"),
                                     Field("w", "float[]", "", "", length="walls"),
                                     Field("p", "float[][2]", "", "", length="walls")))
    ok = {**HEADER, "type": "Long", "version": 1, "z": [], "four": [1, 2, 3, 4], "a": [0.0] * 4, "b": [1.0] * 4,
          "w": [0.5], "p": [[0.0, 1.0]]}
    assert mt._fast(ok) and mt.validate(copy.deepcopy(ok)) == ok
    for key, value in (("four", [1, 2, 3]), ("b", [1.0] * 5), ("p", [[0.0, 1.0]] * 2)):
        bad = {**ok, key: value}
        assert not mt._fast(bad), key
        with pytest.raises(MessageError) as info:
            mt.validate(bad)
        assert info.value.key == key
