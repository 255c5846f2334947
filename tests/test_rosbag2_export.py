"""`phd log export --format rosbag2`: a ROS 2 bag that rosbags' AnyReader reads back, values equal to the log's."""

import json
import sys

import numpy as np
import pytest

pytest.importorskip("rosbags")
from rosbags.highlevel import AnyReader  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402

from passive_haptics.cli import main as phd_main  # noqa: E402
from passive_haptics.messages import (BrakeCommand, DeviceTruth, Event, JointState, PlannerDiagnostics,  # noqa: E402
                                     WallContact)
from test_mcaplog import sample  # noqa: E402
from passive_haptics.records.mcaplog import LogReader, LogWriter  # noqa: E402

START = 1_800_000_000 * 10**9


def lockstep_log(path, n=50, graph=False):
    """A lockstep log: both MCAP times run start + k ms; the stamps the machine's (0.3 ms apart)."""
    with LogWriter(path) as w:
        w.add_metadata("clock", {"log_time_clock": "simulated", "publish_time_clock": "simulated",
                                 "run_start_ns": str(START), "period_ns": "1000000", "epoch_offset_ns": "0"})
        for k in range(n):
            t, stamp = START + 10**6 * k, 10**9 + 300_000 * k
            head = {"seq": k, "stamp_ns": stamp, "source_stamp_ns": stamp}
            w.write("joint_state", JointState.make(q_rad=[0.7 + 0.001 * k, 1.5], qdot_rad_s=[0.01 * k, -0.2],
                                                   tau_h_N_m=[0.5, -0.1 * k], valid=[True, True]) | head,
                    log_time_ns=t, publish_time_ns=t)
            w.write("brake_command", BrakeCommand.make(torque_N_m=[0.2 * k, -0.1], mode=[1, 2], displayable=True)
                    | head | {"stamp_ns": stamp + 10}, log_time_ns=t, publish_time_ns=t)
            w.write("device_truth", DeviceTruth.make(sim_time_s=0.001 * k, q_rad=[0.7, 1.5], qdot_rad_s=[0.0, 0.0],
                                                     brake_torque_N_m=[0.0, 0.0], brake_capacity_N_m=[1.0, 1.0],
                                                     tau_h_N_m=[0.0, 0.0], endpoint_m=[0.0, 0.42],
                                                     hand_force_N=[0.1 * k, -2.0], hand_target_m=[0.0, 0.5])
                    | head, log_time_ns=t, publish_time_ns=t)
        if graph:
            w.attach("graph.json", json.dumps({"nodes": [{"name": "wall", "params": {"walls": [
                {"id": "wall", "type": "half_plane", "point_m": [0.0, 0.45], "normal": [0.0, -1.0],
                 "stiffness_N_m": 2000.0}]}}]}).encode(), "application/json")
            diag = sample(PlannerDiagnostics, 0) | {"seq": 0, "stamp_ns": 10**9 + 5, "source_stamp_ns": 10**9,
                                                     "cone_edges_N": [[1.0, 0.0], [0.0, 1.0]]}
            w.write("planner_diagnostics", diag, log_time_ns=START, publish_time_ns=START)
            contact = sample(WallContact, 1) | {"seq": 0, "stamp_ns": 10**9 + 6, "source_stamp_ns": 10**9}
            w.write("wall_contact", contact, log_time_ns=START + 10**6, publish_time_ns=START + 10**6)
        w.write("events", Event.make(name="experiment_start", detail="seed 3") | {"seq": 0, "stamp_ns": 10**9, "source_stamp_ns": 10**9},
                log_time_ns=START, publish_time_ns=START)
    return path


