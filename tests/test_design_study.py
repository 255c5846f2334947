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
