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


def test_a_fivebar_runs_foxglove_export_draws_its_closed_chain_and_its_report_its_figures(runs, tmp_path):
    """The export of a five-bar run (docs/records.md): every message valid JSON of its schema; the arm both
    legs B_0 E_0 P E_1 B_1 with the links' lengths (the chain closed), its endpoint the device's within the
    encoders' resolution; the FME of its description; the frames each leg's links, the left chain's
    endpoint where the arm's is drawn. Then the report's figures of the same run."""
    import json
    import math

    jsonschema = pytest.importorskip("jsonschema")
    from mcap.reader import make_reader

    from graphutil import phd
    from passive_haptics.records.mcaplog import LogReader
    from passive_haptics.records.report import write_plots

    log = os.path.join(runs[0], "log.mcap")
    out = str(tmp_path / "fivebar.foxglove.mcap")
    r = phd("log", "export", log, "--format", "foxglove", "--out", out, "--json")
    assert r.returncode == 0, r.stderr
    with open(out, "rb") as fh:
        messages = list(make_reader(fh).iter_messages(log_time_order=True))
    validators = {}
    for schema, _, message in messages:
        v = validators.setdefault(schema.id, jsonschema.Draft202012Validator(json.loads(schema.data)))
        v.validate(json.loads(message.data))
    truth = [m["endpoint_m"] for _, _, m in LogReader(log).messages(["device_truth"])]
    scenes = [json.loads(m.data) for _, c, m in messages if c.topic == "/scene"]
    tfs = [json.loads(m.data) for _, c, m in messages if c.topic == "/tf"]
    assert len(scenes) == len(tfs) > 10
    a, b, d = 0.2, 0.3, 0.1  # the live design: proximal, distal, base
    for scene, tf in list(zip(scenes, tfs))[:: max(1, len(scenes) // 10)]:
        ents = {e["id"]: e for e in scene["entities"]}
        (line,) = ents["arm"]["lines"]
        B0, E0, P, E1, B1 = (np.array([p["x"], p["y"]]) for p in line["points"])
        np.testing.assert_allclose([B0, B1], [[-d / 2, 0.0], [d / 2, 0.0]], atol=1e-15)
        for B, E in ((B0, E0), (B1, E1)):
            assert abs(np.hypot(*(E - B)) - a) < 1e-12 and abs(np.hypot(*(P - E)) - b) < 1e-12
        assert min(np.hypot(*(P - np.array(t))) for t in truth) < 2e-3  # quantised encoders: the true pose nearby
        assert ents["passive_fme"]["lines"] and len(ents["arm"]["spheres"]) == 5
        frames = {t["child_frame_id"]: t for t in tf["transforms"]}
        assert set(frames) == {"left_proximal", "left_distal", "endpoint", "right_proximal", "right_distal"}
        x, y, yaw = 0.0, 0.0, 0.0
        for name in ("left_proximal", "left_distal", "endpoint"):  # compose world → endpoint along the left leg
            t = frames[name]
            tx, ty = t["translation"]["x"], t["translation"]["y"]
            x, y = x + tx * math.cos(yaw) - ty * math.sin(yaw), y + tx * math.sin(yaw) + ty * math.cos(yaw)
            q = t["rotation"]
            yaw += 2 * math.atan2(q["z"], q["w"])
        np.testing.assert_allclose([x, y], P, atol=1e-12)
    paths = write_plots(runs[0])
    assert paths and all(os.path.getsize(p) > 0 for p in paths)
