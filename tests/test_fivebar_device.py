"""The five-bar's closed-chain dynamics (device/fivebar.py) and the implicit Coulomb step with redundant brakes
(mechanism/coulomb.py)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from passive_haptics.device import DeviceParams
from passive_haptics.device.config import DeviceConfigError
from passive_haptics.device.fivebar import FiveBarDynamics, fivebar_params, simulate_wall
from passive_haptics.mechanism import fivebar as F
from passive_haptics.mechanism.coulomb import coulomb_step

BRAKE_SETS = [(0, 1), (0, 1, 2), (0, 1, 2, 3), (0, 1, 2, 3, 4), (2, 3, 4)]


def test_coulomb_step_meets_the_optimality_conditions_with_more_brakes_than_degrees_of_freedom():
    rng = np.random.default_rng(0)
    several_held = 0
    for _ in range(1000):
        m = int(rng.integers(2, 6))
        G, k = rng.normal(size=(m, 2)), rng.uniform(0, 1, m)
        L = rng.normal(size=(2, 2))
        A, b = L @ L.T + 0.1 * np.eye(2), rng.normal(size=2) * rng.choice([0.3, 2.0])
        s = coulomb_step(A, b, G, k)
        assert np.abs(A @ s.u - b - s.impulse @ G).max() < 1e-9  # A u = b + Σ p_i g_i
        assert np.all(np.abs(s.impulse) <= k + 1e-12)
        rate = G @ s.u
        assert np.all(np.abs(rate[s.held]) <= 1e-12 * max(1.0, np.abs(s.u).max() * np.abs(G).max()))
        assert np.allclose(s.impulse[~s.held], -k[~s.held] * np.sign(rate[~s.held]))  # slip: −k sgn
        several_held += int(s.held.sum() >= 3)
    assert several_held > 150  # the statically indeterminate case was exercised


def test_bias_is_the_lagrangian_one_and_free_motion_keeps_its_energy():
    rng = np.random.default_rng(1)
    d = FiveBarDynamics(fivebar_params(joint_damping_N_m_s_rad=0.0, brakes=(0, 1)))
    for _ in range(10):
        P = d.P + rng.uniform(-0.03, 0.03, 2)
        v = rng.normal(size=2)
        th = F.inverse_kinematics(d.fb, P).theta
        M, h = d.mass_and_bias(th, v)
        assert np.allclose(M, M.T) and np.all(np.linalg.eigvalsh(M) > 0)

        def mass(p, v=v):
            return d.mass_and_bias(F.inverse_kinematics(d.fb, p).theta, v)[0]

        e = 1e-6
        dM = [(mass(P + e * np.eye(2)[j]) - mass(P - e * np.eye(2)[j])) / (2 * e) for j in range(2)]
        expected = (dM[0] * v[0] + dM[1] * v[1]) @ v - 0.5 * np.array([v @ dM[j] @ v for j in range(2)])
        assert np.allclose(h, expected, rtol=1e-6, atol=1e-9)  # h = Ṁ v − ½ ∂(vᵀ M v)/∂P
    d.v = np.array([0.3, 0.1])
    e0 = d.kinetic_energy()
    for _ in range(500):
        d.step(2e-5, [0.0, 0.0], [0.0, 0.0])
    assert abs(d.kinetic_energy() / e0 - 1) < 1e-5


@settings(max_examples=15)
@given(seed=st.integers(0, 2**32 - 1), brakes=st.sampled_from(BRAKE_SETS))
def test_brakes_never_add_energy_in_the_closed_chain(seed, brakes):
    # the dissipated power −τ_i θ̇_i is never negative, whatever the pushes and the capacities
    rng = np.random.default_rng(seed)
    d = FiveBarDynamics(fivebar_params(brakes=brakes))
    for _ in range(100):
        s = d.step(1e-3, rng.normal(size=2) * 3.0, rng.uniform(0, 0.3, len(brakes)))
        scale = max(1e-12, float(np.abs(s.brake_torque).max() * np.abs(s.brake_rate).max()))
        assert np.all(s.brake_power_W <= 1e-12 * scale)


@pytest.mark.parametrize("brakes", BRAKE_SETS)
def test_held_brakes_keep_the_endpoint_still_below_breakaway_and_balance_the_push(brakes):
    d = FiveBarDynamics(fivebar_params(brakes=brakes))
    K = d.gradients()[list(brakes)]
    push = np.array([0.8, -0.5])
    need = np.abs(F.least_torques(F.BrakeKinematics(np.eye(2), K), push))
    capacity = np.full(len(brakes), 2.0 * need.max())  # every brake could hold the push alone twice over
    start = d.P.copy()
    for _ in range(100):
        s = d.step(1e-3, push, capacity)
        assert s.held.all() and not s.v.any()
    assert (d.P == start).all()
    # static balance: Σ τ_i g_i + F_H = 0, each within its capacity
    assert np.allclose(s.brake_torque @ K + push, 0.0, atol=1e-9)
    assert np.all(np.abs(s.brake_torque) <= capacity + 1e-12)
    # past breakaway (capacities a tenth of the need) the endpoint moves
    for _ in range(50):
        s = d.step(1e-3, push, capacity / 20)
    assert np.linalg.norm(d.P - start) > 1e-6


def test_steps_are_deterministic():
    def run():
        d = FiveBarDynamics(fivebar_params(brakes=(0, 1, 2, 3, 4)))
        rng = np.random.default_rng(4)
        out = []
        for _ in range(150):
            s = d.step(1e-3, rng.normal(size=2), rng.uniform(0, 0.2, 5))
            out.append(np.concatenate([d.P, s.brake_torque]))
        return np.array(out)

    assert np.array_equal(run(), run())


def test_the_workspace_edge_is_an_end_stop():
    d = FiveBarDynamics(fivebar_params(brakes=(0, 1)))
    for _ in range(400):
        s = d.step(1e-3, [0.0, 20.0], [0.0, 0.0])  # pulled straight out until a leg stretches
    assert s.at_edge and not s.v.any()
    assert np.all(np.abs(F.singularities(d.theta).leg_sine) > 0.02)


@pytest.mark.parametrize("field,value", [("brakes", (0,)), ("link_lengths_m", (0.1, -0.1, 0.2, 0.2)),
                                         ("link_lengths_m", (0.1, 0.1, 0.2)), ("q0_rad", (0.0,)),
                                         ("joint_damping_N_m_s_rad", (0.1, 0.1)), ("assembly", 2),
                                         ("max_current_A", (1.0, 1.0)), ("qdot0_rad_s", (0.0, 0.0))])
def test_bad_parameters_name_their_field(field, value):
    with pytest.raises(DeviceConfigError) as err:
        fivebar_params(**{field: value})
    assert err.value.key.startswith(field)


def test_closed_loop_wall_brakes_only_dissipate_and_the_run_repeats():
    # the wall y = 0.29 m just above the start (0, 0.286 m), outward normal −y; the hand presses up, then slides
    def hand(t, P):
        return np.array([0.0, 1.0]) if t < 0.15 else np.array([1.0, 1.0])

    a = simulate_wall(fivebar_params(brakes=(0, 1, 2, 3)), [0.0, 0.29], [0.0, -1.0], hand, steps=250)
    b = simulate_wall(fivebar_params(brakes=(0, 1, 2, 3)), [0.0, 0.29], [0.0, -1.0], hand, steps=250)
    assert a.penetration.max() > 0  # the wall was met
    assert np.all(a.brake_power_W <= 0.0)  # τ_i θ̇_i ≤ 0 on every braked joint at every step
    assert all(np.array_equal(x, y) for x, y in zip(a, b))


def test_the_fivebar_is_a_device_params_with_its_own_defaults_and_the_serial_arm_keeps_its_own():
    p = fivebar_params()
    assert p.mechanism == "fivebar" and p.joints == 5 and p.braked_joints == (0, 1, 2, 3)
    assert p.link_lengths_m == (0.15, 0.15, 0.2, 0.2) and p.handle_mass_kg == 0.05
    assert p.inertia_com_kg_m2 == pytest.approx(tuple(0.1 * x * x / 12 for x in p.link_lengths_m))
    assert p.max_capacity_N_m == (2.0,) * 4 and p.joint_damping_N_m_s_rad == (0.002,) * 5
    assert fivebar_params(brakes=(4, 0)).braked_joints == (0, 4)
    serial = DeviceParams()
    assert serial.mechanism == "serial" and serial.braked_joints == (0, 1) and serial.handle_mass_kg == 0.0
    for field, value in (("brakes", (0, 1)), ("base_m", 0.1), ("handle_mass_kg", 0.1), ("mechanism", "delta")):
        with pytest.raises(DeviceConfigError) as err:
            DeviceParams(**{field: value})
        assert err.value.key == field
    with pytest.raises(DeviceConfigError) as err:
        FiveBarDynamics(serial)
    assert err.value.key == "mechanism"
