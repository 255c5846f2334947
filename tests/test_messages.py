"""Message schemas: round trips, and every kind of bad input rejected with a clear error."""

import math
import os

import msgpack
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from passive_haptics import messages as m
from passive_haptics.environment import scene_fields
from passive_haptics.errors import KeyedError
from passive_haptics.messages.doc import render_markdown
from graphutil import REPO


def stamped(msg: dict) -> dict:
    msg.update(stamp_ns=10, seq=0, source_stamp_ns=5)
    return msg


def joint_state(n=2, **over):
    fields = dict(q_rad=[0.1] * n, qdot_rad_s=[0.0] * n, tau_h_N_m=[0.0] * n, valid=[True] * n)
    fields.update(over)
    return stamped(m.JointState.make(**fields))


SAMPLES = {
    "JointState": lambda: joint_state(),
    "WallContact": lambda: stamped(m.WallContact.make(endpoint_m=[0.1, 0.2], in_contact=True, wall_id="w0", penetration_m=0.001,
                                                       normal=[0.0, 1.0], closest_point_m=[0.1, 0.201], force_desired_N=[0.0, 2.0])),
    "Scene": lambda: stamped(m.Scene.make(scene_version=1, **scene_fields({"walls": []}), t_s=0.0, moving=False,
                                          update_period_s=0.01)),
    "BrakeCommand": lambda: stamped(m.BrakeCommand.make(torque_N_m=[-0.1, 0.0], mode=[1, 3], displayable=False)),
    "BrakeDrive": lambda: stamped(m.BrakeDrive.make(current_A=[0.1, 0.0], enable=[True, False])),
    "BrakeStatus": lambda: stamped(m.BrakeStatus.make(current_A=[0.1, 0.0], fault=[0, 0], watchdog="ok", released=False, command_age_s=0.001)),
    "BrakeMeasurement": lambda: stamped(m.BrakeMeasurement.make(current_A=[0.1, 0.0], fault=[0, 0x20])),
    "PlannerDiagnostics": lambda: stamped(m.PlannerDiagnostics.make(
        reference_labels=["A", "B"], reference_forces_N=[[1.0, 0.0], [0.0, 1.0]], cone_edges_N=[[1.0, 0.0]],
        force_desired_N=[0.0, 1.0], force_displayed_N=[0.0, 1.0], angle_error_rad=0.0, displayable=True, guidance_possible=True)),
    "DeviceTruth": lambda: stamped(m.DeviceTruth.make(
        sim_time_s=0.1, q_rad=[0.1, 0.2], qdot_rad_s=[0.0, 0.1], brake_torque_N_m=[0.0, -0.1], brake_capacity_N_m=[0.0, 0.2],
        tau_h_N_m=[0.0, 0.1], endpoint_m=[0.1, 0.2], hand_force_N=[1.0, 0.0], hand_target_m=[0.2, 0.2])),
    "NodeStatus": lambda: stamped(m.NodeStatus.make(node="n", state="running", pid=1, uptime_s=1.0, counters={"received": 1}, rates_hz={"t": 1.0})),
    "Event": lambda: stamped(m.Event.make(name="experiment_start")),
    "CvtRatio": lambda: stamped(m.CvtRatio.make(cvt_ratio=2.0)),
}


def test_every_type_has_a_sample():
    assert set(SAMPLES) == set(m.REGISTRY)


@pytest.mark.parametrize("name", sorted(SAMPLES))
def test_round_trip(name):
    msg = SAMPLES[name]()
    out = m.decode(m.encode(msg), m.lookup(name))
    assert out == msg
    assert m.decode(m.encode(msg)) == msg  # by the type in the header


@given(st.lists(st.floats(allow_nan=False, allow_infinity=False, width=64), min_size=1, max_size=8))
@settings(max_examples=100, deadline=None)
def test_joint_state_round_trip_any_finite(values):
    n = len(values)
    msg = joint_state(n, q_rad=values, qdot_rad_s=values[::-1], tau_h_N_m=values)
    assert m.decode(m.encode(msg), m.JointState) == msg


