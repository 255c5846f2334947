"""benchmarks/design_study.py draws its figure into its run directory; only --update-docs writes the tracked one.

The runs are not launched: each run directory holds a report.json as a finished run leaves it, and --reuse
takes it (the study's own way to go on with complete runs), so what is tested is where the figure goes.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import os

import pytest

from graphutil import REPO

DOCS_FIGURE = os.path.join(REPO, "docs", "figures", "design_study.png")


@pytest.fixture
def study():
    spec = importlib.util.spec_from_file_location("design_study", os.path.join(REPO, "benchmarks", "design_study.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def finished_runs(study, out, design="2link"):
    report = {"commands_traced_to_state": 1.0, "lockstep_timeouts": 0, "longest_lock_s": 0.5, "slide_m": 0.1,
              "displayable_fraction_in_contact": 0.6, "angle_error_mean_deg": 10.0, "penetration_max_m": 0.002,
              "guard_activations": 1}
    for task in study.TASKS:
        for guard in ("on", "off"):
            run_dir = out / f"{task}-{design}-guard_{guard}"
            run_dir.mkdir(parents=True)
            (run_dir / "report.json").write_text(json.dumps(report))


def digest(path):
    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()


def test_one_design_draws_into_the_run_directory_not_the_docs(study, tmp_path, capsys):
    finished_runs(study, tmp_path)
    before = digest(DOCS_FIGURE)
    assert study.main(["--out", str(tmp_path), "--designs", "2link", "--reuse"]) == 0
    assert (tmp_path / "design_study.png").stat().st_size > 0
    assert digest(DOCS_FIGURE) == before
    out, err = capsys.readouterr()
    assert "| fig7a | 2link | off |" in out
    assert f"figure: {tmp_path / 'design_study.png'}" in err


def test_update_docs_draws_the_docs_figure(study, tmp_path, monkeypatch):
    finished_runs(study, tmp_path / "runs")
    monkeypatch.setattr(study, "REPO", str(tmp_path))  # the docs' figure of a copy, not of this checkout
    assert study.main(["--out", str(tmp_path / "runs"), "--designs", "2link", "--reuse", "--update-docs"]) == 0
    assert (tmp_path / "docs" / "figures" / "design_study.png").stat().st_size > 0
    assert not (tmp_path / "runs" / "design_study.png").exists()


def test_a_fivebar_spec_runs_and_is_analysed_at_the_live_designs_links(study):
    from passive_haptics.device.designs import launch_args

    assert launch_args("fivebar:0123") == ["design=fivebar", "brakes=0,1,2,3"]
    assert study.workspace_args("fivebar:012") == ["--design", "fivebar", "--links", "0.1,0.2,0.2,0.3,0.3",
                                                   "--brakes", "0,1,2"]
    assert study.workspace_args("cvt:2") == ["--links", "0.3,0.3", "--cvt", "2"]
    assert study.workspace_args("cvt:1:planner") is None  # k moves: no one workspace


def tracked():
    with open(os.path.join(REPO, "docs", "figures", "design_study.json")) as f:
        return json.load(f)


def test_the_docs_tables_are_what_the_tracked_rows_render(study):
    with open(os.path.join(REPO, "docs", "designs.md")) as f:
        text = f.read()
    data = tracked()
    assert study.docs_page(text, data) == text
    assert study.table(data["runs"]) in text and study.workspace_table(data["workspace"]) in text
    # one row changed in the file would change the page
    data["runs"][-1] = dict(data["runs"][-1], slide_m=data["runs"][-1]["slide_m"] + 1e-3)
    assert study.docs_page(text, data) != text


def test_update_docs_replaces_the_rows_of_the_designs_run_and_keeps_the_others(study, tmp_path):
    (tmp_path / "docs" / "figures").mkdir(parents=True)
    with open(os.path.join(REPO, "docs", "designs.md")) as f:
        (tmp_path / "docs" / "designs.md").write_text(f.read())
    data = tracked()
    (tmp_path / "docs" / "figures" / "design_study.json").write_text(json.dumps(data))
    row = dict(next(r for r in data["runs"] if r["design"] == "3link"), slide_m=0.5)
    merged = study.update_docs(str(tmp_path), [dict(row, run_dir="x")], [])
    assert len(merged["runs"]) == len(data["runs"]) and row in merged["runs"]
    page = (tmp_path / "docs" / "designs.md").read_text()
    assert f"| {row['task']} | 3link | {'on' if row['guard'] else 'off'} | {row['longest_lock_s']:.3f} | 500.0 |" in page
    assert page.count("| fig7a | 2link | off |") == 1


def test_a_page_without_the_studys_table_is_refused_and_left_whole(study, tmp_path):
    """A page whose table header is not the study's (columns added since) is an error naming the header, and the
    page is as it was: it is rendered before the file is opened for writing."""
    (tmp_path / "docs" / "figures").mkdir(parents=True)
    page = tmp_path / "docs" / "designs.md"
    page.write_text("# Designs\n\n| task | design | guard | longest lock [s] |\n|---|---|---|---|\n")
    (tmp_path / "docs" / "figures" / "design_study.json").write_text(json.dumps(tracked()))
    with pytest.raises(SystemExit, match="no table starting"):
        study.update_docs(str(tmp_path), [], [])
    assert page.read_text() == "# Designs\n\n| task | design | guard | longest lock [s] |\n|---|---|---|---|\n"


@pytest.mark.process
def test_one_lockstep_row_runs_again_to_its_tracked_figures(study, tmp_path):
    """The cheapest run of the table (the 2-link on the virtual wall, guard on: 5.5 s simulated), run again,
    gives its tracked row exactly (lockstep, seed 3)."""
    row = next(r for r in tracked()["runs"] if (r["task"], r["design"], r["guard"]) == ("virtual_wall", "2link", True))
    assert study.tracked_rows([study.run(str(tmp_path), "virtual_wall", "2link", True)]) == [row]


@pytest.mark.parametrize("spec", ["2link:ratio=0.5", "2link:ratio=1.5", "fivebar:0123:ratio=1", "fivebar:0123:ratio=2"])
def test_a_link_ratio_variant_keeps_the_reach_and_starts_at_the_designs_endpoint(study, spec):
    import numpy as np

    from passive_haptics.mechanism import fivebar, forward_kinematics

    d, base = study.arm(spec), study.arm(spec.rsplit(":", 1)[0])
    ratio = float(spec.rsplit("=", 1)[1])
    L = d.link_lengths_m
    if d.mechanism == "fivebar":
        assert L[2] / L[0] == pytest.approx(ratio) and L[0] + L[2] == pytest.approx(base.link_lengths_m[0] + base.link_lengths_m[2])
        endpoint = fivebar.forward_kinematics(d.geometry(), d.q0_rad).endpoint
    else:
        assert L[1] / L[0] == pytest.approx(ratio) and sum(L) == pytest.approx(sum(base.link_lengths_m))
        endpoint = forward_kinematics(L, d.q0_rad)
    np.testing.assert_allclose(endpoint, study.START_M, atol=1e-9)
    assert study.live(spec) == (d.mechanism != "fivebar") and study.live(spec.rsplit(":", 1)[0])


def test_a_2link_variant_is_launched_with_its_links_and_pose_and_the_tasks_own_device_table(study, tmp_path):
    import tomllib

    task = os.path.join(REPO, "launch", "virtual_wall.toml")
    with open(study.variant_launch("2link:ratio=0.5", task, str(tmp_path / "v.toml")), "rb") as f:
        wrapper = tomllib.load(f)
    with open(task, "rb") as f:
        own = tomllib.load(f)["params"]["device"]
    d = study.arm("2link:ratio=0.5")
    assert wrapper["params"]["link_lengths_m"] == list(d.link_lengths_m) == [0.4, 0.2]
    assert wrapper["params"]["device"] == {**own, "q0_rad": list(d.q0_rad)}  # the top file's table replaces the task's
    assert wrapper["include"] == [{"file": task, "args": {"clock": "lockstep"}}] and wrapper["launch"]["clock"] == "lockstep"


def test_a_link_ratio_is_only_for_the_2link_and_the_fivebar(study, capsys):
    with pytest.raises(ValueError, match="2link:ratio=R"):
        study.arm("3link:ratio=2")
    with pytest.raises(ValueError, match="ratio > 0"):
        study.arm("2link:ratio=0")
    for argv, named in ((["--designs", "3link:ratio=2"], "'3link:ratio=2'"), (["--designs", "2link:ratio=x"], "'2link:ratio=x'"),
                        (["--designs", "4link"], "'4link'"), (["--tasks", "fig7b"], "'fig7b'")):
        with pytest.raises(SystemExit) as exc:
            study.main(["--tasks", "", *argv])
        assert exc.value.code == 2 and named in capsys.readouterr().err


@pytest.mark.parametrize("spec", ["2link", "3link", "cvt:2", "fivebar:012"])
def test_the_sweep_starts_every_design_on_each_wall(study, spec):
    import numpy as np

    from passive_haptics.mechanism import fivebar, forward_kinematics, joint_angles

    d = study.arm(spec)
    for place in study.PLACES_M:
        q = study.start_pose(d, place)
        if d.mechanism == "fivebar":
            endpoint = fivebar.forward_kinematics(d.geometry(), q).endpoint
        else:
            endpoint = forward_kinematics(d.link_lengths_m, joint_angles(q, d.transmission))
        np.testing.assert_allclose(endpoint, place, atol=1e-9)


def test_the_2link_locks_on_the_fig7a_wall_of_the_sweep_and_follows_the_opposite_one(study):
    """Through the start point, normal +y (the wall of Fig. 7(a), the hand pushing down and to −x) every SDOF
    tangent points into the wall: the 2-link locks, as ``phd guide`` says; the wall above (normal −y, pushing up
    and to +x) it follows."""
    d = study.arm("2link")
    below, above = (study.follow_wall(d, study.PLACES_M[0], deg) for deg in (90, 270))
    assert below["locked"] and not above["locked"]
    assert above["slide_m"] > below["slide_m"] and above["penetration_max_m"] > 0
    rows = [{"design": "x", "brakes": 2, "walls": 24, "reached": 2, "unlocked": 1, "slide_mean_m": 0.1,
             "penetration_mean_m": 0.005, "angle_error_mean_deg": 3.0}, dict(study.orientation_row("cvt:1:planner"))]
    assert study.orientation_table(rows).splitlines()[2:] == ["| x | 2 | 2/24 | 1/2 | 100.0 | 5.00 | 3.0 |",
                                                              "| cvt:1:planner | 2 | – | – | – | – | – |"]


def test_a_workspace_row_is_analysed_again_to_its_tracked_figures(study):
    """The analysis is deterministic: the 2-link's workspace row (phd workspace, 21 x 21) is the tracked one exactly."""
    assert study.workspace_row("2link") == next(w for w in tracked()["workspace"] if w["design"] == "2link")
