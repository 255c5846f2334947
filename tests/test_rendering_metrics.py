"""Rendering-quality figures (records/rendering.py) on synthetic signals with known answers."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from passive_haptics.records.rendering import (contact_pieces, detrended, highpass_rms, mode_switch_rate_hz,
                                               penetration_ripple, phase_trend_samples, phase_windows,
                                               quadratic_trend_weights, rendering_figures, sample_times_s,
                                               torque_spectrum, torque_ripple, torque_step_rms, walls_in_contact, worst)

RATE = 1000.0


def test_mode_switches_per_second_per_brake():
    modes = np.array([[1, 2], [1, 1], [1, 2], [1, 2], [2, 1]])
    assert mode_switch_rate_hz(modes, 0.5).tolist() == [2.0, 6.0]
    assert mode_switch_rate_hz(modes[:1], 0.5).tolist() == [0.0, 0.0]
    assert mode_switch_rate_hz(modes, 0.0).tolist() == [0.0, 0.0]


def test_a_mode_that_flips_every_m_samples():
    for m in (1, 4, 9):
        k = np.arange(1000)
        modes = ((k // m) % 2)[:, None]
        assert mode_switch_rate_hz(modes, 1.0)[0] == (999 // m)


def test_torque_step_rms_of_a_square_wave_and_a_ramp():
    k = np.arange(1200)
    square = np.where((k // 6) % 2 == 0, 1.25, 1.5)  # 0.25 N·m steps every 6 samples
    ramp = 1e-4 * k
    rho = torque_step_rms(np.stack([square, ramp], 1))
    steps = np.count_nonzero(np.diff(square))
    assert rho[0] == pytest.approx(0.25 * math.sqrt(steps / 1199))
    assert rho[1] == pytest.approx(1e-4)
    assert torque_step_rms(np.zeros((1, 2))).tolist() == [0.0, 0.0]


@settings(max_examples=40, deadline=None)
@given(st.floats(0.01, 2.0), st.integers(25, 200), st.floats(0.0, 3.0))
def test_highpass_rms_of_a_sine_above_and_below_the_cutoff(amplitude, f_hz, offset):
    t = np.arange(2000) / RATE  # 2 s: every integer frequency falls on a bin
    x = offset + amplitude * np.sin(2 * np.pi * f_hz * t)
    assert highpass_rms(x, RATE, 20.0) == pytest.approx(amplitude / math.sqrt(2), rel=1e-9)
    assert highpass_rms(x, RATE, f_hz + 1.0) == pytest.approx(0.0, abs=1e-9 * (amplitude + offset))


def test_highpass_rms_counts_nyquist_once():
    x = np.array([1.0, -1.0] * 500)  # at Nyquist: RMS 1
    assert highpass_rms(x, RATE, 20.0) == pytest.approx(1.0)
    assert highpass_rms(x[:, None], RATE, 20.0).shape == (1,)


def test_torque_spectrum_amplitude():
    t = np.arange(1000) / RATE
    f, a = torque_spectrum(np.stack([1.4 + 0.1 * np.sin(2 * np.pi * 50 * t), np.full(1000, 1.0)], 1), RATE)
    assert f[np.argmax(a[:, 0])] == 50.0 and a[:, 0].max() == pytest.approx(0.1)
    assert a[:, 1].max() == pytest.approx(0.0)


def test_penetration_ripple_removes_the_slow_trend():
    t = np.arange(1200) / RATE
    ripple = 0.0002 * np.sin(2 * np.pi * 50 * t)  # 0.4 mm peak to peak at 50 Hz
    pen = 0.0036 + 0.002 * t + ripple  # a slow ramp on top
    p2p, std = penetration_ripple(pen, 201)
    assert p2p == pytest.approx(0.0004, rel=0.02)
    assert std == pytest.approx(0.0002 / math.sqrt(2), rel=0.02)
    # a ramp and a bend (the endpoint accelerating into the wall) are trend, no ripple; a too-short phase gives 0
    bend = 0.0036 + 0.002 * t + 0.5 * t ** 2
    assert penetration_ripple(bend, 201) == pytest.approx((0.0, 0.0), abs=1e-12)
    assert penetration_ripple(pen[:150], 201) == (0.0, 0.0)
    assert len(detrended(pen, 200)) == 1200 - 200  # the window made odd: 201


def test_a_torque_that_ramps_over_the_phase_has_no_ripple_and_a_saw_tooth_on_it_does():
    # path_guidance's push: brake 2 ramps from -0.52 to -4.17 N·m; the DFT of the phase as it is reads the
    # ramp's start-to-end step as a saw-tooth of the phase's period, 118 mN·m above 20 Hz
    ramp = np.linspace(-0.5207, -4.1692, 2401)
    assert highpass_rms(ramp, RATE) == pytest.approx(0.1179, abs=5e-4)
    k = np.arange(2401)
    saw = 0.01 * np.sin(2 * np.pi * 50 * k / RATE)
    tau = np.stack([ramp, ramp + saw, np.full(2401, 1.4)], 1)
    rho = torque_ripple(tau, RATE, 201)
    assert rho[0] == pytest.approx(0.0, abs=1e-12)
    assert rho[1] == pytest.approx(0.01 / math.sqrt(2), rel=0.02)
    assert rho[2] == pytest.approx(0.0, abs=1e-12)
    assert torque_ripple(tau[:150], RATE, 201).tolist() == [0.0, 0.0, 0.0]  # shorter than the trend window
    assert detrended(tau, 201).shape == (2401 - 200, 3)
    assert np.array_equal(detrended(tau, 201)[:, 1], detrended(tau[:, 1], 201))


def test_the_quadratic_trend_keeps_a_parabola_and_a_short_phase_keeps_half_its_samples():
    c = quadratic_trend_weights(201)
    j = np.arange(-100, 101)
    assert c.sum() == pytest.approx(1.0) and (c * j).sum() == pytest.approx(0.0, abs=1e-12)
    assert (c * j ** 2).sum() == pytest.approx(0.0, abs=1e-9)
    assert [phase_trend_samples(201, n) for n in (1200, 400, 201, 4)] == [201, 201, 101, 3]


def test_a_phase_is_cut_where_the_walls_in_contact_change_not_where_contact_is_lost():
    t = np.arange(1200, 2400) / RATE
    walls = [("top",) if x < 1.98 else ("left", "top") for x in t]
    walls[100:110] = [()] * 10  # out of contact for 10 ms: no cut
    pieces = contact_pieces("slide", 1.2, 2.4, t, walls)
    assert [(n, round(a, 3), round(b, 3)) for n, a, b in pieces] == [("slide", 1.2, 1.88), ("slide (left+top)", 2.18, 2.4)]
    # the second wall for 0.2 s, shorter than the trims (no piece of it), then the first walls again: of the two
    # pieces of "slide" the longer is kept
    back = [("top",) if x < 1.5 or x > 1.7 else ("left", "top") for x in t]
    assert [(n, round(a, 3), round(b, 3)) for n, a, b in contact_pieces("slide", 1.2, 2.4, t, back)] == [("slide", 1.901, 2.4)]
    assert contact_pieces("press", 1.2, 2.4, t, [("top",)] * len(t)) == [("press", 1.2, 2.4)]


def test_the_walls_in_contact_are_the_scenes_hits_at_the_endpoint():
    from passive_haptics.environment import scene_from_dict

    scene = scene_from_dict({"walls": [
        {"id": "top", "type": "half_plane", "point_m": [0.0, 0.45], "normal": [0.0, -1.0], "stiffness_N_m": 2000.0},
        {"id": "left", "type": "half_plane", "point_m": [-0.06, 0.45], "normal": [0.866, 0.5], "stiffness_N_m": 2000.0}]})
    wc = {"in_contact": np.array([True, True, False]),
          "endpoint_m": np.array([[0.0, 0.452], [-0.07, 0.452], [0.0, 0.40]])}
    assert walls_in_contact(wc, scene) == [("top",), ("left", "top"), ()]


EVENTS = {"name": ["experiment_start", "phase", "phase", "phase", "experiment_stop"],
          "detail": ["", "rest", "press", "slide", ""],
          "stamp_ns": np.array([0, 10_000, 1_010_000_000, 2_010_000_000, 4_000_000_000]),
          "values": [{}, {"sim_time_s": 0.0}, {"sim_time_s": 1.0}, {"sim_time_s": 2.0}, {"sim_time_s": 4.0}]}


def test_phase_windows_are_trimmed():
    assert phase_windows(EVENTS, 3.5) == [("rest", 0.2, 0.9), ("press", 1.2, 1.9), ("slide", 2.2, 3.4)]
    assert phase_windows(EVENTS, 3.5, (0.0, 0.0))[-1] == ("slide", 2.0, 3.5)
    assert phase_windows(None, 3.5) == []


def test_sample_times_from_the_truth_or_the_events():
    truth = {"sim_time_s": np.array([0.0, 0.001, 0.002]), "source_stamp_ns": np.array([100, 200, 300]),
             "stamp_ns": np.array([100, 200, 300])}
    assert sample_times_s([200, 250, 300], truth, None).tolist() == [0.001, 0.001, 0.002]
    assert sample_times_s([50], truth, None)[0] != sample_times_s([50], truth, None)[0]  # before any truth: NaN
    assert sample_times_s([1_000_010_000], None, EVENTS).tolist() == [1.0]


def synthetic_run(flip_every: int, ripple_m: float):
    """A 4 s run: rest, press, slide (in contact from 1 s); brake 2 flips mode every ``flip_every`` samples in
    the slide, the penetration ripples by ``ripple_m`` peak to peak at 40 Hz."""
    n = 4000
    k = np.arange(n)
    t = k / RATE
    stamps = 1_000_000 + k * 1_000_000
    in_contact = t >= 1.0
    modes = np.zeros((n, 2), dtype=np.int8)
    modes[in_contact, 0] = 2
    slide = t >= 2.0
    modes[:, 1] = np.where(in_contact, 2, 0)
    modes[slide, 1] = np.where((k[slide] // flip_every) % 2 == 0, 1, 2)
    pen = np.where(in_contact, 0.0036 + 0.5 * ripple_m * np.sin(2 * np.pi * 40 * t), 0.0)
    torque = np.stack([np.zeros(n), np.where(in_contact, 1.4, 0.0)], 1)
    truth = {"sim_time_s": t, "source_stamp_ns": stamps, "stamp_ns": stamps}
    events = dict(EVENTS, stamp_ns=np.array([0, 1_000_000, 1_001_000_000, 2_001_000_000, 4_001_000_000]))
    return {"brake_command": {"stamp_ns": stamps, "source_stamp_ns": stamps, "mode": modes, "torque_N_m": torque},
            "wall_contact": {"source_stamp_ns": stamps, "in_contact": in_contact, "penetration_m": pen},
            "device_truth": truth, "events": events}


def test_rendering_figures_per_contact_phase():
    f = rendering_figures(synthetic_run(5, 0.0004), RATE)
    assert list(f) == ["press", "slide"]  # rest is out of contact
    slide = f["slide"]
    assert slide["t_s"] == pytest.approx([2.2, 3.899])  # the last phase ends at the last sample, 3.999 s
    assert slide["mode_switches_hz"][0] == 0.0
    assert slide["mode_switches_hz"][1] == pytest.approx(np.count_nonzero(np.diff((np.arange(2200, 3900) // 5) % 2)) / 1.699)
    assert slide["penetration_ripple_p2p_m"] == pytest.approx(0.0004, rel=0.02)
    assert slide["torque_ripple_rms_N_m"] == pytest.approx([0.0, 0.0], abs=1e-12)
    assert f["press"]["mode_switches_hz"] == [0.0, 0.0]
    w = worst(f)
    assert w["mode_switches_max_hz"] == slide["mode_switches_hz"][1]
    assert w["penetration_ripple_p2p_max_m"] == pytest.approx(0.0004, rel=0.02)
    g = rendering_figures(synthetic_run(5, 0.0004))  # the rate from the samples' spacing
    assert g["slide"]["mode_switches_hz"] == slide["mode_switches_hz"]
    assert g["slide"]["penetration_ripple_p2p_m"] == pytest.approx(slide["penetration_ripple_p2p_m"])
    assert worst({}) == {} and rendering_figures({}) == {}


def test_true_penetration_ripple_from_the_device_truth():
    """The ripple the hand feels: the true endpoint's penetration, without the encoder's count steps."""
    run = synthetic_run(5, 0.0001)
    wc, truth = run["wall_contact"], run["device_truth"]
    n = len(wc["penetration_m"])
    true_pen = wc["penetration_m"].copy()
    measured = np.where(wc["in_contact"], np.round(true_pen / 0.00013) * 0.00013, 0.0)  # a 0.13 mm count
    wc["penetration_m"] = measured
    wc["normal"] = np.tile([0.0, -1.0], (n, 1))  # a ceiling at y = 0.45: penetration = y - 0.45
    wc["endpoint_m"] = np.stack([np.zeros(n), 0.45 + measured], 1)
    truth["endpoint_m"] = np.stack([np.zeros(n), 0.45 + true_pen], 1)
    f = rendering_figures(run, RATE)["slide"]
    assert f["penetration_ripple_true_p2p_m"] == pytest.approx(0.0001, rel=0.02)
    assert f["penetration_ripple_p2p_m"] > 0.00012  # the logged one carries the count steps
    assert worst({"slide": f})["penetration_ripple_true_p2p_max_m"] == f["penetration_ripple_true_p2p_m"]
    del truth["endpoint_m"]  # no truth to read: no figure
    assert rendering_figures(run, RATE)["slide"]["penetration_ripple_true_p2p_m"] is None
