"""The Foxglove scene of a moment (records.foxglove): geometry, schemas, log lines, the bridge's SDK check."""

from __future__ import annotations

import math
import os
import sys

import numpy as np
import pytest

from passive_haptics.environment import scene_from_dict
from passive_haptics.graph.launch import LaunchError, load_launch
from passive_haptics.graph.node import ParameterError
from passive_haptics.mechanism import endpoint_and_jacobian, force_metric, joint_positions, passive_cone, reference_forces
from passive_haptics.messages import BrakeStatus, Event, JointState, NodeStatus, PlannerDiagnostics, WallContact
from passive_haptics.records import foxglove as fx

jsonschema = pytest.importorskip("jsonschema")

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
Q_PAPER = [math.radians(45), math.radians(90)]
WALL = {"id": "top", "type": "half_plane", "point_m": [0.0, 0.45], "normal": [0.0, -1.0], "stiffness_N_m": 2000.0}
T0 = 1_800_000_000 * 10**9 + 123


def geometry():
    return fx.Geometry([0.3, 0.3], None, scene_from_dict({"walls": [WALL]}))


def state(q=Q_PAPER, qd=(-0.1, 0.2)):
    return JointState.make(q_rad=list(q), qdot_rad_s=list(qd), tau_h_N_m=[0.1, -0.2], valid=[True, True])


def diagnostics(q=Q_PAPER, pattern=(-1, 1)):
    _, J = endpoint_and_jacobian([0.3, 0.3], q)
    cone = passive_cone(np.array(J), np.array(pattern))
    refs = [list(map(float, f)) for f in cone.edges]
    return PlannerDiagnostics.make(reference_labels=list(cone.labels), reference_forces_N=refs,
                                   cone_edges_N=[r for r, m in zip(refs, cone.mask) if m], force_desired_N=[0.0, -10.0],
                                   force_displayed_N=[1.0, -5.0], angle_error_rad=0.1, displayable=False, guidance_possible=True)


def contact():
    return WallContact.make(endpoint_m=[0.0, 0.46], in_contact=True, wall_id="top", penetration_m=0.005, normal=[0.0, -1.0],
                            closest_point_m=[0.0, 0.45], force_desired_N=[0.0, -10.0])


def entities(scene):
    return {e["id"]: e for e in scene["entities"]}


def test_the_arm_is_drawn_by_forward_kinematics():
    scene = fx.scene_update(geometry(), T0, state(), contact(), diagnostics())
    arm = entities(scene)["arm"]
    pts = [(p["x"], p["y"]) for p in arm["lines"][0]["points"]]
    np.testing.assert_allclose(pts, joint_positions([0.3, 0.3], Q_PAPER), atol=1e-12)
    assert [(s["pose"]["position"]["x"], s["pose"]["position"]["y"]) for s in arm["spheres"]] == pts
    assert arm["timestamp"] == {"sec": 1_800_000_000, "nsec": 123}


def test_a_coupled_arm_draws_its_joint_angles():
    T = [[1.0, 0.0], [-1.0, 1.0]]  # θ = T β
    geo = fx.Geometry([0.3, 0.3], T)
    beta = [0.5, 1.2]
    pts = [(p["x"], p["y"]) for p in entities(fx.scene_update(geo, T0, state(beta)))["arm"]["lines"][0]["points"]]
    np.testing.assert_allclose(pts, joint_positions([0.3, 0.3], np.array(T) @ beta), atol=1e-12)


def test_a_cvt_arm_is_drawn_at_each_samples_ratio():
    """The live CVT: a sample's brake coordinates are in its own k (joint_state.cvt_ratio), so the arm, the
    transforms and the FME follow the ratio in use, not the run's starting one."""
    manifest = {"nodes": [{"params": {"design": "cvt", "cvt_ratio": 1.0, "link_lengths_m": [], "walls": [WALL]}}]}
    geo = fx.geometry_from_manifest(manifest)
    beta = [0.5, 1.2]
    for k in (1.0, 2.0, 3.5):
        js = dict(state(beta), cvt_ratio=k)
        T = np.array([[1.0, 0.0], [-k, k]])  # Eq. 10
        scene = entities(fx.scene_update(geo, T0, js))
        pts = [(p["x"], p["y"]) for p in scene["arm"]["lines"][0]["points"]]
        np.testing.assert_allclose(pts, joint_positions(geo.links, T @ beta), atol=1e-12)
        yaws = [tf["rotation"]["z"] for tf in fx.frame_transforms(geo, T0, js)["transforms"][:2]]
        np.testing.assert_allclose(yaws, np.sin(T @ beta / 2), atol=1e-12)


