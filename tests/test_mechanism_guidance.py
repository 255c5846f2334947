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


def test_until_rest_stops_at_the_fixed_point():
    full = run(REFS["A"], steps=600)
    short = run(REFS["A"], steps=600, until_rest=True)
    assert short.at_rest and not full.at_rest
    assert short.locked_step == full.locked_step == 321
    rows = short.penetration.size
    assert rows < 600 and all(len(a) == rows for a in (short.endpoint, short.modes, short.velocity, short.beta))
    # a fixed point: the full run repeats the last row from there on
    assert np.array_equal(short.endpoint, full.endpoint[:rows])
    assert np.allclose(full.endpoint[rows:], short.endpoint[-1]) and (full.modes[rows:] == short.modes[-1]).all()


def test_until_rest_runs_to_the_limit_while_moving():
    r = run(REFS["C"], steps=200, until_rest=True)
    assert not r.at_rest and r.penetration.size == 200


@pytest.mark.parametrize("kw, argument", [
    (dict(dt=0.0), "dt"), (dict(dt=np.inf), "dt"), (dict(damping=0.0), "damping"), (dict(damping=[1, 1, 1]), "damping"),
    (dict(stiffness=np.nan), "stiffness"), (dict(delta=-1.0), "delta"), (dict(steps=0), "steps"),
    (dict(steps=2.5), "steps"), (dict(human_torque=[1, np.nan]), "human_torque"),
    (dict(human_torque=[1, 1, 1]), "human_torque"), (dict(human_torque=None, human_force=[np.inf, 0]), "human_force"),
    (dict(transmission=[[1, 2], [2, 4]]), "transmission"),
])
def test_simulation_validates_every_argument(kw, argument):
    with pytest.raises(mech.MechanismError) as err:
        run(REFS["A"], **kw)
    assert err.value.argument == argument


def test_simulation_validates_the_mechanism():
    with pytest.raises(mech.MechanismError) as err:
        mech.simulate_guidance([1, -1], Q, X0, [0, 1], human_torque=[1, 1])
    assert err.value.argument == "links"
    with pytest.raises(mech.MechanismError) as err:
        mech.simulate_guidance(LINKS, [0.1, 0.2, 0.3], X0, [0, 1], human_torque=[1, 1])
    assert err.value.argument == "beta0"


def test_huge_wall_normal_components_still_give_a_unit_normal():
    r = run([1e308, 1e308], steps=3)
    assert np.all(np.isfinite(r.endpoint)) and np.all(np.isfinite(r.penetration))


def test_verdict_without_a_push_has_no_sign():
    # τ_H = 0: every sign 0, nothing outward; front ends report "not applicable" (GuidanceVerdict)
    v = mech.guidance_verdict(J, REFS["A"], [0, 0], mech.sdof_acceleration(LINKS, Q))
    assert not v.signs.any() and not v.outward.any() and not v.possible
