"""The plain-float kernels (``mechanism.kernels``) agree with the general numpy path within ``kernels.BOUND``.

|kernel − general| ≤ BOUND · scale, the scale being the sum of the magnitudes of the terms the formula adds
(stated per test). Booleans (the Fig. 9 verdict, the device's stuck joints) are equal wherever the value they
test is further than the bound from its threshold. Hypothesis draws the configurations.
"""

import math

import numpy as np
import pytest
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

from passive_haptics.device import ArmDynamics, DeviceParams, SimDevice
from passive_haptics.mechanism import (MODE_NAMES, STRATEGIES, cvt_transmission, forward_kinematics, jacobian,
                                      joint_angles, joint_positions, plan_brake_torques, plan_brake_torques_batch,
                                      reference_forces)
from passive_haptics.mechanism.guard import lock_verdict
from passive_haptics.mechanism.guidance import guidance_verdict
from passive_haptics.mechanism.kernels import BOUND, serial, two_brakes, two_link
from passive_haptics.mechanism.kernels.sdof import TANGENT_TOL
from passive_haptics.mechanism.kinematics import sdof_acceleration
from passive_haptics.mechanism.passive import _reference_forces_general

angle = st.floats(-math.pi, math.pi)
length = st.floats(0.05, 1.5)
positive = st.floats(0.01, 2.0)


def assert_within(kernel, general, scale, what=""):
    kernel, general = np.asarray(kernel, dtype=float), np.asarray(general, dtype=float)
    assert kernel.shape == general.shape, what
    both_nan = np.isnan(kernel) & np.isnan(general)
    err = np.abs(np.where(both_nan, 0.0, kernel - general))
    assert not np.isnan(err).any() and (err <= BOUND * scale).all(), (what, kernel, general, err.max() / scale)


@settings(max_examples=400, deadline=None)
@given(length, length, angle, angle)
@example(1.0, 1.0, math.pi / 4, math.pi / 2)  # the paper's worked example
def test_two_link_endpoint_jacobian_and_curvature(l1, l2, q1, q2):
    scale = l1 + l2
    (x, y), J = two_link.endpoint_and_jacobian(l1, l2, q1, q2)
    assert_within([x, y], forward_kinematics([l1, l2], [q1, q2]), scale, "endpoint")
    assert_within(J, jacobian([l1, l2], [q1, q2]), scale, "jacobian")
    assert_within(two_link.sdof_curvature(l1, l2, q1, q2), sdof_acceleration([l1, l2], [q1, q2]), scale, "curvature")


@st.composite
def serial_arms(draw):
    n = draw(st.integers(1, 4))
    links = draw(st.lists(length, min_size=n, max_size=n))
    beta = draw(st.lists(angle, min_size=n, max_size=n))
    k = draw(st.one_of(st.none(), st.floats(0.2, 5.0))) if n == 2 else None
    return links, beta, None if k is None else cvt_transmission(k).tolist()


@settings(max_examples=400, deadline=None)
@given(serial_arms())
def test_serial_arm_endpoint_jacobian_and_joint_points(arm):
    links, beta, T = arm
    theta = joint_angles(beta, T)
    # J_β = J_θ T sums Σ l_m over each column of T: the scale is Σ l times T's largest column sum of |T_ij|
    t_scale = 1.0 if T is None else float(np.abs(T).sum(axis=0).max())
    scale = sum(links) * t_scale
    assert_within(serial.theta_of(beta, T), theta, sum(abs(b) for b in beta) * t_scale, "theta")
    (x, y), J = serial.endpoint_and_jacobian(links, beta, T)
    assert_within([x, y], forward_kinematics(links, theta), scale, "endpoint")
    assert_within(J, jacobian(links, theta, T), scale, "jacobian")
    assert_within(serial.joint_points(links, beta, T), joint_positions(links, theta), scale, "joint points")


def general_verdict(links, q, J, normal, tau_h):
    return guidance_verdict(J, normal, tau_h, sdof_acceleration(links, joint_angles(q, None), None))


