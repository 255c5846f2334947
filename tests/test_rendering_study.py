"""benchmarks/rendering_study.py: docs/experiments.md's study tables are what its tracked rows render, and a row
run again (lockstep, one process) is the tracked one, figure for figure."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from graphutil import REPO

sys.path.insert(0, os.path.join(REPO, "benchmarks"))
import rendering_study as study  # noqa: E402


def tracked() -> dict:
    with open(os.path.join(REPO, study.DOCS_JSON)) as f:
        return json.load(f)


def test_the_pages_tables_are_what_the_tracked_rows_render():
    with open(os.path.join(REPO, study.DOCS_PAGE), encoding="utf-8") as f:
        text = f.read()
    data = tracked()
    assert study.docs_page(text, data) == text, "run: python benchmarks/rendering_study.py --update-docs"
    rows = {(r["experiment"], r["variant"], r["seed"]) for r in data["runs"]}
    assert rows == {(e, v, s) for e in study.EXPERIMENTS for v in study.VARIANTS for s in study.SEEDS}


def test_a_row_run_again_is_the_tracked_row(tmp_path):
    """virtual_wall, the default rendering, seed 1: every figure of the study the same, to the last bit."""
    row = study.run(str(tmp_path), "virtual_wall", "smooth", 1)
    assert row == next(r for r in tracked()["runs"] if (r["experiment"], r["variant"], r["seed"]) == ("virtual_wall", "smooth", 1))


def row(variant: str, **figures) -> dict:
    base = {key: 1.0 for key, *_ in study.FIGURES}
    base["active_power_releases"] = 0
    return {"experiment": "wall_corner", "variant": variant, "seed": 3, **base, **figures}


def test_worse_lists_a_larger_figure_and_a_shorter_slide_at_the_tables_precision():
    rows = [row("paper", penetration_max_m=0.01179, slide_m=0.1195, angle_error_mean_deg=5.72),
            row("smooth", penetration_max_m=0.01171, slide_m=0.1104, angle_error_mean_deg=5.7201)]
    assert study.worse(rows) == [("wall_corner", 3, "slide_m", "119.5", "110.4")]  # 5.72 = 5.72 as printed
    assert "| wall_corner | 3 | slide [mm] | 119.5 | 110.4 |" in study.worse_table(rows)
    assert study.worse([row("paper"), row("smooth")]) == []
    rows = [dict(r, experiment="virtual_wall") for r in rows]  # virtual_wall is judged by its targets, not here
    assert study.worse(rows) == []


def test_brake_power_at_or_below_zero_is_printed_as_zero():
    assert study.cell({"brake_power_max_W": -3e-7}, "brake_power_max_W") == "0.000"
    assert study.cell({"brake_power_max_W": -0.0}, "brake_power_max_W") == "0.000"  # max(-0.0, 0.0) is -0.0
    assert study.cell({"brake_power_max_W": 0.25}, "brake_power_max_W") == "0.250"


@pytest.mark.parametrize("args, message", [
    (["--seeds", "one"], "--seeds: expected comma-separated integers, got 'one'"),
    (["--variants", "smoth"], "--variants: unknown 'smoth'"),
    (["--experiments", "wall"], "--experiments: unknown 'wall'"),
])
def test_bad_arguments_name_what_was_wrong(args, message):
    proc = subprocess.run([sys.executable, os.path.join(REPO, "benchmarks", "rendering_study.py"), *args],
                          capture_output=True, text=True, cwd=REPO)
    assert proc.returncode == 2 and message in proc.stderr, proc.stderr
