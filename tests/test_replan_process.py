"""Re-planning a recorded run (phd replay --replan, lockstep replay) and diffing the re-plans: the worked
example of docs/records.md, run as written (real processes, real MCAP)."""

import json
import os
import re
import shlex

import pytest

from graphutil import REPO, phd, phd_here, phd_together
from passive_haptics.records.compare import compare_logs
from passive_haptics.records.mcaplog import LogReader
from passive_haptics.records.report import run_summary

pytestmark = [pytest.mark.process, pytest.mark.timeout(900)]  # the fixture runs four graphs

DOC = os.path.join(REPO, "docs", "records.md")
LATENCY = "sensing → brake"  # wall-clock figures: only their label is checked
# The brake's sign limit reads the newest joint_state it received; under load the brake_command of a state can
# reach it before that state (two publishers, fair-queued), so a few drives may differ: counts are checked.
BRAKE_DRIVE = ("brake_drive ", "  current_A ", "  enable ")


def worked_example() -> list[tuple[list[str], list[str]]]:
    """(command arguments after 'phd', the output lines the doc shows) of the worked example."""
    with open(DOC) as fh:
        text = fh.read()
    section = text[text.index("### Worked example: another strategy on a recorded run"):]
    block = re.search(r"```\n(.*?)```", section, re.S).group(1)
    steps: list = []
    for line in block.splitlines():
        if line.startswith("$ phd "):
            steps.append((shlex.split(line[len("$ phd "):]), []))
        else:
            steps[-1][1].append(line)
    return steps


@pytest.fixture(scope="module")
def example(tmp_path_factory):
    """Every command of the worked example, its run directories under a temporary runs/; the outputs."""
    runs = str(tmp_path_factory.mktemp("doc") / "runs")
    steps = [([a.replace("runs/", runs + "/", 1) if a.startswith("runs/") else a for a in args], shown)
             for args, shown in worked_example()]
    results: dict = {}
    for k, (args, _) in enumerate(steps):
        if k in results:
            continue
        if args[0] == "log":  # phd log diff, which starts no graph: by the CLI in this process
            results[k] = phd_here(*args)
            continue
        # the graphs as processes (phd launch, phd replay); the replays next to each other read the same
        # recording into their own run directories: they run side by side
        group = [k]
        while args[0] == "replay" and group[-1] + 1 < len(steps) and steps[group[-1] + 1][0][0] == "replay":
            group.append(group[-1] + 1)
        results.update(zip(group, phd_together([steps[j][0] for j in group], timeout=180)))
    return runs, [(args, shown, results[k]) for k, (args, shown) in enumerate(steps)]


def test_the_worked_example_prints_what_the_doc_shows(example):
    runs, outputs = example
    for args, shown, r in outputs:
        assert r.returncode in ((0, 1) if args[:2] == ["log", "diff"] else (0,)), (args, r.stderr)
        got = r.stdout.rstrip("\n").splitlines() if shown else []
        got = [g for g in got if not g.startswith(BRAKE_DRIVE[1:])]
        shown = [s for s in shown if not s.startswith(BRAKE_DRIVE[1:])]
        assert len(got) == len(shown), (args, r.stdout)
        for g, s in zip(got, shown):
            if s.strip().startswith(LATENCY):
                assert g.strip().startswith(LATENCY)
            elif s.startswith(BRAKE_DRIVE[0]):
                assert g.split()[:4] == s.split()[:4]  # brake_drive 3002 vs 3002
            else:
                assert g == s, args
    codes = [r.returncode for args, _, r in outputs if args[:2] == ["log", "diff"]]
    assert codes[2] == 1  # the other strategy differs
    with open(os.path.join(runs, "diff.png"), "rb") as fh:
        assert fh.read(8) == b"\x89PNG\r\n\x1a\n"


def test_lockstep_replay_answers_every_state(example):
    runs, _ = example
    recorded = [m for _, _, m in LogReader(os.path.join(runs, "vw", "log.mcap")).messages(["joint_state"])]
    for name in ("vw-nearest", "vw-projection"):
        s = run_summary(os.path.join(runs, name))
        assert s["ticks"] == len(recorded) and s["superseded_states"] == 0 and s["lockstep_timeouts"] == 0
        assert s["commands_traced_to_state"] == 1.0
        replay = s["node_counters"]["replay"]
        assert replay["states_released"] == replay["states_answered"] == len(recorded)
        assert s["node_counters"]["wall"].get("dropped", 0) == 0  # the wall node saw every state


