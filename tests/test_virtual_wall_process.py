"""The virtual-wall experiment as a real graph: sim device, wall, planner, brake and logger processes.

Lockstep clock (deterministic), one run shared by the tests that read its log. The tests of the
experiments' behaviour run the graph in one process (``--inproc``: the same nodes and messages, its
control topics identical to the multi-process run's, tests/test_inproc.py); the tests of the graph itself
run one process per node: the watchdog test on the realtime clock, killing the planner by pid, and the
determinism of a multi-process lockstep run.
"""

import os
import signal
import time

import numpy as np
import pytest

from graphutil import REPO, Graph, above_the_graph, first_message, phd, run_inproc, run_processes, wait_for
from passive_haptics.environment import scene_of_fields
from passive_haptics.messages import BrakeCommand
from passive_haptics.records.mcaplog import LogReader
from passive_haptics.records.report import load_run, run_summary

pytestmark = pytest.mark.process

VIRTUAL_WALL = os.path.join(REPO, "launch", "virtual_wall.toml")
PATH_GUIDANCE = os.path.join(REPO, "launch", "path_guidance.toml")
WALL_CORNER = os.path.join(REPO, "launch", "wall_corner.toml")


def run_graph(launch, run_dir, *args, timeout=180, inproc=True, report=False):
    """One run launched from this process without its post-run report, in this process unless not ``inproc``
    (one process per node); or with ``report``, ``phd launch`` (``--inproc`` or not): its report printed."""
    if not report:
        code, out = (run_inproc if inproc else run_processes)(launch, run_dir, *args)
        assert code == 0, out
        run = load_run(run_dir)
        return run, run_summary(run_dir, run), out
    with Graph(launch, run_dir, *args, "--inproc" if inproc else "--processes", "--plots", "wait", report=True) as g:
        code, out, err = g.wait(timeout=timeout)
    assert code == 0, f"{out}\n{err}"
    run = load_run(run_dir)
    return run, run_summary(run_dir, run), out


@pytest.fixture(scope="module")
def wall_run(tmp_path_factory):
    run_dir = str(tmp_path_factory.mktemp("vw") / "run")
    return run_graph(VIRTUAL_WALL, run_dir, "clock=lockstep", "seed=1", report=True)


def node_params(run, suffix):
    return next(n["params"] for n in run["manifest"]["nodes"] if (n["module"] or "").endswith(suffix))


def test_run_is_recorded_and_reported(wall_run):
    run, summary, out = wall_run
    assert "penetration" in out and "sensing → brake" in out  # the report printed at exit
    run_dir = summary["run_dir"]
    for f in ("log.mcap", "graph.json", "report.json", "report_path.png", "report_forces.png", "report_timing.png"):
        assert os.path.getsize(os.path.join(run_dir, f)) > 0, f
    assert summary["sim_time_s"] == pytest.approx(5.5, abs=0.002)
    assert summary["contact_fraction"] > 0.3


def test_penetration_stays_within_the_bound(wall_run):
    """Static: the brakes hold once k Δx ≥ |F_H · n_s| ≤ F_max, so Δx ≤ F_max / k; dynamic overshoot:
    the approach speed into the wall times the brake's current lag and the loop's two-sample delay."""
    run, summary, _ = wall_run
    operator = node_params(run, "sim_device")["operator"]
    wall = node_params(run, "wall")["walls"][0]
    f_max, k = operator["force_limit_N"], wall["stiffness_N_m"]
    truth = run["data"]["device_truth"]
    t, xy = truth["sim_time_s"], truth["endpoint_m"]
    v_in = np.max(np.maximum(0.0, -(np.diff(xy, axis=0) @ np.asarray(wall["normal"], float)) / np.diff(t)))
    tau_lag, rate = 0.010, 1000.0
    bound = f_max / k + v_in * (tau_lag + 2 / rate)
    assert 0.0 < summary["penetration_max_m"] <= bound
    assert summary["penetration_max_m"] > 0.5 * f_max / k  # the hand does press into the wall