def assert_verdicts_agree(fast, slow, links, normal):
    """Floats within the bound; outward equal unless what it tests lies within the bound of its threshold."""
    scale = sum(links)
    for name in ("tangents", "normals", "signs", "signed_tangents"):
        assert_within(getattr(fast, name), getattr(slow, name), 1.0, name)
    assert_within(fast.bend, slow.bend, scale, "bend")
    n_s = np.asarray(normal) / math.hypot(*normal)
    decided = True
    for i in range(len(links)):
        along = float(np.asarray(slow.signed_tangents[i]) @ n_s)
        margin = min(abs(abs(along) - TANGENT_TOL), abs(float(slow.bend[i]) + TANGENT_TOL) / scale)
        if margin > 4 * BOUND:
            assert bool(fast.outward[i]) == bool(slow.outward[i]), (i, fast, slow)
        else:
            decided = False
    if decided:
        assert bool(fast.possible) == bool(slow.possible)


@settings(max_examples=400, deadline=None)
@given(length, length, angle, angle, angle, st.one_of(st.just(0.0), st.floats(-5.0, 5.0)),
       st.one_of(st.just(0.0), st.floats(-5.0, 5.0)))
@example(0.3, 0.3, math.pi / 4, math.pi / 2, -math.pi / 2, 1.0, 1.0)  # the shipped wall above the paper's pose
@example(0.3, 0.3, 0.3, math.pi, math.pi / 2, 1.0, -1.0)  # the endpoint on the base: a zero column, NaN tangent
@example(0.3, 0.3, 0.0, 0.0, math.pi / 2, 1.0, 0.0)  # stretched out, the wall along both tangents
def test_two_brake_verdict_agrees_with_the_general_one(l1, l2, q1, q2, wall_angle, tau1, tau2):
    links, q = [l1, l2], [q1, q2]
    _, J = serial.endpoint_and_jacobian(links, q)
    normal = [math.cos(wall_angle), math.sin(wall_angle)]
    fast = lock_verdict(links, q, None, J, normal, [tau1, tau2])  # what the planner calls
    slow = general_verdict(links, q, J, normal, [tau1, tau2])
    assert fast._fields == slow._fields
    assert_verdicts_agree(fast, slow, links, normal)


@settings(max_examples=400, deadline=None)
@given(length, length, positive, positive, st.floats(0.1, 0.9), st.floats(0.1, 0.9), st.floats(0.0, 0.05),
       st.floats(0.0, 0.05), angle, angle, st.floats(-10.0, 10.0), st.floats(-10.0, 10.0))
def test_two_link_mass_matrix_bias_and_energy(l1, l2, m1, m2, f1, f2, i1, i2, q1, q2, v1, v2):
    com, inertia = [f1 * l1, f2 * l2], [i1, i2]
    kernel = two_link.TwoLinkDynamics([l1, l2], [m1, m2], com, inertia)
    arm = ArmDynamics([l1, l2], [m1, m2], com, inertia)
    m11, m12, m22 = kernel.mass_matrix(q2)
    # the terms M adds: the inertias and every m_k |J_k|², at most m2 (l1 + c2)² for link 2
    m_scale = i1 + i2 + m1 * com[0] ** 2 + m2 * (l1 + com[1]) ** 2
    M = arm.mass_matrix([q1, q2])
    assert_within([[m11, m12], [m12, m22]], M, m_scale, "mass matrix")
    w2 = (abs(v1) + abs(v2)) ** 2
    assert_within(kernel.bias(q2, v1, v2), arm.bias([q1, q2], [v1, v2]), m2 * (l1 + com[1]) ** 2 * w2, "bias")
    assert_within(two_link.kinetic_energy(m11, m12, m22, v1, v2), arm.kinetic_energy([q1, q2], [v1, v2]),
                  m_scale * w2, "kinetic energy")


# One 1 ms step (two substeps) of the 2-link device on the kernels against the numpy n-link path, from the
# same state: |Δq| ≤ BOUND rad, |Δq̇| ≤ 64 BOUND rad/s (9.1e-13) and the same joints stuck. Measured over
# 1,000 random states: 1.1e-16 rad, 2.1e-14 rad/s, no stuck joint different.
BOUND_QDOT = 64 * BOUND


@settings(max_examples=150, deadline=None)
@given(angle, st.floats(0.2, math.pi - 0.2), st.floats(-3.0, 3.0), st.floats(-3.0, 3.0),
       st.floats(0.0, 1.0), st.floats(0.0, 1.0), st.floats(-0.5, 0.5), st.floats(-0.5, 0.5),
       st.sampled_from([0.25e-3, 0.5e-3, 1e-3]), st.sampled_from([0.0, 0.01]))