def test_force_arrows_start_at_the_endpoint_with_the_documented_scale():
    scene = fx.scene_update(geometry(), T0, state(), contact(), diagnostics())
    desired, displayed = entities(scene)["forces"]["arrows"]
    (x, y), _ = endpoint_and_jacobian([0.3, 0.3], Q_PAPER)
    for arrow, force in ((desired, (0.0, -10.0)), (displayed, (1.0, -5.0))):
        assert arrow["pose"]["position"]["x"] == pytest.approx(x) and arrow["pose"]["position"]["y"] == pytest.approx(y)
        length = arrow["shaft_length"] + arrow["head_length"]
        assert length == pytest.approx(math.hypot(*force) * fx.FORCE_SCALE_M_PER_N)
        q = arrow["pose"]["orientation"]
        assert 2 * math.atan2(q["z"], q["w"]) == pytest.approx(math.atan2(force[1], force[0]))
    assert fx.arrow((0, 0), (0.0, 0.0), "desired") is None  # no contact: no arrow
    assert entities(fx.scene_update(geometry(), T0, state()))["forces"]["arrows"] == []


def test_the_fme_outline_and_the_passive_sector():
    _, J = endpoint_and_jacobian([0.3, 0.3], Q_PAPER)
    outline = fx.fme_outline(J)
    M = force_metric(np.array(J))
    np.testing.assert_allclose(np.einsum("ki,ij,kj->k", outline, M, outline), 1.0, atol=1e-9)  # Eq. 6
    refs = reference_forces(np.array(J)).forces
    # region 2 (θ̇1 < 0, θ̇2 > 0) is bounded by A and B (Section 4)
    sector = fx.passive_sector(outline, [refs[0], refs[1]])
    np.testing.assert_allclose(sector[1], refs[0]) and np.testing.assert_allclose(sector[-2], refs[1])
    e1, e2 = refs[0], refs[1]
    def cross(a, b):
        return a[0] * b[1] - a[1] * b[0]

    for f in sector[2:-2]:
        assert cross(e1, f) * cross(e1, e2) >= -1e-12 and cross(f, e2) * cross(e1, e2) >= -1e-12
    scene = fx.scene_update(geometry(), T0, state(), contact(), diagnostics())
    fme = entities(scene)["passive_fme"]
    assert len(fme["lines"]) == 2 and len(fme["arrows"]) == 4  # the FME, the sector; the four reference forces
    at_rest = fx.scene_update(geometry(), T0, state(), contact(), diagnostics(pattern=(0, 0)))
    assert len(entities(at_rest)["passive_fme"]["lines"]) == 1  # no brake moving: the whole FME is passive


def test_the_wall_outline_and_its_hatching():
    walls = entities(fx.scene_update(geometry(), T0, state()))["walls"]
    outline, hatch = walls["lines"]
    assert all(p["y"] == pytest.approx(0.45) for p in outline["points"])
    assert hatch["type"] == fx.LINE_LIST and all(p["y"] >= 0.45 - 1e-12 for p in hatch["points"])  # on the solid side
    assert walls["metadata"] == [{"key": "top", "value": "HalfPlane k=2000 N/m"}]


def _messages():
    geo = geometry()
    lines = fx.LogLines()
    status = NodeStatus.make(node="planner", state="running", pid=1, uptime_s=1.0, counters={"received": 3}, rates_hz={})
    return [("foxglove.SceneUpdate", fx.scene_update(geo, T0, state(), contact(), diagnostics())),
            ("foxglove.FrameTransforms", fx.frame_transforms(geo, T0, state())),
            ("foxglove.JointStates", fx.joint_states(geo, T0, state())),
            ("foxglove.Log", lines.of("node_status", status, T0)[0])]