def test_brakes_never_add_energy(wall_run):
    run, summary, _ = wall_run
    truth = run["data"]["device_truth"]
    power = truth["brake_torque_N_m"] * truth["qdot_rad_s"]
    assert power.max() <= 0.0, "a brake pushed along the motion"
    assert summary["brake_energy_dissipated_J"] > 0.0
    # the commands too: outside the stick band a torque never has the sign of the velocity
    assert summary["command_power_max_W"] <= 0.0
    assert (np.abs(run["data"]["brake_command"]["torque_N_m"]) > 0).any()


def pulls(run) -> tuple[int, int]:
    """(held, released): samples where the hand has pulled for 3 samples (past 4× the torque-sensor noise) to the
    side the wall pushes a joint (sgn τ_H = sgn τ_Cd of the command 3 samples before) whose joint is at rest or
    moving with the pull, its brake still engaged or let go."""
    d = run["data"]
    truth, bc, js = d["device_truth"], d["brake_command"], d["joint_state"]
    delta = node_params(run, "planner")["stick_velocity_rad_s"]
    assert (bc["source_stamp_ns"] == truth["source_stamp_ns"]).all() and (js["stamp_ns"] == truth["source_stamp_ns"]).all()
    cmd, tau_h, qdot = bc["torque_N_m"], truth["tau_h_N_m"], js["qdot_rad_s"]
    margin = 0.02  # N·m, four times the torque-sensor noise
    held, released = 0, 0
    for k in range(3, len(cmd)):
        for i in range(cmd.shape[1]):
            side = np.sign(cmd[k - 3, i])  # the side the wall pushes this joint to (sgn τ_Cd)
            pulling = side != 0 and all(tau_h[j, i] * side > margin for j in range(k - 2, k + 1))
            if not pulling or (abs(qdot[k, i]) >= delta and qdot[k, i] * side < 0):
                continue  # a joint still moving against the pull may be braked (Eq. 3: the brake opposes its motion)
            if cmd[k, i] != 0.0:
                held += 1
            else:
                released += 1
    return held, released


@pytest.fixture(scope="module")
def paper_pull_run(tmp_path_factory):
    """virtual_wall seed 1 with the paper's planner, to its first pull at 1.017 s (joint 1 at rest, its brake on)."""
    run_dir = str(tmp_path_factory.mktemp("vw-paper") / "run")
    return run_graph(VIRTUAL_WALL, run_dir, "clock=lockstep", "seed=1", "rendering=paper", "sim_duration=1.2")[0]


def test_pulling_back_releases_the_brakes(wall_run, paper_pull_run):
    """Pullback release (Eq. 4): a brake in the stick band is let go once the hand's torque at its joint
    has turned to the side the wall pushes (sgn τ_H = sgn τ_Cd), within 3 samples of the turn
    (3 ms: torque-sensor noise and the estimator), so a stuck joint never traps the hand. The paper's planner
    meets such a pull in this script; the default's (rendering=smooth) has let that brake go before (the
    decision reads joint 1 moving): neither holds a brake against a pull."""
    held, released = pulls(paper_pull_run)
    assert released > 0, "the script never pulls back on an engaged brake"
    assert held == 0
    held, _ = pulls(wall_run[0])
    assert held == 0


def test_every_command_traces_to_its_state_without_gaps(wall_run):
    run, summary, _ = wall_run
    d = run["data"]
    js, wc, bc, bd = (d[t] for t in ("joint_state", "wall_contact", "brake_command", "brake_drive"))
    states = js["stamp_ns"].tolist()
    assert wc["source_stamp_ns"].tolist() == states  # one contact per state, in order
    assert bc["source_stamp_ns"].tolist() == states  # one command per state, in order (lockstep)
    state_set = set(states)
    from_states = [s for s in bd["source_stamp_ns"].tolist() if s in state_set]
    assert from_states == states  # every state reached the brake drivers
    for topic in ("joint_state", "wall_contact", "brake_command", "brake_drive", "device_truth"):
        seq = d[topic]["seq"]
        assert (np.diff(seq) == 1).all() and seq[0] == 0, f"sequence gap on {topic}"
    assert summary["lost_control_messages"] == 0


