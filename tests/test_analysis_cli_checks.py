"""Review findings on ``phd fme`` / ``guide`` / ``workspace``: defaults that keep their promise,
negative lists, --plot, bounded numbers, the Fig. 9 wording, clean errors, the Fig. 5 example."""

import json
import re
import shlex
from pathlib import Path

import numpy as np
import pytest

from graphutil import phd_here
from passive_haptics.cli import join_negative_values

ROOT = Path(__file__).resolve().parents[1]


def phd(*args, check=True):
    """``phd ARGS`` by its main() in this process (tests/graphutil.phd_here: stderr shows every warning)."""
    proc = phd_here(*args)
    assert "Traceback" not in proc.stderr, proc.stderr
    assert "Warning" not in proc.stderr, proc.stderr  # no numpy RuntimeWarning, ever
    if check:
        assert proc.returncode == 0, proc.stderr
    return proc


def phd_json(*args):
    return json.loads(phd(*args, "--json").stdout)


def fails(*args, names):
    proc = phd(*args, check=False)
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    assert proc.stderr.startswith(f"phd {args[0]}: error:"), proc.stderr
    assert names in proc.stderr, proc.stderr
    assert proc.stdout == ""
    return proc.stderr


# 1. guide: the defaults lock, as the help says ------------------------------------------------


@pytest.mark.parametrize("links, step", [("1,1", 321), ("0.3,0.3", 736), ("0.1,0.1", 1601)])
def test_guide_defaults_lock_with_realistic_links(links, step):
    out = phd_json("guide", "--links", links)
    assert out["locked"] is True and out["locked_step"] == step
    # run until at rest for good: the last rows are the locked state, and every list has `steps` rows
    assert out["until_rest"] is True and out["at_rest"] is True
    assert out["modes"][-1] == ["stick", "stick"]
    assert len(out["penetration"]) == len(out["modes"]) == out["steps"] <= out["max_steps"] == 5000


def test_guide_steps_runs_exactly_that_many():
    out = phd_json("guide", "--links", "1,1", "--steps", "600")
    assert out["steps"] == 600 == len(out["penetration"]) and out["until_rest"] is False
    assert out["locked_step"] == 321


def test_guide_help_says_what_is_true():
    text = " ".join(phd("guide", "--help").stdout.split())
    assert "With --links 1,1 the defaults are the paper's Fig. 7(a)" in text
    assert "5000 steps" in text and "locks at step 321" in text
    doc = (ROOT / "docs/analysis.md").read_text()
    assert "links 1,1; q = 45°,90°" not in doc  # --links is required, not a default
    assert "`--links` is required" in doc


# 2. negative values in lists, matrices included ------------------------------------------------


def test_negative_transmission_in_both_forms():
    a = phd_json("fme", "--links", "1,1", "--q", "45,90", "--transmission", "-1,0;0,-1")
    b = phd_json("fme", "--links", "1,1", "--q", "45,90", "--transmission=-1,0;0,-1")
    assert a == b and a["transmission"] == [[-1, 0], [0, -1]]
    c = phd_json("fme", "--links", "1,1", "--q", "45,90", "--desired", "-1,0", "--qdot", "-1,2")
    assert c["desired"]["force"] == [-1, 0]


@pytest.mark.parametrize("token", ["-1,0", "-1,0;0,-1", "-.5", "-1e-3,2", "-1, 0", "-inf,0"])
def test_join_negative_values(token):
    assert join_negative_values(["fme", "--x", token]) == ["fme", f"--x={token}"]


def test_join_negative_values_leaves_options_alone():
    assert join_negative_values(["fme", "--json", "--rad"]) == ["fme", "--json", "--rad"]


# 3. --plot: PNG only, never a traceback --------------------------------------------------------

COMMANDS = {
    "fme": ["fme", "--links", "1,1", "--q", "45,90"],
    "guide": ["guide", "--links", "1,1", "--steps", "5"],
    "workspace": ["workspace", "--links", "1,1", "--grid", "5"],
}


@pytest.mark.parametrize("cmd", COMMANDS)
@pytest.mark.parametrize("name", ["x.foo", "x.pdf", "", "DIR", "missing/x.png"])
def test_plot_refuses_what_it_cannot_write(tmp_path, cmd, name):
    path = {"DIR": str(tmp_path), "": ""}.get(name, str(tmp_path / name))
    fails(*COMMANDS[cmd], "--plot", path, names="--plot")
    assert list(tmp_path.iterdir()) == []


def test_plot_accepts_upper_case_png(tmp_path):
    png = tmp_path / "fig.PNG"
    phd(*COMMANDS["fme"], "--plot", str(png))
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# 4. no silent NaN: bounded arguments, finite results ------------------------------------------


