"""phd log diff: two logs aligned per topic (by source sample or seq) and compared field by field, header stamps aside."""

import json
import math

import pytest

from passive_haptics.cli import main as phd_main
from passive_haptics.messages import JointState, WallContact
from passive_haptics.records.compare import compare_logs
from passive_haptics.records.mcaplog import LogWriter


def joint_state(q):
    return JointState.make(q_rad=[q, 0.5], qdot_rad_s=[0.0, 0.0], tau_h_N_m=[0.0, 0.0], valid=[True, True])


def contact(pen):
    return WallContact.make(endpoint_m=[0.0, 0.4], in_contact=pen > 0, wall_id="wall", penetration_m=pen,
                            normal=[0.0, -1.0], closest_point_m=[0.0, 0.45], force_desired_N=[0.0, -2000.0 * pen])


def write_log(path, qs, stamp0=1_000, pens=None, skip_contact=()):
    """joint_states (roots) and, with ``pens``, a wall_contact computed from each (source stamp = its state's),
    but for the states of ``skip_contact``."""
    with LogWriter(str(path)) as w:
        n_contacts = 0  # the wall node's seq: it counts what it published
        for i, q in enumerate(qs):
            t = stamp0 + 1000 * i
            msg = joint_state(q)
            msg.update(stamp_ns=t, seq=i, source_stamp_ns=t)
            w.write("joint_state", msg, log_time_ns=t)
            if pens is not None and i not in skip_contact:
                wc = contact(pens[i])
                wc.update(stamp_ns=t + 300, seq=n_contacts, source_stamp_ns=t)
                n_contacts += 1
                w.write("wall_contact", wc, log_time_ns=t + 300)


def test_stamps_aside_two_logs_are_identical(tmp_path, capsys):
    write_log(tmp_path / "a.mcap", [0.1, 0.2, 0.3], stamp0=1_000, pens=[0.0, 0.001, 0.002])
    write_log(tmp_path / "b.mcap", [0.1, 0.2, 0.3], stamp0=9_999_000, pens=[0.0, 0.001, 0.002])  # another run: other stamps
    for align in ("source", "seq"):
        ds = compare_logs(str(tmp_path / "a.mcap"), str(tmp_path / "b.mcap"), ["joint_state", "wall_contact"], align=align)
        assert all(d.identical and d.equal == d.matched == 3 and not d.fields for d in ds)
    code = phd_main(["log", "diff", str(tmp_path / "a.mcap"), str(tmp_path / "b.mcap"), "--topics", "joint_state",
                     "wall_contact", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0 and out["identical"] and [t["identical"] for t in out["topics"]] == [True, True]


def test_the_first_difference_is_named_with_its_size(tmp_path, capsys):
    write_log(tmp_path / "a.mcap", [0.1, 0.2, 0.3, 0.4])
    write_log(tmp_path / "b.mcap", [0.1, 0.2, 0.35, 0.41])
    (d,) = compare_logs(str(tmp_path / "a.mcap"), str(tmp_path / "b.mcap"), ["joint_state"])
    assert not d.identical and (d.first_index, d.first_field, d.equal, d.matched) == (2, "q_rad", 2, 4)
    assert d.first_a == [0.3, 0.5] and d.first_b == [0.35, 0.5]
    (f,) = d.fields
    assert (f.field, f.matched, f.differing, f.first_index) == ("q_rad", 4, 2, 2)
    assert f.max_abs == pytest.approx(0.05)
    # RMS over every element of every pair: (0.05² + 0.01²) over 8 elements
    assert f.rms == pytest.approx(math.sqrt((0.05 ** 2 + 0.01 ** 2) / 8))
    code = phd_main(["log", "diff", str(tmp_path / "a.mcap"), str(tmp_path / "b.mcap"), "--topics", "joint_state", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 1 and not out["identical"]
    (t,) = out["topics"]
    assert t["first_field"] == "q_rad" and t["identical"] is False and t["fields"][0]["differing"] == 2


def test_a_shorter_log_differs(tmp_path):
    write_log(tmp_path / "a.mcap", [0.1, 0.2, 0.3])
    write_log(tmp_path / "b.mcap", [0.1, 0.2])
    (d,) = compare_logs(str(tmp_path / "a.mcap"), str(tmp_path / "b.mcap"), ["joint_state"])
    assert not d.identical and (d.count_a, d.count_b, d.first_index, d.first_field) == (3, 2, 2, None)
    assert (d.matched, d.unmatched_a, d.unmatched_b) == (2, 1, 0)


def test_source_alignment_lines_a_topic_up_again_after_a_missing_message(tmp_path):
    """B's wall node skipped state 1: by source sample the contacts of states 2 and 3 still pair with A's; by
    seq every later contact is compared with the wrong one."""
    pens = [0.0, 0.001, 0.002, 0.003]
    write_log(tmp_path / "a.mcap", [0.1, 0.2, 0.3, 0.4], pens=pens)
    write_log(tmp_path / "b.mcap", [0.1, 0.2, 0.3, 0.4], pens=pens, stamp0=77_000, skip_contact={1})
    by_source = compare_logs(str(tmp_path / "a.mcap"), str(tmp_path / "b.mcap"), ["wall_contact"])[0]
    assert (by_source.matched, by_source.unmatched_a, by_source.unmatched_b) == (3, 1, 0)
    assert not by_source.identical and [f.field for f in by_source.fields] == ["seq"]  # the data pairs up; B counted one less
    by_seq = compare_logs(str(tmp_path / "a.mcap"), str(tmp_path / "b.mcap"), ["wall_contact"], align="seq")[0]
    assert by_seq.equal == 1 and {f.field for f in by_seq.fields} == {"penetration_m", "force_desired_N"}


def test_a_changed_value_is_found_in_its_topic_and_field_only(tmp_path, capsys):
    write_log(tmp_path / "a.mcap", [0.1, 0.2, 0.3], pens=[0.0, 0.001, 0.002])
    write_log(tmp_path / "b.mcap", [0.1, 0.2, 0.3], pens=[0.0, 0.001, 0.004])
    js, wc = compare_logs(str(tmp_path / "a.mcap"), str(tmp_path / "b.mcap"), ["joint_state", "wall_contact"])
    assert js.identical and not wc.identical
    assert [f.field for f in wc.fields] == ["force_desired_N", "penetration_m"]
    assert wc.fields[1].max_abs == pytest.approx(0.002) and wc.fields[1].first_index == 2
    png = tmp_path / "d.png"
    code = phd_main(["log", "diff", str(tmp_path / "a.mcap"), str(tmp_path / "b.mcap"), "--topics", "joint_state,wall_contact",
                     "--plot", str(png), "--no-merits"])
    text = capsys.readouterr().out
    assert code == 1 and "penetration_m" in text and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_bad_diff_arguments_are_named(tmp_path, capsys):
    write_log(tmp_path / "a.mcap", [0.1])
    assert phd_main(["log", "diff", str(tmp_path / "a.mcap"), str(tmp_path / "nope.mcap")]) == 2
    assert "nope.mcap" in capsys.readouterr().err
    assert phd_main(["log", "diff", str(tmp_path / "a.mcap"), str(tmp_path / "a.mcap"), "--topics", "brake_drive"]) == 2
    assert "--topics brake_drive" in capsys.readouterr().err
    assert phd_main(["log", "diff", str(tmp_path / "a.mcap"), str(tmp_path / "a.mcap"), "--plot", str(tmp_path / "x.svg")]) == 2
