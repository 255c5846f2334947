"""``phd fme`` / ``phd guide`` / ``phd workspace``: by the CLI's main() in this process (its exit code, stdout and
stderr as a subprocess shows them), and the entry point as a real subprocess (the help)."""

import json

import pytest

from graphutil import phd as phd_subprocess, phd_here


def phd(*args, check=True, subprocess=False):
    """``phd ARGS`` by its main() in this process (tests/graphutil.phd_here), or as a real subprocess."""
    proc = phd_subprocess(*args) if subprocess else phd_here(*args)
    assert "Traceback" not in proc.stderr, proc.stderr
    if check:
        assert proc.returncode == 0, proc.stderr
    return proc


def phd_json(*args):
    return json.loads(phd(*args, "--json").stdout)


def test_fme_worked_example_json():
    out = phd_json("fme", "--links", "1,1", "--q", "45,90", "--qdot", "-1,1", "--desired", "-1,0")
    assert out["endpoint"] == pytest.approx([0, 2**0.5], abs=1e-12)
    assert len(out["jacobian"]) == 2 and len(out["jacobian"][0]) == 2
    assert set(out["fme"]) >= {"semi_axes", "directions"}
    labels = [r["label"] for r in out["reference_forces"]]
    assert labels == ["A", "B", "C", "D"]
    assert out["reference_forces"][0]["torque"] == pytest.approx([0, -1], abs=1e-12)
    assert out["passive_cone"]["labels"] == ["A", "B"] and len(out["passive_cone"]["edges"]) == 2
    d = out["desired"]
    assert d["displayable"] is False and d["dot_v"] < 0
    assert d["nearest_reference"] == "B" and d["angle_to_nearest_deg"] == pytest.approx(45)
    assert d["approximation"] == pytest.approx([-0.5, 0.5])
    assert set(d["strategies"]) == {"nearest_reference", "projection"}


def test_fme_plus_x_is_90_degrees_from_a_and_negative_values_in_both_forms():
    a = phd_json("fme", "--links", "1,1", "--q", "45,90", "--qdot", "-1,1", "--desired", "1,0")
    b = phd_json("fme", "--links", "1,1", "--q", "45,90", "--qdot=-1,1", "--desired=1,0")
    assert a == b
    assert a["desired"]["nearest_reference"] == "A" and a["desired"]["angle_to_nearest_deg"] == pytest.approx(90)


def test_fme_radians_cvt_and_three_links():
    rad = phd_json("fme", "--links", "1,1", "--q", "0.7853981633974483,1.5707963267948966", "--rad")
    deg = phd_json("fme", "--links", "1,1", "--q", "45,90")
    assert rad["endpoint"] == pytest.approx(deg["endpoint"])
    cvt = phd_json("fme", "--links", "1,1", "--q", "45,90", "--cvt", "2")
    assert cvt["transmission"] == [[1, 0], [-2, 2]]
    three = phd_json("fme", "--links", "1,0.8,0.5", "--q", "30,50,40", "--qdot", "1,0,-1")
    assert len(three["reference_forces"]) == 6
    assert len(three["jacobian"][0]) == 3


def test_fme_cvt_sweep_turns_a_not_b():
    out = phd_json("fme", "--links", "1,1", "--q", "45,90", "--cvt-sweep", "0.5,1,2")
    dirs = [{r["label"]: r["direction_deg"] for r in row["reference_forces"]} for row in out["cvt_sweep"]]
    assert len({round(d["A"], 6) for d in dirs}) == 3
    assert len({round(d["B"], 6) for d in dirs}) == 1


def test_guide_defaults_are_fig_7a_and_lock():
    out = phd_json("guide", "--links", "1,1")
    assert out["locked"] is True and out["guidance_possible"] is False
    assert len(out["penetration"]) == len(out["endpoint"]) == len(out["modes"]) == out["steps"]
    assert min(out["penetration"]) >= 0 and max(out["penetration"]) > 0
    assert out["modes"][-1] == ["stick", "stick"]
    assert len(out["sdof"]["tangents"]) == 2 and len(out["sdof"]["normals"]) == 2


def test_guide_fig_7b_does_not_lock():
    out = phd_json("guide", "--links", "1,1", "--q", "45,90", "--wall-normal", "C")
    assert out["locked"] is False and out["guidance_possible"] is True
    assert max(out["penetration"]) == 0


