"""The paper's designs as devices (passive_haptics.device.designs): one description, the device with a
transmission (brakes on β, θ = T β), and the launch errors of a disagreement."""

import math
import os
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from graphutil import REPO
from passive_haptics.device import DeviceConfigError, DeviceParams, SimDevice
from passive_haptics.device.designs import DESIGNS, DesignError, arm_of, design
from passive_haptics.graph.launch import LaunchError, load_launch
from passive_haptics.mechanism import cvt_transmission, forward_kinematics, joint_angles
from passive_haptics.parameters import SimDeviceParams, build_device

START_M = (0.0, 0.3 * math.sqrt(2))  # the 2-link's endpoint at θ = (45°, 90°)


@pytest.mark.parametrize("name,k", [("2link", 1.0), ("3link", 1.0), ("cvt", 1.0), ("cvt", 2.0), ("cvt", 0.5), ("cvt", -1.5)])
def test_every_design_starts_at_the_same_endpoint(name, k):
    d = design(name, k)
    theta = joint_angles(d.q0_rad, None if d.transmission is None else np.array(d.transmission))
    assert forward_kinematics(d.link_lengths_m, theta) == pytest.approx(START_M, abs=1e-12)
    assert d.brakes == d.encoders == len(d.link_lengths_m) == {"2link": 2, "3link": 3, "cvt": 2}[name]
    sim = build_device(SimDeviceParams(design=name, cvt_ratio=k))
    assert sim.state().endpoint_m == pytest.approx(START_M, abs=1e-12)


def test_cvt_transmission_is_eq_10_and_the_pose_the_2links():
    d = design("cvt", 2.0)
    assert np.array(d.transmission) == pytest.approx(cvt_transmission(2.0))
    assert np.degrees(joint_angles(d.q0_rad, np.array(d.transmission))) == pytest.approx([45.0, 90.0])


@pytest.mark.parametrize("call,key", [
    (lambda: design("4link"), "design"),
    (lambda: design("2link", 2.0), "cvt_ratio"),
    (lambda: design("3link", 0.5), "cvt_ratio"),
    (lambda: design("cvt", 0.0), "cvt_ratio"),
    (lambda: design("cvt", math.inf), "cvt_ratio"),
])
def test_bad_designs_name_the_key(call, key):
    with pytest.raises(DesignError) as err:
        call()
    assert err.value.key == key


def test_arm_of_a_manifest():
    assert arm_of({"design": "cvt", "cvt_ratio": 2.0, "link_lengths_m": []}) == ([0.3, 0.3], [[1.0, 0.0], [-2.0, 2.0]])
    assert arm_of({"design": "3link", "link_lengths_m": []})[0] == [0.2, 0.2, 0.2]
    assert arm_of({"link_lengths_m": [1, 1], "transmission": []}) == ([1.0, 1.0], None)  # a run from before the designs


def test_device_transmission_is_checked():
    with pytest.raises(DeviceConfigError) as err:
        DeviceParams(transmission=[[1, 2], [2, 4]])
    assert err.value.key == "transmission"
    with pytest.raises(DeviceConfigError) as err:
        DeviceParams(link_lengths_m=[0.2, 0.2, 0.2])  # a 3-link has no default pose
    assert err.value.key == "q0_rad"


# -- the device with a transmission -------------------------------------------------------------------
def _cvt_device(k, damping=0.0, **kw):
    d = design("cvt", k)
    return SimDevice(DeviceParams(link_lengths_m=d.link_lengths_m, q0_rad=d.q0_rad, transmission=d.transmission,
                                  joint_damping_N_m_s_rad=damping, torque_noise_N_m=0.0, **kw))


