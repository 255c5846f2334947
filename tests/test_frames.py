"""A log as tables: to_dataframe(s), the clock mapping, the CSV export's time columns and meta.json."""

from __future__ import annotations

import csv
import json
import os

import pytest

from passive_haptics.cli.main import main as phd_main
from passive_haptics.messages import BrakeCommand, BrakeStatus, JointState, NodeStatus
from passive_haptics.records.frames import clock_of, column_unit, iso_time, legends, to_dataframe, to_dataframes, unit_of_name
from passive_haptics.records.mcaplog import LogReader, LogWriter

pd = pytest.importorskip("pandas")

MONO_NS = 7_000_000_000  # the logger's monotonic clock when it read the wall clock
WALL_NS = 1_797_000_000_123_456_789
FIRST_NS = 7_500_000_000  # log time of the first message


def make_log(path, clock=True, n=20):
    with LogWriter(path) as w:
        if clock:
            w.add_metadata("clock", {"monotonic_ns": MONO_NS, "wall_time_ns": WALL_NS, "host": "lab"})
        w.add_metadata("run", {"name": "unit", "args": {"stiffness": 2000.0, "clock": "lockstep"}})
        w.add_channel("brake_status", BrakeStatus)  # a topic without messages
        for i in range(n):
            t = FIRST_NS + 1_000_000 * i
            w.write("joint_state", JointState.make(q_rad=[0.1 * i, 0.2], qdot_rad_s=[0.0, 1.0], tau_h_N_m=[0.5, -0.5],
                                                   valid=[True, i % 2 == 0]) | {"seq": i, "stamp_ns": t - 10, "source_stamp_ns": t - 20},
                    log_time_ns=t)
            w.write("brake_command", BrakeCommand.make(torque_N_m=[0.2, -0.1], mode=[i % 4, 2], displayable=True)
                    | {"seq": i, "stamp_ns": t + 5, "source_stamp_ns": t - 10}, log_time_ns=t + 500_000)
        w.write("node_status", NodeStatus.make(node="wall", state="running", pid=3, uptime_s=1.0,
                                               counters={"received": 5}, rates_hz={"wall_contact": 1000.0})
                | {"seq": 0, "stamp_ns": 1, "source_stamp_ns": 1}, log_time_ns=FIRST_NS + 30_000_000)
    return path


def test_to_dataframe_has_time_header_and_flattened_fields(tmp_path):
    path = make_log(str(tmp_path / "a.mcap"))
    df = to_dataframe(path, "joint_state")
    assert list(df.columns) == ["t_s", "receipt_time", "log_time_ns", "stamp_ns", "seq", "source_stamp_ns", "q_rad.0", "q_rad.1",
                                "qdot_rad_s.0", "qdot_rad_s.1", "tau_h_N_m.0", "tau_h_N_m.1", "valid.0", "valid.1", "cvt_ratio"]
    # the index is when the sample was taken (its stamp on the epoch clock), the receipt a column
    assert df.index.name == "time" and str(df.index.tz) == "UTC" and str(df["receipt_time"].dt.tz) == "UTC"
    assert df.index[0] == pd.Timestamp(WALL_NS + (FIRST_NS - 10 - MONO_NS), unit="ns", tz="UTC")
    assert df["receipt_time"].iloc[0] == pd.Timestamp(WALL_NS + (FIRST_NS - MONO_NS), unit="ns", tz="UTC")
    assert len(df) == 20 and df["t_s"].iloc[0] == 0.0 and df["t_s"].iloc[5] == pytest.approx(0.005)
    assert df["q_rad.0"].tolist() == pytest.approx([0.1 * i for i in range(20)])
    assert df["valid.1"].tolist() == [i % 2 == 0 for i in range(20)]
    assert df.attrs["units"]["q_rad.0"] == "rad" and df.attrs["units"]["qdot_rad_s.1"] == "rad/s"
    assert df.attrs["units"]["t_s"] == "s" and df.attrs["type"] == "JointState" and df.attrs["topic"] == "joint_state"
    cmd = to_dataframe(LogReader(path), "brake_command")
    # one origin for every topic, the log's first message; t_s from the stamp (15 ns after the state's), not the receipt
    assert cmd["t_s"].iloc[0] == pytest.approx(15e-9) and cmd["log_time_ns"].iloc[0] == FIRST_NS + 500_000
    empty = to_dataframe(path, "brake_status")
    assert len(empty) == 0 and list(empty.columns)[:6] == ["t_s", "receipt_time", "log_time_ns", "stamp_ns", "seq", "source_stamp_ns"]
    with pytest.raises(KeyError):
        to_dataframe(path, "no_such_topic")


def test_to_dataframes_gives_every_topic(tmp_path):
    frames = to_dataframes(make_log(str(tmp_path / "a.mcap")))
    assert sorted(frames) == ["brake_command", "brake_status", "joint_state", "node_status"]
    assert frames["node_status"]["counters.received"].tolist() == [5]
    assert frames["node_status"]["log_time_ns"].tolist() == [FIRST_NS + 30_000_000]