@example(math.pi / 4, math.pi / 2, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.5e-3, 0.0)  # at rest, nothing pushing
def test_device_step_on_the_kernels_agrees_with_the_general_path(q1, q2, v1, v2, i1, i2, tau1, tau2, substep, lag):
    p = DeviceParams(q0_rad=(q1, q2), qdot0_rad_s=(v1, v2), brake_time_constant_s=(lag, lag), max_substep_s=substep,
                     seed=3)
    fast, general = SimDevice(p), SimDevice(p, general=True)
    assert fast._two and not general._two
    for dev in (fast, general):
        dev.step(0.001, [i1, i2], tau_h_N_m=[tau1, tau2])
    a, b = fast.state(), general.state()
    assert_within(a.q_rad, b.q_rad, 1.0, "q")
    assert_within(a.qdot_rad_s, b.qdot_rad_s, 64.0, "qdot")
    assert a.stuck == b.stuck
    assert_within(a.endpoint_m, b.endpoint_m, sum(p.link_lengths_m), "endpoint")


@st.composite
def two_brake_jacobians(draw):
    """J of the 2-link on its joints or through the tendon coupling (Eq. 10), away from singular ones."""
    links, q = draw(st.lists(length, min_size=2, max_size=2)), draw(st.lists(angle, min_size=2, max_size=2))
    k = draw(st.one_of(st.none(), st.floats(0.2, 5.0)))
    J = jacobian(links, q, None if k is None else cvt_transmission(k))
    assume(abs(np.linalg.det(J)) > 1e-6 * (J**2).sum())
    return J


def inverse_scale(J):
    # ‖J⁻¹‖_F = ‖J‖_F / |det J| for 2 × 2: the size of the entries of J⁻ᵀ, which the reference forces are
    return math.sqrt((J**2).sum()) / abs(float(np.linalg.det(J)))


@settings(max_examples=100, deadline=None)
@given(two_brake_jacobians())
@example(jacobian([1.0, 1.0], [math.pi / 4, math.pi / 2]))  # the paper's worked example
def test_two_brake_reference_forces_agree_with_the_general_formula(J):
    fast, general = reference_forces(J), _reference_forces_general(J)  # fast: the kernel on arrays
    assert_within(fast.forces, general.forces, inverse_scale(J), "reference forces")
    assert_within(fast.torques, general.torques, 1.0, "torques")  # unit norm
    assert fast.labels == general.labels
    assert (fast.released == general.released).all()
    rows = J.tolist()
    plain = two_brakes.reference_forces(rows, two_brakes.determinant(rows))  # on floats: the same floats
    assert np.array_equal(np.array(plain), fast.forces)


force_component = st.one_of(st.just(0.0), st.floats(-10.0, 10.0).filter(lambda f: abs(f) > 1e-6))
velocity = st.one_of(st.just(0.0), st.floats(-3.0, 3.0))


@settings(max_examples=250, deadline=None)
@given(two_brake_jacobians(), st.tuples(velocity, velocity), st.tuples(st.floats(-2, 2), st.floats(-2, 2)),
       st.tuples(force_component, force_component), st.sampled_from([0.0, 0.01, 0.5]), st.sampled_from(STRATEGIES))
@example(jacobian([1.0, 1.0], [math.pi / 4, math.pi / 2]), (-1.0, 1.0), (0.0, 0.0), (-1.0, 0.0), 0.0,
         "nearest_reference")  # Section 4: −x in region 2, displayed along B