def official_times(path):
    """(log times, publish times) per topic and the timeline (the statistics' first and last message time) of
    a log as the official MCAP reader (python ``mcap``) reads it: what Foxglove and ``mcap info`` show."""
    from mcap.reader import make_reader

    times = {}
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        stats = reader.get_summary().statistics
        for _, channel, m in reader.iter_messages():
            log, pub = times.setdefault(channel.topic, ([], []))
            log.append(m.log_time)
            pub.append(m.publish_time)
    return times, stats.message_end_time - stats.message_start_time


def assert_on_the_experiments_time(path, sim_duration_s):
    """A lockstep log: the timeline is the experiment's, each 1 kHz topic one message per ms in log and publish
    time (issue 23: receipt times made 5.5 s of experiment 2.23 s of timeline, 2,698 Hz)."""
    times, span_ns = official_times(path)
    assert span_ns == round(sim_duration_s * 1e9)
    for topic in ("joint_state", "brake_command", "wall_contact"):
        log, pub = times[topic]
        assert log == pub, topic
        assert set(np.diff(log).tolist()) == {1_000_000} and len(log) == round(sim_duration_s * 1000) + 1, topic
    return times


def test_the_lockstep_log_is_on_the_experiments_time_for_the_official_reader(wall_run):
    run, summary, _ = wall_run
    times = assert_on_the_experiments_time(os.path.join(summary["run_dir"], "log.mcap"), 5.5)
    stamps = run["data"]["joint_state"]["stamp_ns"]
    assert stamps[0] < 10**17 < times["joint_state"][1][0]  # the stamps as published: the graph's clock, not the epoch


def test_phd_replay_of_a_lockstep_log_plays_a_second_of_the_experiment(wall_run, tmp_path):
    """`phd replay --start 2 --duration 1`: 1,000 samples, from the state at 2 s of the experiment on (1,641 of
    a multi-process lockstep log when the window was in the machine's seconds). The stamps of this in-process
    run are simulated time too; the window on a log whose stamps and experiment disagree:
    tests/test_replay_process.py."""
    run, summary, _ = wall_run
    out = str(tmp_path / "replay")
    r = phd("replay", os.path.join(summary["run_dir"], "log.mcap"), "--start", "2", "--duration", "1",
            "--topics", "joint_state", "--record", "--run-dir", out, "--quiet", timeout=120)
    assert r.returncode == 0, r.stderr
    q = LogReader(os.path.join(out, "log.mcap")).arrays("joint_state")["q_rad"]
    assert abs(len(q) - 1000) <= 1
    assert np.array_equal(q[0], run["data"]["joint_state"]["q_rad"][2000])


def test_fig7a_locks_without_the_guard_and_the_guard_frees_it(tmp_path):
    run_a, off, _ = run_graph(PATH_GUIDANCE, str(tmp_path / "a_off"), "case=a", "guard=false", "clock=lockstep")
    run_g, on, _ = run_graph(PATH_GUIDANCE, str(tmp_path / "a_on"), "case=a", "guard=true", "clock=lockstep")
    run_b, b, _ = run_graph(PATH_GUIDANCE, str(tmp_path / "b_off"), "case=b", "guard=false", "clock=lockstep")
    # (a): every brake stuck in the wall while the hand keeps pushing along it, for most of the push
    assert off["longest_lock_s"] > 0.3
    planner = node_params(run_g, "planner")
    hold = planner["guard_hold_samples"] / 1000.0
    # the guard lets go after guard_hold_samples of every brake stuck by the commands' modes: no lock lasts longer,
    # and the hand slides on. With the window's decision (rendering=smooth) a brake's mode says slip while a count
    # of its joint is in the window, so the guard sees a lock up to the window after the device's truth does
    late = planner["velocity_window_samples"] / 1000.0 if planner["stick_filter"] == "window" else 0.0
    assert on["longest_lock_s"] <= hold + late + 0.002
    assert on["guard_activations"] >= 1 and on["slide_m"] > off["slide_m"] + 0.03
    assert off.get("guard_activations", 0) == 0
    # the price, as documented: with the guard the hand sinks deeper into the wall
    assert on["penetration_max_m"] > off["penetration_max_m"]
    # (b): the same push slides along the wall with a shallow penetration
    assert b["slide_m"] > 0.1 and b["penetration_max_m"] < 0.005


