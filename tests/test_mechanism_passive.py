"""Passive constraint, reference forces, passive FME, approximation, planner (Sections 2, 4, 6)."""

import numpy as np
import pytest
from hypothesis import assume, given, settings, strategies as st

from passive_haptics import mechanism as mech
from passive_haptics.mechanism import FREE, RELEASED, SLIP, STICK

Q_PAPER = np.radians([45, 90])
J_PAPER = mech.jacobian([1, 1], Q_PAPER)
REGION_2 = np.array([-1, 1])  # moving in −y at the paper's configuration


def unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


def angle_deg(a, b):
    return np.degrees(np.arccos(np.clip(unit(a) @ unit(b), -1, 1)))


# ---------------------------------------------------------- worked examples ---

def test_reference_forces_at_45_90_equal_links():
    refs = mech.reference_forces(J_PAPER)
    assert refs.labels == ("A", "B", "C", "D")
    assert np.allclose(refs.torques, [[0, -1], [1, 0], [0, 1], [-1, 0]])
    r2 = np.sqrt(2)
    assert np.allclose(refs.forces, [[0, r2], [-1 / r2, 1 / r2], [0, -r2], [1 / r2, -1 / r2]])
    for F, tau in zip(refs.forces, refs.torques):
        assert np.allclose(J_PAPER.T @ F, tau)


def test_regions_bounded_by_the_papers_reference_forces():
    bounds = {(1, 1): {"A", "D"}, (-1, 1): {"A", "B"}, (-1, -1): {"B", "C"}, (1, -1): {"C", "D"}}
    for pattern, expected in bounds.items():
        cone = mech.passive_cone(J_PAPER, pattern)
        assert {l for l, m in zip(cone.labels, cone.mask) if m} == expected
    assert mech.passive_cone(J_PAPER, [0, 0]).full
    half = mech.passive_cone(J_PAPER, [0, 1])  # joint 1 at rest: a half-plane bounded by B and D
    assert {l for l, m in zip(half.labels, half.mask) if m} == {"B", "D"}


def test_moving_in_minus_y_is_region_2():
    qdot = np.linalg.solve(J_PAPER, [0, -1])
    assert qdot[0] < 0 < qdot[1]


def test_plus_x_not_displayable_90_degrees_from_a():
    a = mech.approximate_force(J_PAPER, REGION_2, [1.0, 0.0])
    assert not a.displayable
    assert mech.reference_labels(2)[a.nearest] == "A"
    assert np.isclose(np.degrees(a.angle_to_nearest), 90)
    assert np.allclose(a.force, 0, atol=1e-12)  # nothing of +x survives the projection onto A


def test_minus_x_approximated_by_b_at_45_degrees():
    a = mech.approximate_force(J_PAPER, REGION_2, [-1.0, 0.0])
    assert not a.displayable
    assert mech.reference_labels(2)[a.nearest] == "B"
    assert np.isclose(np.degrees(a.angle_to_nearest), 45)
    assert np.allclose(a.force, [-0.5, 0.5])  # along B, |F| cos 45°
    p = mech.approximate_force(J_PAPER, REGION_2, [-1.0, 0.0], "projection")
    assert np.allclose(p.force, [-1, 1])  # the torque-space projection: what Eq. 3 alone displays
    assert np.isclose(np.degrees(p.angle_error), 45)


def test_six_reference_forces_for_a_planar_3_link():
    J = mech.jacobian([1, 0.8, 0.5], np.radians([30, 50, 40]))
    refs = mech.reference_forces(J)
    assert len(refs.labels) == 6 == len(set(refs.labels))
    for k, i in enumerate(refs.released):
        assert abs(refs.forces[k] @ J[:, i]) < 1e-12  # normal to the released brake's column
        assert np.isclose(np.linalg.norm(refs.torques[k]), 1)
        assert refs.torques[k][i] == pytest.approx(0, abs=1e-12)
    dirs = np.degrees(np.arctan2(refs.forces[:, 1], refs.forces[:, 0]))
    assert len(np.unique(np.round(dirs, 6))) == 6  # six distinct directions


