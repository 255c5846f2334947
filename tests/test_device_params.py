"""DeviceParams: defaults with units, per-joint broadcasting, errors naming the parameter."""

import math

import pytest

from passive_haptics.device import DeviceConfigError, DeviceParams, SimDevice


def test_defaults_describe_a_desktop_two_link_arm():
    p = DeviceParams()
    assert p.joints == 2
    assert p.link_lengths_m == (0.3, 0.3) and p.link_masses_kg == (0.3, 0.3)
    assert p.com_m == (0.15, 0.15)
    assert p.inertia_com_kg_m2 == pytest.approx((0.3 * 0.09 / 12,) * 2)
    assert p.max_capacity_N_m == (2.0, 2.0)
    assert p.q0_rad == (math.pi / 4, math.pi / 2) and p.qdot0_rad_s == (0.0, 0.0)


def test_from_dict_overrides_only_what_it_names():
    p = DeviceParams.from_dict({"link_masses_kg": [0.4, 0.2], "torque_constant_N_m_A": 0.5, "counts_per_rev": 4096})
    assert p.link_masses_kg == (0.4, 0.2) and p.torque_constant_N_m_A == (0.5, 0.5) and p.counts_per_rev == 4096
    assert p.link_lengths_m == (0.3, 0.3)
    assert DeviceParams.from_dict(None) == DeviceParams()


def test_three_links_need_an_initial_configuration():
    with pytest.raises(DeviceConfigError) as err:
        DeviceParams(link_lengths_m=[0.2, 0.2, 0.2])
    assert err.value.key == "q0_rad"
    p = DeviceParams(link_lengths_m=[0.2, 0.2, 0.2], q0_rad=[0.1, 0.5, 0.5])
    dev = SimDevice(p)
    dev.step(0.001, [0.0, 0.0, 0.0], tau_h_N_m=[0.01, 0.0, -0.01])
    assert dev.state().kinetic_energy_J > 0 and len(dev.state().q_rad) == 3


@pytest.mark.parametrize("config, key", [
    ({"link_masses_kg": [0.3, -0.3]}, "device.link_masses_kg[1]"),
    ({"link_masses_kg": [0.3, 0.3, 0.3]}, "device.link_masses_kg"),
    ({"link_lengths_m": []}, "device.link_lengths_m"),
    ({"com_m": [0.5, 0.1]}, "device.com_m[0]"),
    ({"counts_per_rev": 100.5}, "device.counts_per_rev"),
    ({"velocity_cutoff_Hz": 0}, "device.velocity_cutoff_Hz"),
    ({"torque_noise_N_m": -1}, "device.torque_noise_N_m"),
    ({"max_substep_s": 0}, "device.max_substep_s"),
    ({"q0_rad": [0, "x"]}, "device.q0_rad[1]"),
    ({"seed": -2}, "device.seed"),
    ({"brake_lag_s": 0.01}, "device.brake_lag_s"),
    ("nope", "device"),
])
def test_bad_parameters_name_the_key(config, key):
    with pytest.raises(DeviceConfigError) as err:
        DeviceParams.from_dict(config, key="device.")
    assert err.value.key == key
    assert isinstance(err.value, ValueError)
