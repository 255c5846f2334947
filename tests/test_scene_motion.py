"""Walls that move (the wall node's scene over time) and the planner rendering contact against its scene."""

import time

import pytest

from passive_haptics.environment import SceneError, contact, moving_at, scene_at, scene_fields, scene_from_dict
from passive_haptics.graph.bus import ipc_endpoint
from passive_haptics.graph.node import NodeConfig
from passive_haptics.messages import MODE_RELEASED

FLOOR = {"id": "w", "type": "half_plane", "point_m": [0.0, 0.45], "normal": [0.0, -1.0]}


def test_a_moving_wall_is_translated_between_its_start_and_stop():
    table = {"walls": [dict(FLOOR, velocity_m_s=[0.0, -0.05], move_from_s=0.2, move_until_s=0.8),
                       {"id": "c", "type": "circle", "center_m": [0.1, 0.0], "radius_m": 0.05, "velocity_m_s": [0.1, 0.0]},
                       {"id": "p", "type": "polyline", "points_m": [[0.0, 0.0], [0.1, 0.0]]}]}
    at = {t: scene_at(table, t)["walls"] for t in (0.0, 0.5, 2.0)}
    assert at[0.0][0]["point_m"] == [0.0, 0.45] and at[0.5][0]["point_m"] == pytest.approx([0.0, 0.435])
    assert at[2.0][0]["point_m"] == pytest.approx([0.0, 0.42])  # stopped at move_until_s
    assert at[2.0][1]["center_m"] == pytest.approx([0.3, 0.0])  # no move_until_s: for ever
    assert at[2.0][2] == table["walls"][2]  # a static wall as it was
    assert not any(k.startswith("move") or k == "velocity_m_s" for w in at[0.5] for k in w)  # a static scene
    assert [moving_at({"walls": table["walls"][:1]}, t) for t in (0.1, 0.5, 0.9)] == [False, True, False]
    # the scene at a time is an ordinary scene: contact with the moved wall
    c = contact(scene_from_dict(scene_at(table, 2.0)), (0.0, 0.43))
    assert c.in_contact and c.wall_id == "w" and c.penetration_m == pytest.approx(0.01)


@pytest.mark.parametrize("extra, key", [
    ({"velocity_m_s": [0.0]}, "walls[0].velocity_m_s"),
    ({"move_from_s": 1.0}, "walls[0].move_from_s"),
    ({"velocity_m_s": [0.0, 1.0], "move_from_s": 1.0, "move_until_s": 0.5}, "walls[0].move_until_s"),
    ({"velocity_m_s": [0.0, 1.0], "move_from_s": -1.0}, "walls[0].move_from_s"),
])
def test_bad_motion_is_refused_naming_its_key(extra, key):
    with pytest.raises(SceneError) as exc:
        scene_from_dict({"walls": [dict(FLOOR, **extra)]})
    assert exc.value.key == key


def _planner(tmp_path):
    from passive_haptics.nodes.planner import Planner

    node = Planner(NodeConfig(name="planner", module="planner", run_dir=str(tmp_path),
                              pub_endpoint=ipc_endpoint(str(tmp_path), "pl"), clock="lockstep"))
    node.setup()
    out = []
    node.publish = lambda port, msg, source_stamp_ns=None: out.append((port, msg, source_stamp_ns))
    return node, out


def _state(q=(0.785398, 1.570796)):
    return {"stamp_ns": time.monotonic_ns(), "q_rad": list(q), "qdot_rad_s": [0.0, 0.0], "tau_h_N_m": [0.0, 0.0],
            "valid": [True, True]}


def _scene(version, y_m):
    return {"scene_version": version, **scene_fields({"walls": [dict(FLOOR, point_m=[0.0, y_m])]}),
            "stamp_ns": time.monotonic_ns(), "moving": False, "update_period_s": 0.01, "heartbeat_period_s": 0.5}


def test_the_planner_renders_each_state_against_the_newest_scene_and_logs_the_contact_after_the_command(tmp_path):
    node, out = _planner(tmp_path)
    first = _state()
    node.on_joint_state(first)  # no scene yet: released, never a command from no walls
    assert [(p, m["release_reason"]) for p, m, _ in out] == [("brake_command", "no_scene")]
    out.clear()
    node.on_scene(_scene(1, 0.45))  # the endpoint (0, 0.4243) is below the wall: free
    s = _state()
    node.on_joint_state(s)
    assert [p for p, _, _ in out] == ["brake_command", "wall_contact"] and all(src == s["stamp_ns"] for _, _, src in out)
    assert not out[1][1]["in_contact"]
    out.clear()
    node.on_scene(_scene(2, 0.42))  # the wall moved down past the endpoint
    node.on_joint_state(_state())
    assert [p for p, _, _ in out] == ["brake_command", "planner_diagnostics", "wall_contact"]
    wc = out[2][1]
    assert wc["in_contact"] and wc["closest_point_m"][1] == pytest.approx(0.42) and wc["penetration_m"] == pytest.approx(0.0043, abs=1e-4)
    assert out[0][1]["release_reason"] == "" and MODE_RELEASED not in out[0][1]["mode"]
    assert node.counters["scene_updates"] == 2
    node.on_scene(_scene(2, 0.0))  # the same version is the same scene (a heartbeat): not parsed again
    assert node.counters["scene_updates"] == 2
    node.close()


