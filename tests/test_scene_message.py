"""The scene as a typed message (messages/types.py Scene, environment/scene.py scene_fields / scene_of_fields):
every wall type crosses the bus as per-wall fields and comes back as the same walls, bit for bit; a bad message
is refused naming the field or the wall; a scene too large for its message is a launch error at the wall node."""

import msgpack
import pytest

from passive_haptics.environment import SceneError, contact, scene_fields, scene_from_dict, scene_of_fields
from passive_haptics.graph.node import ParameterError
from passive_haptics.messages import MessageError, Scene, decode, encode
from passive_haptics.nodes.wall import Wall

# every type and option, the scene-wide defaults, a normal that is not a unit vector, integers where floats go
TABLE = {
    "stiffness_N_m": 3000, "damping_N_s_m": 2.5,
    "walls": [
        {"id": "ceiling", "type": "half_plane", "point_m": [0, 0.45], "normal": [0.3, -0.7], "stiffness_N_m": 4000.0},
        {"type": "segment", "points_m": [[-0.1, 0.3], [0.1, 0.31]], "normal_side": "right"},
        {"id": "ridge", "type": "polyline", "points_m": [[-0.2, 0.5], [0.0, 0.55], [0.2, 0.5]], "max_depth_m": 0.02},
        {"id": "block", "type": "polygon", "points_m": [[0.3, 0.0], [0.4, 0.0], [0.4, 0.1], [0.3, 0.1]],
         "max_depth_m": 0.01},
        {"id": "ring", "type": "circle", "center_m": [0.0, 0.4], "radius_m": 0.2, "inside": True, "damping_N_s_m": 0},
        {"id": "disk", "type": "circle", "center_m": [-0.3, 0.2], "radius_m": 0.05},
    ],
}


def on_the_wire(fields: dict) -> dict:
    """The fields as a subscriber decodes them: a Scene message, encoded, decoded and validated."""
    body = Scene.make(scene_version=3, **fields, t_s=1.5, moving=False, update_period_s=0.01, heartbeat_period_s=0.5)
    return decode(encode(dict(body, stamp_ns=1, seq=0, source_stamp_ns=1)), Scene)


def test_every_wall_type_comes_back_as_the_same_walls_bit_for_bit():
    sent = scene_from_dict(TABLE)
    received = scene_of_fields(on_the_wire(scene_fields(TABLE)))
    assert received == sent  # dataclass equality: every float exactly
    assert [type(w).__name__ for w in received.walls] == ["HalfPlane", "Polyline", "Polyline", "Polygon", "Circle",
                                                         "Circle"]
    for x in ((0.0, 0.46), (0.0, 0.305), (0.0, 0.54), (0.35, 0.05), (0.0, 0.61), (-0.3, 0.21), (0.9, 0.9)):
        assert contact(received, x, (0.01, -0.02)) == contact(sent, x, (0.01, -0.02))


def test_the_fields_carry_the_defaults_applied_and_the_geometry_as_given():
    f = scene_fields(TABLE)
    assert f["wall_id"] == ["ceiling", "wall1", "ridge", "block", "ring", "disk"]
    assert f["stiffness_N_m"] == [4000.0, 3000.0, 3000.0, 3000.0, 3000.0, 3000.0]
    assert f["damping_N_s_m"] == [2.5, 2.5, 2.5, 2.5, 0.0, 2.5]
    assert f["max_depth_m"] == [0.0, 0.05, 0.02, 0.01, 0.0, 0.0]  # 0: unlimited; a thin wall's default 0.05 m
    assert f["point_count"] == [1, 2, 3, 4, 1, 1] and len(f["points_m"]) == 12
    assert f["normal"][0] == [0.3, -0.7] and f["normal"][1:] == [[0.0, 0.0]] * 5
    assert f["normal_side"] == ["", "right", "left", "", "", ""] and f["inside"] == [False] * 4 + [True, False]
    assert f["radius_m"] == [0.0] * 4 + [0.2, 0.05]
    assert scene_fields({"walls": []})["wall_id"] == []


