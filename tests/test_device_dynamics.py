"""Arm dynamics (Eq. 2 generalised), the implicit Coulomb brake step (Eqs. 3-4) and SimDevice integration."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from passive_haptics.device import ArmDynamics, DeviceParams, SimDevice, brake_step, brake_step_2

angle = st.floats(-math.pi, math.pi)
speed = st.floats(-8.0, 8.0)
positive = st.floats(0.05, 2.0)


def free_params(**kw):
    base = dict(joint_damping_N_m_s_rad=0.0, torque_noise_N_m=0.0)
    base.update(kw)
    return DeviceParams(**base)


def rk4_reference(arm, q, v, duration, dt=1e-4):
    def f(x):
        qq, vv = x[:arm.n], x[arm.n:]
        return np.concatenate([vv, np.linalg.solve(arm.mass_matrix(qq), -arm.bias(qq, vv))])
    x = np.concatenate([q, v])
    for _ in range(round(duration / dt)):
        k1 = f(x); k2 = f(x + dt / 2 * k1); k3 = f(x + dt / 2 * k2); k4 = f(x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x[:arm.n], x[arm.n:]


def test_bias_is_the_christoffel_form_of_the_mass_matrix():
    # h_i = Σ_jk (∂M_ij/∂q_k − ½ ∂M_jk/∂q_i) q̇_j q̇_k, from M alone by central differences.
    rng = np.random.default_rng(3)
    arm = ArmDynamics([0.3, 0.25, 0.2], [0.4, 0.3, 0.2], [0.12, 0.1, 0.08], [0.004, 0.002, 0.001])
    for _ in range(5):
        q, v = rng.uniform(-3, 3, 3), rng.uniform(-4, 4, 3)
        eps = 1e-6
        dM = np.stack([(arm.mass_matrix(q + eps * e) - arm.mass_matrix(q - eps * e)) / (2 * eps) for e in np.eye(3)])
        h = np.einsum("kij,j,k->i", dM, v, v) - 0.5 * np.einsum("ijk,j,k->i", dM, v, v)
        np.testing.assert_allclose(arm.bias(q, v), h, atol=1e-7)


def test_mass_matrix_is_symmetric_positive_definite():
    arm = ArmDynamics([0.3, 0.3, 0.2], [0.3, 0.3, 0.2], [0.15, 0.15, 0.1], [0.002, 0.002, 0.001])
    for q in np.random.default_rng(0).uniform(-3, 3, (20, 3)):
        M = arm.mass_matrix(q)
        np.testing.assert_allclose(M, M.T)
        assert np.all(np.linalg.eigvalsh(M) > 0)


@pytest.mark.parametrize("general", [False, True])
def test_free_arm_conserves_energy_and_base_momentum(general):
    dev = SimDevice(free_params(qdot0_rad_s=(3.0, -5.0)), general=general)
    arm = ArmDynamics(dev.params.link_lengths_m, dev.params.link_masses_kg, dev.params.com_m,
                      dev.params.inertia_com_kg_m2)
    e0 = dev.kinetic_energy()
    p0 = (arm.mass_matrix(dev.state().q_rad) @ dev.state().qdot_rad_s)[0]  # free base joint: conserved
    for _ in range(1000 if general else 2000):
        dev.step(0.001)
    s = dev.state()
    assert abs(s.kinetic_energy_J - e0) <= 1e-9 * e0
    # First-order (semi-implicit Euler) drift of the momentum: 0.25 % over 2 s at 5 rad/s.
    assert abs((arm.mass_matrix(s.q_rad) @ s.qdot_rad_s)[0] - p0) <= 5e-3 * abs(p0)


def test_free_arm_follows_a_fine_rk4_reference():
    dev = SimDevice(free_params(qdot0_rad_s=(2.0, -3.0)))
    arm = ArmDynamics(dev.params.link_lengths_m, dev.params.link_masses_kg, dev.params.com_m,
                      dev.params.inertia_com_kg_m2)
    for _ in range(300):
        dev.step(0.001)
    q_ref, v_ref = rk4_reference(arm, np.array(dev.params.q0_rad), np.array([2.0, -3.0]), 0.3)
    np.testing.assert_allclose(dev.state().q_rad, q_ref, atol=2e-3)
    np.testing.assert_allclose(dev.state().qdot_rad_s, v_ref, atol=2e-2)


def test_damping_only_removes_energy():
    dev = SimDevice(free_params(joint_damping_N_m_s_rad=0.02, qdot0_rad_s=(4.0, 2.0)))
    energy = [dev.kinetic_energy()]
    for _ in range(1000):
        dev.step(0.001)
        energy.append(dev.kinetic_energy())
    assert all(b <= a * (1 + 1e-12) for a, b in zip(energy, energy[1:]))
    assert energy[-1] < 0.9 * energy[0]


def settle_brakes(dev, current_A, steps=200):
    for _ in range(steps):
        dev.step(0.001, current_A)


def test_held_joints_stay_stuck_below_capacity_and_slip_above():
    dev = SimDevice(free_params())
    settle_brakes(dev, [1.0, 1.0])  # capacity → 1 N·m each
    q_start = dev.state().q_rad
    for _ in range(300):
        dev.step(0.001, tau_h_N_m=[0.6, -0.4])
        s = dev.state()
        assert s.qdot_rad_s == (0.0, 0.0) and s.stuck == (True, True)
    assert dev.state().q_rad == q_start
    np.testing.assert_allclose(dev.state().brake_torque_N_m, [-0.6, 0.4], atol=1e-9)  # the reaction −τ_H (Eq. 4)
    for _ in range(50):
        dev.step(0.001, tau_h_N_m=[1.5, 0.0])  # joint 1 past its capacity
    s = dev.state()
    assert s.qdot_rad_s[0] > 0
    assert s.brake_torque_N_m[0] == pytest.approx(-s.brake_capacity_N_m[0])  # slip: −c sgn(θ̇) (Eq. 3)
    assert abs(s.brake_torque_N_m[1]) <= s.brake_capacity_N_m[1] + 1e-12


def test_brake_lag_reaches_63_percent_at_one_time_constant():
    dev = SimDevice(free_params(brake_time_constant_s=0.010))
    for _ in range(10):
        dev.step(0.001, [2.0, 1.0])
    np.testing.assert_allclose(dev.state().brake_current_A, [2.0 * (1 - math.exp(-1)), 1 - math.exp(-1)], rtol=1e-12)
    np.testing.assert_allclose(dev.state().brake_capacity_N_m, dev.state().brake_current_A)  # k_t = 1 N·m/A


def test_current_is_clipped_and_disable_releases():
    dev = SimDevice(free_params(brake_time_constant_s=0.0))
    dev.step(0.001, [5.0, -1.0])
    assert dev.state().brake_current_A == (2.0, 0.0)
    dev.step(0.001, [5.0, 1.0], enable=[False, True])
    assert dev.state().brake_current_A == (0.0, 1.0)
    with pytest.raises(ValueError, match="current_A"):
        dev.command([1.0])
    with pytest.raises(ValueError, match=r"current_A\[1\]"):
        dev.command([1.0, math.nan])
    with pytest.raises(ValueError, match="dt_s"):
        dev.step(0.0)


def test_fast_path_matches_general_path():
    from passive_haptics.device import ScriptedOperator
    op = ScriptedOperator([{"t_s": 0.0, "x_m": 0.0, "y_m": 0.42}, {"t_s": 0.5, "x_m": 0.2, "y_m": 0.3}],
                          force_limit_N=8.0)
    fast, slow = SimDevice(DeviceParams(), op), SimDevice(DeviceParams(), op, general=True)
    for i in range(600):
        cur = [0.4, 0.2] if (i // 100) % 2 else [0.0, 0.05]
        a, b = fast.step(0.001, cur), slow.step(0.001, cur)
        assert a.tau_h_N_m == pytest.approx(b.tau_h_N_m, abs=1e-9)
    sf, ss = fast.state(), slow.state()
    np.testing.assert_allclose(sf.q_rad, ss.q_rad, atol=1e-9)
    np.testing.assert_allclose(sf.qdot_rad_s, ss.qdot_rad_s, atol=1e-8)
    assert sf.stuck == ss.stuck


@st.composite
def brake_problems(draw, n):
    L = np.array(draw(st.lists(st.floats(-1, 1), min_size=n * n, max_size=n * n))).reshape(n, n)
    A = L @ L.T + np.eye(n) * draw(st.floats(0.01, 1.0))
    b = np.array(draw(st.lists(st.floats(-1, 1), min_size=n, max_size=n)))
    k = np.array(draw(st.lists(st.one_of(st.just(0.0), st.floats(0, 1)), min_size=n, max_size=n)))
    return A, b, k


def assert_kkt(A, b, k, u, p):
    np.testing.assert_allclose(A @ u, b + p, atol=1e-9)
    moving = u != 0
    np.testing.assert_allclose(p[moving], -k[moving] * np.sign(u[moving]), atol=1e-12)
    assert np.all(np.abs(p[~moving]) <= k[~moving] + 1e-12)


@given(brake_problems(2))
@settings(max_examples=300, deadline=None)
def test_two_joint_brake_step_solves_the_coulomb_problem(problem):
    A, b, k = problem
    u1, u2, p1, p2 = brake_step_2(A[0, 0], A[0, 1], A[1, 1], b[0], b[1], k[0], k[1])
    assert_kkt(A, b, k, np.array([u1, u2]), np.array([p1, p2]))
    u, _ = brake_step(A, b, k)
    np.testing.assert_allclose(u, [u1, u2], atol=1e-8)


@given(brake_problems(3))
@settings(max_examples=100, deadline=None)
def test_general_brake_step_solves_the_coulomb_problem(problem):
    A, b, k = problem
    u, p = brake_step(A, b, k)
    assert_kkt(A, b, k, u, p)
