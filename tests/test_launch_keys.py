"""The graph's CURVE keys in launch files ([launch] curve_key, allowed_keys; [[external]] server_key,
clock): a missing or bad key file, or keys that do not fit the transport, is a LaunchError naming the
file and the key, before anything starts."""

import os

import pytest

from graphutil import phd, write
from passive_haptics.graph.auth import create_keypair
from passive_haptics.graph.launch import LaunchError, load_launch
from passive_haptics.graph.launcher import Launcher, is_loopback

NODE = '\n[[node]]\nname = "logger"\nmodule = "logger"\n'


@pytest.fixture
def keys(tmp_path):
    for n in ("g", "peer"):
        create_keypair(str(tmp_path / "keys"), n)
    (tmp_path / "keys" / "junk.key").write_text("not a certificate\n")
    return tmp_path


def launch_error(path) -> LaunchError:
    with pytest.raises(LaunchError) as exc:
        load_launch(str(path))
    return exc.value


@pytest.mark.parametrize("table, key, words", [
    ('[launch]\ncurve_key = "keys/none.key_secret"\n', "launch.curve_key", "made by 'phd keys create'"),
    ('[launch]\ncurve_key = "keys/g.key"\n', "launch.curve_key", "no secret key"),
    ('[launch]\ncurve_key = "keys/g.key_secret"\nallowed_keys = ["keys/junk.key"]\n', "launch.allowed_keys[0]", "public key"),
    ('[launch]\ncurve_key = "keys/g.key_secret"\nallowed_keys = "keys/peer.key"\n', "launch.allowed_keys", "a list"),
    ('[launch]\nallowed_keys = ["keys/peer.key"]\n', "launch.allowed_keys", "set curve_key too"),
    ('[launch]\ncurve_key = "keys/g.key_secret"\ninsecure_plain_tcp = true\n', "launch.insecure_plain_tcp", "not both"),
    ('[[external]]\ntopic = "t"\ntype = "JointState"\nendpoint = "tcp://127.0.0.1:9"\nserver_key = "keys/nope.key"\n',
     "external[0].server_key", "public key file"),
    ('[[external]]\ntopic = "t"\ntype = "JointState"\nendpoint = "tcp://127.0.0.1:9"\nclock = "guess"\n',
     "external[0].clock", "same_host"),
], ids=["missing_secret", "public_as_secret", "junk_allowed", "allowed_not_list", "allowed_without_pair",
        "pair_and_plain", "missing_server_key", "unknown_clock"])
def test_a_bad_key_entry_is_a_launch_error_naming_file_and_key(keys, table, key, words):
    path = write(str(keys / "g.toml"), table + NODE)
    err = launch_error(path)
    assert (err.file, err.key) == (path, key) and words in err.expected, str(err)


def test_a_secret_readable_by_others_is_refused(keys):
    os.chmod(keys / "keys" / "g.key_secret", 0o644)
    err = launch_error(write(str(keys / "g.toml"), '[launch]\ncurve_key = "keys/g.key_secret"\n' + NODE))
    assert err.key == "launch.curve_key" and "mode 600" in err.expected


def test_keys_of_an_included_file_are_refused(keys):
    write(str(keys / "inc.toml"), '[launch]\ncurve_key = "keys/g.key_secret"\n' + NODE)
    err = launch_error(write(str(keys / "top.toml"), '[[include]]\nfile = "inc.toml"\n'))
    assert err.key == "launch.curve_key" and "top launch file" in err.expected


def test_keys_are_read_and_checked_against_the_transport(keys):
    ext = '[[external]]\ntopic = "t"\ntype = "JointState"\nendpoint = "tcp://127.0.0.1:9"\n'
    plain_ext = load_launch(write(str(keys / "a.toml"), '[launch]\ncurve_key = "keys/g.key_secret"\n' + ext + NODE))
    assert plain_ext.curve["public_key"] and plain_ext.topics["t"]["server_key"] is None
    with pytest.raises(LaunchError) as exc:  # a CURVE graph connects to CURVE peers only
        Launcher(plain_ext, str(keys / "run"), transport="tcp")
    assert exc.value.key == "external[0].server_key"
    keyed = load_launch(write(str(keys / "b.toml"), ext + 'server_key = "keys/peer.key"\n' + NODE))
    with pytest.raises(LaunchError) as exc:  # a server key without a key pair of its own: no CURVE to use it
        Launcher(keyed, str(keys / "run"), transport="ipc")
    assert exc.value.key == "external[0].server_key" and "needs CURVE" in exc.value.expected
    assert Launcher(plain_ext, str(keys / "run"), transport="ipc").curve_on is False  # ipc: the run dir's 0700


def test_tcp_off_loopback_is_curve_unless_opted_out_by_name(keys):
    bare = load_launch(write(str(keys / "a.toml"), NODE))
    assert Launcher(bare, str(keys / "r"), transport="tcp").curve_on is False  # loopback, no keys: as before
    assert Launcher(bare, str(keys / "r"), transport="tcp", bind="0.0.0.0").curve_on is True  # a key pair per run
    opted = load_launch(write(str(keys / "b.toml"), "[launch]\ninsecure_plain_tcp = true\n" + NODE))
    assert Launcher(opted, str(keys / "r"), transport="tcp", bind="0.0.0.0").curve_on is False
    assert is_loopback("127.0.0.2") and is_loopback("localhost") and not is_loopback("0.0.0.0")


def test_cli_refuses_keys_that_do_not_fit_the_transport_before_anything_starts(keys):
    path = write(str(keys / "b.toml"), '[[external]]\ntopic = "t"\ntype = "JointState"\nendpoint = "tcp://127.0.0.1:9"\n'
                 'server_key = "keys/peer.key"\n' + NODE)
    r = phd("launch", path, "--run-dir", str(keys / "run"), "--no-console")
    assert r.returncode == 2 and "external[0].server_key" in r.stderr and not (keys / "run").exists(), r.stderr
    r = phd("launch", path, "--run-dir", str(keys / "run"), "--bind", "0.0.0.0")
    assert r.returncode == 2 and "--bind: only with --transport tcp" in r.stderr and not (keys / "run").exists()
