"""The planner's stick/slip decision (mechanism/stick.py): estimate, hysteresis, dwell, hand-torque signs, sign rule."""

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from passive_haptics.mechanism import MODE_NAMES, endpoint_and_jacobian, plan_brake_torques, velocity_pattern
from passive_haptics.mechanism.passive import FREE, RELEASED, SLIP, STICK
from passive_haptics.mechanism.stick import (BrakeLagCompensation, StickSlipDecision, breakaway_by_velocity, frame_change, filter_delay_s, hand_torque_signs,
                                             lowpass_gain, rest_capped, sign_rule, stick_slip_step, window_delay_s,
                                             lag_gain, window_error_bound_rad_s, window_velocity)

VEL = st.one_of(st.just(0.0), st.floats(-0.3, 0.3))
TOR = st.one_of(st.just(0.0), st.floats(-3.0, 3.0))


# -- the decision step ------------------------------------------------------------------------------------------
@settings(max_examples=80, deadline=None)
@given(st.lists(st.tuples(VEL, VEL), min_size=1, max_size=30), st.floats(0.0, 0.2))
@example([(0.05, -0.05), (0.0, -0.0), (0.049999, 0.05)], 0.05)
@example([(0.0, 0.0)], 0.0)
def test_without_filter_hysteresis_dwell_the_pattern_is_eqs_3_4s(samples, delta):
    s = None
    for qd in samples:
        s = stick_slip_step(s, qd, delta, 1.0, 0.0, 1)
        assert s.pattern == tuple(velocity_pattern(qd, delta).tolist())


def test_hysteresis_enters_above_delta_plus_h_and_leaves_below_delta_minus_h():
    s, seen = None, []
    for v in (0.055, 0.061, 0.045, 0.041, 0.039, -0.059, -0.061, -0.041, 0.0):
        s = stick_slip_step(s, [v], 0.05, 1.0, 0.01, 1)
        seen.append(s.pattern[0])
    assert seen == [0, 1, 1, 1, 0, 0, -1, -1, 0]


def test_a_reversal_beyond_the_band_takes_the_new_sign_at_once():
    s = stick_slip_step(None, [0.2], 0.05, 1.0, 0.01, 1)
    assert stick_slip_step(s, [-0.2], 0.05, 1.0, 0.01, 1).pattern == (-1,)


def test_hysteresis_larger_than_delta_keeps_a_moving_brake_until_it_reverses_or_stops():
    s = stick_slip_step(None, [0.2], 0.05, 1.0, 0.1, 1)
    assert stick_slip_step(s, [0.001], 0.05, 1.0, 0.1, 1).pattern == (1,)
    assert stick_slip_step(s, [0.0], 0.05, 1.0, 0.1, 1).pattern == (0,)
    assert stick_slip_step(s, [-0.001], 0.05, 1.0, 0.1, 1).pattern == (0,)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(VEL, VEL), min_size=2, max_size=60), st.integers(1, 12), st.floats(0.0, 0.05))
def test_the_pattern_changes_at_most_once_per_dwell(samples, dwell, h):
    s, changes = None, []
    for k, qd in enumerate(samples):
        prev = s
        s = stick_slip_step(s, qd, 0.05, 1.0, h, dwell)
        if prev is not None and s.pattern != prev.pattern:
            changes.append(k)
    assert all(b - a >= dwell for a, b in zip(changes, changes[1:]))


def test_dwell_holds_then_takes_the_new_pattern():
    s = stick_slip_step(None, [0.0], 0.05, 1.0, 0.0, 3)
    seen = []
    for v in (0.1, 0.1, 0.1, 0.0):
        s = stick_slip_step(s, [v], 0.05, 1.0, 0.0, 3)
        seen.append(s.pattern[0])
    assert seen == [0, 0, 1, 1]  # held 3 samples at rest before moving; then the move holds 3 too


def test_lowpass_gain_and_delay():
    assert lowpass_gain(math.inf, 1e-3) == 1.0
    a = lowpass_gain(10.0, 1e-3)
    assert a == pytest.approx(1 - math.exp(-2 * math.pi * 0.01))
    assert filter_delay_s(10.0, 1e-3) == pytest.approx((1 - a) / a * 1e-3)
    assert filter_delay_s(10.0, 1e-3) == pytest.approx(1 / (2 * math.pi * 10), rel=0.04)


