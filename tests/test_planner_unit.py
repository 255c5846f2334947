"""The planner node's guards, one state at a time, without a transport: what it refuses to plan on (a stale
state, a state with any invalid joint, the wrong joint count, no scene, a contact whose state it never saw)
and the exact release it sends instead."""

import math
import time

import pytest

from passive_haptics.environment import scene_fields
from passive_haptics.graph.bus import ipc_endpoint
from passive_haptics.graph.node import NodeConfig
from passive_haptics.mechanism import endpoint_and_jacobian
from passive_haptics.messages import MODE_FREE, MODE_RELEASED, JointState, Scene
from passive_haptics.nodes.planner import Planner
from nodeharness import TEST_ENDPOINT, NodeHarness

Q = [0.785398, 1.570796]  # the endpoint (0, 0.4243) of the default arm: a wall at y = 0.42 is in contact
WALL = {"id": "w", "type": "half_plane", "point_m": [0.0, 0.42], "normal": [0.0, -1.0]}


@pytest.fixture
def planner(tmp_path):
    """A planner on the realtime clock, its published messages as (port, message, source stamp); a state is stale
    after 60 s unless the test says otherwise."""
    made = []

    def make(connect=None, **params):
        params.setdefault("max_state_age_s", 60.0)  # fresh on a loaded machine too (5 ms by default); stale: 10 s old
        node = Planner(NodeConfig(name="planner", module="planner", run_dir=str(tmp_path),
                                  pub_endpoint=ipc_endpoint(str(tmp_path), f"pl{len(made)}"), clock="realtime",
                                  params=params, connect=connect or {}))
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
    assert cmd["torque_N_m"] == [0.0] * n and cmd["mode"] == [MODE_RELEASED] * n and cmd["displayable"] is False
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


@pytest.mark.parametrize("normal", [[0.0, 0.0], [0.0, 2.0], [float("nan"), 1.0]])
def test_a_contact_whose_normal_is_not_a_unit_vector_is_released_never_planned(planner, normal):
    """A wall_contact in contact with a zero, a long or a NaN normal (a wall node's bug): no wall to plan the
    brakes against, whether or not the locking guard would have read it; the state is released with its reason."""
    for guard in (True, False):
        node, out = planner(contact_node="wall", link_lengths_m=[0.3, 0.3], locking_guard=guard)
        s = state(q=LOCK_Q, tau_h=LOCK_TAU_H)
        node.on_joint_state(s)
        node.on_wall_contact(contact(s["stamp_ns"], normal=normal))
        assert_released(out, s["stamp_ns"], "invalid_contact")
        assert node.counters["releases_invalid_contact"] == 1 and node.counters["handler_errors"] == 0
        assert node.info == f"wall_contact normal {normal} is not a unit vector: releasing"
        node.on_wall_contact(contact(s["stamp_ns"], normal=[0.0, 1.0 + 1e-9]))  # a unit normal, rounded: planned
        assert commands(out)[-1][0]["release_reason"] == ""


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


# -- what each planned or released state carries, field by field --------------------------------------------------
def test_out_of_contact_every_brake_is_free_with_zero_torque(planner):
    node, out = planner()
    node.on_scene(scene(wall=dict(WALL, point_m=[0.0, 0.45])))  # the endpoint is below the wall: free
    s = state()
    node.on_joint_state(s)
    (cmd, src), = commands(out)
    assert cmd["torque_N_m"] == [0.0, 0.0] and cmd["mode"] == [MODE_FREE, MODE_FREE] and cmd["displayable"] is True
    assert cmd["release_reason"] == "" and src == s["stamp_ns"]


def test_a_stale_scene_releases_the_state_it_was_rendered_for(planner):
    node, out = planner()
    node.on_scene(dict(scene(), stamp_ns=time.monotonic_ns() - 10_000_000_000))  # 10 s: past 3 heartbeats
    s = state()
    node.on_joint_state(s)
    assert_released(out, s["stamp_ns"], "stale_scene")
    assert node.counters["releases_stale_scene"] == 1


def test_a_state_seen_twice_is_remembered_once_and_forgotten_without_error(planner):
    """Three-hop: a duplicated joint_state (the same stamp twice) leaves two entries in the order of states; the
    second one's turn to be forgotten comes after the first removed the state: nothing to remove, no error."""
    from passive_haptics.nodes.planner import KEEP_STATES

    node, out = planner(contact_node="wall", link_lengths_m=[0.3, 0.3])
    twice = state(stamp_ns=500)
    node.on_joint_state(twice)
    node.on_joint_state(twice)
    for k in range(KEEP_STATES):
        node.on_joint_state(state(stamp_ns=1_000 + k))
    assert 500 not in node.states and len(node.states) == KEEP_STATES and out == []


def harness_state(n=2, q=Q):
    return JointState.make(q_rad=list(q)[:n] + [0.1] * (n - len(q)), qdot_rad_s=[0.0] * n, tau_h_N_m=[0.0] * n,
                           valid=[True] * n)


def harness_scene(version=1, wall=WALL):
    return Scene.make(scene_version=version, **scene_fields({"walls": [wall]}), t_s=0.0, moving=False,
                      update_period_s=0.0, heartbeat_period_s=0.5)


def test_the_wrong_joint_count_warns_with_both_counts_once_per_second(capsys):
    """The warning names the state's joints and the arm's; one key for every wrong count, so a stream of them
    (3, then 4 joints) writes one line a second (simulated time stands still here), not one per count."""
    with NodeHarness(Planner) as h:
        h.publish("scene", harness_scene())
        h.publish("joint_state", harness_state(3))
        h.publish("joint_state", harness_state(4))
        assert h.node.info == "joint_state has 4 joints, link_lengths_m has 2: releasing"
        assert [c["release_reason"] for c in h.published("brake_command")] == ["wrong_joint_count"] * 2
    lines = [ln for ln in capsys.readouterr().err.splitlines() if "joints" in ln]
    assert lines == ["[node] joint_state has 3 joints, link_lengths_m has 2: releasing"]


