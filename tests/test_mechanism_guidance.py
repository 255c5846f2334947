"""SDOF lines, Eq. 9, the Fig. 9 verdict and the quasi-static wall simulation of Fig. 7."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from passive_haptics import mechanism as mech
from passive_haptics.mechanism import STICK

LINKS = [1.0, 1.0]
Q = np.radians([45, 90])
J = mech.jacobian(LINKS, Q)
X0 = mech.forward_kinematics(LINKS, Q)
REFS = dict(zip(mech.reference_labels(2), mech.reference_forces(J).forces))


def run(normal, **kw):
    kw.setdefault("human_torque", [1.0, 1.0])  # τ_H1 > 0, τ_H2 > 0 as in Fig. 7
    return mech.simulate_guidance(LINKS, Q, X0, normal, **kw)


def test_fig_7a_wall_along_a_locks():
    r = run(REFS["A"])
    assert r.locked and r.locked_step > 0
    assert r.penetration[r.locked_step] > 0
    assert np.all(r.penetration >= 0)
    assert np.all(np.diff(r.penetration[: r.locked_step]) >= -1e-12)  # penetration grows until locked
    assert (r.modes[-1] == STICK).all() and np.allclose(r.velocity[-1], 0)
    # the brakes follow the passive constraint: never along the motion
    assert np.all(r.brake_torque * r.velocity <= 1e-12)


def test_fig_7b_wall_along_c_does_not_lock():
    r = run(REFS["C"])
    assert not r.locked and r.locked_step == -1
    assert r.penetration.max() == 0.0  # P leaves the wall at the next sample


def test_fig_7_stick_mode_circle_about_joint_1():
    # τ_H2 small enough for joint 2 to stick at once: P moves on the circle about joint 1.
    r = run(REFS["A"], human_torque=[1.0, 1e-4], steps=50)
    radius = np.linalg.norm(r.endpoint, axis=1)
    assert np.allclose(radius, np.linalg.norm(X0), atol=1e-6)


def test_fig_7_human_force_input_locks_too():
    F_h = np.linalg.solve(J.T, [1.0, 1.0])
    assert F_h @ unit(REFS["A"]) < 0  # pressing into the wall
    assert run(REFS["A"], human_torque=None, human_force=F_h).locked


def unit(v):
    return np.asarray(v) / np.linalg.norm(v)


def test_sdof_tangents_and_normals():
    lines = mech.sdof_tangents(J)
    assert np.allclose(lines.tangents, [[-1, 0], [-np.sqrt(0.5), -np.sqrt(0.5)]], atol=1e-12)
    for i in range(2):
        assert abs(lines.tangents[i] @ lines.normals[i]) < 1e-12
    # n_i is along the reference forces with brake i released (A/C for 1, B/D for 2).
    assert abs(abs(unit(REFS["A"]) @ lines.normals[0]) - 1) < 1e-12
    assert abs(abs(unit(REFS["B"]) @ lines.normals[1]) - 1) < 1e-12


def test_fig_9_verdicts():
    curv = mech.sdof_acceleration(LINKS, Q)
    a = mech.guidance_verdict(J, REFS["A"], [1, 1], curv)
    b = mech.guidance_verdict(J, REFS["C"], [1, 1], curv)
    assert not a.possible and b.possible
    # Fig. 9: wall normal inside region 2 (between A and B); F_HB (τ1 < 0, τ2 > 0) cannot be guided,
    # F_HA (τ1 > 0, τ2 > 0) and F_HC (τ1 < 0, τ2 < 0) can.
    n_s = unit(unit(REFS["A"]) + unit(REFS["B"]))
    assert not mech.guidance_verdict(J, n_s, [-1, 1], curv).possible
    assert mech.guidance_verdict(J, n_s, [1, 1], curv).possible
    assert mech.guidance_verdict(J, n_s, [-1, -1], curv).possible


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-np.pi, np.pi), min_size=2, max_size=2), st.lists(st.floats(-2, 2), min_size=2, max_size=2))
def test_eq_9_coefficients_carry_the_joint_velocity_signs(theta, qdot):
    Jq = mech.jacobian(LINKS, theta)
    if mech.isotropy(Jq) < 1e-3:
        return
    k = mech.sdof_coefficients(Jq, Jq @ np.array(qdot))
    assert np.allclose(k, np.linalg.norm(Jq, axis=0) * qdot, atol=1e-9)
    t = mech.sdof_tangents(Jq).tangents
    assert np.allclose(k @ t, Jq @ np.array(qdot), atol=1e-9)


def test_simulation_argument_errors():
    with pytest.raises(mech.MechanismError):
        mech.simulate_guidance(LINKS, Q, X0, [0, 1])
    with pytest.raises(mech.MechanismError) as err:
        mech.simulate_guidance(LINKS, Q, X0, [0, 0], human_torque=[1, 1])
    assert err.value.argument == "wall_normal"