def test_lowpass_follows_a_ramp_by_its_delay():
    T, slope, alpha = 1e-3, 2.0, lowpass_gain(10.0, 1e-3)
    s = None
    for k in range(3000):
        s = stick_slip_step(s, [slope * k * T], 0.05, alpha)
    lag_s = (slope * 2999 * T - s.velocity_rad_s[0]) / slope
    assert lag_s == pytest.approx(filter_delay_s(10.0, T), rel=1e-6)


# -- the window estimate ---------------------------------------------------------------------------------------------
@settings(max_examples=80, deadline=None)
@given(st.floats(-0.5, 0.5), st.floats(-math.pi, math.pi), st.integers(1, 80), st.sampled_from([1000, 4096, 10000]))
def test_window_estimate_is_within_resolution_over_window_of_the_true_velocity(v, q0, n, counts):
    T, res = 1e-3, 2 * math.pi / counts
    angles, est = (), None
    for k in range(n + 5):
        q = math.floor((q0 + v * k * T) / res + 0.5) * res  # the encoder's quantised angle
        est, angles = window_velocity(angles, [q], n, T)
    assert len(angles) == n + 1
    assert abs(est[0] - v) <= window_error_bound_rad_s(counts, n, T) * (1 + 1e-9) + 1e-12


def test_window_bound_and_delay_figures():
    assert window_error_bound_rad_s(10000, 50, 1e-3) == pytest.approx(0.012566, rel=1e-4)
    assert window_delay_s(50, 1e-3) == pytest.approx(0.025)
    est, angles = window_velocity((), [0.0, 1.0], 50, 1e-3)
    assert est is None and angles == ((0.0, 1.0),)
    est, angles = window_velocity(angles, [0.001, 1.0], 50, 1e-3)
    assert est == pytest.approx((1.0, 0.0))


# -- hand-torque signs, breakaway, sign rule ----------------------------------------------------------------------
def test_hand_torque_signs_with_a_deadband():
    assert hand_torque_signs(None, [0.003, -0.003, 0.0], 0.02) == (1, -1, 0)
    assert hand_torque_signs((1, -1, 0), [-0.019, 0.019, 0.001], 0.02) == (1, -1, 1)
    assert hand_torque_signs((1, -1, 1), [-0.02, 0.02, 0.0], 0.02) == (-1, 1, 1)
    assert hand_torque_signs((1,), [-0.001], 0.0) == (-1,)


@settings(max_examples=80, deadline=None)
@given(st.lists(st.tuples(TOR, TOR), min_size=1, max_size=20))
def test_hand_torque_signs_without_deadband_are_the_signs(samples):
    s = None
    for tau in samples:
        s = hand_torque_signs(s, tau, 0.0)
        assert all(x == np.sign(t) or (t == 0 and x in (-1, 1)) for x, t in zip(s, tau))


def test_breakaway_is_read_from_the_estimate():
    modes = breakaway_by_velocity([SLIP, SLIP, STICK, STICK, RELEASED, FREE], [0.0, -1.0, 0.0, 0.0, 0.0, 0.0],
                                  [0.005, -0.2, -0.0051, 0.0, 0.3, 0.3], 0.005, SLIP, STICK)
    assert modes == [STICK, SLIP, SLIP, STICK, RELEASED, FREE]


def test_sign_rule_names_the_brakes_that_would_push_along_the_motion():
    assert sign_rule([1.0, -1.0, 1.0, 1.0, 0.0], [0.06, 0.06, 0.04, -0.2, 0.3], 0.05) == (0,)


# -- the whole command -----------------------------------------------------------------------------------------
state = st.tuples(st.floats(-math.pi, math.pi), st.floats(0.2, math.pi - 0.2))


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(state, st.tuples(VEL, VEL), st.tuples(TOR, TOR), st.tuples(TOR, TOR)), min_size=1, max_size=25),
       st.sampled_from(["none", "window", "lowpass"]), st.floats(0.0, 0.1), st.floats(0.0, 0.05), st.integers(1, 10))
