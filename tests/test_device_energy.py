"""Property: the brakes never add energy (Eqs. 3-4 as physics: a brake can only dissipate)."""

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from passive_haptics.device import DeviceParams, SimDevice

angle = st.floats(-math.pi, math.pi)
speed = st.floats(-6.0, 6.0)
current = st.floats(0.0, 3.0)
torque = st.floats(-3.0, 3.0)


def device(q, v, general=False, damping=0.0):
    return SimDevice(DeviceParams(q0_rad=q, qdot0_rad_s=v, joint_damping_N_m_s_rad=damping, torque_noise_N_m=0.0),
                     general=general)


def check_brake_power(s):
    for tb, v, stuck in zip(s.brake_torque_N_m, s.qdot_rad_s, s.stuck):
        assert tb * v <= 0.0
        if stuck:
            assert v == 0.0


@given(st.tuples(angle, angle), st.tuples(speed, speed), st.lists(st.tuples(current, current), min_size=1, max_size=4),
       st.tuples(torque, torque), st.floats(0.0, 0.05))
@settings(max_examples=60, deadline=None)
def test_brake_power_is_never_positive(q, v, currents, tau_h, damping):
    dev = device(q, v, damping=damping)
    dissipated = 0.0
    for cur in currents:
        for _ in range(25):
            dev.step(0.001, cur, tau_h_N_m=tau_h)
            s = dev.state()
            check_brake_power(s)
            assert s.brake_dissipated_J >= dissipated
            dissipated = s.brake_dissipated_J


@given(st.tuples(angle, angle), st.tuples(speed, speed), st.lists(st.tuples(current, current), min_size=1, max_size=4),
       st.booleans())
@settings(max_examples=60, deadline=None)
def test_without_human_torque_kinetic_energy_never_increases(q, v, currents, general):
    dev = device(q, v, general=general)
    energy = dev.kinetic_energy()
    for cur in currents:
        for _ in range(10 if general else 25):
            dev.step(0.001, cur)
            check_brake_power(dev.state())
            now = dev.kinetic_energy()
            assert now <= energy * (1 + 1e-12) + 1e-18
            energy = now