@pytest.mark.parametrize("name,msg", _messages(), ids=lambda v: v if isinstance(v, str) else "")
def test_messages_match_their_json_schema_and_the_sdk_classes(name, msg):
    jsonschema.Draft202012Validator.check_schema(fx.WELL_KNOWN_SCHEMAS[name])
    jsonschema.validate(msg, fx.WELL_KNOWN_SCHEMAS[name])
    messages = pytest.importorskip("foxglove.messages")
    sdk = to_sdk(messages, name.split(".")[1], msg)  # every field name is one of the well-known schema's
    assert type(sdk).__name__ == name.split(".")[1] and len(sdk.encode()) > 0


# the SDK's classes of the fields that hold messages
_FIELD_CLASSES = {"entities": "SceneEntity", "deletions": "SceneEntityDeletion", "timestamp": "Timestamp",
                  "lifetime": "Duration", "metadata": "KeyValuePair", "arrows": "ArrowPrimitive",
                  "spheres": "SpherePrimitive", "lines": "LinePrimitive", "pose": "Pose", "position": "Vector3",
                  "orientation": "Quaternion", "size": "Vector3", "color": "Color", "colors": "Color", "points": "Point3",
                  "transforms": "FrameTransform", "translation": "Vector3", "rotation": "Quaternion", "joints": "JointState"}
_ENUMS = {("LinePrimitive", "type"): "LinePrimitiveLineType", ("Log", "level"): "LogLevel"}


def to_sdk(messages, cls_name: str, value: dict):
    kwargs = {}
    for key, v in value.items():
        if (cls_name, key) in _ENUMS:
            enum = getattr(messages, _ENUMS[(cls_name, key)])
            v = next(getattr(enum, m) for m in dir(enum) if not m.startswith("_") and getattr(getattr(enum, m), "value", None) == v)
        elif key in _FIELD_CLASSES and isinstance(v, (dict, list)):  # (JointState.position is a number)
            sub = _FIELD_CLASSES[key]
            v = [to_sdk(messages, sub, x) for x in v] if isinstance(v, list) else to_sdk(messages, sub, v)
        kwargs[key] = v
    return getattr(messages, cls_name)(**kwargs)


def test_log_lines_for_events_status_changes_and_the_watchdog():
    lines = fx.LogLines()
    ev = Event.make(name="phase", detail="press", values={"sim_time_s": 1.5})
    assert [(m["level"], m["name"], m["message"]) for m in lines.of("events", ev, T0)] == [(fx.LOG_INFO, "events", "phase press sim_time_s=1.5")]
    st = dict(node="wall", pid=1, uptime_s=1.0, counters={"received": 3}, rates_hz={})
    assert len(lines.of("node_status", NodeStatus.make(state="running", **st), T0)) == 1
    assert lines.of("node_status", NodeStatus.make(state="running", **st), T0) == []  # a heartbeat without change
    bad = NodeStatus.make(state="running", info="rejected message", **{**st, "counters": {"decode_errors": 2}})
    assert lines.of("node_status", bad, T0)[0]["level"] == fx.LOG_WARNING
    assert [m["node"] if "node" in m else m["name"] for m in lines.current()] == ["wall"]
    bs = dict(current_A=[0.0, 0.0], fault=[0, 0], command_age_s=0.1)
    assert lines.of("brake_status", BrakeStatus.make(watchdog="ok", released=False, **bs), T0) == []
    assert lines.of("brake_status", BrakeStatus.make(watchdog="command_timeout", released=True, **bs), T0)[0]["level"] == fx.LOG_ERROR
    assert lines.of("brake_status", BrakeStatus.make(watchdog="ok", released=False, **bs), T0)[0]["level"] == fx.LOG_INFO