# -- the scene's publisher lost: the loss ends only with a scene stamped after it --------------------------------
def test_a_scene_stamped_at_the_instant_of_the_loss_does_not_end_it(capsys):
    """A scene stamped at the very instant of the loss (one queued since then) does not end the loss, the one
    stamped a nanosecond later does. Two publishers of the scene lost within a second: one warning line."""
    with NodeHarness(Planner, publishers={"scene": ["inproc://wall-b"]}) as h:
        h.publish("scene", harness_scene())
        h.publish("joint_state", harness_state())  # the scene is read when a state comes
        assert h.published("brake_command")[-1]["release_reason"] == ""
        h.advance(0.001)
        h.node.on_publisher_lost(TEST_ENDPOINT)
        h.node.on_publisher_lost("inproc://wall-b")
        assert h.node.counters["scene_publisher_lost"] == 2
        assert h.node.info == ("the scene's publisher is gone (inproc://wall-b): releasing every state until a new "
                               "scene comes")
        lost = h.node.contact_lost_ns
        h.node.on_scene(dict(harness_scene(2), stamp_ns=lost))  # stamped at the loss: no sign the wall is back
        h.publish("joint_state", harness_state())
        assert h.published("brake_command")[-1]["release_reason"] == "stale_scene"
        h.node.on_scene(dict(harness_scene(2), stamp_ns=lost + 1))
        h.publish("joint_state", harness_state())
        assert h.published("brake_command")[-1]["release_reason"] == "" and h.node.contact_lost_ns is None
    lines = [ln for ln in capsys.readouterr().err.splitlines() if "publisher is gone" in ln]
    assert lines == [f"[node] the scene's publisher is gone ({TEST_ENDPOINT}): releasing every state until a new scene comes"]


def test_three_hop_a_contact_stamped_at_the_instant_of_the_loss_does_not_end_it(planner):
    node, out = planner(contact_node="wall", link_lengths_m=[0.3, 0.3], connect={"wall_contact": ["ipc:///wall"]})
    node.on_publisher_lost("ipc:///wall")
    lost = node.contact_lost_ns
    s = state(q=LOCK_Q, tau_h=LOCK_TAU_H)
    node.on_wall_contact(dict(contact(s["stamp_ns"]), stamp_ns=lost))
    assert node.contact_lost_ns == lost and node.waiting is None and out == []
    node.on_wall_contact(dict(contact(s["stamp_ns"]), stamp_ns=lost + 1))
    assert node.contact_lost_ns is None


# -- planner_diagnostics ------------------------------------------------------------------------------------------
def test_diagnostics_carry_the_cone_the_displayed_force_and_a_possible_verdict(planner):
    """A contact whose Fig. 9 verdict is possible: the diagnostics say so; the cone's edges are the reference forces the plan's mask selects."""
    from passive_haptics.mechanism import plan_brake_torques

    node, out = planner(contact_node="wall", link_lengths_m=[0.3, 0.3], diagnostics_rate_hz=1000.0)
    tau_h = (0.05, -0.03)  # Fig. 9: this push's signed tangents leave the wall (possible)
    qdot = (0.5, 0.5)  # both brakes slip: two edges of the cone
    s = state(q=LOCK_Q, qdot=qdot, tau_h=tau_h)
    node.on_joint_state(s)
    node.on_wall_contact(contact(s["stamp_ns"]))
    (_, d, _), = [o for o in out if o[0] == "planner_diagnostics"]
    _, J = endpoint_and_jacobian([0.3, 0.3], LOCK_Q)
    plan = plan_brake_torques(J, list(qdot), list(tau_h), LOCK_CONTACT["force_desired_N"], 0.02, "nearest_reference")
    refs = [list(r) for r in plan.reference_forces]
    assert d["guidance_possible"] is True
    assert d["reference_forces_N"] == refs  # the same operations on the same state: the same floats
    assert d["cone_edges_N"] == [r for r, m in zip(refs, plan.cone_mask) if m] and len(d["cone_edges_N"]) == 2
    assert d["force_displayed_N"] == pytest.approx(list(plan.force))
    assert d["angle_error_rad"] == pytest.approx(float(plan.angle_error))


def test_a_diagnostics_failure_is_counted_and_warned_after_the_command(planner):
    node, out = planner(contact_node="wall", link_lengths_m=[0.3, 0.3], diagnostics_rate_hz=1000.0)
    sent = node.publish

    def publish(port, msg, source_stamp_ns=None):
        if port == "planner_diagnostics":
            raise OSError("disk full")
        sent(port, msg, source_stamp_ns)

    node.publish = publish
    s = state(q=LOCK_Q, tau_h=LOCK_TAU_H)
    node.on_joint_state(s)
    node.on_wall_contact(contact(s["stamp_ns"]))
    (cmd, src), = commands(out)
    assert src == s["stamp_ns"] and cmd["release_reason"] == ""
    assert node.counters["diagnostics_errors"] == 1 and "planner_errors" not in node.counters
    assert node.info == "planner_diagnostics not published: OSError: disk full"


# -- the tendon arm's CVT: each state in the ratio k it carries (0 or none: the design's own) ---------------------
K_DESIGN, K_STATE = 2.0, 3.0
BETA = (math.pi / 4, math.pi / 2)  # brake angles; the joints' θ = T(k) β differ with k