def test_killing_the_planner_releases_the_brakes_through_the_watchdog(tmp_path):
    run_dir = str(tmp_path / "run")
    with Graph(VIRTUAL_WALL, run_dir, "clock=realtime", "sim_duration=4.0") as g:
        manifest = g.wait_running()
        # the hand presses on the wall from about 1 s of simulated time on: wait until the planner commands a
        # torque, read fresh (a starved test reads a queued, old command: by then the hand may have left the wall)
        # (above the graph's SCHED_FIFO nodes where permitted: a test starved behind them reads only a backlog of
        # stale commands until the hand has left the wall; CI once, beside two burners and more)
        planner_endpoint = next(n["endpoint"] for n in manifest["nodes"] if n["name"] == "planner")
        planner = g.node_pid("planner")
        with above_the_graph():
            first_message(planner_endpoint, "brake_command", BrakeCommand, timeout=30, what="a fresh engaged command",
                          predicate=lambda m: max(abs(t) for t in m["torque_N_m"]) > 0.0
                          and time.monotonic_ns() - m["stamp_ns"] < 5_000_000)
            os.kill(planner, signal.SIGKILL)
        code, out, err = g.wait(timeout=60)
    assert code == 1, err  # the graph went on without the planner and ended at sim_duration, and says so
    assert "lost planner: exit code -9" in out
    run = load_run(run_dir)
    d = run["data"]
    bc, bd, st = d["brake_command"], d["brake_drive"], d["brake_status"]
    last_command = int(bc["stamp_ns"][-1])
    engaged = np.abs(bc["torque_N_m"][-20:]).max()
    assert engaged > 0, "the brakes were not engaged when the planner died: nothing to release"
    # drives after the one computed from the last command: the watchdog's
    last_drive = np.nonzero(bd["source_stamp_ns"] == bc["source_stamp_ns"][-1])[0][-1]
    after = np.arange(len(bd["stamp_ns"])) > last_drive
    released = after & (bd["current_A"].max(axis=1) == 0.0)
    assert released.any(), "the brakes were never released after the planner died"
    brake = node_params(run, "brake")
    delay_s = (bd["stamp_ns"][released][0] - last_command) / 1e9
    # within the command timeout, one watchdog period and scheduling slack on a shared machine
    assert delay_s <= brake["command_timeout_s"] + brake["watchdog_period_s"] + 0.05
    assert all(c == 0.0 for c in bd["current_A"][after].ravel()), "a current after the release"
    assert "command_timeout" in st["watchdog"] and st["released"][-1]


def test_wall_corner_renders_both_walls(tmp_path):
    run, summary, _ = run_graph(WALL_CORNER, str(tmp_path / "run"), "clock=lockstep")
    wc = run["data"]["wall_contact"]
    assert {"top", "left"} <= set(wc["wall_id"])
    assert summary["brake_power_max_W"] <= 0.0 and summary["lost_control_messages"] == 0
    # in the corner the desired force is the sum of both springs: it has a component along each normal
    both = [i for i, w in enumerate(wc["wall_id"]) if w == "left" and wc["endpoint_m"][i][1] > 0.45]
    assert both and all(wc["force_desired_N"][i][1] < 0 and wc["force_desired_N"][i][0] > 0 for i in both)


# 1.2 s: the approach and 0.3 s of the press, the brakes engaged in every mode (measured: from sample 895)
SEED4 = ("clock=lockstep", "seed=4", "sim_duration=1.2")


@pytest.fixture(scope="module")
def seed4_run(tmp_path_factory):
    """One undisturbed lockstep run in processes, the reference of the runs below."""
    return run_graph(VIRTUAL_WALL, str(tmp_path_factory.mktemp("seed4") / "a"), *SEED4, inproc=False)