def test_cvt_ratio_turns_the_reference_forces_of_the_theta1_brake():
    dirs = {}
    for k in (0.5, 1.0, 2.0, 4.0):
        refs = mech.reference_forces(mech.jacobian([1, 1], Q_PAPER, mech.cvt_transmission(k)))
        dirs[k] = {l: unit(f) for l, f in zip(refs.labels, refs.forces)}
    for k in (0.5, 2.0, 4.0):
        assert angle_deg(dirs[k]["A"], dirs[1.0]["A"]) > 10  # A and C (θ1 brake released) turn
        assert angle_deg(dirs[k]["C"], dirs[1.0]["C"]) > 10
        assert angle_deg(dirs[k]["B"], dirs[1.0]["B"]) < 1e-6  # B and D (normal to J_θ2) do not
        assert angle_deg(dirs[k]["D"], dirs[1.0]["D"]) < 1e-6
    ks = sorted(dirs)
    turn = [np.degrees(np.arctan2(dirs[k]["A"][1], dirs[k]["A"][0])) for k in ks]
    assert np.all(np.diff(turn) < 0)  # monotonic in k


# ----------------------------------------------------- passive constraint ---

def test_passive_constraint_cases_eq_3_4():
    qdot = np.array([1.0, 1.0, 0.0, 0.0, 0.0, -1.0])
    tau_cd = np.array([-2.0, 2.0, -2.0, -2.0, -2.0, 0.0])
    tau_h = np.array([0.5, 0.5, 1.0, -1.0, 3.0, 1.0])
    pc = mech.passive_constraint(qdot, tau_cd, tau_h, delta=0.1)
    assert pc.torque.tolist() == [-2.0, 0.0, -1.0, 0.0, -2.0, 0.0]
    assert pc.mode.tolist() == [SLIP, RELEASED, STICK, RELEASED, SLIP, FREE]
    assert pc.capacity.tolist() == [2.0, 0.0, 2.0, 0.0, 2.0, 0.0]


def test_pullback_releases_a_stuck_brake():
    held = mech.passive_constraint([0.0], [-1.0], [0.4])
    pulled = mech.passive_constraint([0.0], [-1.0], [-0.4])
    assert held.mode[0] == STICK and held.torque[0] == -0.4
    assert pulled.mode[0] == RELEASED and pulled.torque[0] == 0.0


VEL = st.one_of(st.just(0.0), st.floats(-5, 5, allow_nan=False))
TOR = st.one_of(st.just(0.0), st.floats(-10, 10, allow_nan=False))


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(VEL, TOR, TOR), min_size=1, max_size=6), st.floats(0, 0.5))
def test_passive_constraint_never_pushes_along_the_motion(rows, delta):
    qdot, tau_cd, tau_h = map(np.array, zip(*rows))
    pc = mech.passive_constraint(qdot, tau_cd, tau_h, delta)
    moving = np.abs(qdot) >= delta
    assert np.all(pc.torque[moving] * qdot[moving] <= 0)
    assert np.all(np.abs(pc.torque) <= np.maximum(np.abs(tau_cd), 0) + 1e-12)
    assert np.all(pc.capacity >= 0)


# --------------------------------------------------- random mechanisms ---

def state(n_min=2, n_max=3):
    def build(n):
        return st.tuples(
            st.lists(st.floats(0.2, 2.0), min_size=n, max_size=n),
            st.lists(st.floats(-np.pi, np.pi), min_size=n, max_size=n),
            st.lists(st.one_of(st.just(0.0), st.floats(-3, 3).filter(lambda v: abs(v) > 1e-3)), min_size=n, max_size=n),
            st.tuples(st.floats(-10, 10), st.floats(-10, 10)))
    return st.integers(n_min, n_max).flatmap(build)


def regular(links, theta):
    J = mech.jacobian(links, theta)
    assume(mech.isotropy(J) > 1e-3)
    return J


@settings(max_examples=150, deadline=None)
@given(state(), st.lists(st.floats(0, 5), min_size=6, max_size=6))
def test_every_force_in_the_passive_cone_dissipates_eq_8(case, weights):
    links, theta, qdot, _ = case
    J = regular(links, theta)
    qdot = np.array(qdot)
    cone = mech.passive_cone(J, mech.velocity_pattern(qdot))
    edges = cone.edges[cone.mask]
    v = J @ qdot
    if cone.full:
        return
    for k in range(len(edges)):  # every edge and every positive combination of them
        assert edges[k] @ v <= 1e-9
        assert mech.is_displayable(J, mech.velocity_pattern(qdot), edges[k])
    F = (np.array(weights[: len(edges)])[:, None] * edges).sum(0) if len(edges) else np.zeros(2)
    assert F @ v <= 1e-9 * (1 + np.linalg.norm(F))