def T_at(k):
    from passive_haptics.device.designs import design

    return design("cvt", K_DESIGN).transmission_rows_at(k)


def test_each_state_is_rendered_in_the_cvt_ratio_it_carries(planner):
    """Two-hop: the contact (the endpoint the wall sees) of a state with cvt_ratio k is at T(k) β; of a state
    without one (0), at the design's own k."""
    node, out = planner(design="cvt", cvt_ratio=K_DESIGN)
    node.on_scene(scene(wall=dict(WALL, point_m=[0.0, 2.0])))  # far away: free, the endpoint still reported
    for k in (K_STATE, None):
        s = dict(state(q=BETA), **({"cvt_ratio": k} if k else {}))
        node.on_joint_state(s)
        (x, _), = [endpoint_and_jacobian([0.3, 0.3], BETA, T_at(k or K_DESIGN))]
        wc = [m for p, m, _ in out if p == "wall_contact"][-1]
        assert wc["endpoint_m"] == pytest.approx(list(x), abs=1e-12)
    ends = [m["endpoint_m"] for p, m, _ in out if p == "wall_contact"]
    assert ends[0] != pytest.approx(ends[1], abs=1e-3)  # k matters here


@pytest.mark.parametrize("k", [K_STATE, None])
def test_three_hop_plans_each_state_in_the_cvt_ratio_it_carries(planner, k):
    """Three-hop (J from the state, not from the wall node): at rest every brake sticks and holds its capacity
    |τ_Cd| signed as τ_Cd = J_β(k)ᵀ F_Cd (Eqs. 3-5), J_β at the state's k, or the design's without one."""
    node, out = planner(contact_node="wall", design="cvt", cvt_ratio=K_DESIGN, diagnostics_rate_hz=1000.0)
    s = dict(state(q=BETA), **({"cvt_ratio": k} if k else {}))
    node.on_joint_state(s)
    node.on_wall_contact(contact(s["stamp_ns"]))
    (cmd, _), = commands(out)
    _, J = endpoint_and_jacobian([0.3, 0.3], BETA, T_at(k or K_DESIGN))
    tau_cd = [J[0][i] * 2.0 + J[1][i] * 2.0 for i in range(2)]  # F_Cd = (2, 2)
    assert cmd["mode"] == [2, 2] and cmd["torque_N_m"] == pytest.approx(tau_cd, rel=1e-9)
    (_, d, _), = [o for o in out if o[0] == "planner_diagnostics"]
    assert d["cvt_ratio"] == (k or K_DESIGN)  # the k this state was planned in


@pytest.mark.parametrize("k", [K_STATE, None])
def test_cvt_mode_planner_turns_k_toward_the_desired_force_from_the_states_joint_angles(planner, k):
    """cvt_ratio_toward (Fig. 11) on the joint Jacobian at θ = T(k) β of the state's own k."""
    from passive_haptics.mechanism import cvt_ratio_toward, joint_angles

    node, out = planner(contact_node="wall", design="cvt", cvt_mode="planner", cvt_ratio=K_DESIGN)
    s = dict(state(q=BETA), **({"cvt_ratio": k} if k else {}))
    node.on_joint_state(s)
    force = [1.0, -2.0]  # at k = 3 the ratio toward it from T(k) β is 0.5, from β taken as θ it would be 4
    node.on_wall_contact(contact(s["stamp_ns"], force_desired_N=force))
    _, Jt = endpoint_and_jacobian([0.3, 0.3], joint_angles(BETA, T_at(k or K_DESIGN)).tolist(), None)
    expected, _ = cvt_ratio_toward(Jt, force, (0.5, 4.0))
    (_, ratio, src), = [o for o in out if o[0] == "cvt_ratio"]
    assert ratio["cvt_ratio"] == pytest.approx(expected) and src == s["stamp_ns"] and expected != K_DESIGN


def test_the_cvt_set_points_warning_is_one_line_a_second_whatever_its_text(capsys, monkeypatch):
    """Two set-point failures of different texts within a second (simulated time stands still): one key, one
    line on stderr; each counted, k held, the brake command out before; node_status shows the latest."""
    import passive_haptics.nodes.planner as planner_module

    errors = iter([FloatingPointError("overflow"), ValueError("no ratio")])

    def failing(*args, **kwargs):
        raise next(errors)

    monkeypatch.setattr(planner_module, "cvt_ratio_toward", failing)
    with NodeHarness(Planner, {"contact_node": "wall", "design": "cvt", "cvt_mode": "planner", "cvt_ratio": K_DESIGN,
                               "diagnostics_rate_hz": 0.0}) as h:
        for _ in range(2):
            js = h.publish("joint_state", harness_state(q=BETA))
            h.publish("wall_contact", contact(js["stamp_ns"]), source_stamp_ns=js["stamp_ns"])
        assert h.node.counters["cvt_setpoint_errors"] == 2 and len(h.published("brake_command")) == 2
        assert [m["cvt_ratio"] for m in h.published("cvt_ratio")] == [K_DESIGN, K_DESIGN]
        assert h.node.info == "cvt_ratio held: ValueError: no ratio"
    lines = [ln for ln in capsys.readouterr().err.splitlines() if "cvt_ratio held" in ln]
    assert lines == ["[node] cvt_ratio held: FloatingPointError: overflow"]


def test_cvt_mode_planner_holds_the_designs_k_until_the_first_contact(planner):
    node, out = planner(design="cvt", cvt_mode="planner", cvt_ratio=K_DESIGN)
    node.on_scene(scene(wall=dict(WALL, point_m=[0.0, 2.0])))  # free
    node.on_joint_state(state(q=BETA))
    assert [(p, m.get("cvt_ratio")) for p, m, _ in out if p == "cvt_ratio"] == [("cvt_ratio", K_DESIGN)]


