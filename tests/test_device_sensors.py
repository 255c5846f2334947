"""Encoder quantisation, the board-style velocity estimator, torque-sensor noise, determinism."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from passive_haptics.device import DeviceParams, Encoder, ScriptedOperator, SimDevice, TorqueSensor, VelocityEstimator


@given(st.floats(-50.0, 50.0), st.sampled_from([4096, 10000, 360]))
@settings(max_examples=200, deadline=None)
def test_quantisation_error_is_at_most_half_a_count(q, counts):
    enc = Encoder(counts)
    assert abs(enc.angle(q) - q) <= enc.resolution_rad / 2 + 1e-12
    assert enc.angle(q) == enc.counts(q) * enc.resolution_rad


def test_encoder_rejects_bad_counts():
    with pytest.raises(ValueError, match="counts_per_rev"):
        Encoder(0)


def test_estimator_tracks_a_constant_velocity():
    exact = VelocityEstimator(1, cutoff_Hz=50.0)
    enc = Encoder(10000)
    quantised = VelocityEstimator(1, cutoff_Hz=50.0)
    tail = []
    for k in range(1000):
        t = k * 1e-3
        v_exact = exact.update([1.5 * t], 1e-3)[0]
        v_quant = quantised.update([enc.angle(1.5 * t)], 1e-3)[0]
        if k >= 500:
            tail.append(v_quant)
    assert v_exact == pytest.approx(1.5, rel=1e-9)
    assert np.mean(tail) == pytest.approx(1.5, abs=0.01)


def test_estimator_low_pass_reaches_63_percent_at_its_time_constant():
    cutoff = 10.0
    est = VelocityEstimator(1, cutoff)
    est.reset([0.0])
    dt = 1e-4
    steps = round(1 / (2 * math.pi * cutoff) / dt)
    for k in range(1, steps + 1):
        v = est.update([k * dt], dt)[0]  # a unit velocity step at t = 0
    assert v == pytest.approx(1 - math.exp(-steps * dt * 2 * math.pi * cutoff), rel=1e-9)
    assert v == pytest.approx(1 - math.exp(-1), abs=2e-3)


def test_estimator_priming_and_bad_inputs():
    est = VelocityEstimator(2, math.inf)
    assert not est.primed
    assert est.update([1.0, 2.0], 1e-3) == (0.0, 0.0)
    assert est.primed
    assert est.update([1.001, 1.998], 1e-3) == pytest.approx((1.0, -2.0))
    with pytest.raises(ValueError, match="dt_s"):
        est.update([1.0, 2.0], 0.0)
    with pytest.raises(ValueError, match="velocity_cutoff_Hz"):
        VelocityEstimator(2, -1.0)


def test_torque_noise_statistics_with_a_fixed_seed():
    sensor = TorqueSensor(0.01, np.random.default_rng(42))
    samples = np.array([sensor.measure([0.5, -0.2]) for _ in range(20000)])
    err = samples - [0.5, -0.2]
    assert np.all(np.abs(err.mean(axis=0)) < 4 * 0.01 / math.sqrt(20000))
    np.testing.assert_allclose(err.std(axis=0), 0.01, rtol=0.03)
    assert TorqueSensor(0.0, np.random.default_rng(0)).measure([0.3]) == (0.3,)



def test_torque_noise_drawn_in_blocks_is_the_draw_of_each_measurement():
    # the sensor draws ahead in blocks; each sample must be the one a draw per measurement gives
    sensor = TorqueSensor(0.02, np.random.default_rng(7))
    reference = np.random.default_rng(7)
    for i in range(3 * TorqueSensor.NOISE_BLOCK):
        tau = [0.1, -0.3, 0.2][: 2 + i % 2]  # lengths 2 and 3 in turn: blocks end mid-measurement
        expected = tuple(t + 0.02 * e for t, e in zip(tau, reference.standard_normal(len(tau)).tolist()))
        assert sensor.measure(tau) == expected


def run(seed, steps=300):
    op = ScriptedOperator([{"t_s": 0.0, "x_m": 0.0, "y_m": 0.42}, {"t_s": 0.3, "x_m": 0.15, "y_m": 0.3}])
    dev = SimDevice(DeviceParams(seed=seed), op)
    return [dev.step(0.001, [0.2, 0.1]) for _ in range(steps)], dev.state()


def test_deterministic_for_a_seed():
    a, sa = run(7)
    b, sb = run(7)
    assert a == b and sa == sb
    c, _ = run(8)
    assert [m.tau_h_N_m for m in a] != [m.tau_h_N_m for m in c]
    assert [m.q_rad for m in a] == [m.q_rad for m in c]  # noise does not feed back into the physics


def test_measurement_is_quantised_and_separate_from_the_truth():
    ms, s = run(1)
    m = ms[-1]
    res = 2 * math.pi / 10000
    assert m.t_s == s.t_s == pytest.approx(0.3)
    for qm, q in zip(m.q_rad, s.q_rad):
        assert abs(qm - q) <= res / 2 + 1e-12
        assert qm / res == pytest.approx(round(qm / res), abs=1e-6)
    assert m.valid == (True, True)
    assert m.tau_h_N_m != s.tau_h_N_m
    assert np.allclose(m.tau_h_N_m, s.tau_h_N_m, atol=0.05)
