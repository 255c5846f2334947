"""The planner node on the five-bar (design = fivebar, three brakes: both base joints and the left elbow), one
state at a time without a transport: the pose from the braked joints' sensors, the wall's force at that pose and
velocity, the least-norm brake split of it or of its approximation (Eqs. 3-5, 8 through the description), the
releases for an invalid, a stale and a singular state, and the diagnostics (the 2m reference forces ±g_i, the
cone of the rates' pattern, the Fig. 9 verdict). Each expected value is computed here from the state by the
library's functions, so a planner that passes the wrong argument, field or stamp fails."""

import math
import time

import numpy as np
import pytest

from passive_haptics.device.designs import design
from passive_haptics.environment import contact, scene_fields, scene_of_fields
from passive_haptics.mechanism import approximate_force, fivebar, passive_cone, passive_constraint, reference_forces
from passive_haptics.messages import MODE_FREE, JointState, Scene
from passive_haptics.nodes.planner import Planner
from nodeharness import NodeHarness
from test_planner_unit import assert_released, commands, fail_diagnostics, planner  # noqa: F401 (planner: the fixture)

DESIGN = design("fivebar", 1.0, [], 0.0, "0,1,2")
SENSED = fivebar.SensedFiveBar(DESIGN.geometry(), DESIGN.braked_joints)
REST = SENSED.sense(DESIGN.q0_rad, [0.0, 0.0, 0.0])
Q = [*DESIGN.q0_rad, float(REST.theta[2])]  # the braked joints' angles at the initial pose, endpoint (0, 0.4243)
K = REST.desc.brakes  # rows g_i: θ̇ = K v
NORMAL = np.array([-0.6, 0.8])  # a slanted wall, so that both components of the endpoint's velocity matter
WALL = {"id": "w", "type": "half_plane", "point_m": (REST.endpoint + 0.004 * NORMAL).tolist(), "normal": NORMAL.tolist()}
DAMPING_N_S_M = 50.0
TAU_H = [0.1, -0.2, 0.05]
DELTA = 0.05  # the stick band of these tests (not the default 0.02: joint 2 below turns at 0.032 rad/s)
# endpoint velocities (m/s): into the wall, F_Cd displayable; and one whose F_Cd the rates' pattern cannot display
V_DISPLAYABLE = (0.05, -0.01)
V_APPROXIMATED = (0.05 * math.cos(4.189), 0.05 * math.sin(4.189))
V_PROJECTED = (0.05 * math.cos(2.5307), 0.05 * math.sin(2.5307))  # the two strategies approximate along other edges


def scene(wall=WALL, version=1):
    return {"scene_version": version, **scene_fields({"walls": [wall], "damping_N_s_m": DAMPING_N_S_M}),
            "stamp_ns": time.monotonic_ns(), "moving": False, "update_period_s": 0.0, "heartbeat_period_s": 0.5}


def rates(v):
    return (K @ np.asarray(v)).tolist()


def state(v=(0.0, 0.0), q=Q, valid=(True, True, True), stamp_ns=None, tau_h=TAU_H):
    return {"stamp_ns": time.monotonic_ns() if stamp_ns is None else stamp_ns, "q_rad": list(q), "qdot_rad_s": rates(v),
            "tau_h_N_m": list(tau_h), "valid": list(valid)}


def expected(s, strategy="nearest_reference", delta=DELTA):
    """What the planner is to send for state ``s``: (sensed pose, contact, plan, passive constraint)."""
    sensed = SENSED.sense(s["q_rad"], s["qdot_rad_s"])
    c = contact(scene_of_fields(scene()), sensed.endpoint, sensed.velocity)
    plan = fivebar.plan_brake_torques(sensed.desc, s["qdot_rad_s"], c.force_N, delta, strategy)
    return sensed, c, plan, passive_constraint(s["qdot_rad_s"], plan.torque, s["tau_h_N_m"], delta)