def test_a_singular_joint_jacobian_holds_k_and_says_why(planner):
    """β1 = β2: θ2 = k (β2 - β1) = 0, the arm stretched, J_θ singular: the ratio is held, counted and warned;
    the brake command went out before."""
    node, out = planner(contact_node="wall", design="cvt", cvt_mode="planner", cvt_ratio=K_DESIGN,
                        diagnostics_rate_hz=0.0)
    s = state(q=(0.5, 0.5))
    node.on_joint_state(s)
    node.on_wall_contact(contact(s["stamp_ns"]))
    assert [p for p, _, _ in out] == ["brake_command", "cvt_ratio"] and out[1][1]["cvt_ratio"] == K_DESIGN
    assert node.counters["cvt_setpoint_errors"] == 1
    assert node.info == "cvt_ratio held: LinAlgError: Singular matrix"


# -- the stick/slip decision (mechanism.stick) as the planner sets it up and feeds it -----------------------------
def test_the_decision_gets_the_planners_parameters_and_the_clocks_period(planner):
    from passive_haptics.mechanism.stick import lowpass_gain

    node, _ = planner(stick_filter="window", stick_velocity_rad_s=0.03, velocity_window_samples=7,
                      stick_hysteresis_rad_s=0.004, stick_min_dwell_samples=5, hand_torque_deadband_N_m=0.06,
                      stick_creep_velocity_rad_s=0.002, stick_rest_capacity_N_m=0.07)
    d = node.decision
    assert (d.delta, d.window, d.period_s, d.hysteresis, d.dwell, d.hand_deadband, d.creep, d.literal,
            d.rest_capacity) == (0.03, 7, node.clock.period_s, 0.004, 5, 0.06, 0.002, False, 0.07)
    lowpass, _ = planner(stick_filter="lowpass", velocity_filter_cutoff_Hz=25.0)
    assert lowpass.decision.alpha == lowpass_gain(25.0, lowpass.clock.period_s) and lowpass.decision.window == 0


def moving_states(n, k, start=0):
    # joint 1 turning at 1 rad/s (one sample a ms), the device's own estimate saying so; in the CVT's ratio k
    return [dict(state(q=(BETA[0] + 0.001 * (start + i), BETA[1]), qdot=(1.0, 0.0)), cvt_ratio=k) for i in range(n)]


def test_out_of_contact_states_keep_the_window_warm_and_a_new_k_re_expresses_it(planner):
    """stick_filter window: free states feed the estimate (angles and velocity in the state's k); a state in
    another k keeps the window, its angles re-expressed in the new frame (mechanism/stick.py ``reframed``:
    angles of two frames are never differenced)."""
    node, out = planner(stick_filter="window", velocity_window_samples=4, design="cvt", cvt_ratio=K_DESIGN)
    node.on_scene(scene(wall=dict(WALL, point_m=[0.0, 2.0])))  # free
    for s in moving_states(5, 2.5):
        node.on_joint_state(s)
    d = node.decision.state
    assert len(d.angles) == 5 and d.angles[-1] == (BETA[0] + 0.004, BETA[1])
    assert d.velocity_rad_s == pytest.approx((1.0, 0.0)) and d.pattern == (1, 0)
    node.on_joint_state(moving_states(1, 3.0, 5)[0])
    kept = node.decision.state
    assert len(kept.angles) == 5 and all(math.isfinite(v) for v in kept.velocity_rad_s)
    assert kept.angles[0] != d.angles[0]  # re-expressed, not left in the old frame
    assert all(c["mode"] == [MODE_FREE] * 2 for c, _ in commands(out))


def test_in_contact_the_window_follows_the_states_k(planner):
    node, out = planner(contact_node="wall", stick_filter="window", velocity_window_samples=4, design="cvt",
                        cvt_ratio=K_DESIGN, diagnostics_rate_hz=0.0)
    for s in moving_states(3, 2.5):
        node.on_joint_state(s)
        node.on_wall_contact(contact(s["stamp_ns"]))
    assert len(node.decision.state.angles) == 3
    before = node.decision.state.angles
    s = moving_states(1, 3.0, 3)[0]
    node.on_joint_state(s)
    node.on_wall_contact(contact(s["stamp_ns"]))
    # the state's own k: the window kept across the change, re-expressed (one more sample), A = T(3)⁻¹ T(2.5)
    assert len(node.decision.state.angles) == 4 and len(commands(out)) == 4
    from passive_haptics.mechanism.stick import frame_change, reframed

    A = frame_change(T_at(2.5), T_at(3.0))
    assert flat(node.decision.state.angles) == pytest.approx(flat((*reframed(before, A), s["q_rad"])), abs=1e-15)


