"""One limit of the drive: the brake node's max_current_A and the simulated device's device.max_current_A
say the same saturation; a launch where they differ is refused before anything starts (LaunchError at the
setting that departs, exit code 2)."""

import os

import pytest

from graphutil import REPO, phd, write
from passive_haptics.graph.launch import LaunchError, load_launch

WALL = os.path.join(REPO, "launch", "virtual_wall.toml")


def top(tmp_path, params: str) -> str:
    return write(str(tmp_path / "top.toml"), f"{params}\n[[include]]\nfile = '{WALL}'\n")


@pytest.mark.parametrize("device", ["sim", "can"])
def test_a_brake_limit_the_device_does_not_share_is_refused_at_its_key(tmp_path, device):
    path = top(tmp_path, "[params]\nmax_current_A = [1.5]")
    with pytest.raises(LaunchError) as info:
        load_launch(path, {"device": device})
    assert info.value.file == path and info.value.key == "params.max_current_A"
    assert "device.max_current_A = [2.0, 2.0]" in str(info.value) and "[1.5, 1.5]" in str(info.value)


def test_a_device_limit_the_brake_does_not_share_is_refused_at_its_key(tmp_path):
    write(str(tmp_path / "sim.toml"), open(os.path.join(REPO, "launch", "devices", "sim.toml")).read().replace(
        'params = { seed = "${seed}", sim_duration_s = "${sim_duration}" }',
        'params = { seed = "${seed}", sim_duration_s = "${sim_duration}", device = { max_current_A = [2.0, 1.0] } }'))
    path = write(str(tmp_path / "top.toml"), "[[node]]\nname = 'planner'\nmodule = 'planner'\n"
                                             "[[include]]\nfile = 'sim.toml'\n")
    with pytest.raises(LaunchError) as info:
        load_launch(path)
    assert info.value.file.endswith("sim.toml") and info.value.key == "node[0] (sim_device).params.device.max_current_A"
    assert "[2.0, 1.0]" in str(info.value)


def test_the_same_limit_given_to_both_launches(tmp_path):
    path = top(tmp_path, "[params]\nmax_current_A = [1.5, 1.25]\n[params.device]\nmax_current_A = [1.5, 1.25]")
    desc = load_launch(path)
    assert {n.name: n.params.get("max_current_A") for n in desc.nodes if n.name == "brake"} == {"brake": [1.5, 1.25]}
    assert load_launch(WALL).nodes  # the shipped defaults agree


def test_the_cli_refuses_it_with_exit_2_and_starts_nothing(tmp_path):
    path = top(tmp_path, "[params]\nmax_current_A = [3.0]")
    run_dir = tmp_path / "run"
    r = phd("launch", path, "--run-dir", str(run_dir))
    assert r.returncode == 2, r.stderr
    assert "params.max_current_A" in r.stderr and "device.max_current_A" in r.stderr and "Traceback" not in r.stderr
    assert not run_dir.exists()