def test_rosbag2_export_reads_back_through_rosbags_with_the_logs_values(tmp_path, capsys):
    log = lockstep_log(str(tmp_path / "log.mcap"))
    bag = str(tmp_path / "bag")
    assert phd_main(["log", "export", log, "--format", "rosbag2", "--out", bag, "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["bag_topics"] == {"/joint_states": 50, "/tf": 50, "/brake_torques": 50, "/hand_force": 50, "/rosout": 1}
    source = LogReader(log).by_topic()
    typestore = get_typestore(Stores.ROS2_HUMBLE)
    got: dict[str, list] = {}
    with AnyReader([tmp_path / "bag"], default_typestore=typestore) as reader:
        assert reader.connections and all(c.msgtype for c in reader.connections)
        for conn, t_ns, raw in reader.messages():
            got.setdefault(conn.topic, []).append((t_ns, reader.deserialize(raw, conn.msgtype)))
        assert {c.msgtype for c in reader.connections} == {"sensor_msgs/msg/JointState", "tf2_msgs/msg/TFMessage",
                                                           "geometry_msgs/msg/WrenchStamped", "rcl_interfaces/msg/Log"}
    js = got["/joint_states"]
    for k, ((t_ns, m), src) in enumerate(zip(js, source["joint_state"])):
        # the experiment's time in the bag and in the header, not the machine's stamps
        assert t_ns == START + 10**6 * k == m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
        assert np.array_equal(m.position, src.msg["q_rad"]) and np.array_equal(m.velocity, src.msg["qdot_rad_s"])
        assert np.array_equal(m.effort, src.msg["tau_h_N_m"]) and list(m.name) == ["joint1", "joint2"]
    assert [list(m.effort) for _, m in got["/brake_torques"]] == [src.msg["torque_N_m"] for src in source["brake_command"]]
    assert [(m.wrench.force.x, m.wrench.force.y) for _, m in got["/hand_force"]] == [
        tuple(src.msg["hand_force_N"]) for src in source["device_truth"]]
    tf = got["/tf"][0][1].transforms
    assert [t.child_frame_id for t in tf] == ["link1", "link2", "endpoint"] and tf[0].header.frame_id == "world"
    assert tf[0].transform.rotation.z == pytest.approx(np.sin(0.7 / 2))  # link1 turned by q1
    (t_log, line), = got["/rosout"]
    assert (t_log, line.name, line.msg) == (START, "events", "experiment_start: seed 3")


def test_rosbag2_export_refuses_an_existing_output(tmp_path, capsys):
    log = lockstep_log(str(tmp_path / "log.mcap"), n=2)
    (tmp_path / "bag").mkdir()
    assert phd_main(["log", "export", log, "--format", "rosbag2", "--out", str(tmp_path / "bag")]) == 2
    assert "exists" in capsys.readouterr().err


def test_rosbag2_export_draws_the_walls_and_the_passive_fme_as_markers(tmp_path, capsys):
    log = lockstep_log(str(tmp_path / "log.mcap"), n=3, graph=True)
    assert phd_main(["log", "export", log, "--format", "rosbag2", "--out", str(tmp_path / "bag"), "--json"]) == 0
    assert {"/walls": 1, "/passive_fme": 1, "/brake_force": 1, "/wall_force": 1}.items() <= json.loads(
        capsys.readouterr().out)["bag_topics"].items()
    got, times = {}, {}
    with AnyReader([tmp_path / "bag"], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
        for conn, t_ns, raw in reader.messages([c for c in reader.connections if c.topic in (
                "/walls", "/passive_fme", "/brake_force", "/wall_force")]):
            got[conn.topic], times[conn.topic] = reader.deserialize(raw, conn.msgtype), t_ns
    source = LogReader(log).by_topic()
    for bag_topic, topic, field in (("/brake_force", "planner_diagnostics", "force_displayed_N"),
                                    ("/wall_force", "wall_contact", "force_desired_N")):
        (src,), m = source[topic], got[bag_topic]
        assert (m.wrench.force.x, m.wrench.force.y, m.wrench.force.z) == (*src.msg[field], 0.0), bag_topic
        assert times[bag_topic] == src.log_time_ns == m.header.stamp.sec * 10**9 + m.header.stamp.nanosec  # lockstep: one axis
    outline, hatching = got["/walls"].markers
    assert (outline.type, hatching.type) == (4, 5)  # LINE_STRIP, LINE_LIST
    assert {round(p.y, 9) for p in outline.points} == {0.45}  # the half-plane's edge y = 0.45 m
    fme, sector = got["/passive_fme"].markers
    assert fme.points[0].x == pytest.approx(fme.points[-1].x) and len(sector.points) > 4  # the FME closed; the sector


def test_rosbag2_export_without_the_extra_names_it(tmp_path, capsys, monkeypatch):
    """Without rosbags (the ros2 extra not installed): exit 2 naming the extra, no traceback, no bag left."""
    log = lockstep_log(str(tmp_path / "log.mcap"), n=2)
    for name in ("rosbags", "rosbags.rosbag2", "rosbags.typesys"):
        monkeypatch.setitem(sys.modules, name, None)  # what `import` finds for a package that is not installed
    assert phd_main(["log", "export", log, "--format", "rosbag2", "--out", str(tmp_path / "bag")]) == 2
    err = capsys.readouterr().err
    assert "pip install 'passive-haptics[ros2]'" in err and "Traceback" not in err
    assert not (tmp_path / "bag").exists()