def test_geometry_from_the_wall_nodes_parameters(tmp_path):
    manifest = {"nodes": [{"params": {"link_lengths_m": [0.2, 0.25, 0.1], "clock": "lockstep"}},
                          {"params": {"link_lengths_m": [0.4, 0.4], "transmission": [], "walls": [WALL]}}]}
    geo = fx.geometry_from_manifest(manifest)
    assert geo.links == [0.4, 0.4] and geo.transmission is None and [w.id for w in geo.walls] == ["top"]
    scene_file = tmp_path / "scene.toml"
    scene_file.write_text('[[walls]]\nid = "disk"\ntype = "circle"\ncenter_m = [0.1, 0.4]\nradius_m = 0.05\n')
    geo = fx.geometry_from_manifest({"nodes": [{"params": {"link_lengths_m": [0.3, 0.3], "scene_file": "scene.toml", "walls": []}}]},
                                    str(tmp_path))
    assert [w.id for w in geo.walls] == ["disk"]
    geo = fx.geometry_from_manifest({"nodes": [{"params": {"link_lengths_m": [0.2, 0.2, 0.2]}}]})
    assert geo.links == [0.2, 0.2, 0.2] and geo.walls == () and geo.joint_names == ["joint1", "joint2", "joint3"]


def test_without_the_sdk_the_launch_check_says_how_to_install_it(monkeypatch):
    from passive_haptics.nodes import foxglove_bridge

    monkeypatch.setitem(sys.modules, "foxglove", None)  # import foxglove raises ImportError
    with pytest.raises(ParameterError, match=r"pip install 'passive-haptics\[viz\]'"):
        foxglove_bridge.FoxgloveBridge.validate_params({})
    with pytest.raises(LaunchError, match=r"foxglove_bridge.*needs foxglove-sdk.*pip install 'passive-haptics\[viz\]'"):
        load_launch(os.path.join(REPO, "launch", "virtual_wall.toml"), {"viz": "foxglove"})
    load_launch(os.path.join(REPO, "launch", "virtual_wall.toml"), {"viz": "none"})  # the default needs nothing


def test_the_shipped_layout_shows_the_published_topics():
    import importlib.resources
    import json

    shipped = importlib.resources.files("passive_haptics.records") / "foxglove_layout.json"
    layout = json.loads(shipped.read_text())
    assert os.path.samefile(str(shipped), fx.LAYOUT_FILE)
    panels = {k.split("!")[0]: v for k, v in layout["configById"].items()}
    assert set(panels) == {"3D", "Plot", "RosOut", "RawMessages"}
    assert panels["3D"]["topics"]["/scene"]["visible"] and panels["3D"]["followTf"] == fx.WORLD_FRAME
    assert panels["RosOut"]["topicToRender"] == fx.LOG_TOPIC
    paths = [p["value"] for p in panels["Plot"]["paths"]]
    assert paths[0] == "wall_contact.penetration_m" and all(p.startswith(("wall_contact.", "brake_command.")) for p in paths)
    leaves = []

    def walk(node):
        if isinstance(node, str):
            leaves.append(node)
        else:
            walk(node["first"]), walk(node["second"])

    walk(layout["layout"])
    assert sorted(leaves) == sorted(layout["configById"])


def test_draw_scene_draws_every_entity(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    fx.draw_scene(fx.scene_update(geometry(), T0, state(), contact(), diagnostics()), ax)
    assert len(ax.lines) >= 5 and len(ax.patches) == 6  # two force arrows, four reference forces
    plt.close(fig)


def test_a_frame_depends_only_on_its_own_messages_whatever_was_built_before():
    # the scene's constant parts are built once and shared (walls, colours, the unit circle of the FME):
    # a frame must come out the same after frames of other states, in other geometries
    import orjson

    frames = fx.Frames(geometry())
    other = fx.Frames(fx.Geometry([0.25, 0.35], None, scene_from_dict({"walls": [dict(WALL, point_m=[0.0, 0.3])]})))

    def frame_json(fr, q, pattern):
        fr.take("joint_state", state(q))
        fr.take("wall_contact", contact())
        fr.take("planner_diagnostics", diagnostics(q, pattern))
        return [orjson.dumps(msg) for _, msg in fr.frame(T0)]

    first = frame_json(frames, Q_PAPER, (-1, 1))
    frame_json(other, [0.3, 1.9], (1, 0))
    frame_json(frames, [0.2, 1.4], (0, 1))
    assert frame_json(frames, Q_PAPER, (-1, 1)) == first
    scene = fx.scene_update(geometry(), T0, state(), contact(), diagnostics())
    assert orjson.dumps(scene) == first[0]  # as the module's functions build it, without the Frames
