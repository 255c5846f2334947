"""The CAN codec: every frame kind through the DBC, scaling, clipping, counters, bad frames,
DBCs adapted by a lab (other IDs, scales, sizes) and incomplete DBCs, bus load by hand."""

from __future__ import annotations

import re

import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from passive_haptics.can import (
    DEFAULT_DBC,
    BoardState,
    BrakeFault,
    Decoded,
    DeviceCodec,
    FrameError,
    can_frame_bits,
    counter_ok,
    next_counter,
)

J = 8  # the packaged DBC defines 8 joints


@pytest.fixture(scope="module")
def codec8():
    return DeviceCodec(joints=J)


@pytest.fixture(scope="module")
def codec():
    return DeviceCodec()


def dbc_text() -> str:
    with open(DEFAULT_DBC) as fh:
        return fh.read()


def write_dbc(tmp_path, text: str, name: str = "lab.dbc") -> str:
    path = tmp_path / name
    path.write_text(text)
    return str(path)


def drop_message(text: str, frame_id: int) -> str:
    """The DBC without message frame_id (its BO_ block and every line naming it)."""
    text = re.sub(rf"BO_ {frame_id} \w+:.*?\n\n", "", text, flags=re.S)
    return "\n".join(line for line in text.splitlines() if f" {frame_id} " not in line) + "\n"


# -- counters --------------------------------------------------------------
def test_counter_helpers_wrap_at_16():
    assert [next_counter(c) for c in (0, 1, 14, 15)] == [1, 2, 15, 0]
    assert counter_ok(None, 7)
    assert counter_ok(15, 0) and counter_ok(3, 4)
    assert not counter_ok(3, 3) and not counter_ok(3, 5) and not counter_ok(15, 1)


# -- round trips -----------------------------------------------------------
def test_every_frame_of_every_joint_brake_and_board_round_trips(codec8):
    seen_ids = set()
    for i in range(J):
        for msg, kind, values in (
            (codec8.encoder_frame(i, -100_000 + 7 * i, counter=i, status=i % 3), "encoder",
             {"counts": -100_000 + 7 * i, "status": i % 3}),
            (codec8.torque_frame(i, 0.25 * i - 1.0, counter=i + 1, status=0), "torque",
             {"tau_h": 0.25 * i - 1.0, "status": 0}),
            (codec8.brake_command_frame(i, 0.1 * i, enable=bool(i % 2), counter=i + 2), "brake_command",
             {"current": 0.1 * i, "enable": bool(i % 2)}),
            (codec8.brake_status_frame(i, 0.05 * i, fault=int(BrakeFault.OVERTEMPERATURE) if i == 3 else 0,
                                       counter=i + 3), "brake_status",
             {"current": 0.05 * i, "fault": 2 if i == 3 else 0}),
        ):
            assert not msg.is_extended_id and not msg.is_remote_frame
            d = codec8.decode(msg)
            assert isinstance(d, Decoded)
            assert (d.kind, d.index) == (kind, i)
            assert d.values.keys() == values.keys()
            for k, v in values.items():
                assert d.values[k] == pytest.approx(v, abs=1e-9), (kind, i, k)
            seen_ids.add(msg.arbitration_id)
    for b in (0, 1, 2):
        msg = codec8.heartbeat_frame(b, BoardState.OPERATIONAL, counter=b)
        d = codec8.decode(msg)
        assert (d.kind, d.index, d.values, d.counter) == ("heartbeat", b, {"state": 1}, b)
        seen_ids.add(msg.arbitration_id)
    assert len(seen_ids) == 4 * J + 3


def test_ids_dlc_and_wire_layout_follow_the_frame_table(codec8):
    assert codec8.ids("encoder") == [0x100 + i for i in range(J)]
    assert codec8.ids("torque") == [0x110 + i for i in range(J)]
    assert codec8.ids("brake_command") == [0x200 + i for i in range(J)]
    assert codec8.ids("brake_status") == [0x210 + i for i in range(J)]
    assert codec8.ids("heartbeat") == [0x700, 0x701, 0x702]
    with pytest.raises(ValueError, match="kind"):
        codec8.ids("nope")
    # little-endian layouts
    enc = codec8.encoder_frame(1, -2, counter=5, status=3)
    assert (enc.arbitration_id, enc.dlc, bytes(enc.data)) == (0x101, 8, bytes([0xFE, 0xFF, 0xFF, 0xFF, 3, 5, 0, 0]))
    tq = codec8.torque_frame(0, -1.0, counter=2)
    assert (tq.dlc, bytes(tq.data)) == (4, (-1000).to_bytes(2, "little", signed=True) + bytes([0, 2]))
    cmd = codec8.brake_command_frame(7, 1.5, True, counter=9)
    assert (cmd.arbitration_id, bytes(cmd.data)) == (0x207, (1500).to_bytes(2, "little") + bytes([1, 9]))
    st_ = codec8.brake_status_frame(2, 2.0, int(BrakeFault.OVERCURRENT | BrakeFault.COMMAND_TIMEOUT), counter=1)
    assert bytes(st_.data) == (2000).to_bytes(2, "little") + bytes([0x05, 1])
    hb = codec8.heartbeat_frame(1, BoardState.FAULT, counter=15)
    assert (hb.arbitration_id, hb.dlc, bytes(hb.data)) == (0x701, 2, bytes([2, 15]))


