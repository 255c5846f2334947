"""phd log diff: two logs compared message for message, header stamps aside."""

import json

from passive_haptics.cli import main as phd_main
from passive_haptics.messages import JointState
from passive_haptics.records.compare import compare_logs
from passive_haptics.records.mcaplog import LogWriter


def write_log(path, qs, stamp0=1_000):
    with LogWriter(str(path)) as w:
        for i, q in enumerate(qs):
            msg = JointState.make(q_rad=[q, 0.5], qdot_rad_s=[0.0, 0.0], tau_h_N_m=[0.0, 0.0], valid=[True, True])
            msg.update(stamp_ns=stamp0 + 1000 * i, seq=i, source_stamp_ns=stamp0 + 1000 * i)
            w.write("joint_state", msg, log_time_ns=stamp0 + 1000 * i)


def test_stamps_aside_two_logs_are_identical(tmp_path):
    write_log(tmp_path / "a.mcap", [0.1, 0.2, 0.3], stamp0=1_000)
    write_log(tmp_path / "b.mcap", [0.1, 0.2, 0.3], stamp0=9_999_000)  # another run: other stamps
    (d,) = compare_logs(str(tmp_path / "a.mcap"), str(tmp_path / "b.mcap"), ["joint_state"])
    assert d.identical and d.equal == 3
    assert phd_main(["log", "diff", str(tmp_path / "a.mcap"), str(tmp_path / "b.mcap"), "--topics", "joint_state"]) == 0


def test_the_first_difference_is_named(tmp_path, capsys):
    write_log(tmp_path / "a.mcap", [0.1, 0.2, 0.3, 0.4])
    write_log(tmp_path / "b.mcap", [0.1, 0.2, 0.35, 0.4])
    (d,) = compare_logs(str(tmp_path / "a.mcap"), str(tmp_path / "b.mcap"), ["joint_state"])
    assert not d.identical and (d.first_index, d.first_field, d.equal) == (2, "q_rad", 3)
    assert d.first_a == [0.3, 0.5] and d.first_b == [0.35, 0.5]
    code = phd_main(["log", "diff", str(tmp_path / "a.mcap"), str(tmp_path / "b.mcap"), "--topics", "joint_state", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 1 and out[0]["first_field"] == "q_rad" and out[0]["identical"] is False


def test_a_shorter_log_differs(tmp_path):
    write_log(tmp_path / "a.mcap", [0.1, 0.2, 0.3])
    write_log(tmp_path / "b.mcap", [0.1, 0.2])
    (d,) = compare_logs(str(tmp_path / "a.mcap"), str(tmp_path / "b.mcap"), ["joint_state"])
    assert not d.identical and (d.count_a, d.count_b, d.first_index, d.first_field) == (3, 2, 2, None)
