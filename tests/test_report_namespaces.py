"""The report of an experiment included under a namespace (records/report.py): its topics ``NS/joint_state``, ...
are reported into RUN_DIR/NS/, one report per namespace, with the figures the same experiment has at the top; a
log with no experiment is refused naming what is missing (exit 2), not reported empty."""

import json
import os

import pytest

from graphutil import REPO, phd_here, write
from passive_haptics import api
from passive_haptics.messages import BrakeCommand, JointState
from passive_haptics.records.mcaplog import LogWriter
from passive_haptics.records.report import ReportError, namespaces, report, reports

VIRTUAL_WALL = os.path.join(REPO, "launch", "virtual_wall.toml")
INCLUDED = """
[launch]
name = "included_wall"
clock = "lockstep"
report = true

[[include]]
file = "{file}"
namespace = "left"
args = {{ clock = "lockstep", sim_duration = 1.0, seed = 3 }}
"""
# what differs between the two reports by construction: where they are, the launch file's name and arguments,
# the log's size (longer topic names)
OWN = ("run_dir", "log", "name", "args", "namespace", "log_bytes_read", "log_file_size", "seq_gaps")


def test_namespaces_are_the_prefixes_of_the_experiment_topics():
    assert namespaces(["joint_state", "brake_command", "events"]) == [""]
    assert namespaces(["left/joint_state", "left/events", "right/brake_command", "a/b/joint_state"]) == ["a/b", "left",
                                                                                                       "right"]
    assert namespaces(["node_status", "signal", "relay/out"]) == []


@pytest.mark.process
@pytest.mark.timeout(600)
def test_an_included_experiment_is_reported_with_the_figures_it_has_at_the_top(tmp_path, capsys):
    launch = write(str(tmp_path / "included.toml"), INCLUDED.format(file=VIRTUAL_WALL))
    included = api.run(api.LaunchDescription.load(launch, run_dir=str(tmp_path / "ns")), "inproc",
                       str(tmp_path / "ns"), report=True, plots=False, quiet=False)
    assert included.exit_code == 0
    printed = capsys.readouterr().out
    assert "run included_wall (namespace left): " in printed and "simulated time     1.000 s, 1001 samples" in printed
    inside = json.load(open(tmp_path / "ns" / "left" / "report.json"))
    assert not (tmp_path / "ns" / "report.json").exists()  # the top has no experiment of its own
    top = api.run(api.LaunchDescription.load(VIRTUAL_WALL, run_dir=str(tmp_path / "top"), clock="lockstep",
                                             sim_duration=1.0, seed=3), "inproc", str(tmp_path / "top"))
    at_top = top.report()
    assert inside["namespace"] == "left" and inside["ticks"] == 1001 and inside["penetration_max_m"] > 0
    assert {k: v for k, v in inside.items() if k not in OWN} == {k: v for k, v in at_top.items() if k not in OWN}
    assert inside["seq_gaps"] == {t: n for t, n in at_top["seq_gaps"].items() if t != "node_status"}  # the graph's own
    r = phd_here("report", str(tmp_path / "ns"), "--no-plots")
    assert r.returncode == 0 and "run included_wall (namespace left)" in r.stdout and "brake modes" in r.stdout


def two_experiments(path: str, spaces=("left", "right"), samples=(5, 7)) -> None:
    with LogWriter(path) as w:
        for ns, n in zip(spaces, samples):
            prefix = f"{ns}/" if ns else ""
            w.add_channel(prefix + "joint_state", JointState)
            w.add_channel(prefix + "brake_command", BrakeCommand)
            for i in range(n):
                state = JointState.make(q_rad=[0.1, 0.2], qdot_rad_s=[0.0, 0.0], tau_h_N_m=[0.0, 0.0], valid=[True, True])
                cmd = BrakeCommand.make(torque_N_m=[0.0, 0.0], mode=[0, 0], displayable=True)
                stamp = 1_000_000 * (i + 1)
                w.write(prefix + "joint_state", state | {"stamp_ns": stamp, "seq": i, "source_stamp_ns": stamp}, stamp)
                w.write(prefix + "brake_command", cmd | {"stamp_ns": stamp + 1, "seq": i, "source_stamp_ns": stamp},
                        stamp + 1)


def test_two_namespaces_give_two_reports_each_in_its_directory(tmp_path):
    two_experiments(str(tmp_path / "log.mcap"))
    done = reports(str(tmp_path), plots=False)
    assert [(s["namespace"], s["ticks"], s["commands_traced_to_state"]) for s, _ in done] == [("left", 5, 1.0),
                                                                                                ("right", 7, 1.0)]
    assert json.load(open(tmp_path / "right" / "report.json"))["ticks"] == 7
    with pytest.raises(ReportError, match="2 experiments in it, under the namespaces left, right"):
        report(str(tmp_path), plots=False)
    assert report(str(tmp_path), plots=False, namespace="left")[0]["ticks"] == 5
    r = phd_here("report", str(tmp_path), "--no-plots", "--json")
    assert r.returncode == 0 and [s["ticks"] for s in json.loads(r.stdout)] == [5, 7]


def test_a_log_without_an_experiment_is_refused_naming_what_is_missing(tmp_path):
    with LogWriter(str(tmp_path / "log.mcap")) as w:
        w.add_channel("left/signal", JointState)
    r = phd_here("report", str(tmp_path), "--no-plots")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert f"{tmp_path / 'log.mcap'}: no experiment in it: no joint_state or brake_command topic" in r.stderr
