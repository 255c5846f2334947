"""Every launch-file mistake is reported with file, key and what was expected, exit code 2, and starts nothing."""

import os

import pytest

from graphutil import phd, write
from passive_haptics.graph.launch import LaunchError, load_launch

GOOD = """
[launch]
name = "t"
duration_s = "${duration}"

[args.duration]
default = 1.0

[[node]]
name = "source"
module = "signal_source"
params = { rate_hz = 50.0 }
"""

CASES = {
    "unknown_top_key": ("[lanch]\nname = 'x'\n", "lanch", "unknown key"),
    "unknown_node_key": ("[[node]]\nname = 'a'\nmodule = 'signal_source'\nrespwan = true\n", "node[0] (a).respwan", "unknown key"),
    "wrong_type": ("[[node]]\nname = 'a'\nmodule = 'signal_source'\nrespawn = 'yes'\n", "node[0] (a).respawn", "expected true or false"),
    "wrong_param_type": ("[[node]]\nname = 'a'\nmodule = 'signal_source'\nparams = { rate_hz = 'fast' }\n",
                         "node[0] (a).params.rate_hz", "expected a number"),
    "unknown_param": ("[[node]]\nname = 'a'\nmodule = 'signal_source'\nparams = { rate = 5.0 }\n",
                      "node[0] (a).params.rate", "unknown parameter 'rate'"),
    "unknown_module": ("[[node]]\nname = 'a'\nmodule = 'no_such_node'\n", "node[0] (a).module", "unknown node module"),
    "missing_include": ("[[include]]\nfile = 'devices/nothing.toml'\n", "include[0].file", "does not exist"),
    "unresolved": ("[[node]]\nname = 'a'\nmodule = 'signal_source'\nparams = { rate_hz = '${speed}' }\n",
                   "node[0] (a).params.rate_hz", "unresolved ${speed}"),
    "syntax": ("[[node]]\nname = 'a\nmodule = 'x'\n", "", "TOML syntax error"),
    "no_publisher": ("[[node]]\nname = 'r'\nmodule = 'relay'\n", "node[0] (r).subscribes.joint_state", "has no publisher"),
    "two_publishers": ("[[node]]\nname = 'a'\nmodule = 'signal_source'\n[[node]]\nname = 'b'\nmodule = 'signal_source'\n",
                       "node[1] (b).publishes.joint_state", "two publishers"),
    "type_mismatch": ("[[external]]\ntopic = 'joint_state'\ntype = 'WallContact'\nendpoint = 'tcp://127.0.0.1:1'\n"
                      "[[node]]\nname = 'r'\nmodule = 'relay'\nremap = { output = 'x' }\n",
                      "node[0] (r).subscribes.joint_state", "carries WallContact"),
    "duplicate_name": ("[[node]]\nname = 'a'\nmodule = 'signal_source'\n[[node]]\nname = 'a'\nmodule = 'relay'\nremap = { joint_state = 'joint_state' }\n",
                       "node[1] (a).name", "duplicate node name"),
    "bad_remap_port": ("[[node]]\nname = 'a'\nmodule = 'signal_source'\nremap = { nothing = 'x' }\n", "node[0] (a).remap.nothing", "no such port"),
    "module_and_exec": ("[[node]]\nname = 'a'\nmodule = 'signal_source'\nexec = ['true']\n", "node[0] (a)", "exactly one of"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_mistake_reported(tmp_path, case):
    text, key, expected = CASES[case]
    path = write(str(tmp_path / "bad.toml"), text)
    with pytest.raises(LaunchError) as info:
        load_launch(path)
    err = info.value
    assert err.file.endswith(".toml")
    assert err.key == key, str(err)
    assert expected in err.expected, str(err)


def test_syntax_error_names_the_line(tmp_path):
    path = write(str(tmp_path / "bad.toml"), "[launch]\nname = 'x'\n\n[[node]]\nname = = 'a'\n")
    with pytest.raises(LaunchError, match="line 5"):
        load_launch(path)


def test_wrong_command_line_argument(tmp_path):
    path = write(str(tmp_path / "good.toml"), GOOD)
    with pytest.raises(LaunchError, match="no such argument to override"):
        load_launch(path, {"durration": "2"})
    with pytest.raises(LaunchError, match="expected a number"):
        load_launch(path, {"duration": "soon"})
    assert load_launch(path, {"duration": "2.5"}).duration_s == 2.5


def test_error_in_included_file_names_that_file(tmp_path):
    write(str(tmp_path / "devices" / "d.toml"), "[[node]]\nname = 'a'\nmodule = 'signal_source'\nparams = { joints = 1.5 }\n")
    path = write(str(tmp_path / "top.toml"), "[[include]]\nfile = 'devices/d.toml'\n")
    with pytest.raises(LaunchError) as info:
        load_launch(path)
    assert info.value.file.endswith(os.path.join("devices", "d.toml"))
    assert "expected an integer" in str(info.value)


@pytest.mark.parametrize("case", ["unknown_param", "unknown_module", "syntax"])
def test_cli_exit_2_and_nothing_started(tmp_path, case):
    text, key, expected = CASES[case]
    path = write(str(tmp_path / "bad.toml"), GOOD + text)
    run_dir = tmp_path / "run"
    r = phd("launch", path, "--run-dir", str(run_dir))
    assert r.returncode == 2
    assert "bad.toml" in r.stderr and expected in r.stderr
    assert "Traceback" not in r.stderr
    assert not run_dir.exists()  # no run directory, so no process was started


def test_dry_run_prints_wiring(tmp_path):
    path = write(str(tmp_path / "good.toml"), GOOD)
    r = phd("launch", path, "--dry-run", "--json")
    assert r.returncode == 0, r.stderr
    import json
    wiring = json.loads(r.stdout)
    assert wiring["topics"]["joint_state"]["publisher"] == "source"


def test_emulator_refuses_a_hardware_bus(tmp_path):
    """device=can with a real interface but the emulator left on would put fake sensor frames on the
    device's bus: rejected before anything starts, pointing at emulator=false."""
    run_dir = tmp_path / "run"
    r = phd("launch", os.path.join("launch", "virtual_wall.toml"), "--run-dir", str(run_dir), "device=can",
            "can_interface=socketcan", "can_channel=can0")
    assert r.returncode == 2 and "emulator=false" in r.stderr and "socketcan" in r.stderr, r.stderr
    assert not run_dir.exists()
    ok = phd("launch", os.path.join("launch", "virtual_wall.toml"), "--dry-run", "device=can", "emulator=false",
             "can_interface=socketcan", "can_channel=can0")
    assert ok.returncode == 0, ok.stderr
