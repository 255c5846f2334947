"""The five-bar's analysis (mechanism/fivebar.py) and the general mechanism description (mechanism/description.py)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from passive_haptics import mechanism as mech
from passive_haptics.mechanism import description as D
from passive_haptics.mechanism import fivebar as F

BRAKE_SETS = [(0, 1), (0, 1, 2), (0, 1, 2, 3), (0, 1, 2, 3, 4), (2, 3), (0, 2, 4), (1, 3, 4)]


def _random_pose(rng, margin=0.2):
    """A random five-bar and a pose at least ``margin`` (|sin|) away from both singularities."""
    while True:
        fb = F.make_fivebar(rng.uniform(0.0, 0.2), rng.uniform(0.1, 0.3, 2), rng.uniform(0.15, 0.35, 2),
                            assembly=int(rng.choice([1, -1])))
        pose = F.forward_kinematics(fb, rng.uniform(-np.pi, np.pi, 2))
        if not pose.reachable:
            continue
        sing = F.singularities(pose.theta)
        if np.all(np.abs(sing.leg_sine) > margin) and abs(sing.distal_sine) > margin:
            return fb, pose


def _fd(fun, x, h=1e-3):
    """Sixth-order central differences of fun (→ (k,)) at x (2,): (k, 2) (h = 1e-3: truncation and rounding balance at ~1e-10)."""
    cols = []
    for j in range(2):
        e = np.zeros(2)
        e[j] = h
        cols.append((45 * (fun(x + e) - fun(x - e)) - 9 * (fun(x + 2 * e) - fun(x - 2 * e))
                     + (fun(x + 3 * e) - fun(x - 3 * e))) / (60 * h))
    return np.stack(cols, axis=-1)


def _unwrapped_theta(fb, q, ref):
    th = F.forward_kinematics(fb, q).theta
    return ref + np.mod(th - ref + np.pi, 2 * np.pi) - np.pi  # no 2π jumps inside a stencil


def test_rate_gradients_and_reference_forces_match_finite_differences_of_the_forward_kinematics():
    # The Done-when check: g_i from numeric differentiation of FK (P and θ as functions of the base angles,
    # g_i = rows of (∂θ/∂q)(∂P/∂q)⁻¹) at 100 random non-singular configurations, to 1e-9.
    rng = np.random.default_rng(22)
    worst = 0.0
    for _ in range(100):
        fb, pose = _random_pose(rng)
        q = pose.theta[:2]
        Jq = _fd(lambda x, fb=fb: F.forward_kinematics(fb, x).endpoint, q)
        Kq = _fd(lambda x, fb=fb, ref=pose.theta: _unwrapped_theta(fb, x, ref), q)
        g_fd = Kq @ np.linalg.inv(Jq)
        g = F.rate_gradients(fb, pose.theta).gradients
        worst = max(worst, float(np.abs(g - g_fd).max()))
        refs = mech.reference_forces(F.brake_kinematics(fb, pose.theta, (0, 1, 2, 3, 4)))
        expected = np.stack([s * g_fd[i] for i in range(5) for s in (-1, 1)])
        assert np.abs(refs.forces - expected).max() <= 1e-9
    print(f"five-bar g_i vs finite differences of FK, 100 poses: max |error| {worst:.2e} rad/m")
    assert worst <= 1e-9, worst


def test_second_rates_match_finite_differences_along_a_straight_line():
    rng = np.random.default_rng(5)
    for _ in range(20):
        fb, pose = _random_pose(rng)
        v = rng.normal(size=2)
        h = 1e-4

        leg_fb = fb._replace(working=_working(fb, pose))

        def th(s, leg_fb=leg_fb, p=pose.endpoint, v=v):
            return F.inverse_kinematics(leg_fb, p + s * v).theta

        fd = (-th(2 * h) + 16 * th(h) - 30 * th(0) + 16 * th(-h) - th(-2 * h)) / (12 * h * h)
        assert np.allclose(F.second_rates(fb, pose.theta, v), fd, atol=1e-6, rtol=1e-4)  # FD truncation ~h² f⁗


def _working(fb, pose):
    # the leg modes the forward kinematics' pose is in (the side of the line B_k → P its elbow is on)
    B = np.array([[-0.5 * fb.base_m, 0.0], [0.5 * fb.base_m, 0.0]])
    r, e = pose.endpoint - B, pose.elbows - B
    return tuple(int(np.sign(r[k, 0] * e[k, 1] - r[k, 1] * e[k, 0])) for k in range(2))


def test_inverse_kinematics_inverts_the_forward_kinematics_in_both_assembly_modes():
    rng = np.random.default_rng(3)
    seen = set()
    for _ in range(50):
        fb, pose = _random_pose(rng)
        seen.add(fb.assembly)
        back = F.inverse_kinematics(fb._replace(working=_working(fb, pose)), pose.endpoint)
        assert np.allclose(back.theta, pose.theta, atol=1e-9)
    assert seen == {1, -1}


def test_type1_singularity_is_flagged_and_never_divided_by():
    fb = F.make_fivebar(0.1, 0.15, 0.2)
    # left leg stretched: P at distance a + b from B_0 along 80° (the right leg reaches it bent)
    P = np.array([-0.05, 0.0]) + 0.35 * np.array([np.cos(np.radians(80)), np.sin(np.radians(80))])
    pose = F.inverse_kinematics(fb, P)
    sing = F.singularities(pose.theta)
    assert sing.type1[0] and not sing.type1[1]
    with np.errstate(all="raise"):  # a division by zero would raise here
        rates = F.rate_gradients(fb, pose.theta)
        F.second_rates(fb, pose.theta, [1.0, 0.0])
    assert rates.singular and np.isnan(rates.gradients).all()
    with pytest.raises(mech.SingularConfigurationError, match="type-1") as err:
        F.require_regular(fb, pose.theta, (0, 1))
    assert err.value.key == "q"


def test_type2_singularity_loses_a_force_with_base_brakes_and_elbow_brakes_cure_it():
    # d = 0.1, a = 0.15, b = 0.1 m: with P = (0, √(a² − (d/2)²)) the elbows are at (∓0.1, P_y), the distal links
    # one horizontal line through P
    fb = F.make_fivebar(0.1, 0.15, 0.1)
    pose = F.inverse_kinematics(fb, [0.0, np.sqrt(0.15**2 - 0.05**2)])
    sing = F.singularities(pose.theta)
    assert sing.type2 and not sing.type1.any()
    with pytest.raises(mech.SingularConfigurationError, match="type-2"):
        F.require_regular(fb, pose.theta, (0, 1))
    F.require_regular(fb, pose.theta, (0, 1, 2, 3))
    base = F.brake_kinematics(fb, pose.theta, (0, 1))
    assert F.brake_rank(base) == 1
    assert F.brake_rank(F.brake_kinematics(fb, pose.theta, (0, 1, 2, 3))) == 2


def _serial_equivalent(desc):
    """The non-redundant device with the same two brakes: v = J β̇ with J = K⁻¹ (K = Gᵀ, q = P)."""
    return np.linalg.inv(desc.brakes)


def test_two_base_brakes_reduce_to_the_non_redundant_case():
    rng = np.random.default_rng(7)
    for _ in range(30):
        fb, pose = _random_pose(rng)
        desc = F.brake_kinematics(fb, pose.theta, (0, 1))
        J = _serial_equivalent(desc)
        a, b = mech.reference_forces(desc), mech.reference_forces(J)
        assert a.labels == b.labels == ("A", "B", "C", "D")
        assert np.allclose(a.forces, b.forces, atol=1e-12 * np.abs(b.forces).max())
        assert np.allclose(a.torques, b.torques, atol=1e-12)
        assert np.allclose(mech.fme(desc).semi_axes, mech.fme(J).semi_axes, rtol=1e-9)
        v = rng.normal(size=2)
        pat = mech.velocity_pattern(np.linalg.solve(J, v))
        assert (mech.passive_cone(desc, pat).mask == mech.passive_cone(J, pat).mask).all()
        for strategy in mech.STRATEGIES:
            Fd = rng.normal(size=2)
            x, y = mech.approximate_force(desc, pat, Fd, strategy), mech.approximate_force(J, pat, Fd, strategy)
            assert np.allclose(x.force, y.force, atol=1e-9) and x.displayable == y.displayable and x.edge == y.edge
        FH = rng.normal(size=2)
        va = mech.guidance_verdict(desc, -v, FH)
        vb = mech.guidance_verdict(J, -v, J.T @ FH)
        assert (va.signs == vb.signs).all() and (va.outward == vb.outward).all() and va.possible == vb.possible
        assert np.isclose(mech.displayable_fraction(desc), mech.displayable_fraction(J))


@pytest.mark.parametrize("links,theta", [([1.0, 1.0], [45, 90]), ([1.0, 0.8, 0.5], [30, 50, 40]),
                                         ([0.3, 0.2, 0.2, 0.1], [10, 70, -40, 30])])
def test_the_general_description_with_K_identity_is_the_serial_arm(links, theta):
    # The serial arms keep their own code path; the general one, given (J, I), must agree with it.
    J = mech.jacobian(links, np.radians(theta))
    desc = mech.BrakeKinematics(J, np.eye(len(links)))
    a, b = mech.reference_forces(desc), mech.reference_forces(J)
    assert a.labels == b.labels and (a.released == b.released).all()
    assert np.allclose(a.forces, b.forces) and np.allclose(a.torques, b.torques)
    assert np.allclose(mech.sdof_tangents(desc).tangents, mech.sdof_tangents(J).tangents)
    assert np.allclose(mech.fme(desc).semi_axes, mech.fme(J).semi_axes)
    rng = np.random.default_rng(len(links))
    for _ in range(20):
        pat = rng.integers(-1, 2, len(links))
        assert (mech.passive_cone(desc, pat).mask == mech.passive_cone(J, pat).mask).all()
        assert mech.passive_cone(desc, pat).full == mech.passive_cone(J, pat).full
        Fd = rng.normal(size=2)
        assert mech.is_displayable(desc, pat, Fd) == mech.is_displayable(J, pat, Fd)
        tau_h = rng.normal(size=len(links))
        assert (mech.guidance_verdict(desc, Fd, tau_h).outward == mech.guidance_verdict(J, Fd, tau_h).outward).all()
    assert np.isclose(mech.displayable_fraction(desc), mech.displayable_fraction(J))


@settings(max_examples=60)
@given(seed=st.integers(0, 2**32 - 1), brakes=st.sampled_from(BRAKE_SETS),
       strategy=st.sampled_from(mech.STRATEGIES))
def test_brakes_never_add_energy(seed, brakes, strategy):
    # Whatever the analysis displays for a velocity v (a force inside the passive FME of v's pattern, or an
    # approximation of any desired force) does no positive work: F · v = τ · θ̇ ≤ 0 (Eq. 8).
    rng = np.random.default_rng(seed)
    fb, pose = _random_pose(rng)
    desc = F.brake_kinematics(fb, pose.theta, brakes)
    v = rng.normal(size=2)
    pat = mech.velocity_pattern(desc.brakes @ v)
    Fd = rng.normal(size=(16, 2))
    approx = np.array([mech.approximate_force(desc, pat, f, strategy).force for f in Fd])
    assert np.all(approx @ v <= 1e-9 * np.linalg.norm(Fd, axis=-1) * np.linalg.norm(v))
    shown = mech.is_displayable(desc, pat, Fd)
    assert np.all((Fd @ v)[shown] <= 1e-9 * np.linalg.norm(Fd[shown], axis=-1) * np.linalg.norm(v))
    # the brake torques of a bounding reference force oppose every joint's motion
    cone = mech.passive_cone(desc, pat)
    thetadot = desc.brakes @ v
    torques = mech.reference_forces(desc).torques[cone.mask]
    assert np.all(torques @ thetadot <= 1e-9 * np.abs(thetadot).max())


def test_more_brakes_widen_the_passive_fme():
    rng = np.random.default_rng(11)
    fb, pose = _random_pose(rng, margin=0.4)
    fractions = [float(mech.displayable_fraction(F.brake_kinematics(fb, pose.theta, b)))
                 for b in [(0, 1), (0, 1, 2), (0, 1, 2, 3), (0, 1, 2, 3, 4)]]
    assert fractions == sorted(fractions) and fractions[-1] > fractions[0]


def test_sdof_lines_of_the_fivebar_move_perpendicular_to_g_with_that_brake_locked():
    rng = np.random.default_rng(2)
    fb, pose = _random_pose(rng)
    desc = F.brake_kinematics(fb, pose.theta, (0, 1, 2, 3, 4))
    t = mech.sdof_tangents(desc).tangents
    assert np.allclose((t * desc.brakes).sum(-1), 0.0, atol=1e-12)
    # the curvature: a small step along t, projected back onto θ_ℓ = const, bends as sdof_curvature says
    kappa = F.sdof_curvature(fb, pose.theta, (0, 1, 2, 3, 4))
    assert np.allclose((kappa * t).sum(-1), 0.0, atol=1e-9)
    leg_fb = fb._replace(working=_working(fb, pose))
    for ell in range(5):
        g = desc.brakes[ell]

        def theta_l(p, ell=ell):
            return F.inverse_kinematics(leg_fb, p).theta[ell]

        h = 1e-4
        p = pose.endpoint + h * t[ell]
        for _ in range(5):  # Newton back onto the level set along g
            p = p - (theta_l(p) - pose.theta[ell]) / (g @ g) * g
        # p = P + h t + ½ h² x'' + O(h³)
        assert np.allclose(2 * (p - pose.endpoint - h * t[ell]) / h**2, kappa[ell], rtol=1e-2, atol=1e-2)


def test_bad_brake_sets_are_rejected_by_name():
    for bad in ([0], [0, 0], [0, 5], [0, 1, 2, 3, 4, 4], ["x"]):
        with pytest.raises(mech.MechanismError) as err:
            F.parse_brakes(bad)
        assert err.value.key == "brakes"


def test_description_lines_of_a_fivebar_are_numbered_by_the_locked_brake():
    fb = F.make_fivebar(0.1, 0.15, 0.2)
    th = F.forward_kinematics(fb, np.radians([120, 60])).theta
    lines = D.sdof_lines(F.brake_kinematics(fb, th, (0, 1, 2, 3)))
    assert lines.locked.ravel().tolist() == [0, 1, 2, 3]
    assert mech.reference_forces(F.brake_kinematics(fb, th, (0, 1, 2))).labels == ("G1-", "G1+", "G2-", "G2+", "G3-", "G3+")


@settings(max_examples=40)
@given(seed=st.integers(0, 2**32 - 1), brakes=st.sampled_from(BRAKE_SETS),
       strategy=st.sampled_from(mech.STRATEGIES))
def test_planner_torques_show_the_approximated_force_and_oppose_every_moving_joint(seed, brakes, strategy):
    rng = np.random.default_rng(seed)
    fb, pose = _random_pose(rng)
    desc = F.brake_kinematics(fb, pose.theta, brakes)
    rates = desc.brakes @ rng.normal(size=2)
    Fd = rng.normal(size=2)
    plan = F.plan_brake_torques(desc, rates, Fd, strategy=strategy)
    approx = mech.approximate_force(desc, mech.velocity_pattern(rates), Fd, strategy)
    shown = approx.force
    assert plan.displayable == bool(approx.displayable)  # a sign-feasible split of F_Cd: the FME's own test
    assert np.allclose(plan.force, shown, atol=1e-9 * max(1.0, float(np.abs(Fd).max())))  # Σ τ_i g_i = F
    assert np.all(plan.torque * rates <= 0.0)  # Eq. 3: never along a joint's motion
    # least norm: no other sign-feasible split of the same force is shorter (random feasible perturbations)
    null = np.linalg.svd(desc.brakes.T)[2][2:]  # directions with Σ δτ_i g_i = 0
    for _ in range(20):
        other = plan.torque + null.T @ rng.normal(size=null.shape[0]) * 0.01 if null.size else plan.torque
        if np.all(other * rates <= 0.0):
            assert other @ other >= plan.torque @ plan.torque - 1e-12