def test_the_decided_command_never_pushes_along_the_measured_motion(samples, stick_filter, delta, h, dwell):
    """Brakes never add energy: on every sample, whatever the decision's state (a lagging estimate, a held
    pattern), τ_i θ̇_i ≤ 0 for every brake moving outside the stick band, and the torque's magnitude is the
    capacity |τ_Cd| or 0."""
    d = StickSlipDecision(stick_filter, delta, 10.0, 1e-3, h, dwell, 5, 0.02)
    for q, qd, tau_h, force in samples:
        _, J = endpoint_and_jacobian([0.3, 0.3], list(q))
        c = d.command(J, list(q), list(qd), list(tau_h), list(force), "nearest_reference")
        for t, v, m, cap in zip(c.torque, qd, c.modes, c.plan.capacity):
            assert not (t * v > 0 and abs(v) >= delta), (t, v)
            assert abs(t) in (0.0, cap) and (m in (SLIP, STICK) or t == 0.0), (t, cap, MODE_NAMES[m])


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(state, st.tuples(VEL, VEL), st.tuples(TOR, TOR), st.tuples(TOR, TOR)), min_size=1, max_size=10),
       st.floats(0.0, 0.1))
def test_none_is_the_plain_planner_bit_for_bit(samples, delta):
    d = StickSlipDecision("none", delta, 10.0, 1e-3, 0.01, 10, 50, 0.02)
    for q, qd, tau_h, force in samples:
        _, J = endpoint_and_jacobian([0.3, 0.3], list(q))
        c = d.command(J, list(q), list(qd), list(tau_h), list(force), "projection")
        plan = plan_brake_torques(J, list(qd), list(tau_h), list(force), delta, "projection")
        assert c.plan == plan and c.modes == list(plan.modes) and c.sign_released == ()
        assert c.torque == [math.copysign(cap, t) if cap > 0 else 0.0 for cap, t in zip(plan.capacity, plan.desired_torque)]


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(state, st.tuples(VEL, VEL), st.tuples(TOR, TOR), st.tuples(TOR, TOR)), min_size=1, max_size=25),
       st.sampled_from(["none", "window", "lowpass"]), st.floats(0.0, 0.1), st.floats(0.0, 0.5), st.floats(0.0, 0.2))
@example([((0.8, 1.6), (0.0, 0.0), (0.0, 0.004), (0.0, 20.0))], "window", 0.05, 0.05, 0.02)
def test_the_rest_capped_command_never_pushes_along_the_measured_motion(samples, stick_filter, delta, rest, deadband):
    """Brakes never add energy with the rest capacity too: it only lowers the magnitude of a held brake whose hand
    torque is inside the deadband, to c_r, with τ_Cd's sign; every other torque is the capacity |τ_Cd| or 0."""
    d = StickSlipDecision(stick_filter, delta, 10.0, 1e-3, 0.01, 10, 5, deadband, rest_capacity_N_m=rest)
    for q, qd, tau_h, force in samples:
        _, J = endpoint_and_jacobian([0.3, 0.3], list(q))
        c = d.command(J, list(q), list(qd), list(tau_h), list(force), "nearest_reference")
        for t, v, m, cap, h, want in zip(c.torque, qd, c.modes, c.plan.capacity, tau_h, c.plan.desired_torque):
            assert not (t * v > 0 and abs(v) >= delta), (t, v)
            capped = stick_filter != "none" and m == STICK and abs(h) < deadband and 0.0 < rest < cap
            assert abs(t) in ((rest,) if capped else (0.0, cap)), (t, cap, rest, MODE_NAMES[m])
            assert t == 0.0 or math.copysign(1, t) == math.copysign(1, want)


def test_a_held_brake_the_hand_barely_pushes_is_commanded_the_rest_capacity():
    # wall_corner's corner: brake 2 held (τ_Cd2 < 0) while the hand's torque on joint 2 is noise around 0
    assert rest_capped([-1.11, -1.11, 0.8, -0.03], [STICK, SLIP, STICK, STICK], [0.004, 0.004, 0.02, 0.0], 0.02, 0.05,
                       STICK) == [-0.05, -1.11, 0.8, -0.03]
    assert rest_capped([-1.11], [STICK], [0.0], 0.02, 0.0, STICK) == [-1.11]  # c_r = 0: off
    q = [0.8, 1.6]
    _, J = endpoint_and_jacobian([0.3, 0.3], q)
    force = (-np.array(J)[:, 1] * 20.0).tolist()  # τ_Cd2 = −20 |J_2|² < 0, the joints at rest

    def held(rest, tau_h2):
        d = StickSlipDecision("window", 0.05, 10.0, 1e-3, 0.01, 10, 5, 0.02, rest_capacity_N_m=rest)
        c = d.command(J, q, [0.0, 0.0], [0.0, tau_h2], force, "nearest_reference")
        assert c.modes[1] == STICK and c.plan.capacity[1] > 0.05
        return c.torque[1], c.plan.capacity[1]

    assert held(0.05, 0.004)[0] == -0.05  # the hand barely pushes: the rest capacity
    t, cap = held(0.05, 0.3)
    assert t == -cap  # the hand pushes: the full capacity
    t, cap = held(0.0, 0.004)
    assert t == -cap  # off: the capacity as before