def test_free_coupled_arm_moves_as_the_plain_arm():
    """Without brakes the coupled arm is the plain 2-link arm in other coordinates (M_β = Tᵀ M T, h_β = Tᵀ h):
    started at θ0 = T β0, θ̇0 = T β̇0, both endpoints follow the same path."""
    k = 1.7
    T = cvt_transmission(k)
    bdot0 = np.array([0.8, -0.5])
    coupled = _cvt_device(k, qdot0_rad_s=tuple(bdot0))
    plain = SimDevice(DeviceParams(joint_damping_N_m_s_rad=0.0, torque_noise_N_m=0.0, qdot0_rad_s=tuple(T @ bdot0)),
                      general=True)
    e0 = coupled.kinetic_energy()
    assert e0 == pytest.approx(plain.kinetic_energy(), rel=1e-12)
    for _ in range(300):
        coupled.step(1e-3)
        plain.step(1e-3)
    assert coupled.state().endpoint_m == pytest.approx(plain.state().endpoint_m, abs=2e-5)
    assert joint_angles(coupled.state().q_rad, T) == pytest.approx(plain.state().q_rad, abs=1e-4)
    assert coupled.kinetic_energy() == pytest.approx(e0, rel=1e-6)


def test_held_brake_holds_its_coordinate_not_a_joint():
    """Brake 2 of the tendon arm holds the pulley θ3: θ2 = k θ3 − k θ1 still moves with θ1."""
    k = 2.0
    sim = _cvt_device(k)
    for _ in range(200):
        sim.step(1e-3, current_A=[0.0, 2.0], tau_h_N_m=[0.3, 0.05])
    s = sim.state()
    assert s.qdot_rad_s[1] == 0.0 and s.qdot_rad_s[0] > 0.0
    theta = joint_angles(s.q_rad, cvt_transmission(k))
    assert theta[1] == pytest.approx(k * (s.q_rad[1] - s.q_rad[0]))
    assert theta[1] < math.pi / 2 - 0.01  # joint 2 moved although brake 2 held


@settings(max_examples=40, deadline=None)
@given(k=st.floats(0.3, 3.0).filter(lambda x: abs(x) > 0.3),
       current=st.lists(st.floats(0.0, 2.0), min_size=2, max_size=2),
       tau=st.lists(st.floats(-1.0, 1.0), min_size=2, max_size=2),
       v0=st.lists(st.floats(-3.0, 3.0), min_size=2, max_size=2))
def test_coupled_brakes_never_add_energy(k, current, tau, v0):
    """Σ τ_β,i β̇_i ≤ 0 for every brake at every sample, and without a human the energy never rises."""
    sim = _cvt_device(k, damping=0.005, qdot0_rad_s=tuple(v0))
    e = sim.kinetic_energy()
    for step in range(60):
        human = tau if step < 30 else [0.0, 0.0]
        sim.step(1e-3, current_A=current, tau_h_N_m=human)
        s = sim.state()
        for t_b, v in zip(s.brake_torque_N_m, s.qdot_rad_s):
            assert t_b * v <= 1e-12
        if step >= 30:
            assert s.kinetic_energy_J <= e + 1e-12
        e = s.kinetic_energy_J


def test_three_link_device_holds_with_every_brake():
    sim = build_device(SimDeviceParams(design="3link", device={"torque_noise_N_m": 0.0}))
    for _ in range(100):
        sim.step(1e-3, current_A=[1.0, 1.0, 1.0], tau_h_N_m=[0.2, -0.1, 0.1])
    s = sim.state()
    assert s.qdot_rad_s == (0.0, 0.0, 0.0) and all(s.stuck)


# -- launch errors --------------------------------------------------------------------------------------
VIRTUAL_WALL = os.path.join(REPO, "launch", "virtual_wall.toml")


def _launch_file(tmp_path, body):
    path = tmp_path / "exp.toml"
    path.write_text(f'[launch]\nname = "exp"\nclock = "lockstep"\n\n{body}\n'
                    '[[node]]\nname = "sim_device"\nmodule = "sim_device"\n'
                    '[[node]]\nname = "brake"\nmodule = "brake"\n'
                    '[[node]]\nname = "wall"\nmodule = "wall"\nparams = { walls = [{ id = "w", type = "half_plane", '
                    'point_m = [0.0, 0.45], normal = [0.0, -1.0], stiffness_N_m = 2000.0 }] }\n'
                    '[[node]]\nname = "planner"\nmodule = "planner"\n')
    return str(path)