def test_guide_numeric_normal_and_human_force():
    out = phd_json("guide", "--links", "1,1", "--wall-normal", "0,1", "--human-force", "-1,-0.2", "--steps", "100")
    assert out["human"]["force"] == [-1, -0.2]
    assert isinstance(out["locked"], bool)


def test_guide_three_links_and_cvt_defaults():
    three = phd_json("guide", "--links", "1,0.7,0.3", "--steps", "50")
    assert three["wall"]["normal_from_reference"] == "R1-" and len(three["modes"][0]) == 3
    cvt = phd_json("guide", "--links", "1,1", "--cvt", "2")
    assert cvt["locked"] is False and max(cvt["penetration"]) > 0  # slides along its wall


def test_workspace_json():
    out = phd_json("workspace", "--links", "1,1", "--index", "displayable_fraction", "--grid", "9")
    assert len(out["values"]) == 9 and len(out["values"][0]) == 9
    vals = [v for row in out["values"] for v in row if v is not None]
    assert vals and all(0 <= v <= 1 for v in vals)
    iso = phd_json("workspace", "--links", "1,1", "--cvt", "2", "--index", "isotropy", "--grid", "7")
    assert iso["design"].startswith("cvt")


@pytest.mark.parametrize("cmd", [
    ["fme", "--links", "1,1", "--q", "45,90", "--qdot", "-1,1", "--desired", "-1,0"],
    ["fme", "--links", "1,1", "--q", "45,90", "--cvt-sweep", "0.5,1,2"],
    ["guide", "--links", "1,1"],
    ["workspace", "--links", "1,1,0.5", "--index", "worst_angle", "--grid", "9", "--postures", "4"],
])
def test_plot_writes_a_png(tmp_path, cmd):
    png = tmp_path / "fig.png"
    phd(*cmd, "--plot", str(png))
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("args, names", [
    (["fme", "--links", "1,0", "--q", "45,90"], "--links"),
    (["fme", "--links", "1,-1", "--q", "45,90"], "--links"),
    (["fme", "--links", "1,1", "--q", "45"], "--q"),
    (["fme", "--links", "1,1", "--q", "45,nan"], "--q"),
    (["fme", "--links", "1,1", "--q", "45,inf"], "--q"),
    (["fme", "--links", "1,1", "--q", "45,0"], "--q"),  # stretched: singular
    (["fme", "--links", "1,1", "--q", "45,90", "--transmission", "1,0;0"], "--transmission"),
    (["fme", "--links", "1,1", "--q", "45,90", "--transmission", "1,2;2,4"], "--transmission"),
    (["fme", "--links", "1,1", "--q", "45,90", "--transmission", "1,0,0;0,1,0"], "--transmission"),
    (["fme", "--links", "1,1", "--q", "45,90", "--cvt", "0"], "--cvt"),
    (["fme", "--links", "1,1,1", "--q", "45,90,10", "--cvt", "2"], "--cvt"),
    (["fme", "--links", "1,1", "--q", "45,90", "--qdot", "1"], "--qdot"),
    (["fme", "--links", "1,1", "--q", "45,90", "--desired", "1,x"], "--desired"),
    (["guide", "--links", "1,1", "--wall-normal", "0,0"], "--wall-normal"),
    (["guide", "--links", "1,1", "--wall-normal", "Z"], "--wall-normal"),
    (["guide", "--links", "1,1", "--stiffness", "-5"], "--stiffness"),
    (["guide", "--links", "1,1", "--human-torque", "1,2,3"], "--human-torque"),
    (["workspace", "--links", "1,1", "--grid", "1"], "--grid"),
])
def test_bad_input_exits_2_naming_the_argument(args, names):
    proc = phd(*args, "--json", check=False)
    assert proc.returncode == 2, proc.stderr
    assert names in proc.stderr
    assert proc.stderr.startswith(f"phd {args[0]}: error:")
    assert proc.stdout == ""


def test_help_lists_the_commands():
    out = phd("--help", subprocess=True).stdout
    for cmd in ("fme", "guide", "workspace"):
        assert cmd in out
    assert "--desired" in phd("fme", "--help", subprocess=True).stdout