def test_the_default_planner_has_no_rest_capacity():
    from passive_haptics.nodes.planner import Planner

    assert Planner.Params().stick_rest_capacity_N_m == 0.0


def test_a_lagging_estimate_is_released_by_the_sign_rule():
    # joint 2 moved up at 1 rad/s, the brake opposing it (τ_2 < 0); the measured velocity reverses to −1 rad/s
    # while the window estimate still says +1: Eqs. 3-4 on the decision keep τ_2 < 0, which now pushes along the
    # motion; the sign rule on the measured velocity releases brake 2 on that very sample
    d = StickSlipDecision("window", 0.05, 10.0, 1e-3, 0.0, 1, 10)
    q = [0.8, 1.6]
    _, J = endpoint_and_jacobian([0.3, 0.3], q)
    force = (-np.array(J)[:, 1]).tolist()  # τ_Cd = Jᵀ F: τ_2 = −|J_2|² < 0
    for k in range(12):
        c = d.command(J, [q[0], q[1] + 0.001 * k], [0.0, 1.0], [0.0, 0.0], force, "nearest_reference")
    assert c.torque[1] < 0.0 and c.modes[1] == SLIP and c.sign_released == ()
    c = d.command(J, [q[0], q[1] + 0.0105], [0.0, -1.0], [0.0, 0.0], force, "nearest_reference")
    assert d.state.pattern[1] == 1 and c.plan.torque[1] < 0.0  # the decision lags
    assert c.sign_released == (1,) and c.torque[1] == 0.0 and c.modes[1] == RELEASED


def test_reset_forgets_the_estimate_and_the_signs():
    d = StickSlipDecision("lowpass", 0.05, 10.0, 1e-3, 0.0, 1, 50, 0.02)
    d.velocity([0.0], [1.0])
    d.hand_torque([0.5])
    d.reset()
    assert d.state is None and d.hand_signs is None
    assert d.velocity([0.0], [0.01]) == ((0.0,), StickSlipDecision.PATTERN_BAND)


def test_unknown_filter_is_refused():
    with pytest.raises(ValueError, match="stick_filter"):
        StickSlipDecision("kalman", 0.05, 10.0, 1e-3)


def test_out_of_contact_samples_keep_the_estimate_warm():
    d = StickSlipDecision("window", 0.05, 10.0, 1e-3, 0.0, 1, 4)
    for k in range(6):
        d.observe([0.001 * k], [1.0])
    assert d.state.velocity_rad_s[0] == pytest.approx(1.0) and d.state.pattern == (1,)
    literal = StickSlipDecision("none", 0.05, 10.0, 1e-3)
    literal.observe([0.0], [1.0])
    assert literal.state is None
    assert FREE != STICK  # the modes are distinct ints


def test_the_window_restarts_when_the_cvt_ratio_changes():
    # a change of k re-references the pulley's angle: a difference across it is no velocity
    d = StickSlipDecision("window", 0.05, 10.0, 1e-3, 0.0, 1, 4)
    for _k in range(6):
        d.observe([0.0], [0.0], 1.0)
    assert d.velocity([0.3], [0.01], 1.5) == ((0.0,), StickSlipDecision.PATTERN_BAND)  # the device's 0.01: at rest
    assert len(d.state.angles) == 1 and d.state.velocity_rad_s == (0.01,)
    d.velocity([0.3], [0.0], 1.5)
    assert d.state.velocity_rad_s == (0.0,) and len(d.state.angles) == 2