def test_a_lockstep_logs_frames_are_indexed_by_the_experiments_time(tmp_path):
    """publish_time_clock simulated: the index is run start + the experiment's time, whatever the stamps."""
    path = str(tmp_path / "ls.mcap")
    start = 1_800_000_000 * 10**9
    with LogWriter(path) as w:
        w.add_metadata("clock", {"log_time_clock": "simulated", "publish_time_clock": "simulated",
                                 "run_start_ns": str(start), "period_ns": "1000000", "epoch_offset_ns": "5"})
        for k in range(10):
            msg = JointState.make(q_rad=[0.1, 0.2], qdot_rad_s=[0.0, 1.0], tau_h_N_m=[0.5, -0.5], valid=[True, True])
            t = start + 10**6 * k
            w.write("joint_state", msg | {"seq": k, "stamp_ns": 10**9 + 300_000 * k, "source_stamp_ns": 1}, log_time_ns=t,
                    publish_time_ns=t)
    df = to_dataframes(path)["joint_state"]
    assert df["t_s"].tolist() == pytest.approx([0.001 * k for k in range(10)])
    assert df.index[3] == pd.Timestamp(start + 3_000_000, unit="ns", tz="UTC")
    assert "simulated" in df.attrs["time"]


def test_epoch_log_times_are_wall_times_already(tmp_path):
    """The logger writes log times on the epoch clock (log_time_clock = epoch): no offset is added again."""
    path = str(tmp_path / "e.mcap")
    with LogWriter(path) as w:
        w.add_clock_metadata("the logger")
        log_ns = w.now_ns()
        w.write("joint_state", JointState.make(q_rad=[0.1, 0.2], qdot_rad_s=[0.0, 1.0], tau_h_N_m=[0.5, -0.5],
                                               valid=[True, True]) | {"seq": 0, "stamp_ns": 1, "source_stamp_ns": 1},
                log_time_ns=log_ns)
    reader = LogReader(path)
    clock = clock_of(reader)
    assert clock.offset_ns == 0 and clock.wall_ns(log_ns) == log_ns
    assert clock.stamp_wall_ns(log_ns - w.clock_offset_ns) == log_ns  # a stamp taken at receipt, on the same host
    assert abs(clock.wall_ns(log_ns) - int(reader.metadata["clock"]["wall_time_ns"])) < 60e9  # today, not 2080


def test_a_log_without_clock_metadata_maps_by_the_files_time(tmp_path):
    path = make_log(str(tmp_path / "b.mcap"), clock=False)
    os.utime(path, ns=(WALL_NS, WALL_NS))
    clock = clock_of(LogReader(path))
    assert clock.source == "file modification time"
    assert clock.wall_ns(FIRST_NS + 30_000_000) == WALL_NS  # the last message: when the file was written


def test_units_from_definitions_and_names():
    assert unit_of_name("tau_h_N_m") == "N·m" and unit_of_name("qdot_rad_s") == "rad/s" and unit_of_name("mode") == ""
    assert column_unit("JointState", "q_rad.1") == "rad" and column_unit("JointState", "stamp_ns") == "ns"
    assert column_unit("NodeStatus", "rates_hz.wall_contact") == "Hz"
    assert column_unit("Event", "values.force_N") == "N"  # a map's key carries its unit
    assert legends("BrakeStatus")["fault"]["0x04"] == "command_timeout" and legends("JointState") == {}
    assert iso_time(1_797_000_000_123_456_789) == "2026-12-11T14:40:00.123456789Z"


def test_csv_export_time_columns_and_sidecar(tmp_path, capsys):
    path = make_log(str(tmp_path / "a.mcap"))
    out = str(tmp_path / "csv")
    assert phd_main(["log", "export", path, "--format", "csv", "--out", out]) == 0
    capsys.readouterr()
    with open(os.path.join(out, "brake_command.csv"), newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0])[:2] == ["t_s", "wall_time"]
    assert float(rows[1]["t_s"]) == pytest.approx(0.0015)
    assert rows[0]["wall_time"] == iso_time(WALL_NS + FIRST_NS + 500_000 - MONO_NS)
    df = to_dataframe(path, "brake_command")
    assert pd.to_datetime(pd.Series([r["wall_time"] for r in rows])).tolist() == df["receipt_time"].tolist()
    with open(os.path.join(out, "meta.json")) as fh:
        meta = json.load(fh)
    assert meta["clock"]["offset_ns"] == WALL_NS - MONO_NS and meta["clock"]["source"] == "clock metadata"
    assert meta["run"]["args"] == {"stiffness": 2000.0, "clock": "lockstep"}
    bc = meta["topics"]["brake_command"]
    assert bc["file"] == "brake_command.csv" and bc["type"] == "BrakeCommand" and bc["rows"] == 20
    assert bc["units"]["torque_N_m.0"] == "N·m" and bc["units"]["t_s"] == "s" and bc["units"]["mode.1"] == ""
    assert bc["legends"]["mode.0"] == {"0": "free", "1": "slip", "2": "stick", "3": "released"}
    assert meta["topics"]["joint_state"]["units"]["qdot_rad_s.1"] == "rad/s"
    assert set(bc["units"]) == set(rows[0])  # a unit for every column
