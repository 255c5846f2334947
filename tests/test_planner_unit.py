"""The planner node's guards, one state at a time, without a transport: what it refuses to plan on (a stale
state, a state with any invalid joint, the wrong joint count, no scene, a contact whose state it never saw)
and the exact release it sends instead."""

import math
import time

import pytest

from passive_haptics.environment import scene_fields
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
        node.close()


def state(stamp_ns=None, valid=(True, True), q=Q, qdot=(0.0, 0.0), tau_h=(0.0, 0.0)):
    return {"stamp_ns": time.monotonic_ns() if stamp_ns is None else stamp_ns, "q_rad": list(q),
            "qdot_rad_s": list(qdot), "tau_h_N_m": list(tau_h), "valid": list(valid)}


def scene(version=1, wall=WALL):
    # a static scene as the wall node sends it: 2 Hz heartbeats, its header's stamp now
    return {"scene_version": version, **scene_fields({"walls": [wall]}), "stamp_ns": time.monotonic_ns(),
            "moving": False, "update_period_s": 0.0, "heartbeat_period_s": 0.5}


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


# -- the three-hop loop (contact_node = "wall"): contacts paired with their states by source stamp ---------------
LOCK_CONTACT = {"in_contact": True, "penetration_m": 0.002, "normal": [0.0, 1.0], "force_desired_N": [2.0, 2.0],
                "endpoint_m": [0.0, 0.4243], "wall_id": "w", "closest_point_m": [0.0, 0.4243]}
LOCK_TAU_H = (0.5, 0.3)  # Fig. 7(a): the hand pushes down-left, 1.18 N along the wall
LOCK_Q = (math.pi / 4, math.pi / 2)  # exactly: SDOF line 1 runs along the wall (tests/test_guard.py)


def contact(stamp, **fields):
    return {**LOCK_CONTACT, "source_stamp_ns": stamp, **fields}


def test_a_contact_before_its_state_waits_for_it(planner):
    node, out = planner(contact_node="wall", link_lengths_m=[0.3, 0.3])
    s = state(q=LOCK_Q, tau_h=LOCK_TAU_H)
    node.on_wall_contact(contact(s["stamp_ns"]))
    assert out == [] and node.waiting is not None
    node.on_joint_state(s)  # its state comes: planned at once
    (cmd, src), = commands(out)
    assert src == s["stamp_ns"] and cmd["release_reason"] == "" and node.waiting is None


def test_a_second_contact_without_a_state_releases_the_first(planner):
    node, out = planner(contact_node="wall", link_lengths_m=[0.3, 0.3])
    first, second = time.monotonic_ns(), time.monotonic_ns() + 1
    node.on_wall_contact(contact(first))
    node.on_wall_contact(contact(second))
    assert_released(out, first, "unpaired_contact")
    assert node.counters["unpaired_contacts"] == 1 and node.waiting["source_stamp_ns"] == second


def test_the_remembered_states_are_bounded(planner):
    from passive_haptics.nodes.planner import KEEP_STATES

    node, out = planner(contact_node="wall", link_lengths_m=[0.3, 0.3])
    states = [state(stamp_ns=1_000 + k) for k in range(KEEP_STATES + 1)]
    for s in states:
        node.on_joint_state(s)
    assert len(node.states) == KEEP_STATES == len(node.order) and states[0]["stamp_ns"] not in node.states
    assert states[1]["stamp_ns"] in node.states


def test_a_failure_while_planning_a_paired_contact_releases_then_raises(planner):
    node, out = planner(contact_node="wall", link_lengths_m=[0.3, 0.3])
    s = state()
    node.on_joint_state(s)
    with pytest.raises(Exception):
        node.on_wall_contact(contact(s["stamp_ns"], force_desired_N="north"))
    assert_released(out, s["stamp_ns"], "planner_error")


@pytest.mark.parametrize("locking_guard", [True, False])
def test_the_locking_guard_releases_brake_0_after_its_hold_samples(planner, locking_guard):
    """Every brake stuck in the wall of Fig. 7(a), the verdict impossible, the hand pushing along the wall:
    after guard_hold_samples states the guard releases brake 0 (Section 5) with reason 'locking_guard'; without
    the guard both keep holding."""
    node, out = planner(contact_node="wall", link_lengths_m=[0.3, 0.3], guard_hold_samples=3,
                        locking_guard=locking_guard, diagnostics_rate_hz=0.0)
    for _k in range(4):
        s = state(q=LOCK_Q, tau_h=LOCK_TAU_H)
        node.on_joint_state(s)
        node.on_wall_contact(contact(s["stamp_ns"]))
    cmds = [c for c, _ in commands(out)]
    assert all(c["mode"] == [2, 2] for c in cmds[:2])  # stick, stick
    if locking_guard:
        assert [c["release_reason"] for c in cmds] == ["", "", "locking_guard", "locking_guard"]
        assert cmds[2]["mode"] == [MODE_RELEASED, 2] and cmds[2]["torque_N_m"][0] == 0.0
        assert cmds[2]["torque_N_m"][1] < 0.0  # brake 1 still holds: its capacity, signed as τ_Cd2 < 0
        assert node.counters["guard_activations"] == 1
    else:
        assert [c["release_reason"] for c in cmds] == [""] * 4 and all(c["mode"] == [2, 2] for c in cmds)
        assert "guard_activations" not in node.counters
    assert all(c["torque_N_m"][1] == pytest.approx(-0.8485, abs=1e-3) for c in cmds)  # capacity |τ_Cd2| = |Jᵀ F|₂