def test_the_window_is_re_expressed_across_a_change_of_the_cvt_ratio():
    """cvt_mode=planner changes k every few samples: the window's angles are mapped into the new brake
    coordinates (β' = T(k')⁻¹ T(k) β, Eq. 10), so a steady motion reads as its velocity across the change,
    with the whole window, not a restart."""
    def T(k):
        return [[1.0, 0.0], [-k, k]]  # the tendon arm: θ2 = k θ3 − k θ1, β = (θ1, θ3)

    d = StickSlipDecision("window", 0.05, 10.0, 1e-3, 0.0, 1, 10, reframe=lambda a, b: frame_change(T(a), T(b)))
    theta_dot = np.array([0.2, -0.1])
    for i in range(30):
        k = 1.0 if i < 15 else 1.5
        beta = np.linalg.solve(T(k), theta_dot * i * 1e-3)
        d.velocity(beta.tolist(), [0.0, 0.0], k)
        assert len(d.state.angles) == min(i + 1, 11)
        assert d.state.velocity_rad_s == pytest.approx(np.linalg.solve(T(k), theta_dot).tolist(), abs=1e-9) or i == 0


# -- the default: the paper's literal Eqs. 3-4 until the decision meets issue 25's figures --------------------
def test_the_shipped_experiments_render_smooth_and_the_paper_preset_is_the_planners_literal_defaults():
    import glob
    import os
    import tomllib

    from passive_haptics.nodes.planner import Planner

    repo = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    presets = {}
    for name in ("smooth", "paper"):
        with open(os.path.join(repo, "launch", "rendering", f"{name}.toml"), "rb") as fh:
            data = tomllib.load(fh)
        args = {k: v["default"] for k, v in data["args"].items()}
        # each global parameter is its argument's value
        presets[name] = {k: args[v[2:-1]] for k, v in data["params"].items()}
    node = Planner.Params()
    # rendering=paper is the planner node's own defaults: Eqs. 3-4 on each sample, as before the preset
    assert presets["paper"] == {k: getattr(node, k) for k in presets["paper"]}
    assert node.stick_filter == "none" and not node.subcount_angles and node.stick_rest_capacity_N_m == 0.0
    assert presets["smooth"] == {"stick_filter": "window", "brake_lag_s": 0.0, "subcount_angles": True,
                                 "subcount_observer": "auto", "stick_rest_capacity_N_m": 0.05}
    shipped = {}
    for path in sorted(glob.glob(os.path.join(repo, "launch", "*.toml"))):
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
        if any(n.get("module") == "planner" for n in data.get("node", [])):
            shipped[os.path.basename(path)] = (data["args"]["rendering"]["default"],
                                               [i["file"] for i in data.get("include", [])])
            planner = next(n for n in data["node"] if n.get("module") == "planner")
            assert not set(planner.get("params", {})) & set(presets["smooth"]), path  # the preset's, not the node's
    assert set(shipped) == {"virtual_wall.toml", "path_guidance.toml", "wall_corner.toml", "replan.toml"}
    for name, (default, includes) in shipped.items():
        assert default == "smooth" and "rendering/${rendering}.toml" in includes, name


# -- the brakes' current lag, compensated in the command ----------------------------------------------------------
def brake_capacity(commands, tau_s, period_s=1e-3, substeps=2):
    """What the simulated brake's capacity does with these commanded magnitudes (SimDevice, step 1: the exact
    first-order lag per substep), sampled at the end of each period."""
    from passive_haptics.device.params import DeviceParams
    from passive_haptics.device.sim import SimDevice

    sim = SimDevice(DeviceParams(brake_time_constant_s=tau_s, link_masses_kg=1e3, max_current_A=10.0))
    out = []
    for u in commands:
        sim.step(period_s, current_A=[abs(x) for x in u])
        out.append(sim.state().brake_capacity_N_m)
    return np.array(out)


