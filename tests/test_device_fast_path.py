"""The scripted hand's per-tick force gives the very floats of the general lookups.

``ScriptedOperator.force`` reads its segment's constants formed once instead of ``_target_in``/``_velocity_in``:
the same floats, compared bit for bit (==, not approx). The device's two-link substep runs on the kernels of
``mechanism.kernels.two_link``, checked against the numpy n-link path in tests/test_kernels.py.
"""

import math

from passive_haptics.device import ScriptedOperator

WAYPOINTS = [{"t_s": 0.0, "x_m": 0.0, "y_m": 0.4243}, {"t_s": 0.5, "x_m": 0.0, "y_m": 0.4243},
             {"t_s": 1.5, "x_m": 0.0, "y_m": 0.49}, {"t_s": 2.0, "x_m": 0.0, "y_m": 0.49},
             {"t_s": 3.5, "x_m": -0.08, "y_m": 0.49}, {"t_s": 4.5, "x_m": -0.08, "y_m": 0.40}]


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