def fivebar_planner(planner, **params):  # noqa: F811 (the fixture, passed on)
    return planner(design="fivebar", brakes="0,1,2", stick_velocity_rad_s=DELTA, diagnostics_rate_hz=0.0, **params)


def test_a_fivebar_state_in_contact_is_commanded_the_least_norm_split_of_its_damped_wall_force(planner):  # noqa: F811
    """Moving into the slanted wall: F_Cd is k Δx n_s plus the damping of the endpoint's velocity v (the
    least-squares v of K v = θ̇), displayable, split least-norm over the three brakes under the rates' signs, then
    Eqs. 3-4 on the measured rates with the planner's stick band (joint 2 at 0.032 rad/s is at rest within δ)."""
    node, out = fivebar_planner(planner)
    node.on_scene(scene())
    s = state(V_DISPLAYABLE)
    node.on_joint_state(s)
    sensed, c, plan, pc = expected(s)
    (cmd, src), = commands(out)
    assert src == s["stamp_ns"] and cmd["release_reason"] == "" and cmd["displayable"] is True and plan.displayable
    assert cmd["torque_N_m"] == pytest.approx(pc.torque.tolist(), abs=1e-12) and cmd["mode"] == pc.mode.tolist()
    assert cmd["torque_N_m"][2] == 0.0 and pc.mode.tolist() != passive_constraint(
        s["qdot_rad_s"], plan.torque, TAU_H, 0.02).mode.tolist()  # the band decides joint 2
    (wc, wsrc), = [(m, src) for p, m, src in out if p == "wall_contact"]
    assert wsrc == s["stamp_ns"] and wc["in_contact"] and wc["endpoint_m"] == pytest.approx(sensed.endpoint.tolist())
    assert wc["force_desired_N"] == pytest.approx(list(c.force_N), abs=1e-12)
    undamped = contact(scene_of_fields(scene()), sensed.endpoint).force_N
    assert np.linalg.norm(np.subtract(c.force_N, undamped)) > 1.0  # the velocity matters here
    assert [p for p, _, _ in out] == ["brake_command", "wall_contact"]


@pytest.mark.parametrize("strategy", ["nearest_reference", "projection"])
def test_a_fivebar_force_its_rates_cannot_display_is_approximated_by_the_planners_strategy(planner, strategy):  # noqa: F811
    node, out = fivebar_planner(planner, strategy=strategy)
    node.on_scene(scene())
    s = state(V_APPROXIMATED)
    node.on_joint_state(s)
    _, _, plan, pc = expected(s, strategy)
    other = expected(s, "projection" if strategy == "nearest_reference" else "nearest_reference")[3]
    (cmd, src), = commands(out)
    assert cmd["displayable"] is False and not plan.displayable and src == s["stamp_ns"]
    assert cmd["torque_N_m"] == pytest.approx(pc.torque.tolist(), abs=1e-12) and cmd["mode"] == pc.mode.tolist()
    assert cmd["torque_N_m"] != pytest.approx(other.torque.tolist(), abs=1e-6)  # the strategy matters here


def test_out_of_contact_a_fivebar_brakes_nothing_and_its_guard_restarts(planner):  # noqa: F811
    node, out = fivebar_planner(planner)
    node.on_scene(scene(dict(WALL, point_m=(REST.endpoint - 0.01 * NORMAL).tolist())))  # 1 cm outside the wall
    node.guard.locked_samples = 7
    s = state(V_DISPLAYABLE)
    node.on_joint_state(s)
    (cmd, src), = commands(out)
    assert cmd["torque_N_m"] == [0.0] * 3 and cmd["mode"] == [MODE_FREE] * 3 and cmd["displayable"] is True
    assert cmd["release_reason"] == "" and src == s["stamp_ns"] and node.guard.locked_samples == 0
    (wc, wsrc), = [(m, src) for p, m, src in out if p == "wall_contact"]
    assert not wc["in_contact"] and wsrc == s["stamp_ns"]