def test_the_compensated_brake_follows_the_plan_with_the_target_lag():
    """A step of the plan by 0.15 N·m: through the device's 10 ms current lag the plain command reaches 63 % in
    10 ms; the compensated one (τ_f = 2 ms) in 2 ms: the brake's capacity is the plan low-passed at τ_f. A step
    too large for the limit (1.2 N·m) is sent at the limit until the model catches up, still faster than plain."""
    lag = BrakeLagCompensation(2, 0.010, 0.002, 1e-3, 2.0)
    plan = [[0.0, 0.15]] * 40
    sent = [lag.apply(t) for t in plan]
    plain, advanced = brake_capacity(plan, 0.010)[:, 1], brake_capacity(sent, 0.010)[:, 1]
    assert plain[9] == pytest.approx(0.15 * (1 - math.exp(-1.0)), rel=1e-6)  # 10 ms: 63 %
    assert advanced == pytest.approx(0.15 * (1 - np.exp(-np.arange(1, 41) / 2.0)), rel=1e-9)  # τ_f = 2 ms
    assert max(abs(t[1]) for t in sent) < 0.15 * 0.394 / 0.0952 + 1e-9  # the first, g_f/g times the step
    lag = BrakeLagCompensation(2, 0.010, 0.002, 1e-3, 2.0)
    sent = [lag.apply(t) for t in [[0.0, 1.2]] * 40]
    big = brake_capacity(sent, 0.010)[:, 1]
    assert [t[1] for t in sent[:3]] == [2.0, 2.0, 2.0] and max(abs(t[1]) for t in sent) == 2.0
    assert np.all(big >= brake_capacity([[0.0, 1.2]] * 40, 0.010)[:, 1] - 1e-12) and big[20] == pytest.approx(1.2, rel=1e-3)


def test_the_compensation_keeps_signs_zeros_and_the_limit():
    lag = BrakeLagCompensation(2, 0.010, 0.002, 1e-3, 2.0)
    assert lag.apply([-1.0, 0.0]) == [-2.0, 0.0]  # a step: the limit, the plan's sign; a free brake stays 0
    assert lag.apply([0.0, 0.5])[0] == 0.0  # released at once, whatever the brake still holds
    assert lag.apply([0.0]) == [0.0]  # a release for a wrong joint count
    off = BrakeLagCompensation(2, 0.010, 0.010, 1e-3, 2.0)  # τ_f = τ: the plan itself
    assert off.apply([0.7, -0.3]) == pytest.approx([0.7, -0.3]) and lag_gain(0.0, 1e-3) == 1.0


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(state, st.tuples(VEL, VEL), st.tuples(TOR, TOR), st.tuples(TOR, TOR)), min_size=1, max_size=25),
       st.sampled_from(["none", "window", "lowpass"]), st.floats(0.0, 0.1), st.floats(0.0005, 0.02), st.floats(0.0, 0.02))
def test_the_lag_compensated_command_never_pushes_along_the_measured_motion(samples, stick_filter, delta, tau, tau_f):
    """Brakes never add energy with the compensation too: it changes only the magnitude of an engaged brake,
    within [0, limit], never its sign, so τ_i θ̇_i ≤ 0 outside the stick band on every sample, and a zero stays zero."""
    d = StickSlipDecision(stick_filter, delta, 10.0, 1e-3, 0.01, 10, 5, 0.02)
    lag = BrakeLagCompensation(2, tau, tau_f, 1e-3, 2.0)
    for q, qd, tau_h, force in samples:
        _, J = endpoint_and_jacobian([0.3, 0.3], list(q))
        c = d.command(J, list(q), list(qd), list(tau_h), list(force), "nearest_reference")
        sent = lag.apply(c.torque)
        for t, planned, v in zip(sent, c.torque, qd):
            assert not (t * v > 0 and abs(v) >= delta), (t, v)
            # a zero stays zero; an engaged brake keeps the plan's sign (or is let go at once to drop faster)
            assert (planned != 0.0 or t == 0.0) and (t == 0.0 or math.copysign(1, t) == math.copysign(1, planned))
            assert 0.0 <= abs(t) <= 2.0


def test_the_default_planner_has_no_lag_compensation():
    from passive_haptics.nodes.planner import Planner

    assert Planner.Params().brake_lag_s == 0.0


