"""Packaged experiments (phd launch NAME, --list, phd init) and the wheel installed in a fresh environment."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tomllib

import pytest

import passive_haptics
from passive_haptics.cli import main
from passive_haptics.cli import experiments

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SHIPPED = ("demo", "path_guidance", "replan", "virtual_wall", "wall_corner")


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_every_top_level_launch_file_is_a_packaged_experiment():
    found = experiments.experiments()
    assert tuple(found) == SHIPPED
    assert all(os.path.samefile(p, os.path.join(REPO, "launch", f"{n}.toml")) for n, p in found.items())
    # the included parts ship too, in their directories
    parts = set(experiments.launch_files())
    assert {"devices/sim.toml", "devices/can.toml", "devices/faults/stuck.toml", "fig7/a.toml", "viz/foxglove.toml"} <= parts


def test_a_name_finds_the_packaged_file_and_an_existing_path_wins(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    packaged = os.path.join(experiments.packaged_dir(), "virtual_wall.toml")
    assert experiments.resolve("virtual_wall") == packaged
    assert experiments.resolve("virtual_wall.toml") == packaged
    (tmp_path / "virtual_wall.toml").write_text("[launch]\nname = 'mine'\n")
    assert experiments.resolve("virtual_wall.toml") == "virtual_wall.toml"  # the lab's own file
    with pytest.raises(passive_haptics.cli.CliError, match="'nosuch'.*packaged: demo, path_guidance"):
        experiments.resolve("nosuch")


def test_launch_by_name_dry_run_from_another_directory(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    code, out, err = run(capsys, "launch", "path_guidance", "case=b", "--dry-run", "--json")
    assert code == 0, err
    wiring = json.loads(out)
    assert wiring["name"] == "path_guidance" and wiring["args"]["case"] == "b"  # fig7/b.toml included
    code, out, err = run(capsys, "launch", "nosuch", "--dry-run")
    assert code == 2 and "no packaged experiment" in err


def test_launch_list_names_and_describes_every_experiment(capsys):
    code, out, _ = run(capsys, "launch", "--list")
    assert code == 0
    lines = dict(line.split(None, 1) for line in out.splitlines())
    assert tuple(lines) == SHIPPED
    assert lines["virtual_wall"].startswith("brake-rendered half-plane wall")
    code, out, _ = run(capsys, "launch", "--list", "--json")
    rows = json.loads(out)
    assert [r["name"] for r in rows] == list(SHIPPED) and all(r["description"] for r in rows)


def test_launch_without_a_file_says_what_to_give(capsys):
    code, _, err = run(capsys, "launch")
    assert code == 2 and "--list" in err


def test_init_copies_the_tree_and_refuses_to_overwrite(tmp_path, capsys):
    dest = tmp_path / "lab"
    code, out, err = run(capsys, "init", str(dest))
    assert code == 0, err
    copied = sorted(str(p.relative_to(dest)) for p in dest.rglob("*.toml"))
    assert copied == experiments.launch_files()
    assert not list(dest.rglob("*.py"))
    (dest / "demo.toml").write_text("# edited\n")
    code, _, err = run(capsys, "init", str(dest))
    assert code == 2 and "--force" in err and "1 of them edited (demo.toml" in err
    assert (dest / "demo.toml").read_text() == "# edited\n"  # untouched
    code, _, err = run(capsys, "init", str(dest), "--force", "--quiet")
    assert code == 0 and (dest / "demo.toml").read_text().startswith("#")
    # the copy runs on its own: its includes resolve inside it
    code, out, err = run(capsys, "launch", str(dest / "virtual_wall.toml"), "device=can", "--dry-run", "--json")
    assert code == 0, err
    assert "can_sensing" in {n["name"] for n in json.loads(out)["nodes"]}
    (dest / "devices" / "can.toml").unlink()  # the copy's own includes, not the package's
    code, _, err = run(capsys, "launch", str(dest / "virtual_wall.toml"), "device=can", "--dry-run")
    assert code == 2 and str(dest / "devices" / "can.toml") in err


def test_the_version_has_one_source(capsys):
    with open(os.path.join(REPO, "pyproject.toml"), "rb") as fh:
        project = tomllib.load(fh)
    assert "version" not in project["project"] and "version" in project["project"]["dynamic"]
    assert project["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "passive_haptics.__version__"}
    with pytest.raises(SystemExit):
        main(["--version"])
    assert capsys.readouterr().out.strip() == f"passive-haptics {passive_haptics.__version__}"


def _venv_bin(venv: str, name: str) -> str:
    return os.path.join(venv, "bin", name)


@pytest.mark.process
@pytest.mark.timeout(900)
def test_the_wheel_runs_the_experiments_from_a_fresh_environment(tmp_path):
    """Build the wheel, install it into a new virtual environment (dependencies from the package index or
    pip's cache), and use it from a directory that is not the repository."""
    wheels, venv, work = tmp_path / "wheels", str(tmp_path / "venv"), tmp_path / "elsewhere"
    work.mkdir()

    def sh(*cmd, timeout=600, cwd=work):
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=cwd,
                           env={**os.environ, "PYTHONPATH": ""})
        assert r.returncode == 0, f"{cmd}: {r.stdout[-2000:]}\n{r.stderr[-3000:]}"
        return r

    sh(sys.executable, "-m", "pip", "wheel", REPO, "--no-deps", "-q", "-w", str(wheels))
    (wheel,) = wheels.glob("passive_haptics-*.whl")
    assert wheel.name.startswith(f"passive_haptics-{passive_haptics.__version__}-")
    # this pip installs into the new environment (--python): no pip of its own (ensurepip) and no .pyc compiled
    # ahead for every file of every dependency (the modules a run imports compile on first use, as in any venv)
    sh(sys.executable, "-m", "venv", "--without-pip", venv)
    sh(sys.executable, "-m", "pip", "--python", _venv_bin(venv, "python"), "install", "-q", "--no-compile", str(wheel))
    phd = _venv_bin(venv, "phd")
    # the package comes from the environment, not from the checkout
    where = sh(_venv_bin(venv, "python"), "-c", "import passive_haptics.launch as l; print(l.__file__)").stdout
    assert where.startswith(venv)

    r = sh(phd, "launch", "--list")
    assert "virtual_wall" in r.stdout and "brake-rendered half-plane wall" in r.stdout
    r = sh(phd, "launch", "virtual_wall", "clock=lockstep", "sim_duration=0.5", "--quiet", "--no-report", "--run-dir",
           "run", timeout=300)  # (the report, whose failure would not change the exit code, is not read here)
    assert (work / "run" / "log.mcap").stat().st_size > 0
    manifest = json.loads((work / "run" / "graph.json").read_text())
    assert manifest["state"] == "stopped" and manifest["launch_file"].startswith(venv)
    sh(phd, "init", "lab")
    assert (work / "lab" / "devices" / "faults" / "stuck.toml").is_file()
    r = sh(phd, "launch", "lab/virtual_wall.toml", "device=can", "faults=stuck", "--dry-run")
    assert "can_sensing" in r.stdout
    assert sh(phd, "--version").stdout.strip() == f"passive-haptics {passive_haptics.__version__}"


def test_min_constraints_pin_every_dependency_to_its_lower_bound():
    r = subprocess.run([sys.executable, os.path.join(REPO, "tools", "min_constraints.py")], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    pins = dict(line.split("==") for line in r.stdout.split())
    with open(os.path.join(REPO, "pyproject.toml"), "rb") as fh:
        project = tomllib.load(fh)["project"]
    extras = project["optional-dependencies"]
    declared = project["dependencies"] + [r for name, reqs in extras.items() if name not in ("bench", "test") for r in reqs]
    assert len(pins) == len(declared)
    for req in declared:
        name, _, low = req.partition(">=")
        assert pins[name.split("[")[0].strip()] == low.split(",")[0].strip(), req
    assert pins["mcap"] == "1.1" and pins["python-can"] == "4.6"