@example(jacobian([1.0, 1.0], [0.0, 3.0]), (0.0, 1.0), (0.0, 0.0), (0.0, -5e-324), 0.0, "nearest_reference")  # subnormal F
def test_two_brake_plan_agrees_with_the_general_planner(J, qdot, tau_h, F, delta, strategy):
    """Floats within BOUND of their scale; every choice (displayable, edge, modes) equal where the value it tests
    is further than the bound from its threshold (else the rest is not compared). The scales: the reference forces
    ‖J⁻¹‖; the force |F| ‖J‖ ‖J⁻¹‖ (the projection scales a torque gain by a reference force); torques ‖J‖ times
    that; the angle error √(2 BOUND) (acos near 0 turns a bound on the cosine into its square root)."""
    fast = plan_brake_torques(J, qdot, tau_h, F, delta, strategy)  # the kernel, as the planner node calls it
    slow = plan_brake_torques_batch(J, qdot, tau_h, F, delta, strategy)
    for t, v in zip(fast.torque, qdot):  # a brake never pushes a joint that moves (Eq. 3)
        assert not (abs(v) >= delta and v != 0 and t * v > 0), (fast.torque, qdot)
    n_j, f_norm = math.sqrt((J**2).sum()), math.hypot(*F)
    s_force = f_norm * n_j * inverse_scale(J)
    s_torque = n_j * s_force
    assert fast.cone_mask == tuple(slow.cone_mask.tolist())
    assert_within(fast.reference_forces, slow.reference_forces, inverse_scale(J), "reference forces")
    pattern = [np.sign(v) if abs(v) >= delta and v != 0 else 0.0 for v in qdot]
    tol = two_brakes.CONE_TOL * n_j * f_norm
    tau_d = J.T @ np.asarray(F)
    if any(abs(s * t - tol) <= BOUND * n_j * f_norm for s, t in zip(pattern, tau_d) if s != 0):
        return  # on the cone's boundary within the bound: either answer is right
    assert fast.displayable == bool(slow.displayable)
    if not fast.displayable:
        edges = np.nan_to_num(np.asarray(slow.reference_forces))[list(np.flatnonzero(slow.cone_mask))]
        if strategy == "nearest_reference":
            score = edges @ np.asarray(F) / (np.hypot(edges[:, 0], edges[:, 1]) * f_norm)
            spread = BOUND
        else:
            score = (edges @ J) @ tau_d
            spread = BOUND * s_torque
        if len(score) > 1 and abs(score[0] - score[1]) <= 4 * spread:
            return  # two edges tie within the bound
        assert fast.edge == int(slow.edge)
    assert_within(fast.force, slow.force, s_force, "force")
    assert abs(fast.angle_error - float(slow.angle_error)) <= math.sqrt(2 * BOUND), "angle error"
    assert_within(fast.desired_torque, slow.desired_torque, s_torque, "desired torque")
    noise = two_brakes.CONE_TOL * n_j * math.hypot(*slow.force)
    for d, th in zip(slow.desired_torque.tolist(), tau_h):
        if abs(abs(d) - noise) <= BOUND * s_torque or (d != 0 and abs(abs(th) - abs(d)) <= BOUND * s_torque):
            return  # a desired torque at the noise floor, or a push at the capacity: either mode is right
    assert [MODE_NAMES[m] for m in fast.modes] == [MODE_NAMES[m] for m in slow.modes.tolist()]
    assert_within(fast.torque, slow.torque, s_torque, "torque")
    assert_within(fast.capacity, slow.capacity, s_torque, "capacity")


def test_the_two_brake_kernels_mode_labels_are_the_brake_modes():
    labels = {two_brakes.brake(qd, tcd, th, 0.01)[2] for qd in (-1.0, 0.0, 1.0) for tcd in (-0.5, 0.0, 0.5)
              for th in (-1.0, -0.2, 0.2, 1.0)}
    assert labels == set(MODE_NAMES.values())


# -- the five-bar (kernels.fivebar, kernels.coulomb) against the general numpy path of mechanism.fivebar --

def _fivebar_reference_mass_and_bias(fb, p, theta, v):
    """M, h of (D1) from the general numpy rates (``rate_gradients``, ``second_rates``), as device.fivebar reads."""
    from passive_haptics.mechanism import fivebar as F

    g = F.rate_gradients(fb, theta).gradients
    acc = F.second_rates(fb, theta, v)
    alpha = theta[:2]
    phi = alpha + theta[2:4]
    M, h = p.handle_mass_kg * np.eye(2), np.zeros(2)
    for k in range(2):
        ga, gp = g[k], g[k] + g[2 + k]
        add, pdd = acc[k], acc[k] + acc[2 + k]
        a, c, md, Id = p.link_lengths_m[k], p.com_m[2 + k], p.link_masses_kg[2 + k], p.inertia_com_kg_m2[2 + k]
        IB = p.inertia_com_kg_m2[k] + p.link_masses_kg[k] * p.com_m[k] ** 2
        ua, pa = np.array([np.cos(alpha[k]), np.sin(alpha[k])]), np.array([-np.sin(alpha[k]), np.cos(alpha[k])])
        up, pp = np.array([np.cos(phi[k]), np.sin(phi[k])]), np.array([-np.sin(phi[k]), np.cos(phi[k])])
        C = a * np.outer(pa, ga) + c * np.outer(pp, gp)
        a_c0 = a * (add * pa - (ga @ v) ** 2 * ua) + c * (pdd * pp - (gp @ v) ** 2 * up)
        M += IB * np.outer(ga, ga) + md * C.T @ C + Id * np.outer(gp, gp)
        h += IB * add * ga + md * C.T @ a_c0 + Id * pdd * gp
    return M, h, g