@pytest.mark.parametrize("case", ["invalid", "stale"])
def test_an_invalid_or_a_stale_fivebar_state_is_released_with_its_reason_and_no_contact(planner, case):  # noqa: F811
    """One invalid joint of three (fresh), or every joint valid but 10 s old: released by the planner's rules,
    never sensed into a pose, no wall_contact logged for it."""
    node, out = fivebar_planner(planner, max_state_age_s=0.5)
    node.on_scene(scene())
    s = state(V_DISPLAYABLE, valid=(True, True, False)) if case == "invalid" else \
        state(V_DISPLAYABLE, stamp_ns=time.monotonic_ns() - 10_000_000_000)
    node.on_joint_state(s)
    assert_released(out, s["stamp_ns"], "invalid_state" if case == "invalid" else "stale_state", n=3)
    assert [p for p, _, _ in out] == ["brake_command"]


def test_a_singular_fivebar_pose_is_released_as_singular_without_a_contact(planner):  # noqa: F811
    """Leg 1 stretched (its distal link in line with its proximal one: a type-1 singularity): no pose to plan
    from, every brake released with the reason 'singular'."""
    q = [1.2, 0.99140828, 0.0]
    assert SENSED.sense(q, [0.0] * 3) is None
    node, out = fivebar_planner(planner)
    node.on_scene(scene())
    s = state(q=q)
    node.on_joint_state(s)
    assert_released(out, s["stamp_ns"], "singular", n=3)
    assert [p for p, _, _ in out] == ["brake_command"] and node.counters["releases_singular"] == 1


LOCK_DESIGN = design("fivebar", 1.0, [], 0.0, "0,1")
LOCK_SENSED = fivebar.SensedFiveBar(LOCK_DESIGN.geometry(), LOCK_DESIGN.braked_joints)
LOCK_WALL = {"id": "w", "type": "half_plane", "point_m": [0.0, 0.4283], "normal": [0.0, 1.0]}


@pytest.mark.parametrize("case", ["approximated", "projection", "locked"])
def test_fivebar_diagnostics_carry_its_reference_forces_its_cone_and_its_verdict(planner, case):  # noqa: F811
    """planner_diagnostics after the command, with the state's stamp: the 2m reference forces ±g_i of the
    description and their labels, the cone's edges (the pattern's mask), F_Cd and the displayed force, the
    approximation's angle error, and the Fig. 9 verdict of the state (possible while moving out of the corner of
    the approximation; impossible for the locked state of test_planner_unit.py's five-bar guard test)."""
    strategy = "projection" if case == "projection" else "nearest_reference"
    if case != "locked":
        node, out = planner(design="fivebar", brakes="0,1,2", stick_velocity_rad_s=DELTA, diagnostics_rate_hz=1000.0,
                            strategy=strategy)
        node.on_scene(scene())
        s, sensed_fb, wall = state(V_PROJECTED if case == "projection" else V_APPROXIMATED), SENSED, WALL
    else:
        rest = LOCK_SENSED.sense(LOCK_DESIGN.q0_rad, [0.0, 0.0])
        tau_h = np.linalg.solve(np.asarray(rest.desc.brakes).T, [1.0, -3.0]).tolist()
        node, out = planner(design="fivebar", brakes="0,1", stick_velocity_rad_s=DELTA, diagnostics_rate_hz=1000.0)
        node.on_scene(scene(LOCK_WALL))
        s = {**state(), "q_rad": list(LOCK_DESIGN.q0_rad), "qdot_rad_s": [0.0, 0.0], "tau_h_N_m": tau_h,
             "valid": [True, True]}
        sensed_fb, wall = LOCK_SENSED, LOCK_WALL
    node.on_joint_state(s)
    sensed = sensed_fb.sense(s["q_rad"], s["qdot_rad_s"])
    c = contact(scene_of_fields(scene(wall)), sensed.endpoint, sensed.velocity)
    plan = fivebar.plan_brake_torques(sensed.desc, s["qdot_rad_s"], c.force_N, DELTA, strategy)
    refs = reference_forces(sensed.desc)
    cone = passive_cone(sensed.desc, plan.pattern, refs)
    error = approximate_force(sensed.desc, plan.pattern, c.force_N, strategy, cone=cone).angle_error
    verdict = fivebar.lock_verdict(sensed_fb.fb, sensed_fb.brakes, sensed, c.normal, s["tau_h_N_m"])
    assert [p for p, _, _ in out] == ["brake_command", "planner_diagnostics", "wall_contact"]
    _, d, src = out[1]
    m = len(s["q_rad"])
    assert src == s["stamp_ns"] and len(d["reference_forces_N"]) == 2 * m == len(d["reference_labels"])
    assert d["reference_labels"] == list(refs.labels) and d["reference_forces_N"] == refs.forces.tolist()
    assert d["cone_edges_N"] == [f for f, k in zip(refs.forces.tolist(), cone.mask.tolist()) if k]
    assert d["force_desired_N"] == pytest.approx(list(c.force_N)) and d["force_displayed_N"] == pytest.approx(plan.force.tolist())
    assert d["angle_error_rad"] == pytest.approx(float(error)) and d["displayable"] is bool(plan.displayable)
    assert d["guidance_possible"] is bool(verdict.possible) and d["cvt_ratio"] == 0.0
    if case == "projection":  # the planner's strategy, not the default, decides the angle error here
        assert error != pytest.approx(approximate_force(sensed.desc, plan.pattern, c.force_N).angle_error)
    if case != "locked":
        assert d["displayable"] is False and d["angle_error_rad"] > 0.01
        assert d["guidance_possible"] is True or case == "projection"
        assert 0 < len(d["cone_edges_N"]) < 2 * m  # a moving joint's sign bounds the cone
    else:
        assert d["displayable"] is True and d["guidance_possible"] is False and d["cone_edges_N"] == []  # all stuck