def test_a_lagging_window_estimate_is_released_by_the_sign_rule_with_its_reason(planner):
    """tests/test_stick_decision.py's lagging estimate, through the node: joint 2 moved up at 1 rad/s, the brake
    opposing it; the measured velocity reverses while the window still says up: brake 2 is released on that
    sample, the command says why, and the node counts it."""
    node, out = planner(contact_node="wall", stick_filter="window", stick_velocity_rad_s=0.05,
                        stick_hysteresis_rad_s=0.0, stick_min_dwell_samples=1, velocity_window_samples=10,
                        diagnostics_rate_hz=0.0)
    q = [0.8, 1.6]
    _, J = endpoint_and_jacobian([0.3, 0.3], q)
    force = [-J[0][1], -J[1][1]]  # τ_Cd = Jᵀ F: τ_2 = −|J_2|² < 0

    def step(q2, v2):
        s = state(q=(q[0], q2), qdot=(0.0, v2))
        node.on_joint_state(s)
        node.on_wall_contact(contact(s["stamp_ns"], force_desired_N=force))
        return commands(out)[-1][0]

    for k in range(12):
        cmd = step(q[1] + 0.001 * k, 1.0)
    assert cmd["release_reason"] == "" and cmd["torque_N_m"][1] < 0.0 and "sign_rule_releases" not in node.counters
    cmd = step(q[1] + 0.0105, -1.0)
    assert cmd["release_reason"] == "sign_rule" and cmd["mode"][1] == MODE_RELEASED and cmd["torque_N_m"][1] == 0.0
    assert node.counters["sign_rule_releases"] == 1


def test_the_sign_rule_counts_every_brake_it_releases(planner):
    """Both joints moved up at 1 rad/s against F_Cd = (1, 1), then both reverse: both brakes released on that
    sample, counted two."""
    node, out = planner(contact_node="wall", stick_filter="window", stick_velocity_rad_s=0.05,
                        stick_hysteresis_rad_s=0.0, stick_min_dwell_samples=1, velocity_window_samples=10,
                        diagnostics_rate_hz=0.0)
    for k, v in [*((k, 1.0) for k in range(12)), (10.5, -1.0)]:
        s = state(q=(0.8 + 0.001 * k, 1.6 + 0.001 * k), qdot=(v, v))
        node.on_joint_state(s)
        node.on_wall_contact(contact(s["stamp_ns"], force_desired_N=[1.0, 1.0]))
    cmd = commands(out)[-1][0]
    assert cmd["release_reason"] == "sign_rule" and cmd["mode"] == [MODE_RELEASED] * 2
    assert node.counters["sign_rule_releases"] == 2


# -- subcount_angles: the contact law at the angle between encoder counts -----------------------------------------
def test_subcount_angles_render_the_contact_at_the_boundary_crossed_and_restart_after_an_invalid_state(planner):
    from passive_haptics.environment import scene_of_fields, state_contact

    res = 2 * math.pi / 10000
    q0 = [round(x / res) * res for x in Q]  # on counts, as the encoder gives them
    q1 = [q0[0], q0[1] + res]
    wall = scene_of_fields(scene())

    def penetration(q):
        return state_contact(wall, [0.3, 0.3], q, [0.0, 0.0])[2].penetration_m

    for subcount, at in ((False, q1), (True, [q0[0], q0[1] + res / 2])):
        node, out = planner(subcount_angles=subcount)
        node.on_scene(scene())
        for q in (q0, q1):
            node.on_joint_state(state(q=q))
        wc = [m for p, m, _ in out if p == "wall_contact"][-1]
        assert wc["penetration_m"] == pytest.approx(penetration(at), abs=1e-12), subcount
    node.on_joint_state(state(q=q1, valid=(True, False)))
    assert node.subcount.state is None  # no angle between counts across an invalid state


def test_the_arm_observer_moves_the_contact_angle_of_a_joint_the_hand_pushes_past_its_brake(planner):
    """subcount_observer arm: after a count of joint 2 (at rest, its brake off, the hand's torque on it) the contact
    is rendered from the boundary crossed plus the motion the arm's dynamics give the next state; the interval
    observer has no velocity yet and renders the boundary."""
    from passive_haptics.environment import scene_of_fields, state_contact

    res = 2 * math.pi / 10000
    q0 = [round(x / res) * res for x in Q]
    q1 = [q0[0], q0[1] + res]
    wall = scene_of_fields(scene())
    got = {}
    for observer in ("interval", "arm"):
        node, out = planner(subcount_angles=True, subcount_observer=observer)
        node.on_scene(scene())
        for q in (q0, q1, q1):
            node.on_joint_state(state(q=q, tau_h=[0.0, 0.5]))
        got[observer] = [m for p, m, _ in out if p == "wall_contact"][-1]["penetration_m"]
    boundary = state_contact(wall, [0.3, 0.3], [q0[0], q0[1] + res / 2], [0.0, 0.0])[2].penetration_m
    assert got["interval"] == pytest.approx(boundary, abs=1e-12)
    assert got["arm"] != pytest.approx(boundary, abs=1e-9)


@pytest.mark.parametrize("locking_guard", [True, False])
def test_the_fivebar_planner_acts_on_its_locking_guard(planner, locking_guard):
    """design=fivebar brakes=0,1 at its initial pose, 4 mm into a wall below (n_s = +y: 8 N up), the hand pushing
    3 N into it and 1 N along it, both brakes stuck: the Fig. 9 verdict of the five-bar's description is impossible,
    and after guard_hold_samples states the guard releases a brake ('locking_guard'), as the serial arm's does."""
    import numpy as np

    from passive_haptics.device.designs import design
    from passive_haptics.mechanism import fivebar

    d = design("fivebar", 1.0, [], 0.0, "0,1")
    theta = fivebar.forward_kinematics(d.geometry(), np.array(d.q0_rad)).theta
    K = np.asarray(fivebar.require_regular(d.geometry(), theta, [0, 1]).brakes)
    tau_h = np.linalg.solve(K.T, [1.0, -3.0]).tolist()
    node, out = planner(design="fivebar", brakes="0,1", guard_hold_samples=3, locking_guard=locking_guard,
                        diagnostics_rate_hz=0.0)
    wall = {"id": "w", "type": "half_plane", "point_m": [0.0, 0.4283], "normal": [0.0, 1.0]}
    node.on_scene(scene(wall=wall))
    for _k in range(4):
        node.on_joint_state(state(q=d.q0_rad, tau_h=tau_h))
    cmds = [c for c, _ in commands(out)]
    assert all(c["mode"] == [2, 2] for c in cmds[:2])  # stick, stick
    if locking_guard:
        assert [c["release_reason"] for c in cmds] == ["", "", "locking_guard", "locking_guard"]
        released = [i for i, m in enumerate(cmds[2]["mode"]) if m == MODE_RELEASED]
        assert released == list(node.guard.released) and len(released) == 1
        assert cmds[2]["torque_N_m"][released[0]] == 0.0 and node.counters["guard_activations"] == 1
    else:
        assert [c["release_reason"] for c in cmds] == [""] * 4 and all(c["mode"] == [2, 2] for c in cmds)


