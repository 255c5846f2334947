"""The CVT of the tendon arm (Eq. 10, Fig. 11) as a library: the actuator, the schedule, the device's change
of ratio, the planner's choice of k, and the launch checks that every node serves the same design."""

import math
import os
import subprocess
import sys

import numpy as np
import pytest

from graphutil import REPO
from passive_haptics.device.cvt import CvtActuator, parse_schedule
from passive_haptics.device.designs import DesignError, design
from passive_haptics.graph.launch import LaunchError, load_launch
from passive_haptics.mechanism import (cvt_ratio_toward, cvt_transmission, forward_kinematics, jacobian, joint_angles,
                                       joint_jacobian, reference_forces)
from passive_haptics.parameters import SimDeviceParams, build_device

VIRTUAL_WALL = os.path.join(REPO, "launch", "virtual_wall.toml")


def test_actuator_moves_at_its_rate_within_its_range():
    cvt = CvtActuator(1.0, (0.5, 4.0), 2.0)
    assert cvt.command(9.0) == 4.0  # clipped to the range
    ks = []
    for _ in range(3):
        assert cvt.advance(0.5)
        ks.append(cvt.ratio)
    assert ks == [2.0, 3.0, 4.0] and not cvt.advance(0.5)  # 2/s over 0.5 s steps, then there
    cvt.command(3.7)
    assert cvt.advance(0.5) and cvt.ratio == 3.7  # a gap within one step's reach is closed
    for bad in (0.0, -1.0, math.nan, math.inf, True):
        with pytest.raises(ValueError):
            cvt.command(bad)
    assert cvt.commanded == 3.7


def test_schedule_text():
    assert parse_schedule("") == ()
    assert parse_schedule("0:1, 1.5:2.5") == ((0.0, 1.0), (1.5, 2.5))
    for bad in ("1", "1:x", "1:0", "-1:2", "1:2,1:3", "2:1,1:2"):
        with pytest.raises(DesignError) as err:
            parse_schedule(bad)
        assert err.value.key == "cvt_schedule"


def test_design_carries_the_actuator():
    d = design("cvt", 2.0)
    assert d.cvt_ratio_range == (0.5, 4.0) and d.cvt_rate_limit_per_s == 4.0
    assert design("cvt", 2.0, [1.0, 3.0], 10.0).cvt_ratio_range == (1.0, 3.0)
    assert d.transmission_rows_at(3.0) == cvt_transmission(3.0).tolist() and d.transmission_rows_at(0.0) == d.transmission_rows
    assert design("2link").transmission_rows_at(2.0) is None  # no CVT: the fixed transmission, whatever the sample says
    for call, key in [(lambda: design("cvt", 1.0, [2.0, 1.0]), "cvt_ratio_range"),
                      (lambda: design("cvt", 1.0, None, -1.0), "cvt_rate_limit_per_s"),
                      (lambda: design("2link", 1.0, [0.5, 2.0]), "cvt_ratio_range")]:
        with pytest.raises(DesignError) as err:
            call()
        assert err.value.key == key


def test_a_change_of_ratio_keeps_the_arm_and_re_references_the_pulley():
    sim = build_device(SimDeviceParams(design="cvt", cvt_ratio=1.0, device={"torque_noise_N_m": 0.0}))
    sim.set_state(sim.params.q0_rad, [0.4, -0.3])
    for _ in range(20):
        sim.step(0.001)
    T1, T2 = cvt_transmission(1.0), cvt_transmission(2.0)
    before = sim.state()
    theta, thetadot = joint_angles(before.q_rad, T1), T1 @ np.array(before.qdot_rad_s)
    sim.set_transmission(T2.tolist())
    after = sim.state()
    # the links do not move: the same θ, θ̇, endpoint and kinetic energy; β re-expressed by T2⁻¹ T1
    assert joint_angles(after.q_rad, T2) == pytest.approx(theta, abs=1e-12)
    assert T2 @ np.array(after.qdot_rad_s) == pytest.approx(thetadot, abs=1e-12)
    assert after.q_rad[0] == before.q_rad[0] and after.q_rad[1] != pytest.approx(before.q_rad[1])
    assert after.endpoint_m == pytest.approx(before.endpoint_m, abs=1e-12)
    assert after.kinetic_energy_J == pytest.approx(before.kinetic_energy_J, rel=1e-12)
    # the velocity estimate follows the new coordinates: no spike at the next sample
    m = sim.step(0.001)
    assert m.qdot_rad_s == pytest.approx(sim.state().qdot_rad_s, abs=0.1)
    assert forward_kinematics(sim.params.link_lengths_m, joint_angles(m.q_rad, T2)) == pytest.approx(sim.state().endpoint_m, abs=1e-3)
    plain = build_device(SimDeviceParams(design="2link"))
    with pytest.raises(ValueError):
        plain.set_transmission(T2.tolist())


