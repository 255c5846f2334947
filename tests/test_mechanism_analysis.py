"""mechanism/analysis.py: the analyses phd reports, as frozen results (no subprocess, no printing)."""

import dataclasses
import math

import numpy as np
import pytest

from passive_haptics import mechanism as mech
from passive_haptics.mechanism import analysis

THETA = np.radians([45.0, 90.0])  # the paper's worked example (Section 4), l1 = l2 = 1
REGION_2 = [-1.0, 1.0]             # θ̇1 < 0, θ̇2 > 0: the endpoint moves in −y


def test_worked_example_region_2_is_bounded_by_a_and_b():
    a = analysis.analyse_fme([1, 1], THETA, qdot_rad_s=REGION_2)
    assert [r.label for r in a.reference_forces] == ["A", "B", "C", "D"]
    torques = {r.label: r.torque_N_m.tolist() for r in a.reference_forces}
    assert torques == {"A": [0, -1], "B": [1, 0], "C": [0, 1], "D": [-1, 0]}
    assert [r.released_brake for r in a.reference_forces] == [1, 2, 1, 2]
    for r in a.reference_forces:  # τ = Jᵀ F (Eq. 5) and the direction in rad
        np.testing.assert_allclose(a.jacobian_m_rad.T @ r.force_N, r.torque_N_m, atol=1e-12)
        assert r.direction_rad == pytest.approx(math.atan2(r.force_N[1], r.force_N[0]))
    c = a.passive_fme
    assert c.pattern.tolist() == [-1, 1] and c.labels == ("A", "B") and not c.full
    assert c.opening_rad == pytest.approx(math.radians(45.0))
    v = c.endpoint_velocity_m_s
    assert v[1] < 0 and v[0] == pytest.approx(-v[1])  # moving in −y (and +x at this posture)
    np.testing.assert_allclose(a.endpoint_m, [0.0, math.sqrt(2)], atol=1e-12)
    assert a.desired is None


def test_worked_example_plus_x_is_not_displayable_a_is_90_degrees_away():
    d = analysis.analyse_fme([1, 1], THETA, qdot_rad_s=REGION_2, desired_force_N=[1.0, 0.0]).desired
    assert d.displayable is False
    assert d.dot_v_W > 0  # Eq. 8 fails: the force would push along the motion
    assert d.nearest_reference == "A" and d.angle_to_nearest_rad == pytest.approx(math.pi / 2)
    np.testing.assert_allclose(d.desired_torque_N_m, analysis.analyse_fme([1, 1], THETA).jacobian_m_rad.T @ [1, 0])


def test_worked_example_minus_x_is_approximated_by_b_45_degrees_away():
    d = analysis.analyse_fme([1, 1], THETA, qdot_rad_s=REGION_2, desired_force_N=[-1.0, 0.0]).desired
    assert d.displayable is False and d.nearest_reference == "B"
    assert d.angle_to_nearest_rad == pytest.approx(math.pi / 4)
    assert d.strategy == "nearest_reference"
    approx = d.approximation
    assert approx.along == "B" and approx.angle_error_rad == pytest.approx(math.pi / 4)
    np.testing.assert_allclose(approx.force_N, [-0.5, 0.5], atol=1e-12)  # the projection of −x on B
    assert approx.magnitude_error_N == pytest.approx(math.sqrt(0.5) - 1)
    assert approx.error_norm_N == pytest.approx(math.sqrt(0.5))
    assert set(d.strategies) == set(mech.STRATEGIES)
    assert d.strategies["nearest_reference"].along == "B"


def test_at_rest_every_force_is_displayable():
    a = analysis.analyse_fme([1, 1], THETA, qdot_rad_s=[0.001, -0.001], desired_force_N=[1.0, 0.0],
                             stick_band_rad_s=0.01)
    assert a.passive_fme.full and a.passive_fme.opening_rad == pytest.approx(2 * math.pi)
    assert a.desired.displayable and a.desired.approximation.along is None


def test_results_are_frozen():
    a = analysis.analyse_fme([1, 1], THETA)
    with pytest.raises(dataclasses.FrozenInstanceError):
        a.isotropy = 0.0


def test_singular_configuration_names_theta():
    with pytest.raises(mech.SingularConfigurationError) as e:
        analysis.analyse_fme([1, 1], np.radians([45.0, 0.0]))
    assert e.value.argument == "theta"


def test_cvt_sweep_turns_a_and_c_keeps_b_and_d():
    rows = analysis.cvt_sweep([1, 1], THETA, [0.5, 1.0, 2.0])
    assert [r.ratio for r in rows] == [0.5, 1.0, 2.0]
    directions = {lbl: [next(f.direction_rad for f in r.reference_forces if f.label == lbl) for r in rows]
                  for lbl in "ABCD"}
    assert len({round(d, 9) for d in directions["B"]}) == 1 and len({round(d, 9) for d in directions["D"]}) == 1
    assert len({round(d, 9) for d in directions["A"]}) == 3  # Fig. 11
    for r in rows:
        np.testing.assert_allclose(r.jacobian_m_rad, mech.jacobian([1, 1], THETA, mech.cvt_transmission(r.ratio)))


def test_guidance_fig_7a_locks_and_fig_9_says_impossible():
    g = analysis.analyse_guidance([1, 1], THETA, wall_normal="A", human_torque_N_m=[1.0, 1.0], stiffness_N_m=1000.0,
                                  damping_N_m_s_rad=1.0, dt_s=1e-3, steps=5000, stick_band_rad_s=1e-3,
                                  until_rest=True)
    assert g.wall_normal_label == "A" and np.hypot(*g.wall_normal) == pytest.approx(1.0)
    np.testing.assert_allclose(g.wall_point_m, mech.forward_kinematics([1, 1], THETA))
    assert g.presses_into_wall and g.run.locked and g.run.locked_step == 321 and g.run.at_rest
    assert not g.verdict.possible
    b = analysis.analyse_guidance([1, 1], THETA, wall_normal="C", human_torque_N_m=[1.0, 1.0], stiffness_N_m=1000.0,
                                  damping_N_m_s_rad=1.0, dt_s=1e-3, steps=500, stick_band_rad_s=1e-3,
                                  until_rest=False)
    assert not b.run.locked and b.run.penetration.size == 500  # Fig. 7(b)
    with pytest.raises(mech.MechanismError) as e:
        analysis.analyse_guidance([1, 1], THETA, wall_normal=[0.0, 0.0], human_torque_N_m=[1.0, 1.0],
                                  stiffness_N_m=1000.0, damping_N_m_s_rad=1.0, dt_s=1e-3, steps=5,
                                  stick_band_rad_s=1e-3, until_rest=False)
    assert e.value.argument == "wall_normal"


def test_workspace_map_nan_outside_the_reach():
    chunks = []
    w = analysis.workspace_map([1, 1], "isotropy", 9, progress=lambda c: chunks.extend(c) or c)
    assert w.values.shape == (9, 9) and w.x_m[0] == -2.0 and w.y_m[-1] == 2.0
    assert np.isnan(w.values[0, 0])  # the corner (−2, −2) is out of reach
    finite = w.values[np.isfinite(w.values)]
    assert finite.size and np.all((0 <= finite) & (finite <= 1)) and finite.max() > 0.5
    assert chunks  # the progress wrapper saw the work