# -- the angle between encoder counts (subcount_step) --------------------------------------------------------------
def encoder_run(truth, counts=10000):
    from passive_haptics.device.sensors import Encoder

    enc = Encoder(counts)
    return [enc.angle(x) for x in truth], enc.resolution_rad


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(-0.05, 0.05), st.booleans()), min_size=2, max_size=200), st.floats(-1.0, 1.0))
def test_the_subcount_angle_never_leaves_the_measured_counts_cell(steps, q0):
    from passive_haptics.mechanism.stick import subcount_step

    truth = list(q0 + np.cumsum([v * 1e-3 * 20 for v, _ in steps]))
    measured, res = encoder_run(truth)
    state = None
    for q, true, (_, moving) in zip(measured, truth, steps):
        state, (qh,) = subcount_step(state, [q], [moving], res, 1e-3)
        assert abs(qh - q) <= res / 2 * (1 + 1e-9)
        assert abs(qh - true) <= res * (1 + 1e-9)


def test_the_subcount_angle_starts_at_the_boundary_crossed_and_holds_while_the_brake_sticks():
    from passive_haptics.mechanism.stick import subcount_step

    res = 1.0
    state, _ = subcount_step(None, [0.0], [True], res, 0.1)
    state, (q,) = subcount_step(state, [1.0], [False], res, 0.1)
    assert q == 0.5  # the count 0 → 1 changes at 0.5
    for _ in range(5):
        state, (q,) = subcount_step(state, [1.0], [False], res, 0.1)
        assert q == 0.5  # stuck: no motion between counts
    state, (q,) = subcount_step(state, [0.0], [True], res, 0.1)
    assert q == 0.5  # a reversal: at the same boundary, no velocity


def test_the_subcount_angle_resolves_a_slow_ramp_finer_than_the_counts():
    from passive_haptics.mechanism.stick import subcount_step

    truth = [0.3e-4 + 0.022 * 1e-3 * k for k in range(600)]  # virtual_wall's slide: joint 2 at -0.022 rad/s, 1 kHz
    measured, res = encoder_run(truth)
    state, est = None, []
    for q in measured:
        state, (qh,) = subcount_step(state, [q], [True], res, 1e-3)
        est.append(qh)
    after = slice(200, None)  # once two counts have given a velocity
    count_error = np.abs(np.array(measured) - truth)[after].mean()
    subcount_error = np.abs(np.array(est) - truth)[after].mean()
    assert count_error > 0.2 * res and subcount_error < 0.05 * res, (count_error / res, subcount_error / res)


def test_subcount_angles_restart_on_a_change_of_frame_and_gate_on_the_capacity():
    from passive_haptics.mechanism.stick import SubCountAngles, slipping

    assert slipping([1.0, -1.0, 0.3], [0.95, 0.9, 0.0], 0.01) == (True, True, True)
    assert slipping([0.95, -0.905], [0.95, 0.9], 0.01) == (False, False)
    sub = SubCountAngles(1.0, 0.1, 0.01)
    sub.angles([0.0], [0.0], [0.0])
    assert sub.angles([1.0], [0.0], [0.0]) == (0.5,)
    assert sub.angles([3.0], [0.0], [0.0], frame=2.0) == (3.0,)  # the CVT's k re-referenced the angle: no motion


def test_the_default_planner_reads_the_counts_as_measured():
    from passive_haptics.nodes.planner import Planner

    assert Planner.Params().subcount_angles is False


# -- the angle between counts from the arm's dynamics (subcount_observer arm) ---------------------------------------
def two_link_arm():
    from passive_haptics.device import DeviceParams
    from passive_haptics.mechanism.kernels.two_link import TwoLinkDynamics

    p = DeviceParams(link_lengths_m=[0.3, 0.3], q0_rad=[0.785, 1.571])
    return p, TwoLinkDynamics(p.link_lengths_m, p.link_masses_kg, p.com_m, p.inertia_com_kg_m2)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(-0.05, 0.05), st.floats(-2.0, 2.0)), min_size=2, max_size=200), st.floats(-1.0, 1.0))
def test_the_dynamics_subcount_angle_never_leaves_the_measured_counts_cell(steps, q0):
    from passive_haptics.mechanism.stick import subcount_dynamics_step

    truth = list(q0 + np.cumsum([v * 1e-3 * 20 for v, _ in steps]))
    measured, res = encoder_run(truth)
    state = None
    for q, true, (_, model_v) in zip(measured, truth, steps):  # any modelled velocity, however wrong
        state, (qh,) = subcount_dynamics_step(state, [q], lambda v, mv=model_v: [mv], res, 1e-3)
        assert abs(qh - q) <= res / 2 * (1 + 1e-9)
        assert abs(qh - true) <= res * (1 + 1e-9)


