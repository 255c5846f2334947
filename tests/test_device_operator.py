"""The scripted hand: waypoint target, spring-damper force, force limit, τ_H = Jᵀ F, configuration errors."""

import math

import numpy as np
import pytest

from passive_haptics.device import DeviceConfigError, DeviceParams, ScriptedOperator, SimDevice
from passive_haptics.mechanism import forward_kinematics, jacobian

SCRIPT = [{"t_s": 0.0, "x_m": 0.3, "y_m": 0.2, "label": "approach"},
          {"t_s": 1.0, "x_m": 0.3, "y_m": 0.1, "label": "slide"},
          {"t_s": 3.0, "x_m": 0.1, "y_m": 0.1, "label": "pull_back"},
          {"t_s": 4.0, "x_m": 0.1, "y_m": 0.3}]


def test_target_interpolates_linearly_and_holds_outside():
    op = ScriptedOperator(SCRIPT)
    assert op.target(-1.0) == (0.3, 0.2)
    assert op.target(0.5) == pytest.approx((0.3, 0.15))
    assert op.target(2.0) == pytest.approx((0.2, 0.1))
    assert op.target(1.0) == pytest.approx((0.3, 0.1))
    assert op.target(10.0) == (0.1, 0.3)
    assert op.target_velocity(2.0) == pytest.approx((-0.1, 0.0))
    assert op.target_velocity(5.0) == (0.0, 0.0)
    assert [op.phase(t) for t in (-1, 0.5, 1.5, 3.5, 9)] == ["", "approach", "slide", "pull_back", ""]
    assert op.duration_s == 4.0


def test_force_pulls_toward_the_target_and_damps():
    op = ScriptedOperator(SCRIPT, stiffness_N_m=200.0, damping_N_s_m=5.0)
    assert op.force(-1.0, (0.3, 0.25), (0.0, 0.0)) == pytest.approx((0.0, -10.0))
    # moving away from a resting target: the damper adds to the spring
    assert op.force(-1.0, (0.3, 0.25), (0.0, 1.0)) == pytest.approx((0.0, -15.0))
    # damping acts on the velocity relative to the moving target
    assert op.force(2.0, (0.2, 0.1), (-0.1, 0.0)) == pytest.approx((0.0, 0.0))


def test_force_limit_keeps_the_direction():
    op = ScriptedOperator(SCRIPT, stiffness_N_m=200.0, damping_N_s_m=0.0, force_limit_N=5.0)
    fx, fy = op.force(-1.0, (0.0, -0.2), (0.0, 0.0))
    assert math.hypot(fx, fy) == pytest.approx(5.0)
    assert math.atan2(fy, fx) == pytest.approx(math.atan2(0.4, 0.3))
    assert op.force(-1.0, (0.3, 0.21), (0.0, 0.0)) == pytest.approx((0.0, -2.0))


def test_joint_torque_is_the_jacobian_transpose_of_the_hand_force():
    op = ScriptedOperator(SCRIPT)
    links, q, qd = [0.3, 0.3], [0.4, 1.2], [0.3, -0.5]
    tau, force = op.joint_torque(0.7, links, q, qd)
    J = jacobian(links, q)
    assert force == pytest.approx(op.force(0.7, forward_kinematics(links, q), J @ qd))
    np.testing.assert_allclose(tau, J.T @ force, atol=1e-12)


def test_operator_drives_the_device_to_a_resting_target():
    op = ScriptedOperator([{"t_s": 0.0, "x_m": 0.25, "y_m": 0.25}], damping_N_s_m=3.0)
    dev = SimDevice(DeviceParams(joint_damping_N_m_s_rad=0.01), op)
    for _ in range(3000):
        dev.step(0.001)
    s = dev.state()
    assert s.endpoint_m == pytest.approx((0.25, 0.25), abs=2e-3)
    assert s.hand_target_m == (0.25, 0.25)


@pytest.mark.parametrize("waypoints, key, text", [
    ([], "waypoints", "at least one"),
    ("abc", "waypoints", "list"),
    ({"t_s": 0}, "waypoints", "list"),
    ([{"t_s": 0.0, "x_m": 0.1}], "waypoints[0].y_m", "missing"),
    ([{"t_s": 0.0, "x_m": 0.1, "y_m": "a"}], "waypoints[0].y_m", "number"),
    ([{"t_s": 0.0, "x_m": 0.1, "y_m": 0.2, "z_m": 0}], "waypoints[0].z_m", "unknown"),
    ([{"t_s": 0.0, "x_m": 0.1, "y_m": 0.2}, {"t_s": 0.0, "x_m": 0.1, "y_m": 0.2}], "waypoints[1].t_s", "after"),
    ([{"t_s": 0.0, "x_m": 0.1, "y_m": 0.2}, [1, 2, 3]], "waypoints[1]", "table"),
    ([{"t_s": math.nan, "x_m": 0.1, "y_m": 0.2}], "waypoints[0].t_s", "finite"),
    ([{"t_s": 0.0, "x_m": 0.1, "y_m": 0.2, "label": 3}], "waypoints[0].label", "string"),
])
def test_bad_waypoints_are_rejected_naming_the_key(waypoints, key, text):
    with pytest.raises(DeviceConfigError, match=text) as err:
        ScriptedOperator(waypoints)
    assert err.value.key == key


def test_from_config_names_nested_keys():
    op = ScriptedOperator.from_config({"waypoints": SCRIPT, "stiffness_N_m": 150.0, "force_limit_N": 8.0})
    assert op.stiffness_N_m == 150.0 and op.force_limit_N == 8.0
    cases = [({"waypoints": SCRIPT, "stiffnes_N_m": 1}, "operator.stiffnes_N_m"),
             ({"stiffness_N_m": 1}, "operator.waypoints"),
             ({"waypoints": SCRIPT, "force_limit_N": 0}, "operator.force_limit_N"),
             ({"waypoints": SCRIPT, "damping_N_s_m": -1}, "operator.damping_N_s_m"),
             ({"waypoints": [{"t_s": 0, "x_m": 0}]}, "operator.waypoints[0].y_m")]
    for config, key in cases:
        with pytest.raises(DeviceConfigError) as err:
            ScriptedOperator.from_config(config, key="operator.")
        assert err.value.key == key, config
        assert str(err.value).startswith(key + ":")
