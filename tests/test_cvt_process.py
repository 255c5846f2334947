"""The live CVT in closed loop (lockstep, virtual_wall.toml design=cvt): a ratio changed during the run.

- cvt_mode=schedule, the three-hop loop (the wall node renders contact): k steps from 1 to 2 at
  t = 0.95 s, in contact. The device's truth, the joint state, the wall node's contact and the
  planner's reference forces all switch to the new k at the same sample, checked against an
  independent computation (finite differences of the endpoint, Eq. 10) from the logged state.
- cvt_mode=planner: one cvt_ratio set-point per state; the ratio the device reports follows the
  set-points at the actuator's rate limit, within its range.

Both run the graph in one process (the in-process executor: the same nodes, messages and control topics
as one process per node, tests/test_inproc.py): what they test is what the nodes do, not the transport.
"""

import os

import numpy as np
import pytest

from graphutil import REPO, run_inproc
from passive_haptics.device.designs import design
from passive_haptics.mechanism import cvt_transmission, forward_kinematics, joint_angles
from passive_haptics.records.mcaplog import LogReader

pytestmark = pytest.mark.process

LINKS = design("cvt").link_lengths_m


def run(tmp_path, *args):
    run_dir = str(tmp_path / "run")
    code, out = run_inproc(os.path.join(REPO, "launch", "virtual_wall.toml"), run_dir, "clock=lockstep", "seed=3",
                           "design=cvt", "cvt_ratio=1", *args)
    assert code == 0, out
    return {t: [m.msg for m in ms] for t, ms in LogReader(os.path.join(run_dir, "log.mcap")).by_topic().items()}


def endpoint(beta, k):
    return forward_kinematics(LINKS, joint_angles(np.asarray(beta), cvt_transmission(k)))


def endpoint_jacobian_fd(beta, k, h=1e-6):
    """J_β by central differences of the endpoint in brake coordinates at ratio k."""
    beta = np.asarray(beta, dtype=float)
    return np.array([(endpoint(beta + e, k) - endpoint(beta - e, k)) / (2 * h) for e in np.eye(2) * h]).T


def test_a_scheduled_change_switches_device_wall_and_planner_at_the_same_sample(tmp_path):
    log = run(tmp_path, "cvt_mode=schedule", "cvt_schedule=0.95:2", "cvt_rate=1000", "contact=wall", "sim_duration=1.05")
    js, truth, contact, diag = (log[t] for t in ("joint_state", "device_truth", "wall_contact", "planner_diagnostics"))
    assert [m["cvt_ratio"] for m in log["cvt_ratio"]] == [2.0]  # the set-point, logged like every topic
    by_stamp = {m["stamp_ns"]: m for m in js}
    k = np.array([m["cvt_ratio"] for m in js])
    s = int(np.argmax(k == 2.0))
    assert set(k[:s]) == {1.0} and set(k[s:]) == {2.0}  # one step (the rate limit is 1000/s)
    # the device: its truth of sample s moved with the new k, at the time the schedule set
    t_of = {m["source_stamp_ns"]: m for m in truth}
    tr = [t_of[m["stamp_ns"]] for m in js]
    assert [m["cvt_ratio"] for m in tr] == k.tolist()
    assert tr[s]["sim_time_s"] == pytest.approx(0.951)
    # the arm did not jump: the true endpoint is continuous, and it is T(k) of the true β at every sample
    ends = np.array([m["endpoint_m"] for m in tr])
    assert np.abs(np.diff(ends[s - 3:s + 3], axis=0)).max() < 1e-3
    for m in tr[s - 2:s + 2]:
        assert endpoint(m["q_rad"], m["cvt_ratio"]) == pytest.approx(m["endpoint_m"], abs=1e-12)
    power = np.array([np.multiply(m["brake_torque_N_m"], m["qdot_rad_s"]) for m in tr])
    assert (power <= 1e-12).all()  # the brakes only dissipate, through the change too
    # the wall node: the contact of sample s is rendered with the new k (and the old k would be centimetres off)
    c_of = {m["source_stamp_ns"]: m for m in contact}
    assert c_of[js[s]["stamp_ns"]]["in_contact"] and c_of[js[s - 1]["stamp_ns"]]["in_contact"]
    for i in (s - 1, s, s + 1):
        assert c_of[js[i]["stamp_ns"]]["endpoint_m"] == pytest.approx(endpoint(js[i]["q_rad"], k[i]), abs=1e-12)
    assert np.linalg.norm(endpoint(js[s]["q_rad"], 1.0) - endpoint(js[s]["q_rad"], 2.0)) > 0.01
    # the planner: the reference forces of every diagnosed state are J_β⁻ᵀ at that state's k, both sides of s
    sides = set()
    for m in diag:
        state = by_stamp[m["source_stamp_ns"]]
        assert m["cvt_ratio"] == state["cvt_ratio"]
        J = endpoint_jacobian_fd(state["q_rad"], state["cvt_ratio"])
        tau = np.array(m["reference_forces_N"]) @ J  # J_βᵀ F per force: one brake released, the other 1 N·m
        assert np.sort(np.abs(tau), axis=1) == pytest.approx(np.array([[0.0, 1.0]] * 4), abs=1e-4)
        wrong = np.array(m["reference_forces_N"]) @ endpoint_jacobian_fd(state["q_rad"], 3.0 - state["cvt_ratio"])
        assert np.abs(np.sort(np.abs(wrong), axis=1) - [0.0, 1.0]).max() > 0.05
        sides.add(state["cvt_ratio"])
    assert sides == {1.0, 2.0}
    assert len(log["brake_command"]) == len(js)


def test_planner_sets_the_ratio_at_the_rate_limit(tmp_path):
    log = run(tmp_path, "cvt_mode=planner", "sim_duration=1.1")
    js, commands = log["joint_state"], log["cvt_ratio"]
    d = design("cvt")
    lo, hi = d.cvt_ratio_range
    step = d.cvt_rate_limit_per_s / 1000.0
    # one set-point per state, each computed from it
    assert [m["source_stamp_ns"] for m in commands] == [m["stamp_ns"] for m in js]
    k = [m["cvt_ratio"] for m in js]
    cmd = [m["cvt_ratio"] for m in commands]
    assert all(lo <= c <= hi for c in cmd) and all(lo <= x <= hi for x in k)
    # the set-point of state i moves k of state i + 1 toward it by at most the rate limit
    for i in range(len(js) - 1):
        assert k[i + 1] == pytest.approx(k[i] + np.clip(cmd[i] - k[i], -step, step), abs=1e-12)
    assert max(k) - min(k) > 0.1  # in contact the planner turned the ratio