# -- the brakes' current lag compensated in the command (brake_lag_s) ------------------------------------------------
def test_the_brake_lag_compensation_advances_every_command_with_the_planners_parameters(planner):
    """brake_lag_s > 0: each command (releases too) goes through BrakeLagCompensation made of the planner's τ, τ_f,
    limit and the clock's period: the torques of the plain planner's commands for the same states, advanced."""
    from passive_haptics.mechanism.stick import BrakeLagCompensation

    lagged, out = planner(brake_lag_s=0.01, brake_lag_target_s=0.004, brake_lag_limit_N_m=1.5)
    plain, plain_out = planner()
    states = [state(tau_h=(0.0, -0.05)) for _ in range(3)] + [state(valid=(True, False)), state(tau_h=(0.0, -0.05))]
    for node in (lagged, plain):
        node.on_scene(scene())
        for s in states:
            node.on_joint_state(dict(s))
    reference = BrakeLagCompensation(2, 0.01, 0.004, lagged.clock.period_s, 1.5)
    want = [reference.apply(c["torque_N_m"]) for c, _ in commands(plain_out)]
    got = [c["torque_N_m"] for c, _ in commands(out)]
    flat = [t for c in got for t in c]
    assert flat == pytest.approx([t for c in want for t in c], abs=1e-12)
    assert flat != pytest.approx([t for c, _ in commands(plain_out) for t in c["torque_N_m"]])
    assert 1.5 in [abs(t) for c in got for t in c] and got[3] == [0.0, 0.0]  # the limit reached; a release stays 0
    assert lagged.lag.model == pytest.approx(reference.model) and plain.lag is None


def test_without_brake_lag_the_command_is_the_plans_whatever_its_size(planner):
    """brake_lag_s 0 (the default): no compensation at all, so no limit either: a stiff contact's 8 N·m hold is
    commanded as planned (the brake node limits magnitudes, not the planner)."""
    node, out = planner(contact_node="wall", link_lengths_m=[0.3, 0.3], diagnostics_rate_hz=0.0)
    s = state(q=LOCK_Q)
    node.on_joint_state(s)
    node.on_wall_contact(contact(s["stamp_ns"], force_desired_N=[20.0, 20.0]))
    (cmd, _), = commands(out)
    _, J = endpoint_and_jacobian([0.3, 0.3], LOCK_Q)
    tau_cd = [J[0][i] * 20.0 + J[1][i] * 20.0 for i in range(2)]
    assert node.lag is None and cmd["torque_N_m"] == pytest.approx(tau_cd, rel=1e-12) and max(map(abs, tau_cd)) > 2.0


@pytest.mark.parametrize("lag", [0.0, 0.01])
def test_subcount_angles_read_each_brakes_capacity_from_the_last_command_or_the_lag_model(planner, lag):
    """Joint 2 counts up twice in a row (one count a sample) with the hand's 0.5 N·m on it: at the second count
    it slips on (the angle one interval further: the count's upper edge) when its brake's modelled capacity is below
    the hand torque, else sticks at the boundary crossed. Without a lag model the capacity is the last command's
    magnitude (1.78 N·m: it sticks); with brake_lag_s the lag model's (0.36 N·m after two samples: it slips),
    not the advanced command's (2 N·m)."""
    from passive_haptics.environment import scene_of_fields, state_contact

    res = 2 * math.pi / 10000
    q0 = [round(x / res) * res for x in Q]
    node, out = planner(subcount_angles=True, brake_lag_s=lag)
    node.on_scene(scene())
    for k in range(3):
        node.on_joint_state(state(q=(q0[0], q0[1] + k * res), tau_h=(0.0, -0.5)))
    last = q0[1] + 2 * res
    edge = last + res / 2 if lag else last - res / 2
    wc = [m for p, m, _ in out if p == "wall_contact"][-1]
    want = state_contact(scene_of_fields(scene()), [0.3, 0.3], [q0[0], edge], [0.0, 0.0])[2].penetration_m
    assert wc["penetration_m"] == pytest.approx(want, abs=1e-12)
    assert node.sent == [abs(t) for t in commands(out)[-1][0]["torque_N_m"]]


def test_subcount_angles_take_the_devices_encoder_resolution(planner):
    """device.counts_per_rev (4096 here, not the default 10 000) sets the count's cell the angle is placed in."""
    from passive_haptics.environment import scene_of_fields, state_contact

    res = 2 * math.pi / 4096
    q0 = [round(x / res) * res for x in Q]
    node, out = planner(subcount_angles=True, device={"counts_per_rev": 4096, "max_current_A": 1.0})
    node.on_scene(scene())
    for q in (q0, [q0[0], q0[1] + res]):
        node.on_joint_state(state(q=q))
    wc = [m for p, m, _ in out if p == "wall_contact"][-1]
    want = state_contact(scene_of_fields(scene()), [0.3, 0.3], [q0[0], q0[1] + res / 2], [0.0, 0.0])[2].penetration_m
    assert wc["penetration_m"] == pytest.approx(want, abs=1e-12)