def test_a_stale_scene_is_released_never_rendered(tmp_path):
    """The scene's age against the period it declares (realtime clock; never on the lockstep clock), and its
    publisher's loss: each releases every brake (stale_scene) until a scene stamped after the loss comes."""
    from passive_haptics.nodes.planner import Planner

    def planner(clock, **params):
        params.setdefault("max_state_age_s", 60.0)  # the states fresh on a loaded machine too: only the scene ages
        node = Planner(NodeConfig(name="planner", module="planner", run_dir=str(tmp_path), params=params,
                                  pub_endpoint=ipc_endpoint(str(tmp_path), f"pl-{clock}-{len(params)}"), clock=clock,
                                  connect={"scene": ["ipc:///wall"]}))
        node.setup()
        out = []
        node.publish = lambda port, msg, source_stamp_ns=None: out.append(msg)
        return node, out

    def reason(node, out, scene_age_s, moving=False):
        scene = dict(_scene(1, 0.42), stamp_ns=time.monotonic_ns() - int(scene_age_s * 1e9), moving=moving)
        node.on_scene(scene)
        out.clear()
        node.on_joint_state(_state())
        return out[0]["release_reason"]

    node, out = planner("realtime")
    # static: 3 heartbeats of 0.5 s; moving: 3 updates of 10 ms
    assert [reason(node, out, 0.0), reason(node, out, 2.0), reason(node, out, 0.2), reason(node, out, 0.2, True)] == \
        ["", "stale_scene", "", "stale_scene"]
    assert reason(node, out, 0.02, True) == ""
    fixed, fixed_out = planner("realtime", max_scene_age_s=5.0)  # declared: the scene's periods do not matter
    assert [reason(fixed, fixed_out, 2.0), reason(fixed, fixed_out, 6.0)] == ["", "stale_scene"]
    lockstep, lockstep_out = planner("lockstep")  # device time does not pass between samples: never stale by age
    assert reason(lockstep, lockstep_out, 60.0) == ""
    # the publisher gone: released, on either clock, whatever the scene's age; a scene sent before the loss (still
    # queued) does not end it, the first one stamped after it does
    for n, o in ((node, out), (lockstep, lockstep_out)):
        before = dict(_scene(1, 0.42), stamp_ns=time.monotonic_ns())
        n.on_publisher_lost("ipc:///other")  # another publisher of the planner's (the device): not the scene's
        assert reason(n, o, 0.0) == ""
        n.on_publisher_lost("ipc:///wall")
        n.on_scene(before)
        o.clear()
        n.on_joint_state(_state())
        assert o[0]["release_reason"] == "stale_scene" and o[0]["torque_N_m"] == [0.0, 0.0]
        assert reason(n, o, 0.0) == ""  # a new scene: the wall node is back
        assert n.counters["scene_publisher_lost"] == 1
    for n in (node, fixed, lockstep):
        n.close()


def test_three_hop_a_lost_wall_contact_publisher_releases_each_state(tmp_path):
    """contact_node = wall: the wall node renders; once its wall_contact publisher is gone each state is released
    (stale_scene), and a contact sent before the loss never re-engages a brake after those releases."""
    from passive_haptics.nodes.planner import Planner

    node = Planner(NodeConfig(name="planner", module="planner", run_dir=str(tmp_path), params={"contact_node": "wall", "max_state_age_s": 60.0},
                              pub_endpoint=ipc_endpoint(str(tmp_path), "pl3"), clock="realtime",
                              connect={"wall_contact": ["ipc:///wall"], "joint_state": ["ipc:///device"]}))
    node.setup()
    out = []
    node.publish = lambda port, msg, source_stamp_ns=None: out.append((msg, source_stamp_ns)) if port == "brake_command" else None

    def contact(js):
        return {"source_stamp_ns": js["stamp_ns"], "stamp_ns": time.monotonic_ns(), "endpoint_m": [0.0, 0.4243],
                "in_contact": True, "wall_id": "w", "penetration_m": 0.001, "normal": [0.0, -1.0],
                "closest_point_m": [0.0, 0.4253], "force_desired_N": [0.0, -2.0]}

    s1 = _state()
    node.on_joint_state(s1)
    early = contact(s1)  # computed before the wall died, delivered after
    node.on_publisher_lost("ipc:///device")  # not wall_contact's publisher
    node.on_publisher_lost("ipc:///wall")
    s2 = _state()
    node.on_joint_state(s2)
    assert [(m["release_reason"], src) for m, src in out] == [("stale_scene", s2["stamp_ns"])]
    node.on_wall_contact(early)
    assert len(out) == 1
    s3 = _state()
    node.on_joint_state(s3)  # still gone: released, nothing stored to pair
    node.on_wall_contact(contact(s3))  # a contact stamped after the loss: the wall node is back
    assert [m["release_reason"] for m, _ in out] == ["stale_scene", "stale_scene"] and node.contact_lost_ns is None
    s4 = _state()
    node.on_joint_state(s4)
    node.on_wall_contact(contact(s4))
    assert out[-1][1] == s4["stamp_ns"] and out[-1][0]["release_reason"] == ""
    node.close()
