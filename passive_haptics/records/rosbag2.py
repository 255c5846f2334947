"""A log as a ROS 2 bag: ``phd log export LOG --format rosbag2 --out DIR`` (the ``ros2`` extra: rosbags).

The bag is what ``ros2 bag record`` writes: a directory with ``metadata.yaml`` and one MCAP file
(``ros2`` profile, CDR messages, the ROS 2 message definitions as schemas), so ``ros2 bag info``,
``ros2 bag play``, rosbags' ``AnyReader``, PlotJuggler and Foxglove open it. Standard types only:

======================  ============================  ==========================================================
topic                   type                          from
======================  ============================  ==========================================================
``/joint_states``       ``sensor_msgs/JointState``    ``joint_state``: position q_rad, velocity qdot_rad_s,
                                                      effort tau_h_N_m (the human's torques, brake coordinates)
``/brake_torques``      ``sensor_msgs/JointState``    ``brake_command``: effort torque_N_m (the brakes' τ_C)
``/brake_force``        ``geometry_msgs/WrenchStamped`` ``planner_diagnostics``: force_displayed_N (endpoint)
``/wall_force``         ``geometry_msgs/WrenchStamped`` ``wall_contact``: force_desired_N, F_Cd of Eq. 1
``/hand_force``         ``geometry_msgs/WrenchStamped`` ``device_truth``: hand_force_N (the scripted hand)
``/tf``                 ``tf2_msgs/TFMessage``        ``joint_state``: world → link1 → ... → endpoint
``/walls``              ``visualization_msgs/MarkerArray`` the walls' outlines and hatching (once, at the start)
``/passive_fme``        ``visualization_msgs/MarkerArray`` ``planner_diagnostics`` with the newest ``joint_state``:
                                                      the FME (Eq. 6) and its passive sector at the endpoint
``/rosout``             ``rcl_interfaces/Log``        every Event topic (INFO; logger name = the topic, text = name: detail)
======================  ============================  ==========================================================

Times: every header stamp and bag timestamp is the message's time on the log's axis (docs/records.md:
the sample's stamp on the epoch clock, or a lockstep run's simulated time), so a lockstep run plays
at the experiment's pace. Forces are in N (``wrench.force``, frame ``world``), torques N·m.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil

from passive_haptics.records.foxglove import (LINE_LIST, LINE_LOOP, _fme_entity_at, frame_transforms,
                                              geometry_from_manifest)

WORLD = "world"
INFO = 20


def export_rosbag2(reader, out_dir: str, topics=None, start_ns=None, end_ns=None) -> dict:
    """Write the ROS 2 bag ``out_dir`` (it must not exist: rosbag2 writers refuse one). ``topics``: the
    log's topics to convert (default: all). Returns the bag's topics with their message counts."""
    try:
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise ImportError("the rosbag2 export needs rosbags: pip install 'passive-haptics[ros2]'") from None
    from passive_haptics.records.frames import clock_of, publish_on_axis

    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    Time, Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]
    JointState, Wrench, WrenchStamped = T["sensor_msgs/msg/JointState"], T["geometry_msgs/msg/Wrench"], T["geometry_msgs/msg/WrenchStamped"]
    Vector3, Quaternion = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"]
    Transform, TransformStamped, TFMessage = (T["geometry_msgs/msg/Transform"], T["geometry_msgs/msg/TransformStamped"],
                                              T["tf2_msgs/msg/TFMessage"])
    Log = T["rcl_interfaces/msg/Log"]
    import numpy as np

    clock = clock_of(reader)
    on_axis = None if publish_on_axis(reader) else clock.stamp_wall_ns  # an older log's stamps: moved onto the epoch
    graph = reader.attachment("graph.json")
    try:
        manifest = json.loads(graph) if graph else {}
    except ValueError:
        manifest = {}
    geo = geometry_from_manifest(manifest, os.path.dirname(reader.path))
    empty = np.zeros(0, dtype=np.float64)

    def header(t_ns: int, frame: str = WORLD):
        sec, nsec = divmod(int(t_ns), 1_000_000_000)
        return Header(stamp=Time(sec=sec, nanosec=nsec), frame_id=frame)

    def joints(t_ns, n, position=empty, velocity=empty, effort=empty):
        names = geo.joint_names[:n] if len(geo.joint_names) >= n else [f"joint{i + 1}" for i in range(n)]
        return JointState(header=header(t_ns), name=names, position=np.asarray(position, dtype=np.float64),
                          velocity=np.asarray(velocity, dtype=np.float64), effort=np.asarray(effort, dtype=np.float64))

    def wrench(t_ns, force_N):
        return WrenchStamped(header=header(t_ns), wrench=Wrench(force=Vector3(x=float(force_N[0]), y=float(force_N[1]), z=0.0),
                                                                torque=Vector3(x=0.0, y=0.0, z=0.0)))

    def tf(t_ns, msg):
        out = []
        for t in frame_transforms(geo, t_ns, msg)["transforms"]:
            tr, rot = t["translation"], t["rotation"]
            out.append(TransformStamped(header=header(t_ns, t["parent_frame_id"]), child_frame_id=t["child_frame_id"],
                                        transform=Transform(translation=Vector3(**tr), rotation=Quaternion(**rot))))
        return TFMessage(transforms=out)

    def log_line(t_ns, name, text):
        sec, nsec = divmod(int(t_ns), 1_000_000_000)
        return Log(stamp=Time(sec=sec, nanosec=nsec), level=INFO, name=name, msg=text, file="", function="", line=0)

    MarkerArray = T["visualization_msgs/msg/MarkerArray"]

    def build(typename: str, **given):
        """A message of ``typename`` with ``given`` fields, the others zero, empty or their type's default."""
        cls = T[typename]
        values = {}
        for f in dataclasses.fields(cls):
            if str(f.type).startswith("ClassVar"):  # the type's constants
                continue
            if f.name in given:
                values[f.name] = given[f.name]
            elif f.type in ("str",):
                values[f.name] = ""
            elif f.type in ("int", "float", "bool"):
                values[f.name] = {"int": 0, "float": 0.0, "bool": False}[f.type]
            elif f.type.startswith("list["):
                values[f.name] = []
            elif f.type.startswith("np."):
                values[f.name] = np.zeros(0, dtype=np.uint8 if "uint8" in f.type else np.float64)
            else:
                values[f.name] = build(f.type.replace("__msg__", "/msg/").replace("__", "/"))
        return cls(**values)

    def markers(t_ns, ns: str, lines: list[dict]):
        out = []
        for i, line in enumerate(lines):
            pts = [build("geometry_msgs/msg/Point", x=p["x"], y=p["y"], z=0.0) for p in line["points"]]
            if line["type"] == LINE_LOOP and pts:
                pts.append(pts[0])
            c = line["color"]
            out.append(build("visualization_msgs/msg/Marker", header=header(t_ns), ns=ns, id=i,
                             type=5 if line["type"] == LINE_LIST else 4, action=0,  # LINE_LIST, LINE_STRIP; ADD
                             pose=build("geometry_msgs/msg/Pose", orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)),
                             scale=Vector3(x=float(line["thickness"]), y=0.0, z=0.0),
                             color=build("std_msgs/msg/ColorRGBA", r=c["r"], g=c["g"], b=c["b"], a=c["a"]), points=pts))
        return MarkerArray(markers=out)

    state = {"js": None}

    def passive_fme(t_ns, diag):
        js = state["js"]
        if js is None:
            return None
        (x, y), J = geo.arm.fme_jacobian(js["q_rad"], geo.transmission_of(js))
        return markers(t_ns, "passive_fme", _fme_entity_at(x, y, J, t_ns, diag)["lines"])

    # graph message type -> [(bag topic, bag type, convert(t_ns, msg))]
    rules = {
        "JointState": [("/joint_states", JointState, lambda t, m, _: joints(t, len(m["q_rad"]), m["q_rad"], m["qdot_rad_s"], m["tau_h_N_m"])),
                       ("/tf", TFMessage, lambda t, m, _: tf(t, m))],
        "BrakeCommand": [("/brake_torques", JointState, lambda t, m, _: joints(t, len(m["torque_N_m"]), effort=m["torque_N_m"]))],
        "PlannerDiagnostics": [("/brake_force", WrenchStamped, lambda t, m, _: wrench(t, m["force_displayed_N"])),
                               ("/passive_fme", MarkerArray, lambda t, m, _: passive_fme(t, m))],
        "WallContact": [("/wall_force", WrenchStamped, lambda t, m, _: wrench(t, m["force_desired_N"]))],
        "DeviceTruth": [("/hand_force", WrenchStamped, lambda t, m, _: wrench(t, m["hand_force_N"]))],
        "Event": [("/rosout", Log, lambda t, m, topic: log_line(t, topic, m["name"] + (f": {m['detail']}" if m["detail"] else "")))],
    }
    counts: dict[str, int] = {}
    if os.path.exists(out_dir):
        raise FileExistsError(out_dir)
    try:
        with Writer(out_dir, version=8, storage_plugin=StoragePlugin.MCAP) as w:
            conns = {}

            def put(bag_topic, cls, t_ns, out):
                conn = conns.get(bag_topic)
                if conn is None:
                    conn = conns[bag_topic] = w.add_connection(bag_topic, cls.__msgtype__, typestore=ts)
                    counts[bag_topic] = 0
                w.write(conn, t_ns, ts.serialize_cdr(out, cls.__msgtype__))
                counts[bag_topic] += 1

            walls = None
            for topic, _log_ns, pub_ns, msg in reader.timed_messages(topics, start_ns, end_ns):
                t_ns = pub_ns if on_axis is None else on_axis(msg["stamp_ns"])
                if walls is None:
                    walls = geo.wall_lines[0]
                    if walls:
                        put("/walls", MarkerArray, t_ns, markers(t_ns, "walls", walls))
                if msg["type"] == "JointState":
                    state["js"] = msg
                for bag_topic, cls, convert in rules.get(msg["type"], ()):
                    if bag_topic not in ("/tf", "/rosout") and topic != _own(msg["type"], topic):
                        bag_topic = "/" + topic + bag_topic  # a second topic of the type: under its own name
                    out = convert(t_ns, msg, topic)
                    if out is not None:
                        put(bag_topic, cls, t_ns, out)
    except BaseException:
        shutil.rmtree(out_dir, ignore_errors=True)
        raise
    return {"file": out_dir, "messages": sum(counts.values()), "bag_topics": counts}


# the topic each converted type comes from in the shipped experiments; another topic of the type keeps its name
_OWN = {"JointState": "joint_state", "BrakeCommand": "brake_command", "PlannerDiagnostics": "planner_diagnostics",
        "WallContact": "wall_contact", "DeviceTruth": "device_truth", "Event": "events"}


def _own(type_name: str, topic: str) -> str:
    return _OWN.get(type_name, topic)