@settings(max_examples=150, deadline=None)
@given(state())
def test_approximations_are_displayable_and_no_farther_than_the_nearest_reference(case):
    links, theta, qdot, F = case
    J = regular(links, theta)
    pattern = mech.velocity_pattern(np.array(qdot))
    F = np.array(F)
    near = mech.approximate_force(J, pattern, F, "nearest_reference")
    proj = mech.approximate_force(J, pattern, F, "projection")
    cone = mech.passive_cone(J, pattern)
    for a in (near, proj):
        assert mech.is_displayable(J, pattern, a.force) or np.allclose(a.force, 0, atol=1e-9)
        if a.displayable:
            assert np.allclose(a.force, F)
        elif a.nearest >= 0:
            assert a.angle_error <= np.pi + 1e-9
    if near.displayable or near.nearest < 0:
        return
    # The nearest bounding reference force, scaled by projection, is the Section-4 answer:
    e = unit(cone.edges[near.nearest])
    ref = max(F @ e, 0) * e
    assert np.isclose(near.angle_error, near.angle_to_nearest)
    assert np.linalg.norm(near.force - F) <= np.linalg.norm(ref - F) + 1e-9
    # ...and the torque-metric projection is no farther from F_Cd in brake torques.
    assert np.linalg.norm(J.T @ (proj.force - F)) <= np.linalg.norm(J.T @ (ref - F)) + 1e-9
    # Euclidean least squares over every displayable ray equals the nearest reference force.
    for k in np.flatnonzero(cone.mask):
        ek = unit(cone.edges[k])
        assert np.linalg.norm(near.force - F) <= np.linalg.norm(max(F @ ek, 0) * ek - F) + 1e-9


@settings(max_examples=60, deadline=None)
@given(st.lists(state(3, 3), min_size=2, max_size=5))
def test_vectorised_and_scalar_results_agree(cases):
    links = np.array(cases[0][0])
    theta = np.array([c[1] for c in cases])
    qdot = np.array([c[2] for c in cases])
    F = np.array([c[3] for c in cases])
    J = mech.jacobian(links, theta)
    pattern = mech.velocity_pattern(qdot)
    batch = mech.approximate_force(J, pattern, F)
    refs = mech.reference_forces(J)
    for k in range(len(cases)):
        one = mech.approximate_force(J[k], pattern[k], F[k])
        assert np.allclose(one.force, batch.force[k], equal_nan=True)
        assert one.nearest == batch.nearest[k]
        assert np.allclose(mech.reference_forces(J[k]).forces, refs.forces[k], equal_nan=True)
        assert np.allclose(mech.fme(J[k]).semi_axes, mech.fme(J).semi_axes[k], equal_nan=True)


# ------------------------------------------------------------- planner ---

def test_planner_on_the_paper_example():
    plan = mech.plan_brake_torques(J_PAPER, [-0.5, 0.5], [0.2, 0.2], [-1.0, 0.0], delta=0.01)
    assert not plan.displayable
    assert plan.labels[plan.edge] == "B"
    assert np.allclose(plan.force, [-0.5, 0.5])
    assert np.isclose(np.degrees(plan.angle_error), 45)
    assert plan.modes == (SLIP, FREE)
    assert np.allclose(plan.torque, J_PAPER.T @ np.array([-0.5, 0.5]))
    assert isinstance(plan.torque[0], float)


def test_planner_at_a_singular_configuration_releases_rather_than_fails():
    J = mech.jacobian([1, 1], [0.2, 0.0])
    plan = mech.plan_brake_torques(J, [0.3, 0.3], [0.1, 0.1], [1.0, 1.0], delta=0.01)
    assert all(np.isfinite(plan.torque))
    assert all(t * v <= 0 for t, v in zip(plan.torque, (0.3, 0.3)))


# The two-brake fast path against the general planner, and that it never pushes:
# tests/test_kernels.py::test_two_brake_plan_agrees_with_the_general_planner (within kernels.BOUND).
