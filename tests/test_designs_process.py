"""Each design in closed loop (lockstep): virtual_wall and path_guidance case=a, sim and CAN.

Per run: one brake command per state with a torque for every brake; τ_β,i β̇_i ≤ 0 for every brake
at every sample of the device's truth; planner diagnostics with 4, 6 and 4 reference forces; for
the cvt design, reference forces that follow Eq. 10 with the run's k, checked against an
independent computation (finite differences of the endpoint in brake coordinates) from the logged state.
"""

import os

import numpy as np
import pytest

from graphutil import REPO, run_inproc, run_processes
from passive_haptics.device.designs import design
from passive_haptics.mechanism import forward_kinematics, joint_angles
from passive_haptics.records.report import load_run

pytestmark = pytest.mark.process

EXPERIMENTS = {
    "virtual_wall": ("virtual_wall.toml", "sim_duration=2.6"),  # approach, press and part of the slide
    "path_guidance_a": ("path_guidance.toml", "case=a", "sim_duration=1.2"),
}
# over CAN (one process per node) the press only: every brake acts from 0.9 s on (measured on sim: 0.894-0.896 s)
CAN_DURATION = "sim_duration=1.5"
DESIGN_ARGS = {"2link": ("design=2link",), "3link": ("design=3link",), "cvt": ("design=cvt", "cvt_ratio=2")}
_runs: dict = {}


def run_of(tmp_path_factory, name, experiment, device="sim"):
    key = (name, experiment, device)
    if key not in _runs:
        file, *args = EXPERIMENTS[experiment]
        run_dir = str(tmp_path_factory.mktemp(f"{name}-{experiment}-{device}") / "run")
        launch = os.path.join(REPO, "launch", file)
        if device == "can":
            args = [a for a in args if not a.startswith("sim_duration=")] + [CAN_DURATION]
        args = ("clock=lockstep", "seed=2", f"device={device}", *args, *DESIGN_ARGS[name])
        if device == "sim":  # in one process (the same control topics: tests/test_inproc.py)
            code, out = run_inproc(launch, run_dir, *args)
            assert code == 0, out
        else:  # CAN as on the device: one process per node
            code, out = run_processes(launch, run_dir, *args)  # (no post-run report: the log is read)
            assert code == 0, out
        _runs[key] = load_run(run_dir)
    return _runs[key]


def endpoint_jacobian_fd(links, beta, T, h=1e-6):
    """J_β by central differences of the endpoint in brake coordinates (independent of the library's Jacobian)."""
    cols = []
    for j in range(len(beta)):
        e = np.zeros(len(beta))
        e[j] = h
        cols.append((forward_kinematics(links, joint_angles(beta + e, T)) -
                     forward_kinematics(links, joint_angles(beta - e, T))) / (2 * h))
    return np.array(cols).T


CASES = [(n, e, "sim") for n in DESIGN_ARGS for e in EXPERIMENTS] + [("3link", "virtual_wall", "can"),
                                                                      ("cvt", "virtual_wall", "can")]


@pytest.mark.parametrize("name,experiment,device", CASES)
def test_design_in_closed_loop(tmp_path_factory, name, experiment, device):
    d = design(name, 2.0 if name == "cvt" else 1.0)
    n = d.brakes
    run = run_of(tmp_path_factory, name, experiment, device)
    data = run["data"]
    js, bc, truth, diag = (data[t] for t in ("joint_state", "brake_command", "device_truth", "planner_diagnostics"))
    assert js["q_rad"].shape[1] == n and truth["q_rad"].shape[1] == n
    # one command per state, for every brake
    assert bc["torque_N_m"].shape[1] == n and bc["mode"].shape[1] == n
    stamps = js["stamp_ns"].tolist()
    assert sorted(bc["source_stamp_ns"].tolist()) == sorted(stamps)
    # the brakes only dissipate, each of them, at every sample of the truth
    power = truth["brake_torque_N_m"] * truth["qdot_rad_s"]
    assert power.shape[1] == n and (power <= 1e-12).all()
    assert (np.abs(truth["brake_torque_N_m"]) > 0).any(axis=0).all()  # and every brake acted at some point
    # the planner's reference forces: 2n of them, labelled as phd fme labels them
    assert len(diag["stamp_ns"]) > 0
    labels = {2: ["A", "B", "C", "D"], 3: ["R1-", "R1+", "R2-", "R2+", "R3-", "R3+"]}[n]
    assert all(list(lab) == labels for lab in diag["reference_labels"])
    assert diag["reference_forces_N"].shape[1:] == (2 * n, 2)
    # each reference force: one brake released (τ_β,r = J_βᵀ F ≈ 0 there), ‖J_βᵀ F‖ = 1, two per brake
    T = None if d.transmission is None else np.array(d.transmission)
    q_of = dict(zip(stamps, js["q_rad"]))
    checked = 0
    for src, refs in zip(diag["source_stamp_ns"].tolist(), diag["reference_forces_N"]):
        if src not in q_of:
            continue
        J = endpoint_jacobian_fd(d.link_lengths_m, np.asarray(q_of[src]), T)
        tau = refs @ J  # (2n, n): J_βᵀ F per force
        # the planner renders at the angles between encoder counts (rendering=smooth's subcount_angles: within one
        # count, 0.63 mrad, of the measured angles this J is taken at), so J_βᵀ F is 1 and 0 to a count's change
        planner = next(n["params"] for n in run["manifest"]["nodes"] if (n["module"] or "").endswith("planner"))
        tol = 2e-3 if planner["subcount_angles"] else 1e-4
        assert np.linalg.norm(tau, axis=1) == pytest.approx(np.ones(2 * n), abs=tol)
        released = np.argmin(np.abs(tau), axis=1)
        assert np.abs(tau[np.arange(2 * n), released]).max() < tol
        assert sorted(released.tolist()) == sorted(list(range(n)) * 2)
        if name == "cvt":
            # Eq. 10: column 1 of J_β is J_θ,1 − k J_θ,2, so the forces of released brake 1 are normal to it
            theta = joint_angles(np.asarray(q_of[src]), T)
            Jt = endpoint_jacobian_fd(d.link_lengths_m, theta, None)
            col = Jt[:, 0] - d.cvt_ratio * Jt[:, 1]
            for f in refs[released == 0]:
                assert abs(f @ col) < tol * max(1.0, np.linalg.norm(f))
        checked += 1
    assert checked > 0


def test_cvt_reference_forces_turn_with_k():
    """Fig. 11: at the same joint angles, the reference forces of the coupled brake (brake 1 released
    keeps brake 2, on θ3, holding) turn with k, those of the uncoupled pair do not."""
    from passive_haptics.mechanism import jacobian, reference_forces

    theta = np.radians([45.0, 90.0])
    out = {}
    for k in (0.5, 1.0, 2.0):
        d = design("cvt", k)
        beta = np.asarray(d.q0_rad)
        assert joint_angles(beta, np.array(d.transmission)) == pytest.approx(theta)
        out[k] = reference_forces(jacobian(d.link_lengths_m, theta, np.array(d.transmission)))  # J_β at θ = T β
    directions = {k: np.degrees(np.arctan2(r.forces[:, 1], r.forces[:, 0])) for k, r in out.items()}
    released = out[1.0].released
    for k in (0.5, 2.0):
        turned = np.abs((directions[k] - directions[1.0] + 180) % 360 - 180)
        assert (turned[released == 0] > 5).all() and (turned[released == 1] < 1e-6).all()
