"""``phd fme|guide|workspace --design fivebar``: the five-bar's analysis on the command line (main() in this process)."""

import json

import numpy as np
import pytest

from graphutil import phd_here

from passive_haptics.mechanism import fivebar as F


def phd(*args, code=0):
    proc = phd_here(*args)
    assert "Traceback" not in proc.stderr, proc.stderr
    assert proc.returncode == code, proc.stderr
    return proc


def test_fme_reports_the_reference_forces_plus_minus_g_i_and_the_passive_fme():
    out = json.loads(phd("fme", "--design", "fivebar", "--q", "120,60", "--brakes", "0,1,2,3", "--qdot", "10,-5",
                         "--desired", "1,0", "--json").stdout)
    fb = F.make_fivebar(0.1, 0.15, 0.2)
    g = F.rate_gradients(fb, F.forward_kinematics(fb, np.radians([120, 60])).theta).gradients
    forces = np.array([r["force"] for r in out["reference_forces"]])
    assert forces == pytest.approx(np.stack([s * g[i] for i in range(4) for s in (-1, 1)]))
    assert [r["applied_brake"] for r in out["reference_forces"]] == [0, 0, 1, 1, 2, 2, 3, 3]
    assert out["passive_cone"]["labels"] == ["G1-", "G2+"] and not out["passive_cone"]["full"]
    assert out["desired"]["displayable"] is False
    # every displayed approximation does no positive work (Eq. 8)
    v = np.array(out["passive_cone"]["endpoint_velocity"])
    for s in out["desired"]["strategies"].values():
        assert np.dot(s["approximation"], v) <= 1e-12


def test_guide_and_workspace_take_the_fivebar():
    out = json.loads(phd("guide", "--design", "fivebar", "--brakes", "0,1,2,3", "--json").stdout)
    assert out["locked"] is True and out["guidance_possible"] is False  # the verdict and the run agree here
    out = json.loads(phd("guide", "--design", "fivebar", "--brakes", "0,1,2,3", "--wall-normal", "G2-", "--json").stdout)
    assert out["locked"] is False and out["guidance_possible"] is True
    two = json.loads(phd("workspace", "--design", "fivebar", "--brakes", "0,1", "--grid", "11", "--json").stdout)
    four = json.loads(phd("workspace", "--design", "fivebar", "--brakes", "0,1,2,3", "--grid", "11", "--json").stdout)
    assert four["summary"]["mean"] > two["summary"]["mean"]


@pytest.mark.parametrize("args,message", [
    (("fme", "--design", "fivebar", "--q", "120,60", "--brakes", "0,9"), "--brakes '0,9'"),
    (("fme", "--design", "fivebar", "--q", "120,60", "--brakes", "0"), "2 to 5 distinct"),
    (("fme", "--design", "fivebar", "--links", "0.1,0.15,0.1", "--q", "109.47122,70.52878"), "type-2"),
    (("fme", "--design", "fivebar", "--links", "0.1,0.2", "--q", "120,60"), "D,A,B"),
    (("fme", "--design", "fivebar", "--q", "120,60", "--plot", "x.png"), "--plot"),
    (("fme", "--links", "1,1", "--q", "45,90", "--brakes", "0,1"), "only with --design fivebar"),
])
def test_bad_fivebar_input_is_a_clear_error(args, message):
    proc = phd(*args, code=2)
    assert message in proc.stderr


def test_the_guidance_verdict_and_the_quasi_static_run_agree_on_a_wall_along_a_reference_force():
    # brakes 0,1, wall normal along C: SDOF1 runs along the wall and bends into it, SDOF2 points into it, so Eq. 9
    # says impossible; the run slides 40 mm with the penetration growing and locks at 16.5 s of quasi-static time
    # (the default 5000 steps of 1 ms end before: "still moving", not a disagreement)
    out = json.loads(phd("guide", "--design", "fivebar", "--brakes", "0,1", "--wall-normal", "C", "--dt", "0.005",
                         "--json").stdout)
    assert out["guidance_possible"] is False
    assert out["locked"] is True and out["locked_step"] == 3300 and out["at_rest"] is True
    assert out["max_penetration"] == pytest.approx(4.072e-3, abs=1e-6)