def test_leaving_the_wall_resets_the_guard(planner):
    node, out = planner(contact_node="wall", link_lengths_m=[0.3, 0.3], guard_hold_samples=3)
    for _k in range(2):
        s = state(q=LOCK_Q, tau_h=LOCK_TAU_H)
        node.on_joint_state(s)
        node.on_wall_contact(contact(s["stamp_ns"]))
    s = state(q=LOCK_Q, tau_h=LOCK_TAU_H)
    node.on_joint_state(s)
    node.on_wall_contact(contact(s["stamp_ns"], in_contact=False))
    assert commands(out)[-1][0]["mode"] == [MODE_FREE, MODE_FREE] and node.guard.locked_samples == 0
    for _k in range(2):
        s = state(q=LOCK_Q, tau_h=LOCK_TAU_H)
        node.on_joint_state(s)
        node.on_wall_contact(contact(s["stamp_ns"]))
    assert all(c["release_reason"] == "" for c, _ in commands(out))  # 2 + 2 locked states: not 3 in a row


def test_diagnostics_of_a_planned_state(planner):
    node, out = planner(contact_node="wall", link_lengths_m=[0.3, 0.3], diagnostics_rate_hz=1000.0)
    s = state(q=LOCK_Q, tau_h=LOCK_TAU_H)
    node.on_joint_state(s)
    node.on_wall_contact(contact(s["stamp_ns"]))
    assert [p for p, _, _ in out] == ["brake_command", "planner_diagnostics"]
    _, d, src = out[1]
    assert src == s["stamp_ns"] and d["force_desired_N"] == [2.0, 2.0] and d["guidance_possible"] is False
    assert d["reference_labels"] == ["A", "B", "C", "D"] and len(d["reference_forces_N"]) == 4
    assert d["cvt_ratio"] == 0.0 and d["displayable"] == out[0][1]["displayable"]
    assert d["force_displayed_N"] != [0.0, 0.0] and d["angle_error_rad"] >= 0.0



def test_cvt_mode_planner_sets_k_in_contact_and_holds_it_out_of_contact(planner):
    """design cvt, cvt_mode planner: one cvt_ratio per state right after its brake_command (same source
    stamp): in contact the ratio toward F_Cd (Fig. 11) within the actuator's range, out of contact and on a
    release the last one held."""
    node, out = planner(design="cvt", cvt_mode="planner", cvt_ratio=1.0)
    node.on_scene(scene())
    ratios = []
    for q in (Q, [0.5, 1.2]):
        s = state(q=q)
        node.on_joint_state(s)
        ports = [p for p, _, _ in out]
        assert ports[:2] == ["brake_command", "cvt_ratio"] and out[1][2] == s["stamp_ns"]
        ratios.append(out[1][1]["cvt_ratio"])
        out.clear()
    assert 0.5 <= ratios[0] <= 4.0 and 0.5 <= ratios[1] <= 4.0 and ratios[0] != 1.0 and ratios[0] != ratios[1]
    node.on_scene(scene(2, wall=dict(WALL, point_m=[0.0, 0.9])))  # the endpoint is below the wall now: free
    node.on_joint_state(state(q=[0.5, 1.2]))
    assert [p for p, _, _ in out][:2] == ["brake_command", "cvt_ratio"] and out[1][1]["cvt_ratio"] == ratios[1]
    out.clear()
    node.on_joint_state(state(valid=(False, True)))  # a release: the ratio held too
    assert [(p, m.get("cvt_ratio")) for p, m, _ in out][:2] == [("brake_command", None), ("cvt_ratio", ratios[1])]


def test_without_cvt_mode_planner_no_ratio_is_sent(planner):
    node, out = planner(design="cvt", cvt_ratio=1.0)
    node.on_scene(scene())
    node.on_joint_state(state())
    assert "cvt_ratio" not in [p for p, _, _ in out] and "cvt_ratio" not in Planner.ports_for(node.params)[0]
    assert "cvt_ratio" in Planner.ports_for(Planner.params_of({"design": "cvt", "cvt_mode": "planner"}))[0]


def test_the_ports_of_each_loop():
    two_hop = Planner.ports_for(Planner.params_of({}))
    three_hop = Planner.ports_for(Planner.params_of({"contact_node": "wall"}))
    assert set(two_hop[0]) == {"brake_command", "wall_contact", "planner_diagnostics"}
    assert set(two_hop[1]) == {"joint_state", "scene"} and not two_hop[1]["scene"].wakes
    assert set(three_hop[0]) == {"brake_command", "planner_diagnostics"}
    assert set(three_hop[1]) == {"joint_state", "wall_contact"} and not three_hop[1]["joint_state"].latest


def test_every_release_restarts_the_stick_slip_estimate(planner):
    """stick_filter = window: a released sample (here: no scene yet, then a scene past its age) leaves no
    window behind, so the first estimate after the gap spans no unplanned samples."""
    node, out = planner(stick_filter="window")
    node.on_joint_state(state())  # no scene: released
    assert node.decision.state is None
    node.on_scene(scene())
    for _ in range(3):
        node.on_joint_state(state())
    assert node.decision.state is not None
    node.on_scene(dict(scene(), stamp_ns=time.monotonic_ns() - 10_000_000_000))  # a scene past its age
    node.on_joint_state(state())
    assert commands(out)[-1][0]["release_reason"] == "stale_scene" and node.decision.state is None