@settings(max_examples=300, deadline=None)
@given(st.floats(-0.12, 0.12), st.floats(0.25, 0.47), st.floats(-1.0, 1.0), st.floats(-1.0, 1.0),
       st.sampled_from([(0, 1), (0, 1, 2), (0, 1, 2, 3), (0, 1, 2, 3, 4)]))
def test_fivebar_kinematics_dynamics_and_step(x, y, vx, vy, brakes):
    """The live design's five-bar at a random reachable endpoint and velocity: the kernel's pose, rates, second
    rates, least-norm torques, M and h within BOUND of their scale; its device step within BOUND of one assembled
    from the general path (numpy IK and rates, ``coulomb.coulomb_step`` on the reference M, h)."""
    from passive_haptics.device.designs import design
    from passive_haptics.device.fivebar import EDGE_SINE, FiveBarDynamics
    from passive_haptics.mechanism import fivebar as F
    from passive_haptics.mechanism.coulomb import coulomb_step
    from passive_haptics.mechanism.kernels import fivebar as kf

    d = design("fivebar", brakes=list(brakes))
    p = DeviceParams(link_lengths_m=d.link_lengths_m, link_masses_kg=d.link_masses_kg, q0_rad=d.q0_rad,
                     **d.device_fields())
    dyn = FiveBarDynamics(p)
    fb, kern = dyn.fb, dyn.kernel
    pose = F.inverse_kinematics(fb, [x, y])
    legs = kern.legs(x, y)
    assume(legs is not None and pose.reachable and np.isfinite(pose.theta).all())
    theta = pose.theta
    assume(np.all(np.abs(F.singularities(theta).leg_sine) > 0.05))
    reach = max(p.link_lengths_m) + p.base_m
    def wrapped(angles):  # the difference from theta on the circle (±π are one angle)
        return theta + np.mod(np.asarray(angles) - theta + math.pi, 2 * math.pi) - math.pi

    assert_within(wrapped(kf.joint_angles(legs)), theta, math.pi, "joint angles")
    fk = kf.forward(fb.base_m, fb.proximal_m, fb.distal_m, fb.assembly, legs[0], legs[1])
    assert fk is not None
    assert_within(fk[0], F.forward_kinematics(fb, theta[:2]).endpoint, reach, "forward kinematics")
    assert_within(wrapped(kf.joint_angles(fk[1])), theta, math.pi, "forward kinematics' joint angles")
    v = np.array([vx, vy])
    M, h, g = _fivebar_reference_mass_and_bias(fb, p, theta, v)
    grads = kern.gradients(legs)
    g_scale = float(np.abs(g).max())  # rad/m: 1 / (a s) at most
    assert_within(grads[2], g, g_scale, "rate gradients")
    acc = F.second_rates(fb, theta, v)
    acc_legs = [acc[0], acc[1], acc[0] + acc[2], acc[1] + acc[3]]
    assert_within(kf.second_rates(fb.proximal_m, fb.distal_m, legs, vx, vy), acc_legs,
                  g_scale**2 * reach * float(v @ v) + 1e-300, "second rates")
    K = g[list(brakes)]
    assert_within(kf.least_torques([grads[2][i] for i in brakes], 0.7, -0.4),
                  F.least_torques(F.BrakeKinematics(np.eye(2), K), [0.7, -0.4]), 1.0 / g_scale * 10, "least torques")
    (m11, m12, m22), hk = kern.mass_and_bias(legs, grads, vx, vy)
    inertia = sum(p.link_masses_kg) * reach**2 * g_scale**2 + p.handle_mass_kg
    assert_within([[m11, m12], [m12, m22]], M, inertia, "mass matrix")
    assert_within(hk, h, inertia * g_scale * reach * float(v @ v) + 1e-300, "bias")
    # one 0.5 ms step under a push with mid-range capacities, against the general path's
    dt, push, cap = 5e-4, np.array([1.5, -2.0]), np.linspace(0.05, 0.2, len(brakes))
    D = sum(dj * np.outer(gj, gj) for dj, gj in zip(p.joint_damping_N_m_s_rad, g))
    s = coulomb_step(M + dt * D, M @ v + dt * (push - h), K, dt * cap)
    P, u, _, _, torque, rate, held, edge = kern.step((x, y), (vx, vy), legs, grads, list(brakes), dt, *push,
                                                     cap.tolist(), EDGE_SINE)
    assume(not edge)
    assert held == s.held.tolist()
    assert_within(u, s.u, inertia * (float(np.abs(v).max()) + 1.0) / float(np.linalg.eigvalsh(M)[0]), "velocity")
    assert_within(torque, s.impulse / dt, float(cap.max()) * 10, "brake torques")
    assert_within(P, np.array([x, y]) + dt * s.u, reach, "endpoint")