def test_lockstep_runs_are_deterministic_for_a_seed(seed4_run, tmp_path):
    a, sa, _ = seed4_run
    b, sb, _ = run_graph(VIRTUAL_WALL, str(tmp_path / "b"), *SEED4, inproc=False)
    for s in (sa, sb):
        assert s["lockstep_timeouts"] == 0 and not s["watchdog_releases"], s["node_counters"]
        # one process per node: the logger reads a command before the sample it followed at times, and places it
        assert_on_the_experiments_time(os.path.join(s["run_dir"], "log.mcap"), 1.2)
    assert (np.abs(a["data"]["brake_command"]["torque_N_m"]) > 0).any()  # the runs compared include the brakes acting
    for topic, field in (("device_truth", "endpoint_m"), ("device_truth", "brake_torque_N_m"),
                         ("joint_state", "qdot_rad_s"), ("brake_command", "torque_N_m"), ("brake_command", "mode")):
        assert np.array_equal(a["data"][topic][field], b["data"][topic][field]), f"{topic}.{field} differs"



def test_a_lockstep_run_whose_brake_stops_longer_than_any_wait_is_the_undisturbed_run(seed4_run, tmp_path):
    """Load makes a lockstep run slower, never different: the brake SIGSTOPped mid-run until the device says its
    tick has waited more than lockstep_timeout_s (0.5 s: where the tick once went on without its drive, so a
    loaded hour gave lockstep timeouts and a different log), then SIGCONT: the control topics are the
    undisturbed run's, message for message."""
    from passive_haptics.records.compare import DETERMINISTIC_TOPICS, compare_logs

    run_dir = str(tmp_path / "stopped")
    stderr = os.path.join(run_dir, "logs", "sim_device.stderr")

    def device_says_it_waits():
        with open(stderr) as fh:
            return "waits for its answer for more than 0.5 s" in fh.read()

    with Graph(VIRTUAL_WALL, run_dir, *SEED4, "--processes") as g:
        g.wait_running()
        brake = g.node_pid("brake")
        os.kill(brake, signal.SIGSTOP)
        try:
            wait_for(device_says_it_waits, 120, what="the device waiting past lockstep_timeout_s")
        finally:
            os.kill(brake, signal.SIGCONT)
        code, out, err = g.wait(timeout=180)
    assert code == 0, f"{out}\n{err}"
    summary = run_summary(run_dir, load_run(run_dir))
    assert summary["lockstep_timeouts"] == 0 and summary["node_counters"]["sim_device"]["lockstep_long_waits"] == 1
    diffs = compare_logs(os.path.join(seed4_run[1]["run_dir"], "log.mcap"), os.path.join(run_dir, "log.mcap"),
                         topics=DETERMINISTIC_TOPICS)
    assert all(d.identical for d in diffs) and {d.topic: d.count_a for d in diffs}["joint_state"] == 1201, \
        "\n".join(map(str, diffs))



def test_a_lockstep_graph_never_starts_before_every_node_is_ready(seed4_run, tmp_path):
    """With startup_timeout_s 0 every node is late: a realtime graph would start at once (its first samples
    unheard); a lockstep one waits for them all, so its log is the undisturbed run's, from the first sample on
    (a logger that took 15 s to start under load once gave 5,500 samples instead of 5,501)."""
    import contextlib
    import dataclasses
    import io

    from passive_haptics import api
    from passive_haptics.records.compare import DETERMINISTIC_TOPICS, compare_logs

    run_dir = str(tmp_path / "late")
    desc = api.LaunchDescription.load(VIRTUAL_WALL, run_dir=run_dir, clock="lockstep", seed=4, sim_duration=1.2)
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        result = api.run(dataclasses.replace(desc, startup_timeout_s=0.0), "processes", run_dir, quiet=False, console=None)
    assert result.exit_code == 0 and "the lockstep clock waits for them" in out.getvalue(), out.getvalue()
    diffs = compare_logs(os.path.join(seed4_run[1]["run_dir"], "log.mcap"), os.path.join(run_dir, "log.mcap"),
                         topics=DETERMINISTIC_TOPICS)
    assert all(d.identical for d in diffs), "\n".join(map(str, diffs))