def harness_state(v=V_DISPLAYABLE):
    return JointState.make(q_rad=list(Q), qdot_rad_s=rates(v), tau_h_N_m=list(TAU_H), valid=[True] * 3)


def test_a_fivebar_diagnostics_failure_is_counted_and_warned_once_a_second_after_the_command(capsys):
    """Two failures of different texts within a second (simulated time stands still): both counted, both
    commands out, node_status shows the latest, stderr one line (the key is the diagnostics', not the text)."""
    params = {"design": "fivebar", "brakes": "0,1,2", "stick_velocity_rad_s": DELTA, "diagnostics_rate_hz": 1000.0}
    with NodeHarness(Planner, params) as h:
        fail_diagnostics(h.node, OSError("disk full"), ValueError("bad cone"))
        h.publish("scene", Scene.make(**{k: v for k, v in scene().items() if k != "stamp_ns"}, t_s=0.0))
        h.publish("joint_state", harness_state())
        h.publish("joint_state", harness_state())
        cmds = h.published("brake_command")
        assert len(cmds) == 2 and all(c["release_reason"] == "" and c["torque_N_m"][:2] != [0.0, 0.0] for c in cmds)
        assert h.node.counters["diagnostics_errors"] == 2 and "planner_errors" not in h.node.counters
        assert h.node.info == "planner_diagnostics not published: ValueError: bad cone"
        assert len(h.published("wall_contact")) == 2
    lines = [ln for ln in capsys.readouterr().err.splitlines() if "planner_diagnostics" in ln]
    assert lines == ["[node] planner_diagnostics not published: OSError: disk full"]


def test_subcount_angles_leave_the_fivebars_sensed_pose_as_it_is(planner):  # noqa: F811
    """subcount_angles is the serial arms' contact law (the five-bar's pose is sensed, not counted): a five-bar
    planner with it sets up and sends the commands it sends without it."""
    got = []
    for subcount in (False, True):
        node, out = fivebar_planner(planner, subcount_angles=subcount)
        node.on_scene(scene())
        for v in (V_DISPLAYABLE, V_APPROXIMATED):
            node.on_joint_state(state(v))
        got.append([c["torque_N_m"] for c, _ in commands(out)])
    assert got[0] == got[1] and len(got[0]) == 2