def test_scaling_rounds_to_the_lsb_and_clipping_holds_the_range(codec):
    d = codec.decode(codec.torque_frame(0, 1.23449, counter=0))
    assert d.values["tau_h"] == pytest.approx(1.234)
    assert codec.decode(codec.torque_frame(0, 40.0, 0)).values["tau_h"] == pytest.approx(32.767)
    assert codec.decode(codec.torque_frame(1, -40.0, 0)).values["tau_h"] == pytest.approx(-32.767)
    assert codec.signal_range("torque", 0, "tau_h") == pytest.approx((-32.767, 32.767))
    assert codec.decode(codec.brake_command_frame(0, 100.0, True, 0)).values["current"] == pytest.approx(65.535)
    assert codec.decode(codec.brake_command_frame(0, -3.0, True, 0)).values["current"] == 0.0
    assert codec.decode(codec.brake_status_frame(1, -0.01, 0, 0)).values["current"] == 0.0
    assert codec.decode(codec.brake_status_frame(1, 70.0, 0, 0)).values["current"] == pytest.approx(65.535)
    # counts wrap at the signal width, as the hardware counter does
    assert codec.decode(codec.encoder_frame(0, 2**31, 0)).values["counts"] == -(2**31)
    assert codec.decode(codec.encoder_frame(0, -(2**31) - 1, 0)).values["counts"] == 2**31 - 1
    # bit fields do not clip: out of range is an error naming the signal
    with pytest.raises(ValueError, match="status"):
        codec.encoder_frame(0, 0, 0, status=256)
    with pytest.raises(ValueError, match="fault"):
        codec.brake_status_frame(0, 0.0, fault=-1, counter=0)
    with pytest.raises(ValueError, match="brake_command index 2"):
        codec.brake_command_frame(2, 0.0, False, 0)


def test_counters_wrap_at_16_in_every_frame(codec):
    frames = [codec.encoder_frame(0, 0, counter=16), codec.torque_frame(0, 0.0, counter=31),
              codec.brake_command_frame(1, 0.0, False, counter=47), codec.brake_status_frame(1, 0.0, 0, counter=16),
              codec.heartbeat_frame(0, 0, counter=17)]
    assert [codec.decode(m).counter for m in frames] == [0, 15, 15, 0, 1]
    prev = None
    for k in range(40):
        d = codec.decode(codec.encoder_frame(1, k, counter=k))
        assert counter_ok(prev, d.counter)
        prev = d.counter


@settings(max_examples=200, deadline=None)
@given(tau=st.floats(-32.767, 32.767), amps=st.floats(0.0, 65.535), counts=st.integers(-(2**31), 2**31 - 1))
def test_in_range_values_round_trip_within_half_an_lsb(codec, tau, amps, counts):  # one codec: each parses the DBC
    assert codec.decode(codec.torque_frame(1, tau, 0)).values["tau_h"] == pytest.approx(tau, abs=0.0005 + 1e-12)
    assert codec.decode(codec.brake_command_frame(0, amps, True, 0)).values["current"] == pytest.approx(
        amps, abs=0.0005 + 1e-12)
    assert codec.decode(codec.encoder_frame(0, counts, 0)).values["counts"] == counts


# -- decode: unknown and bad frames ----------------------------------------
def test_unknown_ids_decode_as_none(codec):
    assert codec.decode(can.Message(arbitration_id=0x123, is_extended_id=False, data=bytes(8))) is None
    assert codec.decode(can.Message(arbitration_id=0x18FF0001, is_extended_id=True, data=bytes(8))) is None
    # a joint the DBC has but the frame set (joints=2) does not
    assert codec.decode(DeviceCodec(joints=J).encoder_frame(5, 1, 0)) is None