def test_two_replans_of_one_log_are_identical(example):
    runs, _ = example
    log = lambda name: os.path.join(runs, name, "log.mcap")  # noqa: E731
    for a, b in (("vw-nearest", "vw-nearest-2"), ("vw", "vw-nearest")):
        for d in compare_logs(log(a), log(b)):
            if d.topic == "brake_drive":  # see BRAKE_DRIVE
                assert d.count_a == d.count_b == d.matched
            else:
                assert d.identical, (a, b, d)
    by_topic = {d.topic: d for d in compare_logs(log("vw-nearest"), log("vw-projection"))}
    assert {t for t, d in by_topic.items() if not d.identical} >= {"brake_command", "planner_diagnostics"}
    # the same input; the contact (the planner's, rendered at the angles between counts under rendering=smooth,
    # which move with the brakes' commanded capacities) follows the new commands
    assert by_topic["joint_state"].identical and by_topic["device_truth"].identical


def test_the_settings_come_from_the_recording(example):
    runs, _ = example
    nodes = {}
    for name in ("vw", "vw-projection"):
        with open(os.path.join(runs, name, "graph.json")) as fh:
            nodes[name] = {n["name"]: n for n in json.load(fh)["nodes"]}
    old, new = nodes["vw"], nodes["vw-projection"]
    assert new["wall"]["params"] == old["wall"]["params"] and old["wall"]["params"]["walls"]  # replan.toml has none
    assert new["planner"]["params"]["link_lengths_m"] == old["planner"]["params"]["link_lengths_m"]
    assert new["planner"]["params"]["stick_velocity_rad_s"] == old["planner"]["params"]["stick_velocity_rad_s"] == 0.05
    assert new["planner"]["params"]["strategy"] == "projection" != old["planner"]["params"]["strategy"]
    assert new["brake"]["params"]["stick_velocity_rad_s"] == old["brake"]["params"]["stick_velocity_rad_s"]


def test_a_log_without_a_manifest_is_refused(tmp_path):
    from passive_haptics.messages import JointState
    from passive_haptics.records.mcaplog import LogWriter

    path = str(tmp_path / "bare.mcap")
    with LogWriter(path) as w:
        msg = JointState.make(q_rad=[0.0, 0.5], qdot_rad_s=[0.0, 0.0], tau_h_N_m=[0.0, 0.0], valid=[True, True])
        msg.update(stamp_ns=1, seq=0, source_stamp_ns=1)
        w.write("joint_state", msg, log_time_ns=1)
    r = phd("replay", path, "--replan", "--run-dir", str(tmp_path / "x"))
    assert r.returncode == 2 and "graph.json" in r.stderr and not os.path.exists(str(tmp_path / "x"))
    r = phd("replay", path, "--replan", "--topics", "joint_state")
    assert r.returncode == 2 and "--topics" in r.stderr


def test_a_composed_replan_gives_the_process_replans_log(example, tmp_path):
    """``--replan compose=loop``: the wall, planner and brake in one container, the replay node and the logger apart."""
    runs, _ = example
    run_dir = str(tmp_path / "composed")
    r = phd("replay", os.path.join(runs, "vw", "log.mcap"), "--replan", "compose=loop", "--run-dir", run_dir,
            "--quiet", timeout=180)
    assert r.returncode == 0, r.stderr
    with open(os.path.join(run_dir, "graph.json")) as fh:
        manifest = json.load(fh)
    assert [sorted(c["nodes"]) for c in manifest["containers"]] == [["brake", "planner", "wall"]]
    assert {n["name"]: n["container"] for n in manifest["nodes"]}["replay"] is None
    for d in compare_logs(os.path.join(runs, "vw-nearest", "log.mcap"), os.path.join(run_dir, "log.mcap")):
        if d.topic == "brake_drive":  # see BRAKE_DRIVE
            assert d.count_a == d.count_b == d.matched
        else:
            assert d.identical, d
