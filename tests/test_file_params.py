"""File parameters (``param(..., path=True)``: a scene file, a DBC, a log to replay) resolve against the launch
file that sets them, as an include does, in the launch check and in the node alike (``graph.node.resolve_paths``
through ``Node.params_of``); a value given on the command line is the user's, relative to where phd launch runs.
A wall node that cannot read its scene stops the experiment and the summary names the file."""

import contextlib
import io
import json
import os

import pytest

from graphutil import phd, phd_here, write
from passive_haptics.graph.launch import LaunchError, load_launch, parse_overrides
from passive_haptics.records.mcaplog import LogReader

SCENE = """
[[walls]]
id = "disk"
type = "circle"
center_m = [0.1, 0.4]
radius_m = 0.05
"""

EXPERIMENT = """
[launch]
name = "scene_file"
duration_s = 1.0

[args.scene]
default = "scenes/disk.toml"

[[node]]
name = "wall"
module = "wall"
required = true
params = {{ scene_file = {scene} }}
{more}
"""


def experiment(root, scene='"${scene}"', more="", name="exp.toml") -> str:
    write(str(root / "scenes" / "disk.toml"), SCENE)
    return write(str(root / name), EXPERIMENT.format(scene=scene, more=more))


def wall_params(desc) -> dict:
    return desc.node("wall").params


def test_a_relative_scene_file_is_the_launch_files_wherever_phd_launch_runs(tmp_path, monkeypatch):
    path = experiment(tmp_path / "exp")
    monkeypatch.chdir(tmp_path)  # not the launch file's directory: the check resolved against this one
    assert wall_params(load_launch(path))["scene_file"] == str(tmp_path / "exp" / "scenes" / "disk.toml")
    # an included file's relative path is its own, as its includes are; a global [params] one, the file of [params]
    write(str(tmp_path / "exp" / "parts" / "scenes" / "disk.toml"), SCENE)
    inner = write(str(tmp_path / "exp" / "parts" / "wall.toml"),
                  '[[node]]\nname = "wall"\nmodule = "wall"\nparams = { scene_file = "scenes/disk.toml" }\n')
    top = write(str(tmp_path / "exp" / "top.toml"), '[[include]]\nfile = "parts/wall.toml"\n')
    assert wall_params(load_launch(top))["scene_file"] == str(tmp_path / "exp" / "parts" / "scenes" / "disk.toml")
    write(inner, '[[node]]\nname = "wall"\nmodule = "wall"\n')
    write(top, '[params]\nscene_file = "scenes/disk.toml"\n\n[[include]]\nfile = "parts/wall.toml"\n')
    assert wall_params(load_launch(top))["scene_file"] == str(tmp_path / "exp" / "scenes" / "disk.toml")
    # given on the command line: the user's path, relative to here; an absolute one as it is
    write(str(tmp_path / "mine.toml"), SCENE)
    assert wall_params(load_launch(path, parse_overrides(["scene=mine.toml"])))["scene_file"] == str(tmp_path / "mine.toml")
    assert wall_params(load_launch(path, {"scene": str(tmp_path / "mine.toml")}))["scene_file"] == str(tmp_path / "mine.toml")


def test_a_missing_scene_file_is_refused_at_the_check_naming_its_key(tmp_path, monkeypatch):
    path = experiment(tmp_path / "exp", scene='"runs/lf/scene.toml"')
    os.makedirs(tmp_path / "runs" / "lf")
    write(str(tmp_path / "runs" / "lf" / "scene.toml"), SCENE)  # where the check used to look: the working directory
    monkeypatch.chdir(tmp_path)
    with pytest.raises(LaunchError) as exc:
        load_launch(path)
    assert exc.value.key == "node[0] (wall).params.scene_file" and exc.value.file == path
    assert str(tmp_path / "exp" / "runs" / "lf" / "scene.toml") in exc.value.expected
    r = phd_here("launch", path, "--run-dir", str(tmp_path / "run"), "--no-console")
    assert r.returncode == 2 and "node[0] (wall).params.scene_file" in r.stderr and "Traceback" not in r.stderr
    assert not os.path.exists(tmp_path / "run")  # refused before anything started


def test_a_replay_and_a_dbc_resolve_alike(tmp_path, monkeypatch):
    """Every file parameter of the stack is declared path=True: the log a replay plays, the boards' DBC."""
    from passive_haptics.nodes.can_sensing import CanSensing
    from passive_haptics.nodes.replay import Replay

    monkeypatch.chdir(tmp_path)
    assert Replay.parameters["file"].path and CanSensing.parameters["dbc_file"].path and not CanSensing.parameters["record_file"].path
    p = CanSensing.params_of({"dbc_file": "boards.dbc"}, base_dir=str(tmp_path / "exp"))
    assert p.dbc_file == str(tmp_path / "exp" / "boards.dbc")
    assert CanSensing.params_of({"dbc_file": ""}).dbc_file == ""  # none: the packaged one
    # a node given a relative path outside any launch file: where phd launch ran (the launcher tells its nodes)
    monkeypatch.setenv("PHD_LAUNCH_CWD", str(tmp_path / "there"))
    assert CanSensing.params_of({"dbc_file": "boards.dbc"}).dbc_file == str(tmp_path / "there" / "boards.dbc")


@pytest.mark.process
def test_the_wall_reads_the_launch_files_scene_from_another_directory(tmp_path):
    path = experiment(tmp_path / "exp", more='\n[[node]]\nname = "logger"\nmodule = "logger"\n')
    os.makedirs(tmp_path / "elsewhere")
    run_dir = str(tmp_path / "run")
    r = phd("launch", path, "--run-dir", run_dir, "--no-console", "--quiet", cwd=str(tmp_path / "elsewhere"))
    assert r.returncode == 0, r.stdout + r.stderr
    with open(os.path.join(run_dir, "graph.json")) as fh:
        wall = next(n for n in json.load(fh)["nodes"] if n["name"] == "wall")
    assert wall["params"]["scene_file"] == str(tmp_path / "exp" / "scenes" / "disk.toml")
    scenes = [m for _, _, m in LogReader(os.path.join(run_dir, "log.mcap")).messages(["scene"])]
    assert scenes and scenes[0]["wall_id"] == ["disk"] and scenes[0]["wall_type"] == ["circle"]


@pytest.mark.process
def test_a_wall_that_cannot_read_its_scene_stops_the_run_naming_the_file(tmp_path):
    from passive_haptics.graph.launcher import Launcher

    path = experiment(tmp_path / "exp", more='\n[[node]]\nname = "logger"\nmodule = "logger"\n')
    desc = load_launch(path)
    scene = str(tmp_path / "exp" / "scenes" / "disk.toml")
    os.remove(scene)  # gone between the check and the start
    desc.duration_s = 60.0  # the wall's failure ends it, not the duration
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = Launcher(desc, str(tmp_path / "run")).run()
    summary = out.getvalue()
    assert code == 1 and "required node wall exited with code 1" in summary, summary
    assert scene in summary, summary  # its last words: no such file <the path>