def test_a_message_whose_arrays_disagree_is_refused_naming_the_field():
    f = scene_fields(TABLE)
    with pytest.raises(MessageError, match="walls"):
        on_the_wire(dict(f, radius_m=f["radius_m"][:-1]))  # one wall short: the length 'walls' of the message
    with pytest.raises(SceneError) as counts:
        scene_of_fields(on_the_wire(dict(f, point_count=[1, 2, 3, 4, 1, 2])))
    assert counts.value.key == "point_count"
    with pytest.raises(SceneError) as radius:
        scene_of_fields(on_the_wire(dict(f, radius_m=[0.0] * 4 + [-0.2, 0.05])), "scene.")
    assert radius.value.key == "scene.walls[4].radius_m"
    with pytest.raises(SceneError) as kind:
        scene_of_fields(on_the_wire(dict(f, wall_type=["half_plane", "segment", "polyline", "polygon", "circle",
                                                       "ellipse"])))
    assert kind.value.key == "walls[5].type"


def test_a_scene_too_large_for_its_message_is_a_parameter_error_of_the_wall_node():
    many = [{"id": f"w{i}", "type": "half_plane", "point_m": [0.0, 0.5 + i * 1e-3], "normal": [0.0, -1.0]}
            for i in range(1000)]
    with pytest.raises(ParameterError) as err:
        Wall.check_params(Wall.params_of({"walls": many}))
    assert err.value.key == "walls" and "too large for a Scene message (1000 walls, 1000 points)" in err.value.reason
    Wall.check_params(Wall.params_of({"walls": many[:60]}))  # within the bound


def test_the_message_is_plain_msgpack_of_typed_fields():
    raw = msgpack.unpackb(encode(dict(Scene.make(scene_version=1, **scene_fields(TABLE), t_s=0.0, moving=False,
                                                 update_period_s=0.01), stamp_ns=1, seq=0, source_stamp_ns=1)))
    assert raw["version"] == 2 and "scene_json" not in raw and raw["points_m"][0] == [0.0, 0.45]


def test_a_logged_scene_is_read_back_and_exported_as_typed_columns(tmp_path):
    from graphutil import phd_here
    from passive_haptics.records.mcaplog import LogReader, LogWriter

    log = str(tmp_path / "log.mcap")
    body = Scene.make(scene_version=1, **scene_fields(TABLE), t_s=0.0, moving=False, update_period_s=0.01)
    with LogWriter(log) as w:
        w.add_channel("scene", Scene)
        w.write("scene", dict(body, stamp_ns=1000, seq=0, source_stamp_ns=1000), 1000)
    (_, _, read), = LogReader(log).messages(["scene"])
    assert scene_of_fields(read) == scene_from_dict(TABLE)
    assert phd_here("log", "export", log, "--format", "csv", "--out", str(tmp_path / "csv")).returncode == 0
    header, row = (tmp_path / "csv" / "scene.csv").read_text().splitlines()[:2]
    columns = dict(zip(header.split(","), row.split(",")))
    assert columns["wall_id.0"] == "ceiling" and columns["points_m.11.0"] == "-0.3" and columns["radius_m.4"] == "0.2"
    assert phd_here("log", "export", log, "--format", "json-mcap", "--out", str(tmp_path / "x.mcap")).returncode == 0
    (_, _, again), = LogReader(str(tmp_path / "x.mcap")).messages(["scene"])
    assert scene_of_fields(again) == scene_from_dict(TABLE)


def v1_scene(scene_json: str) -> bytes:
    """A Scene as builds before version 2 recorded it: the scene table as JSON text."""
    return msgpack.packb({"type": "Scene", "version": 1, "stamp_ns": 5, "seq": 0, "source_stamp_ns": 5,
                          "scene_version": 1, "scene_json": scene_json, "t_s": 0.0, "moving": False,
                          "update_period_s": 0.01, "heartbeat_period_s": 0.5})


def test_a_version_1_scene_from_an_older_record_is_read_as_the_same_walls():
    """A log recorded before the typed scene replays and replans: its scenes are upgraded, not dropped as bad."""
    import json

    msg = decode(v1_scene(json.dumps(TABLE)), Scene)
    assert msg["version"] == 2 and "scene_json" not in msg
    assert scene_of_fields(msg) == scene_from_dict(TABLE)
    assert msg["heartbeat_period_s"] == 0.5 and msg["scene_version"] == 1


def test_a_version_1_scene_that_is_no_scene_table_is_refused_at_scene_json_and_unknown_versions_stay_refused():
    with pytest.raises(MessageError) as info:
        decode(v1_scene("[1, 2"), Scene)
    assert info.value.key == "scene_json"
    future = msgpack.unpackb(v1_scene("{}"))
    future["version"] = 9
    with pytest.raises(MessageError) as info:
        decode(msgpack.packb(future), Scene)
    assert info.value.key == "version"
