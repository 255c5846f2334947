"""`phd launch --plots`: the report's figures drawn in the background (the default), before the command ends, or
not at all; the summary and report.json at the end of the command in every case."""

import os
import time

import pytest

from graphutil import REPO, phd_here
from passive_haptics import plots
from passive_haptics.records.report import PLOTS_LOG

VIRTUAL_WALL = os.path.join(REPO, "launch", "virtual_wall.toml")
# through the approach and the press: a contact phase, so the ripple figure too
ARGS = ("clock=lockstep", "seed=3", "sim_duration=2.0", "--inproc", "--no-console")
EVERY_FIGURE = {*plots.REPORT_FIGURES, plots.RIPPLE_FIGURE}
PNG = b"\x89PNG\r\n\x1a\n"


def launch(run_dir: str, *extra: str) -> list[str]:
    """`phd launch` of the short virtual_wall: the figure files its summary lists (the report.json it wrote checked)."""
    r = phd_here("launch", VIRTUAL_WALL, *ARGS, "--run-dir", run_dir, *extra)
    assert r.returncode == 0, (r.stdout, r.stderr)
    assert "penetration" in r.stdout and "sensing → brake" in r.stdout  # the summary, at the end of the command
    assert os.path.getsize(os.path.join(run_dir, "report.json")) > 0
    return [line.split(None, 1)[1] for line in r.stdout.splitlines() if line.startswith("  plot ")]


def figures_in(run_dir: str) -> set[str]:
    return {f for f in os.listdir(run_dir) if f.startswith("report_") and not f.endswith(".json")}


def assert_whole_pngs(run_dir: str, names) -> None:
    for name in names:
        with open(os.path.join(run_dir, name), "rb") as fh:
            assert fh.read(8) == PNG, name


def test_the_figures_are_drawn_in_the_background_by_default(tmp_path):
    run_dir = str(tmp_path / "run")
    listed = launch(run_dir)
    assert {os.path.basename(f) for f in listed} == EVERY_FIGURE
    assert all(os.path.dirname(f) == run_dir for f in listed)
    deadline = time.monotonic() + 180  # a loaded machine: the drawing process's start-up and four figures
    while not all(os.path.exists(f) for f in listed) and time.monotonic() < deadline:
        time.sleep(0.1)
    with open(os.path.join(run_dir, PLOTS_LOG)) as fh:
        output = fh.read()
    assert figures_in(run_dir) == EVERY_FIGURE, output  # each file is renamed into place whole: nothing else
    assert_whole_pngs(run_dir, EVERY_FIGURE)


def test_plots_wait_draws_every_figure_before_the_command_ends(tmp_path):
    run_dir = str(tmp_path / "run")
    listed = launch(run_dir, "--plots", "wait")
    assert {os.path.basename(f) for f in listed} == EVERY_FIGURE
    assert figures_in(run_dir) == EVERY_FIGURE
    assert_whole_pngs(run_dir, EVERY_FIGURE)
    assert not os.path.exists(os.path.join(run_dir, PLOTS_LOG))  # no drawing process


def test_plots_none_draws_no_figure(tmp_path):
    run_dir = str(tmp_path / "run")
    assert launch(run_dir, "--plots", "none") == []
    assert figures_in(run_dir) == set()
    assert not os.path.exists(os.path.join(run_dir, PLOTS_LOG))


def test_a_figure_that_fails_half_written_leaves_no_file(tmp_path):
    """A figure is written under a temporary name and renamed: a write that fails half-way (a full disk) leaves
    neither the figure nor the temporary file, so a figure file that exists is whole."""
    plt, fig, _ = plots._figure()

    def half_written(path, **kwargs):
        with open(path, "wb") as fh:
            fh.write(PNG)
        raise OSError(28, "No space left on device")

    fig.savefig = half_written
    with pytest.raises(OSError):
        plots._save(plt, fig, str(tmp_path / "report_path.png"), format=None)
    assert os.listdir(tmp_path) == []