@pytest.mark.parametrize("force", [(-1.0, 0.0), (0.3, 1.0), (1.0, -0.2), (0.0, 1.0), (1.0, 1.0)])
def test_planner_ratio_turns_the_pulley_reference_forces_toward_the_force(force):
    links, theta, rng = [0.3, 0.3], np.radians([45.0, 90.0]), (0.5, 4.0)
    k, angle = cvt_ratio_toward(joint_jacobian(links, theta), force, rng)
    assert rng[0] <= k <= rng[1]

    def pulley_angle(k):  # independent: the library's reference forces with brake 1 released (Fig. 11)
        refs = reference_forces(jacobian(links, theta, cvt_transmission(k)))
        f = refs.forces[refs.released == 0][0]
        # atan2, not acos of the cosine: acos(1 - 1e-16) is 1.5e-8, an ulp of the dot product's rounding
        return math.atan2(abs(f[0] * force[1] - f[1] * force[0]), abs(f @ force))

    assert pulley_angle(k) == pytest.approx(angle, abs=1e-9)
    assert all(pulley_angle(x) >= angle - 1e-9 for x in np.linspace(*rng, 141))  # no ratio in range does better


def _nodes_file(tmp_path, planner_params):
    path = tmp_path / "exp.toml"
    path.write_text('[launch]\nname = "exp"\nclock = "lockstep"\n\n[params]\ndesign = "cvt"\ncvt_ratio = 1.0\n'
                    '[[node]]\nname = "sim_device"\nmodule = "sim_device"\n'
                    '[[node]]\nname = "brake"\nmodule = "brake"\n'
                    '[[node]]\nname = "wall"\nmodule = "wall"\nparams = { walls = [{ id = "w", type = "half_plane", '
                    'point_m = [0.0, 0.45], normal = [0.0, -1.0], stiffness_N_m = 2000.0 }] }\n'
                    f'[[node]]\nname = "planner"\nmodule = "planner"\nparams = {{ {planner_params} }}\n')
    return str(path)


@pytest.mark.parametrize("override,key", [('design = "2link"', "design"), ("cvt_ratio = 1.5", "cvt_ratio"),
                                          ('cvt_mode = "planner"', "cvt_mode"), ("cvt_rate_limit_per_s = 8.0", "cvt_rate_limit_per_s")])
def test_a_node_level_design_override_is_a_launch_error(tmp_path, override, key):
    path = _nodes_file(tmp_path, override)
    with pytest.raises(LaunchError) as err:
        load_launch(path)
    assert err.value.file == path and err.value.key == f"node[3] (planner).params.{key}", err.value
    assert "node planner" in str(err.value) and "sim_device" in str(err.value)


def test_a_node_level_setting_that_agrees_is_no_error(tmp_path):
    desc = load_launch(_nodes_file(tmp_path, 'design = "cvt", cvt_ratio = 1.0'))
    assert {n.params["cvt_ratio"] for n in desc.nodes if "design" in n.params} == {1.0}


@pytest.mark.parametrize("args,key", [
    ({"cvt_mode": "planner"}, "cvt_mode"),  # a CVT mode on the 2-link
    ({"design": "cvt", "cvt_mode": "schedule"}, "cvt_schedule"),  # a schedule without set-points
    ({"design": "cvt", "cvt_schedule": "1:2"}, "cvt_schedule"),  # set-points without the schedule
    ({"design": "cvt", "cvt_ratio": "5", "cvt_mode": "planner"}, "cvt_ratio"),  # starting outside the CVT's range
    ({"design": "cvt", "cvt_mode": "planner", "device": "can"}, "cvt_mode"),  # the CAN frames carry no ratio
])
def test_cvt_disagreements_name_the_global_key(args, key):
    with pytest.raises(LaunchError) as err:
        load_launch(VIRTUAL_WALL, args)
    assert err.value.key == f"params.{key}" and err.value.file.endswith("design.toml"), err.value


def test_cvt_modes_wire_the_topic():
    def wiring(mode, **extra):
        desc = load_launch(VIRTUAL_WALL, {"design": "cvt", "cvt_mode": mode, **extra})
        return desc.topics.get("cvt_ratio"), next(n for n in desc.nodes if n.name == "sim_device").subscribes

    assert wiring("fixed")[0] is None
    t, _ = wiring("planner")
    assert t["publisher"] == "planner" and {"sim_device", "logger"} <= set(t["subscribers"])
    assert wiring("schedule", cvt_schedule="1:2")[0]["publisher"] == "sim_device"
    t, _ = wiring("topic")
    assert t["publisher"] is None and t["endpoint"].startswith("tcp://127.0.0.1:")  # external: phd topic pub


def test_an_override_on_one_node_exits_2_before_anything_starts(tmp_path):
    path = _nodes_file(tmp_path, 'design = "2link"')
    proc = subprocess.run([sys.executable, "-m", "passive_haptics.cli", "launch", path, "--run-dir", str(tmp_path / "run"),
                           "--quiet", "--no-console"], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert "node[3] (planner).params.design" in proc.stderr and "every node" in proc.stderr
    assert not os.path.exists(tmp_path / "run" / "log.mcap")
