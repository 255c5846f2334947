"""The report's loop figures from a real MCAP log with known stamps: the values, not only that they exist."""

import pytest

from passive_haptics.messages import BrakeDrive, JointState
from passive_haptics.records.mcaplog import LogWriter
from passive_haptics.records.report import run_summary

T0 = 1_000_000_000
PERIOD_NS = 1_000_000
LATENCY_US = [100, 200, 300, 400, 500, 600, 700, 800, 900, 1000]  # sensing to brake of state k


def write_log(path):
    with LogWriter(path) as w:
        for k, lat in enumerate(LATENCY_US):
            stamp = T0 + k * PERIOD_NS
            js = JointState.make(q_rad=[0.1, 0.2], qdot_rad_s=[0.0, 0.0], tau_h_N_m=[0.0, 0.0], valid=[True, True])
            w.write("joint_state", js | {"stamp_ns": stamp, "seq": k, "source_stamp_ns": stamp}, stamp)
            if k == 4:
                continue  # state 4 is never answered (a newer one was acted on)
            drive = BrakeDrive.make(current_A=[0.0, 0.0], enable=[True, True])
            w.write("brake_drive", drive | {"stamp_ns": stamp + lat * 1000, "seq": k, "source_stamp_ns": stamp},
                    stamp + lat * 1000)
        # a drive answering no logged state (a state before the log began): not a sensing-to-brake sample
        drive = BrakeDrive.make(current_A=[0.0, 0.0], enable=[True, True])
        w.write("brake_drive", drive | {"stamp_ns": T0 + 20 * PERIOD_NS, "seq": 99, "source_stamp_ns": T0 - 7},
                T0 + 20 * PERIOD_NS)


def test_sensing_to_brake_is_the_drives_stamp_minus_its_states(tmp_path):
    write_log(str(tmp_path / "log.mcap"))
    s = run_summary(str(tmp_path))
    answered = [lat for k, lat in enumerate(LATENCY_US) if k != 4]
    stb = s["sensing_to_brake"]
    assert stb["n"] == 9
    assert stb["p50_us"] == pytest.approx(600.0) and stb["max_us"] == pytest.approx(1000.0)
    assert stb["mean_us"] == pytest.approx(sum(answered) / 9)
    assert stb["p99_us"] == pytest.approx(992.0)  # numpy's linear interpolation between 900 and 1000 µs
    assert s["ticks"] == 10 and s["loop_period"]["p50_us"] == pytest.approx(1000.0)
    assert s["loop_period"]["std_us"] == pytest.approx(0.0)
    assert s["superseded_states"] == 1  # state 4: not answered, and an answered one came after it