@pytest.mark.parametrize("body,key", [
    ('[params]\ndesign = "3link"\nlink_lengths_m = [0.3, 0.3]\n', "params.link_lengths_m"),  # links vs brakes
    ('[params]\ndesign = "3link"\n', "brake"),  # the brake node told 2 brakes (below)
    ('[params]\ntransmission = [[1.0, 0.0], [-2.0, 2.0]]\n', "params.transmission"),  # no node can honour it
    ('[params]\ncvt_ratio = 2.0\n', "params.cvt_ratio"),  # a CVT ratio on a device without one
    ('[params]\ndesign = "3link"\ndevice = { q0_rad = [0.4, 1.3] }\n', "params.device"),  # 3-link without its pose
])
def test_disagreements_are_launch_errors(tmp_path, body, key):
    path = _launch_file(tmp_path, body)
    if key == "brake":
        path_text = open(path).read().replace('module = "brake"\n', 'module = "brake"\nparams = { joints = 2 }\n')
        open(path, "w").write(path_text)
    with pytest.raises(LaunchError) as err:
        load_launch(path)
    assert err.value.key.startswith(key) or (key == "brake" and err.value.key.endswith("params.joints")), err.value


def test_a_disagreement_exits_2_before_anything_starts(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "passive_haptics.cli", "launch", VIRTUAL_WALL, "cvt_ratio=2",
                           "--run-dir", str(tmp_path / "run"), "--quiet", "--no-console"],
                          cwd=REPO, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert "cvt_ratio" in proc.stderr and "no CVT" in proc.stderr
    assert not os.path.exists(tmp_path / "run" / "log.mcap")


@pytest.mark.parametrize("name", sorted(DESIGNS))
def test_experiments_take_every_design(name):
    for f in ("virtual_wall.toml", "path_guidance.toml", "wall_corner.toml"):
        args = [f"design={name}"] + (["cvt_ratio=2"] if name == "cvt" else [])
        desc = load_launch(os.path.join(REPO, "launch", f), dict(a.split("=") for a in args))
        n = design(name, 2.0 if name == "cvt" else 1.0).brakes
        for node in desc.nodes:
            if "design" in node.params:
                assert node.params["design"] == name, (f, node.name)
        brake = next(x for x in desc.nodes if x.name == "brake")
        assert brake.params["joints"] in (0, n)


def test_tendon_arm_at_k2_slides_on_a_straight_sdof_line():
    """phd guide --links 1,1 --cvt 2: holding the pulley brake, θ2 = −2θ1 + c puts the endpoint on a straight
    line through the base, here the wall itself; the verdict and the run agree that nothing locks."""
    from passive_haptics.mechanism import guidance_verdict, jacobian, reference_forces, sdof_acceleration

    links, theta, T = [1.0, 1.0], np.radians([45.0, 90.0]), cvt_transmission(2.0)  # the 2-link pose, β = (45°, 90°)
    J = jacobian(links, theta, T)
    normal = reference_forces(J).forces[0]  # A
    v = guidance_verdict(J, normal, [1.0, 1.0], sdof_acceleration(links, theta, T))
    assert abs(v.signed_tangents[0] @ normal) < 1e-9 and abs(v.bend[0]) < 1e-9
    assert bool(v.possible)
    proc = subprocess.run([sys.executable, "-m", "passive_haptics.cli", "guide", "--links", "1,1", "--cvt", "2"],
                          cwd=REPO, capture_output=True, text=True, timeout=60)
    assert "did not lock" in proc.stdout and "guidance      possible" in proc.stdout
    assert "runs straight along the wall" in proc.stdout
