"""The planner node's guards, one state at a time, without a transport: what it refuses to plan on (a stale
state, a state with any invalid joint, the wrong joint count, no scene, a contact whose state it never saw)
and the exact release it sends instead."""

import json
import time

import pytest

from passive_haptics.graph.bus import ipc_endpoint
from passive_haptics.graph.node import NodeConfig
from passive_haptics.messages import MODE_FREE, MODE_RELEASED
from passive_haptics.nodes.planner import Planner

Q = [0.785398, 1.570796]  # the endpoint (0, 0.4243) of the default arm: a wall at y = 0.42 is in contact
WALL = {"id": "w", "type": "half_plane", "point_m": [0.0, 0.42], "normal": [0.0, -1.0]}


@pytest.fixture
def planner(tmp_path):
    """A planner on the realtime clock, its published messages as (port, message, source stamp)."""
    made = []

    def make(**params):
        node = Planner(NodeConfig(name="planner", module="planner", run_dir=str(tmp_path),
                                  pub_endpoint=ipc_endpoint(str(tmp_path), f"pl{len(made)}"), clock="realtime",
                                  params=params))
        node.setup()
        out = []
        node.publish = lambda port, msg, source_stamp_ns=None: out.append((port, msg, source_stamp_ns))
        made.append(node)
        return node, out

    yield make
    for node in made:
        node._pub.close()
        node._sub.close()


def state(stamp_ns=None, valid=(True, True), q=Q, qdot=(0.0, 0.0), tau_h=(0.0, 0.0)):
    return {"stamp_ns": time.monotonic_ns() if stamp_ns is None else stamp_ns, "q_rad": list(q),
            "qdot_rad_s": list(qdot), "tau_h_N_m": list(tau_h), "valid": list(valid)}


def scene(version=1, wall=WALL):
    return {"scene_version": version, "scene_json": json.dumps({"walls": [wall]})}


def commands(out):
    return [(m, src) for port, m, src in out if port == "brake_command"]


def assert_released(out, stamp, reason, n=2):
    (cmd, src), = commands(out)
    assert cmd["release_reason"] == reason
    assert cmd["torque_N_m"] == [0.0] * n and cmd["mode"] == [MODE_RELEASED] * n and not cmd["displayable"]
    assert src == stamp


def test_a_stale_state_is_released_as_stale_and_nothing_else(planner):
    """A state older than max_state_age_s (by its stamp, on the realtime clock) gets one release with the
    reason 'stale_state' exactly, in contact as out of it; the same state fresh is planned."""
    node, out = planner(max_state_age_s=0.5)
    node.on_scene(scene())
    old = time.monotonic_ns() - 10_000_000_000  # 10 s old: stale whatever the machine's load
    node.on_joint_state(state(old))
    assert_released(out, old, "stale_state")
    assert node.counters["releases_stale_state"] == 1
    assert [p for p, _, _ in out] == ["brake_command", "wall_contact"]  # the contact still logged, after it
    out.clear()
    fresh = state()
    node.on_joint_state(fresh)
    (cmd, src), = commands(out)
    assert cmd["release_reason"] == "" and MODE_RELEASED not in cmd["mode"] and src == fresh["stamp_ns"]


def test_a_stale_state_out_of_contact_is_released_not_freed(planner):
    node, out = planner(max_state_age_s=0.5)
    node.on_scene(scene(wall=dict(WALL, point_m=[0.0, 0.45])))  # the endpoint is below the wall: free
    old = time.monotonic_ns() - 10_000_000_000
    node.on_joint_state(state(old))
    assert_released(out, old, "stale_state")
    out.clear()
    node.on_joint_state(state())
    (cmd, _), = commands(out)
    assert cmd["mode"] == [MODE_FREE, MODE_FREE] and cmd["release_reason"] == "" and cmd["displayable"]


def test_a_state_from_the_future_is_stale(planner):
    node, out = planner(max_state_age_s=0.5)
    node.on_scene(scene())
    ahead = time.monotonic_ns() + 10_000_000_000
    node.on_joint_state(state(ahead))
    assert_released(out, ahead, "stale_state")


@pytest.mark.parametrize("valid", [(True, False), (False, True), (False, False)])
def test_a_state_with_any_invalid_joint_is_released(planner, valid):
    """One invalid joint is enough (a CAN fault marks every joint at once; a single board's fault does not):
    the other joint's valid sample is never planned on."""
    node, out = planner()
    node.on_scene(scene())
    s = state(valid=valid)
    node.on_joint_state(s)
    assert_released(out, s["stamp_ns"], "invalid_state")
    assert node.counters["releases_invalid_state"] == 1


def test_an_invalid_state_that_is_also_stale_is_released_as_invalid(planner):
    node, out = planner(max_state_age_s=0.5)
    node.on_scene(scene())
    old = time.monotonic_ns() - 10_000_000_000
    node.on_joint_state(state(old, valid=(True, False)))
    assert_released(out, old, "invalid_state")


def test_no_scene_yet_releases_and_logs_no_contact(planner):
    node, out = planner()
    s = state()
    node.on_joint_state(s)
    assert_released(out, s["stamp_ns"], "no_scene")
    assert [p for p, _, _ in out] == ["brake_command"] and node.counters["releases_no_scene"] == 1


def test_the_wrong_joint_count_releases_every_joint_of_the_state(planner):
    node, out = planner()
    node.on_scene(scene())
    s = {"stamp_ns": time.monotonic_ns(), "q_rad": [0.1, 0.2, 0.3], "qdot_rad_s": [0.0] * 3, "tau_h_N_m": [0.0] * 3,
         "valid": [True] * 3}
    node.on_joint_state(s)
    assert_released(out, s["stamp_ns"], "wrong_joint_count", n=3)
    assert node.counters["releases_wrong_joint_count"] == 1


def test_a_failure_while_planning_releases_then_raises(planner):
    node, out = planner()
    node.on_scene(scene())
    s = state(q=["a", "b"])  # not angles: the contact cannot be computed
    with pytest.raises(Exception):
        node.on_joint_state(s)
    assert_released(out, s["stamp_ns"], "planner_error")


def test_in_contact_the_command_holds_with_the_capacity_signed_as_the_desired_torque(planner):
    """At rest in the wall every brake sticks (Eqs. 3-4), each commanded its capacity with the sign of its
    desired torque τ_Cd = Jᵀ F_Cd (F_Cd along +y here: out of the wall, which is below the endpoint's y)."""
    node, out = planner()
    node.on_scene(scene())
    s = state()
    node.on_joint_state(s)
    (cmd, src), = commands(out)
    wc = next(m for p, m, _ in out if p == "wall_contact")
    assert wc["in_contact"] and src == s["stamp_ns"] and cmd["release_reason"] == ""
    plan = [(t, m) for t, m in zip(cmd["torque_N_m"], cmd["mode"])]
    assert all(m != MODE_RELEASED and m != MODE_FREE for _, m in plan) and any(t != 0.0 for t, _ in plan)