def bad(msg_or_bytes, expected=m.JointState):
    data = msg_or_bytes if isinstance(msg_or_bytes, bytes) else msgpack.packb(msg_or_bytes)
    with pytest.raises(m.MessageError) as info:
        m.decode(data, expected)
    return str(info.value)


def test_garbage_bytes():
    assert "not a msgpack message" in bad(b"\xc1\xff\x00garbage")
    assert "expected a msgpack map" in bad(msgpack.packb([1, 2, 3]))


def test_wrong_type():
    assert "expected type JointState" in bad(SAMPLES["WallContact"]())


def test_missing_field():
    msg = joint_state()
    del msg["tau_h_N_m"]
    assert "missing field 'tau_h_N_m'" in bad(msg)


def test_missing_header():
    msg = joint_state()
    del msg["seq"]
    assert "'seq'" in bad(msg)


def test_wrong_length_between_joint_fields():
    err = bad(joint_state(q_rad=[0.1, 0.2, 0.3]))
    assert "JointState.qdot_rad_s" in err and "joints" in err


def test_wrong_fixed_length():
    msg = SAMPLES["WallContact"]()
    msg["normal"] = [0.0, 1.0, 0.0]
    assert "WallContact.normal: expected length 2, got 3" in bad(msg, m.WallContact)


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_non_finite_numbers(value):
    assert "JointState.q_rad" in bad(joint_state(q_rad=[0.1, value]))
    msg = SAMPLES["WallContact"]()
    msg["penetration_m"] = value
    assert "penetration_m" in bad(msg, m.WallContact)


def test_wrong_element_types():
    assert "q_rad" in bad(joint_state(q_rad=["a", 0.0]))
    assert "valid" in bad(joint_state(valid=[1, 0]))  # an int is not a bool
    assert "q_rad" in bad(joint_state(q_rad=[True, 0.0]))  # nor a bool a number


def test_version_mismatch():
    msg = joint_state()
    msg["version"] = 99
    assert "schema version 99" in bad(msg)


def test_defaults_filled_in():
    msg = SAMPLES["BrakeCommand"]()
    del msg["release_reason"]
    assert m.decode(m.encode(msg), m.BrakeCommand)["release_reason"] == ""


def test_unknown_field_rejected_when_making():
    with pytest.raises(m.MessageError, match="unknown field"):
        m.JointState.make(q=[0.0])


def test_docs_agree_with_definitions():
    with open(os.path.join(REPO, "docs", "messages.md")) as fh:
        assert fh.read() == render_markdown(), "docs/messages.md is stale: run 'phd msg doc -o docs/messages.md'"


@pytest.mark.parametrize("key", ["seq", "stamp_ns", "source_stamp_ns"])
@pytest.mark.parametrize("name", sorted(SAMPLES))
def test_negative_header_integers_rejected(name, key):
    msg = SAMPLES[name]()
    msg[key] = -1
    mtype = m.lookup(name)
    assert not mtype._fast(msg)  # the generated validator on the 1 kHz path rejects it too
    err = bad(msg, mtype)
    assert f"header field '{key}' must be an integer ≥ 0, got -1" in err
    with pytest.raises(m.MessageError, match=f"'{key}'"):
        m.decode(msgpack.packb(msg))  # by the type in the header


def test_header_integers_zero_and_large_accepted():
    for value in (0, 2**63 - 1):
        msg = joint_state()
        msg.update(stamp_ns=value, seq=value, source_stamp_ns=value)
        assert m.JointState._fast(msg)
        assert m.decode(m.encode(msg), m.JointState) == msg


def _error(msg_or_bytes, expected=m.JointState):
    data = msg_or_bytes if isinstance(msg_or_bytes, bytes) else msgpack.packb(msg_or_bytes)
    with pytest.raises(m.MessageError) as info:
        m.decode(data, expected)
    return info.value


