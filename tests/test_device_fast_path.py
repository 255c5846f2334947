"""The per-tick fast paths of the simulated device give the very floats of the general functions they write out.

``SimDevice._substep2`` writes out ``_lag``, ``TwoLinkDynamics``, ``brake_step_2``'s inputs, ``_scale``,
``_finish`` and ``_human_at`` (with ``endpoint_and_jacobian``); ``ScriptedOperator.force`` reads its
segment's constants formed once instead of ``_target_in``/``_velocity_in``. Both are compared here, bit for
bit (==, not approx), with the composition of the general helpers, which stay (the n-link path and the
analysis use them).
"""

import math

import pytest

from passive_haptics.device import DeviceParams, ScriptedOperator, SimDevice, brake_step_2

WAYPOINTS = [{"t_s": 0.0, "x_m": 0.0, "y_m": 0.4243}, {"t_s": 0.5, "x_m": 0.0, "y_m": 0.4243},
             {"t_s": 1.5, "x_m": 0.0, "y_m": 0.49}, {"t_s": 2.0, "x_m": 0.0, "y_m": 0.49},
             {"t_s": 3.5, "x_m": -0.08, "y_m": 0.49}, {"t_s": 4.5, "x_m": -0.08, "y_m": 0.40}]


class ComposedTwoLink(SimDevice):
    """The two-link substep as the helpers compose it (what ``_substep2`` read before it was written out)."""

    def _substep2(self, h: float, t_end_s: float) -> None:
        k1, k2 = self._lag(h)
        q1, q2 = self._q
        v1, v2 = self._v
        t1, t2 = self._tau_h
        m11, m12, m22 = self._mass
        c1, c2 = self._arm2.bias(q2, v1, v2)
        b1 = m11 * v1 + m12 * v2 + h * (t1 - c1)
        b2 = m12 * v1 + m22 * v2 + h * (t2 - c2)
        u1, u2, p1, p2 = brake_step_2(m11 + h * self._damp[0], m12, m22 + h * self._damp[1], b1, b2, k1, k2)
        det = m11 * m22 - m12 * m12
        w1, w2 = (m22 * b1 - m12 * b2) / det, (m11 * b2 - m12 * b1) / det
        t_before = 0.5 * (m11 * v1 * v1 + 2 * m12 * v1 * v2 + m22 * v2 * v2)
        t_free = 0.5 * (b1 * w1 + b2 * w2)
        t_braked = 0.5 * (m11 * u1 * u1 + 2 * m12 * u1 * u2 + m22 * u2 * u2)
        target = t_before + 0.5 * h * (t1 * (v1 + w1) + t2 * (v2 + w2)) + t_braked - t_free
        q = [q1 + h * u1, q2 + h * u2]
        self._mass = n11, n12, n22 = self._arm2.mass_matrix(q[1])
        after = 0.5 * (n11 * u1 * u1 + 2 * n12 * u1 * u2 + n22 * u2 * u2)
        s = self._scale(target, after)
        self._finish(h, t_end_s, q, [s * u1, s * u2], [p1, p2])


def composed_force(op: ScriptedOperator, t_s: float, x, v):
    """The hand force from ``target`` and ``target_velocity`` (the general lookups)."""
    tx, ty = op.target(t_s)
    tvx, tvy = op.target_velocity(t_s)
    fx = op.stiffness_N_m * (tx - x[0]) + op.damping_N_s_m * (tvx - v[0])
    fy = op.stiffness_N_m * (ty - x[1]) + op.damping_N_s_m * (tvy - v[1])
    if op.force_limit_N is not None and math.hypot(fx, fy) > op.force_limit_N:
        mag = math.hypot(fx, fy)
        fx, fy = fx * op.force_limit_N / mag, fy * op.force_limit_N / mag
    return fx, fy


def _pair(operator: bool, **params):
    p = DeviceParams(q0_rad=(math.pi / 4, math.pi / 2), seed=3, **params)
    make_op = (lambda: ScriptedOperator(WAYPOINTS, 200.0, 4.0, 8.0)) if operator else (lambda: None)
    return SimDevice(p, make_op()), ComposedTwoLink(p, make_op())


@pytest.mark.parametrize("operator", [True, False])
def test_two_link_substep_gives_the_floats_of_the_composed_helpers(operator):
    fast, composed = _pair(operator)
    for i in range(5000):  # the hand's whole script: free, pressed, held, slipping, released
        cmd = [0.3 * ((i // 40) % 4), 0.25 * ((i // 70) % 3)]
        tau = None if operator else [0.02 * math.sin(i / 50), -0.01]
        assert fast.step(0.001, cmd, tau_h_N_m=tau) == composed.step(0.001, cmd, tau_h_N_m=tau)
        assert fast.state() == composed.state()
    assert any(fast.state().stuck) and fast.state().brake_dissipated_J > 0  # the brakes held and slipped


def test_two_link_substep_with_several_substeps_per_step_and_no_lag():
    fast, composed = _pair(True, max_substep_s=0.25e-3, brake_time_constant_s=(0.0, 0.02))
    for i in range(2000):
        cmd = [0.5 if (i // 200) % 2 else 0.0, 0.4]
        assert fast.step(0.001 if i % 3 else 0.0007, cmd) == composed.step(0.001 if i % 3 else 0.0007, cmd)
        assert fast.state() == composed.state()


def test_hand_force_from_the_segment_constants_equals_the_general_lookups():
    op = ScriptedOperator(WAYPOINTS, 200.0, 4.0, 8.0)
    unlimited = ScriptedOperator(WAYPOINTS[1:4], 150.0, 3.0)
    times = [-0.5, 0.0, 0.25, 0.5, 1.0, 1.5, 1.999, 2.0, 3.5, 4.4999, 4.5, 7.0] + [i * 0.00137 for i in range(4000)]
    for t in times:
        x, v = (0.01 * math.sin(t), 0.43 + 0.02 * math.cos(3 * t)), (0.1 * math.cos(t), -0.05)
        assert op.force(t, x, v) == composed_force(op, t, x, v)
        assert unlimited.force(t, x, v) == composed_force(unlimited, t, x, v)
    single = ScriptedOperator(WAYPOINTS[:1])
    assert single.force(3.0, (0.01, 0.4), (0.0, 0.0)) == composed_force(single, 3.0, (0.01, 0.4), (0.0, 0.0))
