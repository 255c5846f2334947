"""Bad inputs off the control path end cleanly: launch files rejected before anything starts, reports
refused with the file and what was wrong (exit 2, no traceback)."""

import glob
import os

import pytest

from graphutil import phd, phd_here, write
from passive_haptics.messages import BrakeCommand, BrakeDrive, JointState
from passive_haptics.records.mcaplog import LogWriter

NODE = "[[node]]\nname = '{name}'\nmodule = 'signal_source'\n{extra}\n"
LAUNCH_CASES = {
    "long_node_name": (NODE.format(name="n" * 300, extra=""), f"node[0] ({'n' * 300}).name", "at most 64 characters"),
    "deep_array": (NODE.format(name="a", extra="params = { x = " + "[" * 500 + "]" * 500 + " }"), "",
                   "nested at most 16 levels"),
    "huge_links": ("[[node]]\nname = 'sim'\nmodule = 'sim_device'\nparams = { link_lengths_m = [1e308, 1e308] }\n",
                   "node[0] (sim).params.link_lengths_m", "link lengths must be ≤"),
    "empty": ("", "node", "at least one [[node]]"),
    "long_topic": (NODE.format(name="a", extra="remap = { joint_state = '" + "t" * 200 + "' }"),
                   "node[0] (a).publishes.joint_state", "at most 128 characters"),
    # an integer literal beyond float range as a float argument's default: no OverflowError traceback
    "argument_beyond_float_range": (f"[args.rate]\ndefault = {10**400}\n" + NODE.format(name="a", extra="params = { rate_hz = '${rate}' }"),
                                    "node[0] (a).params.rate_hz", "expected a number"),
}


@pytest.mark.parametrize("case", sorted(LAUNCH_CASES))
def test_a_bad_launch_file_is_refused_before_anything_starts(tmp_path, case, monkeypatch):
    text, key, expected = LAUNCH_CASES[case]
    path = write(str(tmp_path / "bad.toml"), text)
    tmpdir = tmp_path / "t"  # the launcher's phd-ipc-* dirs go here: this test's own, whatever runs beside it
    tmpdir.mkdir()
    monkeypatch.setenv("TMPDIR", str(tmpdir))
    ipc_before = set(glob.glob(os.path.join(str(tmpdir), "phd-ipc-*")))
    run_dir = tmp_path / "run"
    r = phd("launch", path, "--run-dir", str(run_dir), "--no-console", timeout=120)
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr and expected in r.stderr and path in r.stderr
    assert f"{path}: {key}: " in r.stderr if key else f"{path}: expected" in r.stderr
    assert not run_dir.exists()  # nothing started, nothing left behind
    assert set(glob.glob(os.path.join(str(tmpdir), "phd-ipc-*"))) <= ipc_before


def js(n: int, stamp: int, seq: int) -> dict:
    m = JointState.make(q_rad=[0.1] * n, qdot_rad_s=[0.2] * n, tau_h_N_m=[0.0] * n, valid=[True] * n)
    return m | {"stamp_ns": stamp, "seq": seq, "source_stamp_ns": stamp}


def command(torque: list, stamp: int, seq: int) -> dict:
    m = BrakeCommand.make(torque_N_m=torque, mode=[1] * len(torque), displayable=True)
    return m | {"stamp_ns": stamp + 1, "seq": seq, "source_stamp_ns": stamp}


def joints_change(w):
    for i in range(10):
        w.write("joint_state", js(2 if i < 5 else 3, 1000 + i, i), 1000 + i)


def joints_differ(w):
    for i in range(10):
        w.write("joint_state", js(2, 1000 + i, i), 1000 + i)
        w.write("brake_command", command([0.1] * 3, 1000 + i, i), 1001 + i)


def huge_stamps(w):
    for i in range(5):
        w.write("joint_state", js(2, 2**63 + i, i), 1000 + i)
        drive = BrakeDrive.make(current_A=[0.0, 0.0], enable=[True, True])
        w.write("brake_drive", drive | {"stamp_ns": 2**63 + i, "seq": i, "source_stamp_ns": 2**63 + i}, 1000 + i)


def huge_torque(w):
    for i in range(5):
        w.write("joint_state", js(2, 1000 + i, i), 1000 + i)
        w.write("brake_command", command([1e308, -1e308], 1000 + i, i), 1001 + i)


REPORT_CASES = {
    "joint_count_changes": (joints_change, "joint_state.q_rad", "joint count changes"),
    "joint_counts_differ": (joints_differ, "brake_command.torque_N_m", "3 joints, but joint_state.q_rad has 2"),
    "stamps_beyond_int64": (huge_stamps, "joint_state", "≥ 2⁶³"),
    "torque_1e308": (huge_torque, "brake_command.torque_N_m", "beyond any physical value"),
}


@pytest.mark.parametrize("case", sorted(REPORT_CASES))
def test_report_refuses_a_log_it_cannot_compute_from(tmp_path, case):
    fill, key, expected = REPORT_CASES[case]
    log = str(tmp_path / "log.mcap")
    with LogWriter(log) as w:
        for topic, mtype in (("joint_state", JointState), ("brake_command", BrakeCommand), ("brake_drive", BrakeDrive)):
            w.add_channel(topic, mtype)
        fill(w)
    r = phd_here("report", str(tmp_path))  # in this process: it reads files
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    assert f"{log}: {key}: " in r.stderr and expected in r.stderr


def test_report_refuses_a_file_that_is_no_mcap(tmp_path):
    (tmp_path / "log.mcap").write_text("a text file, not a log\n")
    r = phd_here("report", str(tmp_path))  # in this process: it reads files
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert f"{tmp_path / 'log.mcap'}: not an MCAP file" in r.stderr