def test_subcount_angles_on_a_three_link_arm(planner):
    """The angles between counts for every joint the arm has (three here: its own links and joint count for the
    encoder model's device constants)."""
    q = [0.4480906819676813, 1.3181160716528182, 0.5899877365718453]
    node, out = planner(design="3link", subcount_angles=True)
    node.on_scene(scene())
    node.on_joint_state(state(q=q, valid=(True,) * 3, qdot=(0.0,) * 3, tau_h=(0.0,) * 3))
    (cmd, _), = commands(out)
    assert cmd["release_reason"] == "" and len(cmd["torque_N_m"]) == 3 and node.subcount.state is not None


def test_the_arm_observer_runs_the_arms_own_dynamics_with_the_planners_gains(planner):
    """subcount_observer arm on a 2-link arm of its own lengths and the device's masses: the contact angles are those
    of a SubCountAngles on TwoLinkDynamics of these links, masses and the device's other constants, with the
    planner's two gains and period, fed the same states and the last commands' capacities."""
    from passive_haptics.device import DeviceParams
    from passive_haptics.environment import scene_of_fields, state_contact
    from passive_haptics.mechanism.kernels.two_link import TwoLinkDynamics
    from passive_haptics.mechanism.stick import SubCountAngles

    links, masses = [0.35, 0.25], [0.5, 0.4]
    node, out = planner(link_lengths_m=links, subcount_angles=True, subcount_observer="arm", subcount_velocity_gain=0.3,
                        subcount_braked_velocity_gain=0.1, device={"link_masses_kg": masses})
    dev = DeviceParams(link_lengths_m=links, q0_rad=[0.0, 0.0], link_masses_kg=masses)
    ref = SubCountAngles(2 * math.pi / dev.counts_per_rev, node.clock.period_s, 0.01,
                         TwoLinkDynamics(links, masses, dev.com_m, dev.inertia_com_kg_m2), dev.joint_damping_N_m_s_rad,
                         0.3, 0.1)
    wall = dict(WALL, point_m=[0.0, 0.4576])  # 3 mm into it: brake 2 slips against joint 2's motion, 1 N·m
    node.on_scene(scene(wall=wall))
    res = 2 * math.pi / dev.counts_per_rev
    q0 = [round(x / res) * res for x in (0.9, 1.4)]
    capacity, got, want = [0.0, 0.0], [], []
    for k in (0, 1, 1, 2, 2, 2):
        s = state(q=(q0[0], q0[1] - k * res), qdot=(0.0, -0.4), tau_h=(0.1, 0.6))
        node.on_joint_state(s)
        q_hat = ref.angles(s["q_rad"], s["tau_h_N_m"], capacity, 0.0, s["qdot_rad_s"])
        want.append(state_contact(scene_of_fields(scene(wall=wall)), links, q_hat, [0.0, 0.0])[2].penetration_m)
        got.append([m for p, m, _ in out if p == "wall_contact"][-1]["penetration_m"])
        capacity = [abs(t) for t in commands(out)[-1][0]["torque_N_m"]]
    assert got == pytest.approx(want, abs=1e-12) and capacity[1] > 0.5 and len(set(got)) > 2


# -- the CVT's k across the stick/slip window: each change re-expresses the window's angles ---------------------
def flat(angles):
    return [float(x) for q in angles for x in q]


def test_a_new_k_re_expresses_the_windows_angles_out_of_contact_exactly(planner):
    """Free states in k = 2.5, then one in k = 3: the window's angles are the old ones in the new frame,
    β' = A β with A = T(3)⁻¹ T(2.5) (mechanism/stick.py ``frame_change``), then the new sample; not the design's
    own k (2) on either side."""
    from passive_haptics.mechanism.stick import frame_change, reframed

    node, out = planner(stick_filter="window", velocity_window_samples=4, design="cvt", cvt_ratio=K_DESIGN)
    node.on_scene(scene(wall=dict(WALL, point_m=[0.0, 2.0])))  # free
    for s in moving_states(5, 2.5):
        node.on_joint_state(s)
    before = node.decision.state.angles
    new = moving_states(1, 3.0, 5)[0]
    node.on_joint_state(new)
    A = frame_change(T_at(2.5), T_at(3.0))
    assert flat(node.decision.state.angles) == pytest.approx(flat((*reframed(before, A)[1:], new["q_rad"])), abs=1e-15)
    assert flat(A) != pytest.approx(flat(frame_change(T_at(K_DESIGN), T_at(3.0)))) and node.decision.frame == 3.0


def fail_diagnostics(node, *errors):
    """The node's planner_diagnostics publishing fails with each of ``errors`` in turn; its other ports publish."""
    sent, left = node.publish, iter(errors)

    def publish(port, msg, source_stamp_ns=None):
        if port == "planner_diagnostics":
            raise next(left)
        return sent(port, msg, source_stamp_ns)

    node.publish = publish


def test_the_serial_diagnostics_warning_is_one_line_a_second_whatever_its_text(capsys):
    """Two diagnostics failures of different texts within a second (simulated time stands still): one key,
    one line on stderr; node_status shows the latest."""
    with NodeHarness(Planner, {"diagnostics_rate_hz": 1000.0}) as h:
        fail_diagnostics(h.node, OSError("disk full"), ValueError("bad cone"))
        h.publish("scene", harness_scene())
        h.publish("joint_state", harness_state())
        h.publish("joint_state", harness_state())
        assert h.node.counters["diagnostics_errors"] == 2 and len(h.published("brake_command")) == 2
        assert h.node.info == "planner_diagnostics not published: ValueError: bad cone"
    lines = [ln for ln in capsys.readouterr().err.splitlines() if "planner_diagnostics" in ln]
    assert lines == ["[node] planner_diagnostics not published: OSError: disk full"]