def _without(field):
    msg = joint_state()
    del msg[field]
    return msg


@pytest.mark.parametrize("data, key, text", [
    (joint_state(q_rad=[0.1, math.nan]), "q_rad", "JointState.q_rad: expected array of finite numbers, bad element nan"),
    (joint_state(q_rad=[0.1, 0.2, 0.3]), "qdot_rad_s", "JointState.qdot_rad_s: expected length 3 (the message's 'joints'), got 2"),
    (_without("tau_h_N_m"), "tau_h_N_m", "JointState: missing field 'tau_h_N_m'"),
    (_without("seq"), "seq", "JointState: header field 'seq' missing or not an integer"),
    ({**joint_state(), "stamp_ns": -1}, "stamp_ns", "JointState: header field 'stamp_ns' must be an integer ≥ 0, got -1"),
    ({**joint_state(), "version": 99}, "version", "JointState: schema version 99, this build reads 1"),
    (SAMPLES["Event"](), "type", "expected type JointState, got 'Event'"),
    (msgpack.packb([1, 2]), "", "expected a msgpack map, got list"),
    (b"\xc1", "", "not a msgpack message (FormatError: "),
])
def test_errors_carry_the_field_as_data(data, key, text):
    """The wrong field is the error's key, and the text is the one users always saw."""
    err = _error(data)
    assert isinstance(err, KeyedError) and err.key == key
    assert str(err).startswith(text), str(err)


def test_errors_by_the_header_type_and_when_making():
    with pytest.raises(m.MessageError) as info:
        m.decode(msgpack.packb({"type": "Nothing"}))
    assert info.value.key == "type" and str(info.value).startswith("unknown message type 'Nothing'; known: ")
    with pytest.raises(m.MessageError) as info:
        m.JointState.make(q=[0.0], b=1)
    assert info.value.key == "b" and str(info.value) == "JointState: unknown field(s) ['b', 'q']"


def test_brake_modes_are_one_enum_with_the_wire_values():
    from passive_haptics import mechanism
    from passive_haptics.mechanism.modes import BrakeMode

    assert [(mode.value, mode.label) for mode in BrakeMode] == [(0, "free"), (1, "slip"), (2, "stick"), (3, "released")]
    assert (m.MODE_FREE, m.MODE_SLIP, m.MODE_STICK, m.MODE_RELEASED) == tuple(BrakeMode)
    assert (mechanism.FREE, mechanism.SLIP, mechanism.STICK, mechanism.RELEASED) == tuple(BrakeMode)
    assert m.MODE_NAMES == mechanism.MODE_NAMES == {0: "free", 1: "slip", 2: "stick", 3: "released"}
    # plain ints where messages are made: an int field takes exactly int, and the wire carries the code
    assert all(type(c) is int for c in (m.MODE_STICK, mechanism.STICK))
    msg = stamped(m.BrakeCommand.make(torque_N_m=[0.0, 0.0], mode=[m.MODE_STICK, m.MODE_RELEASED], displayable=True))
    assert msgpack.unpackb(m.encode(msg))["mode"] == [2, 3]
    assert "per brake: 0 free, 1 slip, 2 stick, 3 released" == m.BrakeCommand.fields[1].doc


def test_one_table_of_kinds():
    """Message fields and launch-file values / node parameters are described from the same table."""
    assert m.KINDS["float[]"] == m.KIND_TEXT["float[]"][0] == "array of finite numbers"
    assert set(m.KINDS) < set(m.KIND_TEXT)
    assert m.value_text(float) == "a number" and m.value_text(bool) == "true or false"
    assert m.value_text(list) == "a list" and m.value_text(list, float) == "a list of numbers"
    assert m.value_text(list, str) == "a list of strings" and m.value_text(list, dict) == "a list of tables"