@settings(max_examples=300, deadline=None)
@given(st.floats(-0.12, 0.12), st.floats(0.25, 0.47), angle, st.floats(-1.0, 1.0), st.floats(-1.0, 1.0),
       st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.sampled_from([(0, 1), (0, 1, 2), (0, 1, 2, 3), (0, 1, 2, 3, 4)]))
@example(0.0, 0.4243, -math.pi / 2, 0.1, -0.1, 0.05, 0.0, (0, 1, 2, 3))  # the live design's start, the shipped wall
def test_fivebar_verdict_agrees_with_the_general_one(x, y, wall_angle, t0, t1, t2, t3, brakes):
    """The planner's five-bar verdict (``fivebar.lock_verdict``, plain floats) against ``guidance_verdict`` of
    the description with F_H = Kᵀ τ_H and ``fivebar.sdof_curvature``."""
    from passive_haptics.device.designs import design
    from passive_haptics.mechanism import fivebar as F

    fb = design("fivebar", brakes=list(brakes)).geometry()
    sensed_fb = F.SensedFiveBar(fb, brakes)
    pose = F.inverse_kinematics(fb, [x, y])
    assume(bool(pose.reachable) and np.isfinite(pose.theta).all())
    assume(np.all(np.abs(F.singularities(pose.theta).leg_sine) > 0.05))
    sensed = sensed_fb.sense(pose.theta[list(brakes)].tolist(), [0.0] * len(brakes))
    assume(sensed is not None)
    tau_h = np.array([t0, t1, t2, t3, 0.3])[: len(brakes)]
    normal = [math.cos(wall_angle), math.sin(wall_angle)]
    fast = F.lock_verdict(fb, brakes, sensed, normal, tau_h.tolist())
    bend = F.sdof_curvature(fb, sensed.theta, brakes)
    F_H = sensed.desc.brakes.T @ tau_h
    slow = guidance_verdict(sensed.desc, normal, F_H, bend)
    # a line's sign is its power q̇_ℓ · F_H: where that is 0 but for rounding, either sign is right
    assume(np.all(np.abs(slow.tangents @ F_H) > 1e-9 * (np.hypot(*F_H) + 1e-300)))
    assert fast._fields == slow._fields
    # the bend's scale: 1/m of the SDOF lines' curvature, |θ̈| / ‖g‖ at unit speed
    assert_verdicts_agree(fast, slow, [float(np.abs(bend).max()) + 1.0] * len(brakes), normal)


def test_the_two_brake_verdict_normalises_the_wall_normal_and_its_tolerance_edges():
    """sdof.verdict's n̂_s = n_s / ‖n_s‖ (bend_i = x''_i · n̂_s for a normal of any length), and its two edges:
    along_i exactly TANGENT_TOL is not outward by itself (the bend decides, here −1: not outward); a bend
    exactly −TANGENT_TOL along the wall still lets the line out."""
    from passive_haptics.mechanism.kernels import sdof

    bend = sdof.verdict(((1.0,), (1.0,)), (3.0, 4.0), (1.0,), ((1.0, 1.0),))[6]
    assert bend[0] == pytest.approx(1.4)
    # column (1e-9, 1): ‖J_i‖ = 1.0 exactly, t_ix = 1e-9; n_s = x: along = TANGENT_TOL exactly
    outward = sdof.verdict(((TANGENT_TOL,), (1.0,)), (1.0, 0.0), (1.0,), ((-1.0, 0.0),))[4]
    assert outward == [False]
    # column along x, wall normal y: along = 0, bend = −TANGENT_TOL exactly
    outward = sdof.verdict(((1.0,), (0.0,)), (0.0, 1.0), (1.0,), ((0.0, -TANGENT_TOL),))[4]
    assert outward == [True]
