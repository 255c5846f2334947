"""The five-bar live on the simulated device (issue 22 item 3): ``phd launch virtual_wall design=fivebar`` in
lockstep, in one process (the in-process executor: the same control topics as one process per node,
tests/test_inproc.py), and once over CAN (one process per node: the emulator serves a board per brake,
can_sensing and the brake node take the design's brake count).

One module-scoped pair of runs (approach and press, 1.5 s of simulated time): a
command per state for every brake; the wall rendered (the endpoint stops within millimetres of it
while the hand presses 8 N into it, which the free five-bar would cross); every braked joint's power
τ_i θ̇_i ≤ 0 at every sample of the device's truth; and the two runs identical on the control topics.
"""

import os

import numpy as np
import pytest

from graphutil import REPO, run_inproc, run_processes
from passive_haptics.records.compare import compare_logs
from passive_haptics.records.report import load_run

pytestmark = [pytest.mark.process, pytest.mark.timeout(600)]

CONTROL_TOPICS = ("joint_state", "wall_contact", "brake_command", "brake_drive", "device_truth", "planner_diagnostics")
ARGS = ("clock=lockstep", "seed=2", "sim_duration=1.5", "design=fivebar", "brakes=0,1,2,3")


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    out = []
    for name in ("a", "b"):
        run_dir = str(tmp_path_factory.mktemp(f"fivebar-{name}") / "run")
        code, text = run_inproc(os.path.join(REPO, "launch", "virtual_wall.toml"), run_dir, *ARGS)
        assert code == 0, text
        out.append(run_dir)
    return out


@pytest.fixture(scope="module")
def can_run(tmp_path_factory):
    run_dir = str(tmp_path_factory.mktemp("fivebar-can") / "run")
    code, text = run_processes(os.path.join(REPO, "launch", "virtual_wall.toml"), run_dir, *ARGS, "device=can")
    assert code == 0, text
    return run_dir


@pytest.mark.parametrize("device", ["sim", "can"])
def test_the_fivebar_renders_the_wall_and_its_brakes_only_dissipate(request, device):
    run_dir = request.getfixturevalue("runs")[0] if device == "sim" else request.getfixturevalue("can_run")
    data = load_run(run_dir)["data"]
    js, bc, truth, wc = (data[t] for t in ("joint_state", "brake_command", "device_truth", "wall_contact"))
    assert js["q_rad"].shape[1] == 4 and bc["torque_N_m"].shape[1] == 4  # one encoder and one brake per braked joint
    assert sorted(bc["source_stamp_ns"].tolist()) == sorted(js["stamp_ns"].tolist())
    power = truth["brake_torque_N_m"] * truth["qdot_rad_s"]
    assert (power <= 1e-12).all()
    assert (np.abs(truth["brake_torque_N_m"]) > 0).any(axis=0).all()  # every brake acted
    # the wall y = 0.45 m: the hand's target goes to 0.49 m (8 N at most: 4 mm into the 2000 N/m wall), the
    # endpoint stays within 6 mm of the surface (measured 3.8 mm)
    assert wc["in_contact"].any() and 0 < wc["penetration_m"].max() < 0.006
    assert truth["endpoint_m"][:, 1].max() < 0.456 and truth["hand_target_m"][:, 1].max() > 0.48
    # the planner's diagnostics in contact: the 2m = 8 reference forces ±g_i and the Fig. 9 verdict
    diag = data["planner_diagnostics"]
    assert np.shape(diag["reference_forces_N"])[1:] == (8, 2) and len(diag["guidance_possible"]) > 5


def test_two_fivebar_runs_are_identical(runs):
    a, b = (os.path.join(r, "log.mcap") for r in runs)
    diffs = compare_logs(a, b, topics=CONTROL_TOPICS)
    assert all(d.identical for d in diffs), "\n".join(map(str, diffs))
    assert all(d.count_a > 1000 for d in diffs if d.topic != "planner_diagnostics")  # 1500 states
