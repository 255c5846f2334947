"""phd sweep: the grid, local runs, resume, a failing point, and the same rows from a Dask cluster on 127.0.0.1."""

import contextlib
import io
import json
import os
import socket
import subprocess
import sys

import pytest

from graphutil import REPO
from passive_haptics.cli import main as phd_main
from passive_haptics.cli.sweep import print_table
from passive_haptics.records import sweep as sw

VIRTUAL_WALL = os.path.join(REPO, "launch", "virtual_wall.toml")


def test_the_grid_is_the_cartesian_product_in_the_order_given():
    points = sw.expand({"stiffness": "1000:2000:500", "strategy": "nearest_reference,projection"}, seeds="0-1")
    assert len(points) == 12 and points[0].name == "stiffness=1000,strategy=nearest_reference,seed=0"
    assert points[-1].as_dict() == {"stiffness": "2000", "strategy": "projection", "seed": "1"}
    assert sw.seeds_of("1,4-5,4") == ["1", "4", "5"]


@pytest.mark.parametrize("swept, seeds, key", [
    ({"k": "3:1:1"}, None, "k"), ({"k": "1:2:0"}, None, "k"), ({"k": "a,,b"}, None, "k"),
    ({"k": "1,2"}, "2-1", "seeds"), ({"seed": "1,2"}, "0-1", "seed"),
])
def test_bad_grids_name_the_argument(swept, seeds, key):
    with pytest.raises(sw.SweepError) as info:
        sw.expand(swept, seeds)
    assert info.value.key == key


def test_a_bad_argument_is_refused_before_any_run(tmp_path, capsys):
    code = phd_main(["sweep", VIRTUAL_WALL, "stiffnes=1,2", "--out", str(tmp_path / "out")])
    assert code == 2 and "stiffnes" in capsys.readouterr().err and not (tmp_path / "out").exists()


SHORT = ["sim_duration=1.2"]
GRID = ["stiffness=2000,4000", "strategy=nearest_reference,projection"]


@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory):
    """The sweep of docs/sweeps.md on the local pool: (its --out directory, its rows, the plot's path)."""
    base = tmp_path_factory.mktemp("local_sweep")
    out, png = str(base / "sweep"), str(base / "sweep.png")
    code = phd_main(["sweep", VIRTUAL_WALL, *GRID, *SHORT, "--jobs", "2", "--out", out, "--json", "--plot", png])
    assert code == 0
    return out, json.load(open(os.path.join(out, "results.json"))), png


@pytest.mark.process
@pytest.mark.timeout(600)
def test_local_sweep_rows_match_single_runs_resume_and_failures(local_sweep, tmp_path):
    out, rows, png = local_sweep
    assert [r["point"] for r in rows] == ["stiffness=2000,strategy=nearest_reference", "stiffness=2000,strategy=projection",
                                          "stiffness=4000,strategy=nearest_reference", "stiffness=4000,strategy=projection"]
    assert all(r["status"] == "ok" and r["penetration_max_m"] > 0 for r in rows)
    assert rows[0]["penetration_max_m"] != rows[2]["penetration_max_m"]  # the stiffness reached the wall
    assert os.path.getsize(png) > 0
    # docs/sweeps.md shows this sweep's table: the same rows
    table = io.StringIO()
    with contextlib.redirect_stdout(table):
        print_table(rows, ["stiffness", "strategy"])
    doc = open(os.path.join(REPO, "docs", "sweeps.md")).read()
    for line in table.getvalue().splitlines():
        assert line in doc, f"docs/sweeps.md is stale; the sweep printed:\n{table.getvalue()}"
    # a single run of one point gives the same figures (lockstep: deterministic)
    single = sw.run_point(VIRTUAL_WALL, sw.Point((("stiffness", "4000"), ("strategy", "projection"))),
                          str(tmp_path / "single"), dict(a.split("=") for a in SHORT))
    assert {k: single[k] for k in sw.FIGURES if "sensing" not in k} == {k: rows[3][k] for k in sw.FIGURES if "sensing" not in k}
    # resuming skips every finished point; a failing point is recorded and the others finish
    marker = os.path.join(out, "points", rows[0]["point"], sw.POINT_FILE)
    before = os.path.getmtime(marker)
    code = phd_main(["sweep", VIRTUAL_WALL, *GRID, *SHORT, "--out", out, "--json"])
    assert code == 0 and os.path.getmtime(marker) == before
    flaky = tmp_path / "flaky.toml"
    flaky.write_text(FLAKY)
    # (a plain executable's exit code: one process per node)
    code = phd_main(["sweep", str(flaky), "code=0,3,0", "--processes", "--out", str(tmp_path / "bad"), "--json"])
    rows = json.load(open(tmp_path / "bad" / "results.json"))
    assert code == 1 and [r["status"] for r in rows] == ["ok", "failed", "ok"] and "exit code 1" in rows[1]["error"]
    assert rows[0]["penetration_max_m"] == 0.001


# a run that fails at run time (not at the launch check): its required node exits with ``code``
FLAKY = """
[launch]
name = "flaky"
clock = "${clock}"
post_run = ["${python}", "-c", "import json, sys; json.dump({'penetration_max_m': 0.001}, open(sys.argv[1] + '/report.json', 'w'))", "${run_dir}"]

[args.clock]
default = "realtime"

[args.code]
default = 0

[[node]]
name = "step"
exec = ["${python}", "-c", "import sys; sys.exit(int(sys.argv[1]))", "${code}"]
required = true
"""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.process
@pytest.mark.timeout(600)
def test_a_dask_cluster_gives_the_same_rows(local_sweep, tmp_path):
    pytest.importorskip("distributed")
    port = free_port()
    bindir = os.path.dirname(sys.executable)
    procs = [subprocess.Popen([os.path.join(bindir, "dask"), "scheduler", "--host", "127.0.0.1", "--port", str(port),
                               "--no-dashboard"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                              cwd=str(tmp_path))]
    try:
        for _ in range(2):
            procs.append(subprocess.Popen([os.path.join(bindir, "dask"), "worker", f"tcp://127.0.0.1:{port}", "--nthreads", "1",
                                           "--no-dashboard", "--local-directory", str(tmp_path / "workers")],
                                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=str(tmp_path)))
        # two points of the local sweep's grid (the local pool ran them: the module's fixture), their reports
        # without plots (--no-plots: the same figures)
        args = [VIRTUAL_WALL, "stiffness=2000,4000", "strategy=nearest_reference", *SHORT, "--json", "--no-plots"]
        assert phd_main(["sweep", *args, "--scheduler", f"tcp://127.0.0.1:{port}", "--out", str(tmp_path / "dask")]) == 0
        remote = json.load(open(tmp_path / "dask" / "results.json"))
        local = [r for r in local_sweep[1] if r["strategy"] == "nearest_reference"]
        keys = ["stiffness", "status"] + [k for k in sw.FIGURES if "sensing" not in k]  # (strategy: not swept here)
        assert len(remote) == len(local) == 2
        assert [{k: r[k] for k in keys} for r in remote] == [{k: r[k] for k in keys} for r in local]
        # the worker's run directory came back: its log and report are here, no shared file system needed
        point = tmp_path / "dask" / "points" / "stiffness=2000"
        assert os.path.isfile(point / "log.mcap") and os.path.isfile(point / "report.json")
        assert not [f for f in os.listdir(point) if f.endswith(".png")]  # --no-plots
        assert [f for f in os.listdir(os.path.join(local_sweep[0], "points", local[0]["point"])) if f.endswith(".png")]
    finally:
        for p in procs:  # exactly the processes started here
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