@pytest.mark.parametrize("msg, reason", [
    (can.Message(arbitration_id=0x100, is_extended_id=False, data=bytes(4)), "wrong_dlc"),
    (can.Message(arbitration_id=0x110, is_extended_id=False, data=bytes(8)), "wrong_dlc"),
    (can.Message(arbitration_id=0x700, is_extended_id=False, data=bytes(0)), "wrong_dlc"),
    (can.Message(arbitration_id=0x200, is_extended_id=False, dlc=4, data=bytes(3)), "wrong_dlc"),
    (can.Message(is_error_frame=True, arbitration_id=0x20000080, data=bytes(8)), "error_frame"),
    (can.Message(arbitration_id=0x100, is_extended_id=False, is_remote_frame=True, dlc=8), "remote_frame"),
    (can.Message(arbitration_id=0x100, is_extended_id=True, data=bytes(8)), "extended_id"),
    (can.Message(arbitration_id=0x110, is_extended_id=False, is_fd=True, data=bytes(4)), "fd_frame"),
])
def test_bad_frames_raise_frame_error_with_a_reason(codec, msg, reason):
    with pytest.raises(FrameError) as info:
        codec.decode(msg)
    assert info.value.reason == reason
    assert str(info.value)  # readable
    assert isinstance(info.value, ValueError)


def test_decoded_carries_the_message_timestamp(codec):
    msg = codec.torque_frame(1, 0.5, counter=4)
    msg.timestamp = 1_700_000_000.125
    d = codec.decode(msg)
    assert d.timestamp == 1_700_000_000.125 and d.counter == 4


# -- a lab's DBC -----------------------------------------------------------
def test_other_ids_scaling_and_sizes_come_from_the_dbc(tmp_path):
    text = dbc_text()
    # ENCODER_0 moved to 0x300
    text = re.sub(r"(BO_|CM_ BO_|CM_ SG_|VAL_|BA_ \"\w+\" BO_) 256\b", r"\1 768", text)
    # torque: 32-bit signal at 0.1 mN.m in an 8-byte frame, +-1000 N.m
    def torque32(m: re.Match) -> str:
        return (m.group(1) + "8" + m.group(2)
                .replace("tau_h : 0|16@1- (0.001,0) [-32.767|32.767]", "tau_h : 0|32@1- (0.0001,0) [-1000|1000]")
                .replace("status : 16|8", "status : 32|8").replace("counter : 24|4", "counter : 40|4"))
    text = re.sub(r"(BO_ \d+ TORQUE_\d+: )4(.*?\n\n)", torque32, text, flags=re.S)
    # brake current in 10 mA steps, 0..5 A
    text = text.replace('current : 0|16@1+ (0.001,0) [0|65.535] "A" BRAKE_BOARD',
                        'current : 0|16@1+ (0.01,0) [0|5] "A" BRAKE_BOARD')
    codec = DeviceCodec(write_dbc(tmp_path, text), joints=2)

    enc = codec.encoder_frame(0, 42, counter=3)
    assert enc.arbitration_id == 0x300 and codec.ids("encoder") == [0x300, 0x101]
    assert codec.decode(enc).values["counts"] == 42
    assert codec.decode(can.Message(arbitration_id=0x100, is_extended_id=False, data=bytes(8))) is None

    tq = codec.torque_frame(1, 123.4567, counter=7, status=1)
    assert tq.dlc == 8 and bytes(tq.data[:4]) == (1234567).to_bytes(4, "little", signed=True)
    d = codec.decode(tq)
    assert d.values == {"tau_h": pytest.approx(123.4567), "status": 1} and d.counter == 7
    assert codec.decode(codec.torque_frame(0, 5000.0, 0)).values["tau_h"] == pytest.approx(1000.0)
    with pytest.raises(FrameError) as info:  # the old 4-byte torque frame is now the wrong length
        codec.decode(DeviceCodec().torque_frame(0, 1.0, 0))
    assert info.value.reason == "wrong_dlc"

    cmd = codec.brake_command_frame(0, 1.234, True, counter=0)
    assert bytes(cmd.data[:2]) == (123).to_bytes(2, "little")
    assert codec.decode(codec.brake_command_frame(0, 9.0, True, 0)).values["current"] == pytest.approx(5.0)
    # the bus load follows the new DLC: torque frames are now 135 bits
    assert codec.bus_load(1000) == pytest.approx(DeviceCodec().bus_load(1000) + 2 * (135 - 95) * 1000 / 1e6)