def test_a_lost_node_ends_a_lockstep_run_and_the_brakes_release(tmp_path):
    """A real loss is still a fault: the planner (not required) killed mid-run ends a lockstep run as a required
    node's loss does (its ticks would wait for it for ever), exit code 1, and the brake's last drive is zero."""
    run_dir = str(tmp_path / "run")
    with Graph(VIRTUAL_WALL, run_dir, "clock=lockstep", "sim_duration=30") as g:
        manifest = g.wait_running()
        planner_endpoint = next(n["endpoint"] for n in manifest["nodes"] if n["name"] == "planner")
        first_message(planner_endpoint, "brake_command", BrakeCommand, timeout=60, what="an engaged command",
                      predicate=lambda m: max(abs(t) for t in m["torque_N_m"]) > 0.0)
        killed_ns = time.monotonic_ns()
        os.kill(g.node_pid("planner"), signal.SIGKILL)
        code, out, err = g.wait(timeout=120)
    assert code == 1 and "node planner exited with code -9" in out, out
    bd = load_run(run_dir)["data"]["brake_drive"]
    assert bd["current_A"].max() > 0 and not bd["current_A"][-1].any() and not bd["enable"][-1].any()
    print(f"lockstep, planner killed: the brake's zero drive {(int(bd['stamp_ns'][-1]) - killed_ns) / 1e6:.1f} ms after the kill")


MOVING_WALL = """
[launch]
name = "moving_wall"
clock = "lockstep"
executor = "inproc"  # the scene moves on simulated time: the same run every time

[params]
link_lengths_m = [0.3, 0.3]
stick_velocity_rad_s = 0.05

[params.operator]
stiffness_N_m = 200.0
damping_N_s_m = 4.0
force_limit_N = 8.0
waypoints = [{{ t_s = 0.0, x_m = 0.0, y_m = 0.4243, label = "rest" }}]

[[include]]
file = "{sim}"
args = {{ seed = 1, sim_duration = 2.0 }}

[[node]]
name = "wall"
module = "wall"
# comes down from 0.45 m to 0.42 m, past the resting endpoint (0, 0.4243), between 0.2 s and 0.8 s
params = {{ walls = [{{ id = "w", type = "half_plane", point_m = [0.0, 0.45], normal = [0.0, -1.0], velocity_m_s = [0.0, -0.05], move_from_s = 0.2, move_until_s = 0.8 }}] }}

[[node]]
name = "planner"
module = "planner"

[[node]]
name = "logger"
module = "logger"
"""


def test_a_moving_wall_reaches_the_planner_through_the_scene(tmp_path):
    launch = tmp_path / "moving_wall.toml"
    launch.write_text(MOVING_WALL.format(sim=os.path.join(REPO, "launch", "devices", "sim.toml")))
    run_dir = str(tmp_path / "run")
    run, _, _ = run_graph(str(launch), run_dir)
    wc = run["data"]["wall_contact"]
    scenes = [m for _, _, m in LogReader(os.path.join(run_dir, "log.mcap")).messages(["scene"])]
    versions = [m["scene_version"] for m in scenes]
    assert versions == sorted(versions) and versions[-1] > 2 and any(m["moving"] for m in scenes)  # republished while it moved
    final = scene_of_fields(scenes[-1]).walls[0]
    assert final.point_m[1] == pytest.approx(0.42) and scenes[-1]["points_m"] == [list(final.point_m)]
    assert not wc["in_contact"][0]  # the wall above the endpoint at first
    # the planner rendered the moved wall: contact with its surface at 0.42 m once the motion ended
    later = [i for i, c in enumerate(wc["in_contact"]) if c and wc["closest_point_m"][i][1] == pytest.approx(0.42)]
    assert later and wc["in_contact"][-1]