def test_subcount_angles_restart_when_the_states_k_changes(planner):
    """design cvt: a count of joint 2 in k = 2.5 places its angle at the boundary crossed; the next state, at the
    same count but in k = 3 (the CVT re-referenced the coordinates: a jump that is no motion), restarts the angles
    between counts: the contact is rendered at the count itself, in the state's own T(k)."""
    res = 2 * math.pi / 10000
    q0 = [round(x / res) * res for x in BETA]
    q1 = [q0[0], q0[1] + res]
    node, out = planner(subcount_angles=True, design="cvt", cvt_ratio=K_DESIGN)
    node.on_scene(scene(wall=dict(WALL, point_m=[0.0, 2.0])))  # free: the endpoint is still reported
    for q, k in ((q0, 2.5), (q1, 2.5), (q1, 3.0)):
        node.on_joint_state(dict(state(q=q), cvt_ratio=k))
    ends = [m["endpoint_m"] for p, m, _ in out if p == "wall_contact"]
    boundary = [q0[0], q0[1] + res / 2]
    assert ends[1] == pytest.approx(list(endpoint_and_jacobian([0.3, 0.3], boundary, T_at(2.5))[0]), abs=1e-12)
    assert ends[2] == pytest.approx(list(endpoint_and_jacobian([0.3, 0.3], q1, T_at(3.0))[0]), abs=1e-12)


# -- the planner's own parameter checks (Planner.check_params, run by params_of) -------------------------------
FIVEBAR_WALL = "the five-bar's contact is rendered in the planner: contact_node planner"
ARM_ONLY = "arm: the 2-link serial arm (design 2link)"


@pytest.mark.parametrize("params, key, reason", [
    ({"design": "fivebar", "brakes": "0,1", "contact_node": "wall"}, "contact_node", FIVEBAR_WALL),
    ({"subcount_observer": "arm", "design": "3link"}, "subcount_observer", ARM_ONLY),
    ({"subcount_observer": "arm", "design": "cvt"}, "subcount_observer", ARM_ONLY),  # two links, two brakes, a CVT
    ({"subcount_observer": "arm", "design": "fivebar", "brakes": "0,1"}, "subcount_observer", ARM_ONLY),  # two brakes
])
def test_the_planner_refuses_what_it_cannot_plan_naming_the_parameter(params, key, reason):
    from passive_haptics.graph.node import ParameterError

    with pytest.raises(ParameterError) as err:
        Planner.params_of(params)
    assert (err.value.key, err.value.reason) == (key, reason)


@pytest.mark.parametrize("params", [{"design": "fivebar", "brakes": "0,1"}, {"subcount_observer": "arm"},
                                    {"design": "3link", "subcount_angles": True}, {"contact_node": "wall"}])
def test_the_planner_accepts_each_mechanism_it_plans(params):
    assert Planner.params_of(params).contact_node == params.get("contact_node", "planner")


@pytest.mark.parametrize("params, observer", [({}, "arm"), ({"design": "3link"}, "interval"),
                                              ({"design": "cvt"}, "interval"),
                                              ({"design": "fivebar", "brakes": "0,1"}, "interval")])
def test_the_auto_observer_is_the_arm_on_the_2link_serial_arm_and_the_interval_elsewhere(params, observer):
    """subcount_observer auto (launch/rendering/smooth.toml's): the arm's dynamics where the planner has that model,
    the count interval's velocity on every other design; never refused, as arm is off the 2-link."""
    p = Planner.params_of({**params, "subcount_observer": "auto", "subcount_angles": True})
    assert Planner.observer_of(p) == observer
    assert Planner.observer_of(Planner.params_of({**params, "subcount_observer": "interval"})) == "interval"


def test_the_cvt_arms_verdict_bends_its_sdof_lines_through_the_states_transmission(planner):
    """Three-hop, design cvt, a state in k = 3: a wall along SDOF line 1 (its normal ⟂ J_β's first column, the
    tie of Fig. 7(b)) is decided by the lines' curvature, which goes through T(k): the diagnostics' verdict is
    lock_verdict's with the state's T; without T (the joints' own curvature) it would be the opposite here."""
    from passive_haptics.mechanism.guard import lock_verdict

    q, tau_h = [0.760639462230231, 2.4009273926518704], [-0.7116807745607325, 0.8972988942744877]
    T = T_at(3.0)
    _, J = endpoint_and_jacobian([0.3, 0.3], q, T)
    c = math.hypot(J[0][0], J[1][0])
    normal = [-J[1][0] / c, J[0][0] / c]
    want = bool(lock_verdict([0.3, 0.3], q, T, J, normal, tau_h).possible)
    assert want != bool(lock_verdict([0.3, 0.3], q, None, J, normal, tau_h).possible)
    node, out = planner(contact_node="wall", design="cvt", cvt_ratio=K_DESIGN, diagnostics_rate_hz=1000.0)
    s = dict(state(q=q, tau_h=tau_h), cvt_ratio=3.0)
    node.on_joint_state(s)
    node.on_wall_contact(contact(s["stamp_ns"], normal=normal, force_desired_N=[2.0 * x for x in normal]))
    (_, d, src), = [o for o in out if o[0] == "planner_diagnostics"]
    assert d["guidance_possible"] is want and src == s["stamp_ns"]