def test_extended_ids_and_big_endian_signals_from_the_dbc(tmp_path):
    text = re.sub(r"(BO_|CM_ BO_|CM_ SG_|VAL_|BA_ \"\w+\" BO_) 256\b", r"\1 %d" % (0x18FF0100 | 0x80000000),
                  dbc_text())
    text = text.replace("tau_h : 0|16@1- (0.001,0)", "tau_h : 7|16@0- (0.001,0)")  # Motorola byte order
    codec = DeviceCodec(write_dbc(tmp_path, text))
    enc = codec.encoder_frame(0, 77, counter=3)
    assert enc.is_extended_id and enc.arbitration_id == 0x18FF0100
    assert codec.decode(enc).values["counts"] == 77
    assert codec.frame_bits(enc) == 160
    with pytest.raises(FrameError) as info:
        codec.decode(can.Message(arbitration_id=0x18FF0100, is_extended_id=False, data=bytes(8)))
    assert info.value.reason == "standard_id"
    tq = codec.torque_frame(0, -1.0, counter=1)
    assert bytes(tq.data[:2]) == (-1000).to_bytes(2, "big", signed=True)
    assert codec.decode(tq).values["tau_h"] == pytest.approx(-1.0)
    assert codec.filters("encoder")[0] == {"can_id": 0x18FF0100, "can_mask": 0x1FFFFFFF, "extended": True}


def test_a_signal_the_lab_adds_is_sent_and_decoded(tmp_path):
    text = dbc_text().replace(
        ' SG_ counter : 40|4@1+ (1,0) [0|15] "" HOST\n\nBO_ 257',
        ' SG_ counter : 40|4@1+ (1,0) [0|15] "" HOST\n SG_ temperature : 48|8@1+ (1,-40) [-40|215] "degC" HOST\n\nBO_ 257')
    codec = DeviceCodec(write_dbc(tmp_path, text))
    d = codec.decode(codec.encoder_frame(0, 5, 1))
    assert d.values == {"counts": 5, "status": 0, "temperature": -40}


def test_a_dbc_missing_a_joints_message_names_it(tmp_path):
    path = write_dbc(tmp_path, drop_message(dbc_text(), 0x211))  # BRAKE_STATUS_1
    with pytest.raises(ValueError, match=r"BRAKE_STATUS_1.*brake 1"):
        DeviceCodec(path, joints=2)
    assert DeviceCodec(path, joints=1).ids("brake_status") == [0x210]
    with pytest.raises(ValueError, match=r"ENCODER_8.*joint 8"):
        DeviceCodec(joints=9)
    no_hb = write_dbc(tmp_path, drop_message(dbc_text(), 0x702), "nohb.dbc")
    with pytest.raises(ValueError, match=r"HEARTBEAT_2.*board 2"):
        DeviceCodec(no_hb, joints=1)


def test_a_dbc_missing_a_signal_or_unreadable_names_it(tmp_path):
    text = dbc_text().replace(' SG_ counter : 40|4@1+ (1,0) [0|15] "" HOST\n\nBO_ 258', '\nBO_ 258')
    text = "\n".join(line for line in text.splitlines() if not line.startswith("CM_ SG_ 257 counter"))
    with pytest.raises(ValueError, match=r"ENCODER_1.*counter"):
        DeviceCodec(write_dbc(tmp_path, text), joints=2)
    with pytest.raises(ValueError, match="cannot"):
        DeviceCodec(write_dbc(tmp_path, "this is not a DBC\n", "bad.dbc"))
    with pytest.raises(ValueError, match="nowhere.dbc"):
        DeviceCodec(str(tmp_path / "nowhere.dbc"))


# -- bits on the wire and bus load -----------------------------------------
def test_frame_bits_with_worst_case_stuffing(codec):
    # 34 + 8n + 13 + floor((34 + 8n - 1) / 4), standard ID
    assert codec.frame_bits(codec.encoder_frame(0, 0, 0)) == 34 + 64 + 13 + 24 == 135
    assert codec.frame_bits(codec.torque_frame(0, 0.0, 0)) == 34 + 32 + 13 + 16 == 95
    assert codec.frame_bits(codec.heartbeat_frame(0, 0, 0)) == 34 + 16 + 13 + 12 == 75
    assert codec.frame_bits(can.Message(arbitration_id=1, is_extended_id=True, data=bytes(8))) == 54 + 64 + 13 + 29
    assert codec.frame_bits(can.Message(arbitration_id=1, is_extended_id=False, is_remote_frame=True, dlc=8)) == 55
    assert can_frame_bits(0) == 34 + 13 + 8
    with pytest.raises(ValueError):
        codec.frame_bits(can.Message(is_error_frame=True))