@pytest.mark.parametrize("args, names", [
    (["--dt", "1e308"], "--dt"),
    (["--dt", "0"], "--dt"),
    (["--human-force", "1e308,1e308"], "--human-force"),
    (["--human-torque", "1e308,1"], "--human-torque"),
    (["--damping", "1e-300"], "--damping"),
    (["--stiffness", "1e300"], "--stiffness"),
    (["--wall-point", "1e300,0"], "--wall-point"),
    (["--q", "1e300,90"], "--q"),
    (["--delta", "-1"], "--delta"),
    (["--steps", "0"], "--steps"),
])
def test_guide_bounds_its_numbers(args, names):
    fails("guide", "--links", "1,1", *args, names=names)


def test_guide_huge_normal_is_still_a_direction():
    out = phd_json("guide", "--links", "1,1", "--wall-normal", "1e308,1e308", "--steps", "5")
    assert out["wall"]["normal"] == pytest.approx([2**-0.5, 2**-0.5])


@pytest.mark.parametrize("args, names", [
    (["--desired", "1e300,0"], "--desired"),
    (["--qdot", "1e300,0"], "--qdot"),
    (["--qdot", "-nan,1"], "--qdot"),
    (["--transmission", "1e300,0;0,1e300"], "--transmission"),
])
def test_fme_bounds_its_numbers(args, names):
    fails("fme", "--links", "1,1", "--q", "45,90", *args, names=names)


# 5. the Fig. 9 verdict says the rule the right way round --------------------------------------


def test_guide_verdict_wording():
    locked = phd("guide", "--links", "1,1").stdout
    assert "guidance      impossible (Fig. 9: both signed SDOF tangents point into the wall)" in locked
    assert "unless" not in locked
    free = phd("guide", "--links", "1,1", "--wall-normal", "C", "--steps", "10").stdout
    assert "guidance      possible (Fig. 9: the signed tangents of SDOF1 and SDOF2 point out of the wall)" in free


@pytest.mark.parametrize("push", [["--human-torque", "0,0"], ["--human-force", "0,0"]])
def test_guide_without_a_push_has_no_verdict(push):
    out = phd_json("guide", "--links", "1,1", *push)
    assert out["guidance_possible"] is True and out["guidance_verdict"] == "not applicable"  # a bool, as documented
    assert out["at_rest"] is True  # nothing pushes: at rest from the first step
    text = phd("guide", "--links", "1,1", *push).stdout
    assert "guidance      not applicable" in text and "impossible" not in text
    assert "sign 0: does not move" in text


# 6. clean errors that name the right argument -------------------------------------------------


@pytest.mark.parametrize("cmd", [["fme", "--q", "45"], ["guide"], ["workspace"]])
def test_one_link_needs_two(cmd):
    err = fails(cmd[0], "--links", "0.3", *cmd[1:], names="--links")
    assert "at least two links" in err and "singular" not in err


def test_cvt_ratio_errors_name_cvt():
    err = fails("fme", "--links", "1,1", "--q", "45,90", "--cvt", "1e-300", names="--cvt")
    assert "--q" not in err
    fails("fme", "--links", "1,1", "--q", "45,90", "--cvt-sweep", "1,1e-300", names="--cvt-sweep")


def test_ill_conditioned_transmission_is_blamed_not_q():
    err = fails("fme", "--links", "1,1", "--q", "45,90", "--transmission", "1,0;0,1e-5", names="--transmission")
    assert "ill-conditioned" in err


def test_huge_links_give_a_clean_error_and_no_warning():
    fails("fme", "--links", "1e308,1e308", "--q", "45,90", names="--links")


def test_transmission_error_quotes_the_whole_value():
    err = fails("fme", "--links", "1,1", "--q", "45,90", "--transmission", "1,0;0,nan", names="--transmission")
    assert "'1,0;0,nan'" in err


# 7. the Fig. 5 worked example really moves in −y ----------------------------------------------


def test_doc_fig5_example_moves_in_minus_y():
    doc = (ROOT / "docs/analysis.md").read_text()
    cmd = re.search(r"^\$ phd (fme .*fig5_region2_minus_x\.png)$", doc, re.M).group(1)
    args = shlex.split(cmd)
    args = args[:args.index("--plot")]
    out = phd_json(*args)
    v = np.array(out["passive_cone"]["endpoint_velocity"])
    assert v[1] < 0 and abs(v[0]) <= 1e-12 * abs(v[1])  # along −y
    d = out["desired"]
    assert d["force"] == [-1, 0] and d["nearest_reference"] == "B" and d["dot_v"] == 0
    assert f"F·v = {d['dot_v']:.4g} W" in doc