@settings(max_examples=80, deadline=None)
@given(st.tuples(st.floats(-0.5, 0.5), st.floats(-0.5, 0.5)), st.tuples(st.floats(0.2, 2.8), st.floats(0.2, 2.8)),
       st.tuples(st.floats(-2.0, 2.0), st.floats(-2.0, 2.0)), st.tuples(st.floats(0.0, 2.0), st.floats(0.0, 2.0)))
def test_the_arm_observers_brakes_never_add_energy(v, q, tau_h, capacity):
    """The model's brakes only take energy out: its kinetic energy after a step is at most what the hand's
    torque alone (brakes off) leaves it with."""
    from passive_haptics.mechanism.kernels.two_link import kinetic_energy
    from passive_haptics.mechanism.stick import arm_velocity_step

    _, arm = two_link_arm()
    m = arm.mass_matrix(q[1])
    braked = arm_velocity_step(arm, (0.0, 0.0), 1e-3, 0.0, list(v), q, tau_h, capacity, (0.0, 0.0))
    free = arm_velocity_step(arm, (0.0, 0.0), 1e-3, 0.0, list(v), q, tau_h, (0.0, 0.0), (0.0, 0.0))
    assert kinetic_energy(*m, *braked) <= kinetic_energy(*m, *free) + 1e-12


@pytest.mark.parametrize("bias_N_m, braked_gain, limit", [(0.0, 0.0, 0.1), (0.004, 0.02, 0.1), (0.004, 0.0, None)])
def test_the_arm_observer_follows_a_braked_joint_breaking_away_between_counts(bias_N_m, braked_gain, limit):
    """The simulated 2-link device, brake 2 holding at 1 N·m, brake 1 off, the hand's torque on joint 2 rising past
    the capacity: joint 2 breaks away. The model's velocity follows the joint's within 10 % once it slips, and
    its angle moves before the first count changes (the interval's cannot: it has no velocity until two counts).
    A torque sensor biased by 4 mN·m on joint 2 makes the model drift ahead (more than 10 %) unless its braked
    joint is pulled toward the measured velocity (``braked_gain``, the planner's 0.02)."""
    from passive_haptics.device.sim import SimDevice
    from passive_haptics.mechanism.stick import SubCountAngles

    p, arm = two_link_arm()
    dev = SimDevice(p)
    res = 2 * math.pi / p.counts_per_rev
    dyn = SubCountAngles(res, 1e-3, 0.01, arm, p.joint_damping_N_m_s_rad, 0.05, braked_gain)
    dev.command([0.0, 1.0 / p.torque_constant_N_m_A[1]])
    model_v, true_v, moved_before_count, q, held_count, held_angle = [], [], None, None, None, None
    for k in range(400):
        tau = (0.01, -0.5 if k < 100 else -(0.95 + 0.1 * (k - 100) / 300))  # held while the current settles
        m = dev.step(1e-3, tau_h_N_m=tau)
        true = dev.state()
        if k == 100:
            held_count = m.q_rad[1]
        if k > 120 and moved_before_count is None and m.q_rad[1] != held_count:
            moved_before_count = q[1] < held_angle - 0.05 * res  # the last angle before the first count: moving?
        q = dyn.angles(m.q_rad, (m.tau_h_N_m[0], m.tau_h_N_m[1] - bias_N_m), true.brake_capacity_N_m, qdot_rad_s=m.qdot_rad_s)
        if k <= 120:
            held_angle = q[1]
            continue
        if true.qdot_rad_s[1] < -0.01:
            model_v.append(dyn.state.velocity_rad_s[1])
            true_v.append(true.qdot_rad_s[1])
    assert len(true_v) > 50 and moved_before_count
    error = np.abs(np.array(model_v) - true_v).mean() / np.abs(true_v).mean()
    assert (error < limit) if limit else (error > 0.1), error


def test_the_arm_observer_is_for_the_2link_arm_and_off_by_default():
    from passive_haptics.graph.node import ParameterError
    from passive_haptics.nodes.planner import Planner

    assert Planner.Params().subcount_observer == "interval"
    p = Planner.Params(subcount_observer="arm", design="3link")
    with pytest.raises(ParameterError, match="subcount_observer"):
        Planner.check_params(p)