def test_bus_load_at_1_khz_for_two_joints_by_hand(codec):
    # encoder (135 bit) + torque (95) per joint and brake command (95) per brake at 1 kHz,
    # brake status (95) at 100 Hz per brake, three heartbeats (75) at 10 Hz
    bits_per_s = 2 * 135 * 1000 + 2 * 95 * 1000 + 2 * 95 * 1000 + 2 * 95 * 100 + 3 * 75 * 10
    assert bits_per_s == 671_250
    assert codec.bus_load(1000.0) == pytest.approx(0.67125)
    assert codec.bus_load(1000.0, bitrate=500_000) == pytest.approx(2 * 0.67125)
    assert codec.bus_load(500.0) == pytest.approx((bits_per_s - (135 + 95 + 95) * 2 * 500) / 1e6)
    assert codec.bus_load(1000.0, frames={"heartbeat": 0.0}) == pytest.approx((bits_per_s - 2250) / 1e6)
    assert codec.bus_load(1000.0, frames={"BRAKE_STATUS_0": 1000.0}) == pytest.approx((bits_per_s + 95 * 900) / 1e6)
    rates = codec.frame_rates(1000.0)
    assert rates["ENCODER_1"] == 1000.0 and rates["BRAKE_STATUS_1"] == 100.0 and rates["HEARTBEAT_2"] == 10.0
    with pytest.raises(ValueError, match="NOPE"):
        codec.bus_load(1000.0, frames={"NOPE": 1.0})


# -- the DBC for the standard tools: value tables and send types -----------
def test_cantools_decodes_fault_and_status_bits_to_names(codec):
    import subprocess
    import sys

    import cantools

    from passive_haptics.can import EncoderStatus, TorqueStatus

    db = cantools.database.load_file(DEFAULT_DBC)
    fault = BrakeFault.COMMAND_TIMEOUT | BrakeFault.BAD_COUNTER
    msg = codec.brake_status_frame(0, 2.0, int(fault), counter=3)
    decoded = db.decode_message(msg.arbitration_id, msg.data)
    assert str(decoded["fault"]) == "COMMAND_TIMEOUT|BAD_COUNTER" and decoded["fault"].value == int(fault)
    assert codec.decode(msg).values["fault"] == int(fault)  # the codec still reads the number
    assert str(db.decode_message(0x210, codec.brake_status_frame(0, 0.0, 0, 0).data)["fault"]) == "OK"
    # every combination of every flag field has its name, and it is the codec's
    for name, signal, flags in (("ENCODER_0", "status", EncoderStatus), ("TORQUE_1", "status", TorqueStatus),
                                ("BRAKE_STATUS_7", "fault", BrakeFault)):
        choices = db.get_message_by_name(name).get_signal_by_name(signal).choices
        assert len(choices) == 1 << len(flags)
        for value, text in choices.items():
            assert text == ("|".join(m.name for m in flags if value & m) or "OK")
    hb = db.decode_message(0x701, codec.heartbeat_frame(1, BoardState.FAULT, 0).data)
    assert str(hb["state"]) == "FAULT"
    assert str(db.decode_message(0x200, codec.brake_command_frame(0, 1.0, True, 0).data)["enable"]) == "DRIVE"
    # the command-line tool prints the names (candump format on stdin)
    line = f"  vcan0  {msg.arbitration_id:03X}   [4]  {' '.join(f'{b:02X}' for b in msg.data)}\n"
    r = subprocess.run([sys.executable, "-m", "cantools", "decode", "--single-line", DEFAULT_DBC], input=line,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert "BRAKE_STATUS_0(current: 2.0 A, fault: COMMAND_TIMEOUT|BAD_COUNTER, counter: 3)" in r.stdout


def test_every_frame_has_a_send_type():
    import cantools

    db = cantools.database.load_file(DEFAULT_DBC)
    send = {m.name: m.send_type for m in db.messages}
    assert {send[f"ENCODER_{i}"] for i in range(J)} == {"Cyclic"} == {send[f"TORQUE_{i}"] for i in range(J)}
    assert {send[f"BRAKE_CMD_{i}"] for i in range(J)} == {"Spontaneous"}  # one per command the brake node computes
    assert {send[f"BRAKE_STATUS_{i}"] for i in range(J)} == {"CyclicAndSpontaneous"}  # 100 Hz and on a fault change
    assert {send[f"HEARTBEAT_{b}"] for b in range(3)} == {"Cyclic"}
