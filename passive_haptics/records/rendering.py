"""Rendering quality of a run per contact phase: mode switches, torque ripple, penetration ripple.

A brake-rendered wall should feel smooth: the stick/slip mode of each brake
should not flicker, the commanded torque should not saw-tooth, and the
endpoint should not buzz in and out of the wall. Pure numpy functions on the
log's columns (``report.load_run``); ``rendering_figures`` assembles them for
the report (``report.json`` key ``rendering``, docs/experiments.md
"Rendering quality", where every formula is given with the command that
measured it).

Phases are the hand script's (the ``phase`` events' ``sim_time_s``); a phase
is a contact phase when at least half of its samples are in contact. Each is
trimmed by ``PHASE_TRIM_S`` at its start (the hand's change of target) and end,
and, given the scene, cut where the walls in contact change (a second wall
reached in a corner: ``contact_pieces``), each piece trimmed the same way.
"""

from __future__ import annotations

import numpy as np

#: seconds cut from the start and the end of each phase: the transient of the hand's new target
PHASE_TRIM_S = (0.2, 0.1)
#: the slow trend of the penetration and the torque: a least-squares quadratic through each sample's centred
#: window of this long (s; Savitzky-Golay, ``quadratic_trend_weights``), so a ramp or a bend of the slow motion
#: (the endpoint accelerating into a wall) is trend, not ripple; the ripple is what changes faster than about 6 Hz
#: (the trend's gain: 0.76 at 5 Hz, −0.21 at 12 Hz)
TREND_WINDOW_S = 0.2
#: torque ripple: the RMS above this frequency (Hz) of the commanded torque less its slow trend (the same
#: quadratic over TREND_WINDOW_S as the penetration's)
RIPPLE_CUTOFF_HZ = 20.0


def mode_switch_rate_hz(modes, duration_s: float) -> np.ndarray:
    """Mode switches per second per brake: r_i = #{k : m_k,i ≠ m_k−1,i} / D.

    ``modes`` (N, n) the brake modes of N consecutive commands, D the time they span (s). (n,) in 1/s.
    """
    m = np.asarray(modes)
    if m.ndim != 2 or len(m) < 2 or not duration_s > 0:
        return np.zeros(m.shape[-1] if m.ndim == 2 else 0)
    return np.count_nonzero(np.diff(m, axis=0) != 0, axis=0) / float(duration_s)


def torque_step_rms(torque_N_m) -> np.ndarray:
    """Torque ripple per tick: the RMS of the commanded torque's change per sample per brake,
    ρ_i = √( (1/(N−1)) Σ_k (τ_k,i − τ_k−1,i)² ) in N·m. ``torque_N_m`` (N, n). A constant or a slow ramp
    gives ≈ 0; a saw-tooth of amplitude A switched every m samples gives ≈ A/√m."""
    t = np.asarray(torque_N_m, dtype=float)
    if t.ndim != 2 or len(t) < 2:
        return np.zeros(t.shape[-1] if t.ndim == 2 else 0)
    return np.sqrt(np.mean(np.diff(t, axis=0) ** 2, axis=0))


def highpass_rms(x, rate_hz: float, cutoff_Hz: float = RIPPLE_CUTOFF_HZ) -> np.ndarray:
    """RMS of the part of ``x`` (N, ...) above ``cutoff_Hz``: by Parseval on its discrete Fourier transform
    X_j (N samples at ``rate_hz``), √( Σ_{f_j > f_c} w_j |X_j|² ) / N, w_j = 2 except at 0 and Nyquist (1).
    A sine of amplitude A above the cut-off gives A/√2; below it, 0."""
    x = np.asarray(x, dtype=float)
    n = len(x)
    if n < 2:
        return np.zeros(x.shape[1:])
    X = np.fft.rfft(x, axis=0)
    f = np.fft.rfftfreq(n, 1.0 / rate_hz)
    w = np.where((f == 0) | ((n % 2 == 0) & (np.arange(len(f)) == len(f) - 1)), 1.0, 2.0)
    keep = (f > cutoff_Hz) * w
    return np.sqrt(np.tensordot(keep, np.abs(X) ** 2, axes=(0, 0))) / n


def torque_spectrum(torque_N_m, rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """(f Hz, amplitude N·m (M, n)): the one-sided amplitude spectrum 2|X_j|/N of each column with its mean
    removed (the report's ripple figure draws it of the detrended torque, ``torque_ripple``'s signal)."""
    t = np.asarray(torque_N_m, dtype=float)
    n = len(t)
    X = np.fft.rfft(t - t.mean(axis=0), axis=0)
    return np.fft.rfftfreq(n, 1.0 / rate_hz), 2.0 * np.abs(X) / max(n, 1)


def quadratic_trend_weights(window_samples: int) -> np.ndarray:
    """The weights of the centre value of a least-squares quadratic through W = 2m + 1 equally spaced samples
    (Savitzky & Golay 1964): c_j = (3(3m² + 3m − 1) − 15 j²) / ((2m − 1)(2m + 1)(2m + 3)), j = −m..m. Σ c_j = 1
    and Σ j² c_j = 0, so a constant, a ramp and a parabola are their own trend. ``window_samples`` made odd.

    >>> (quadratic_trend_weights(5) * 35).round(9).tolist()
    [-3.0, 12.0, 17.0, 12.0, -3.0]
    """
    m = max(1, int(window_samples)) // 2
    j = np.arange(-m, m + 1, dtype=float)
    return (3.0 * (3 * m * m + 3 * m - 1) - 15.0 * j * j) / ((2 * m - 1) * (2 * m + 1) * (2 * m + 3))


def detrended(x, window_samples: int) -> np.ndarray:
    """x (N,) or (N, n) minus its slow trend, per column: r_k = x_k − Σ_j c_j x_k+j, the least-squares quadratic
    through the centred window of ``window_samples`` (odd; made odd) at k (``quadratic_trend_weights``), for the
    samples whose window lies inside x (N − W + 1 of them)."""
    x = np.asarray(x, dtype=float)
    w = max(1, int(window_samples)) | 1
    if len(x) < w:
        return np.zeros((0,) + x.shape[1:])
    if x.ndim == 2:
        return np.stack([detrended(x[:, j], w) for j in range(x.shape[1])], axis=1)
    trend = np.convolve(x, quadratic_trend_weights(w), mode="valid")  # symmetric weights: no reversal needed
    return x[w // 2: len(x) - w // 2] - trend


def torque_ripple(torque_N_m, rate_hz: float, window_samples: int, cutoff_Hz: float = RIPPLE_CUTOFF_HZ) -> np.ndarray:
    """Torque ripple per brake (N·m): the RMS above ``cutoff_Hz`` (``highpass_rms``) of the commanded torque
    less its slow trend (``detrended``, the penetration's). A torque that ramps over the phase has no ripple:
    without the trend removed, the DFT reads a ramp's start-to-end step as a saw-tooth of the phase's period
    (path_guidance's push: 118 mN·m of a straight line). ``torque_N_m`` (N, n); zeros when the phase
    is shorter than the window."""
    r = detrended(np.asarray(torque_N_m, dtype=float), window_samples)
    if len(r) < 2:
        return np.zeros(r.shape[1:])
    return highpass_rms(r, rate_hz, cutoff_Hz)


def phase_trend_samples(window_samples: int, phase_samples: int) -> int:
    """The trend window of a phase of ``phase_samples``: ``window_samples`` (TREND_WINDOW_S), at most half the
    phase (odd), so that a short phase (virtual_wall's press, 0.2 s; a corner's piece) keeps half its samples
    measured; at least 3."""
    return max(3, min(int(window_samples), int(phase_samples) // 2)) | 1


def penetration_ripple(penetration_m, window_samples: int) -> tuple[float, float]:
    """(peak to peak, std) in m of the penetration after removing its slow trend (``detrended``):
    max r − min r and √(mean (r − r̄)²). (0, 0) when the phase is shorter than the trend window."""
    r = detrended(penetration_m, window_samples)
    if len(r) == 0:
        return 0.0, 0.0
    return float(np.ptp(r)), float(np.std(r))


def phase_windows(events: dict | None, end_s: float, trim_s: tuple[float, float] = PHASE_TRIM_S) -> list[tuple[str, float, float]]:
    """(label, start s, end s) of each phase of the hand's script, trimmed, from the ``events`` columns
    (``phase`` events, their ``sim_time_s``); the last one ends at ``end_s``. Empty when none."""
    if events is None:
        return []
    marks = [(d, float(v.get("sim_time_s", np.nan))) for name, d, v in zip(events["name"], events["detail"], events["values"])
             if name == "phase"]
    marks = [(d, t) for d, t in marks if np.isfinite(t)]
    out = []
    for k, (label, t0) in enumerate(marks):
        t1 = marks[k + 1][1] if k + 1 < len(marks) else end_s
        a, b = t0 + trim_s[0], t1 - trim_s[1]
        if b > a:
            out.append((label, a, b))
    return out


def walls_in_contact(wc: dict, scene) -> list[tuple[str, ...]]:
    """The ids of the scene's walls in contact at each wall_contact sample's endpoint (``environment.contact``'s
    hits, sorted; () out of contact)."""
    from passive_haptics.environment import contact

    return [tuple(sorted(h.wall_id for h in contact(scene, x).hits)) if c else ()
            for c, x in zip(wc["in_contact"].tolist(), wc["endpoint_m"].tolist())]


def contact_pieces(label: str, a: float, b: float, t_s, walls, trim_s: tuple[float, float] = PHASE_TRIM_S
                   ) -> list[tuple[str, float, float]]:
    """The phase (``label``, ``a``, ``b``) cut where the walls in contact change from one set to another while in
    contact (a corner's second wall reached or left; making or losing contact does not cut): the endpoint's
    arrival at a wall steps the penetration's trend, as the hand's change of target does at a phase's start,
    so each piece is trimmed as a phase is (``trim_s`` after the change, before the next). ``t_s`` and ``walls``
    (``walls_in_contact``) per sample, in time order. The piece with the phase's first walls keeps ``label``,
    one with others is ``label (id+id)``; of two pieces of one label the longer is kept."""
    t = np.asarray(t_s, dtype=float)
    inside = np.nonzero((t >= a) & (t <= b))[0]
    cuts, first, current = [], (), None
    for k in inside.tolist():
        w = tuple(walls[k])
        if not w:
            continue  # out of contact: no cut
        if current is None:
            first = w
        elif w != current:
            cuts.append((float(t[k]), w))
        current = w
    spans = [(a, cuts[0][0] - trim_s[1] if cuts else b, first)]
    for i, (tc, w) in enumerate(cuts):
        spans.append((tc + trim_s[0], cuts[i + 1][0] - trim_s[1] if i + 1 < len(cuts) else b, w))
    out: dict[str, tuple[str, float, float]] = {}
    for start, end, w in spans:
        if end <= start:
            continue
        name = label if w == first else f"{label} ({'+'.join(w)})"
        if name not in out or end - start > out[name][2] - out[name][1]:
            out[name] = (name, start, end)
    return sorted(out.values(), key=lambda p: p[1])


def sample_times_s(source_stamp_ns, truth: dict | None, events: dict | None) -> np.ndarray:
    """Device time (s) of each state (by its stamp): the simulator's ``sim_time_s`` of that state (the truth
    with that source stamp, else the newest truth before it), or, without a truth, the stamp's seconds counted
    from the first phase event's (NaN when neither is there)."""
    src = np.asarray(source_stamp_ns, dtype=np.int64)
    if truth is not None and len(truth.get("sim_time_s", ())):
        by_src = dict(zip(truth["source_stamp_ns"].tolist(), truth["sim_time_s"].tolist()))
        order = np.argsort(truth["stamp_ns"], kind="stable")
        stamps, times = truth["stamp_ns"][order], truth["sim_time_s"][order]
        i = np.searchsorted(stamps, src, side="right") - 1
        near = np.where(i >= 0, times[np.maximum(i, 0)], np.nan)
        return np.array([by_src.get(s, n) for s, n in zip(src.tolist(), near.tolist())], dtype=float)
    if events is not None:
        for name, st, v in zip(events["name"], events["stamp_ns"].tolist(), events["values"]):
            if name == "phase" and "sim_time_s" in v:
                return (src - st) / 1e9 + float(v["sim_time_s"])
    return np.full(len(src), np.nan)


def truth_rows(source_stamp_ns, truth: dict) -> np.ndarray:
    """The device_truth row of each state (by its stamp): the truth with that source stamp (sim_device), else the
    newest truth published before it (the CAN emulator stamps its own); −1 when none."""
    by_src = {s: i for i, s in enumerate(truth["source_stamp_ns"].tolist())}
    order = np.argsort(truth["stamp_ns"], kind="stable")
    src = np.asarray(source_stamp_ns, dtype=np.int64)
    i = np.searchsorted(truth["stamp_ns"][order], src, side="right") - 1
    near = np.where(i >= 0, order[np.maximum(i, 0)], -1)
    return np.array([by_src.get(s, n) for s, n in zip(src.tolist(), near.tolist())], dtype=np.int64)


def true_penetration(wc: dict, truth: dict | None):
    """The penetration at the device's true endpoint, per wall_contact sample (m; NaN without its truth): the
    logged one (from the encoders' angles) moved by the true endpoint's offset along the contact's normal,
    p_true = p − n · (x_true − x), n the outward normal (first order in the offset, exact for a half-plane).
    What the hand feels, free of the encoder's quantisation (one count of θ₂ is 0.13 mm on virtual_wall)."""
    n = len(wc["penetration_m"])
    if truth is None or not len(truth.get("sim_time_s", ())) or "endpoint_m" not in truth or "endpoint_m" not in wc:
        return np.full(n, np.nan)
    idx = truth_rows(wc["source_stamp_ns"], truth)
    found = idx >= 0
    offset = truth["endpoint_m"][np.maximum(idx, 0)] - wc["endpoint_m"]
    p = wc["penetration_m"] - np.einsum("ij,ij->i", wc["normal"], offset)
    return np.where(found, p, np.nan)


def rendering_figures(data: dict, rate_hz: float | None = None, scene=None) -> dict:
    """The figures of every contact phase, by label: its window ``t_s``, ``mode_switches_hz`` (per brake),
    ``torque_step_rms_N_m`` and ``torque_ripple_rms_N_m`` (``torque_ripple``: detrended, above ``RIPPLE_CUTOFF_HZ``) per brake,
    ``penetration_ripple_p2p_m`` and ``penetration_ripple_std_m``, ``penetration_mean_m``. ``data``: the
    report's columns by topic; ``rate_hz`` the sample rate (None: from the samples' median spacing); ``scene``
    (``environment.Scene``, the run's walls) cuts a phase where the walls in contact change (``contact_pieces``;
    None: the phases whole)."""
    bc, wc = data.get("brake_command"), data.get("wall_contact")
    if bc is None or wc is None or not len(bc["stamp_ns"]) or not len(wc["penetration_m"]):
        return {}
    truth, events = data.get("device_truth"), data.get("events")
    t_cmd = sample_times_s(bc["source_stamp_ns"], truth, events)
    t_wc = sample_times_s(wc["source_stamp_ns"], truth, events)
    if not np.isfinite(t_cmd).any():
        return {}
    end = float(np.nanmax(t_cmd))
    if rate_hz is None:
        spacing = np.diff(t_cmd[np.isfinite(t_cmd)])
        spacing = spacing[spacing > 0]
        if not len(spacing):
            return {}
        rate_hz = 1.0 / float(np.median(spacing))
    w = int(round(TREND_WINDOW_S * rate_hz))
    p_true = true_penetration(wc, truth)
    walls = walls_in_contact(wc, scene) if scene is not None and len(scene.walls) > 1 else None
    windows = phase_windows(events, end)
    if walls is not None:
        windows = [p for label, a, b in windows for p in contact_pieces(label, a, b, t_wc, walls)]
    out = {}
    for label, a, b in windows:
        cmd = (t_cmd >= a) & (t_cmd <= b)
        sel = (t_wc >= a) & (t_wc <= b)
        if not cmd.any() or not sel.any() or wc["in_contact"][sel].mean() < 0.5:
            continue
        pen = wc["penetration_m"][sel & wc["in_contact"]]
        tau = bc["torque_N_m"][cmd]
        wp = phase_trend_samples(w, len(pen))
        p2p, std = penetration_ripple(pen, wp)
        true = p_true[sel & wc["in_contact"]]
        true_p2p, true_std = penetration_ripple(true, wp) if len(true) and np.isfinite(true).all() else (None, None)
        out[label] = {
            "t_s": [a, b],
            "mode_switches_hz": mode_switch_rate_hz(bc["mode"][cmd], b - a).tolist(),
            "torque_step_rms_N_m": torque_step_rms(tau).tolist(),
            "torque_ripple_rms_N_m": torque_ripple(tau, rate_hz, phase_trend_samples(w, len(tau))).tolist(),
            "penetration_ripple_p2p_m": p2p,
            "penetration_ripple_std_m": std,
            "penetration_ripple_true_p2p_m": true_p2p,
            "penetration_ripple_true_std_m": true_std,
            "penetration_mean_m": float(pen.mean()) if len(pen) else 0.0,
        }
    return out


def worst(figures: dict) -> dict:
    """The worst figure over contact phases and brakes (the flat keys of the report, the diff and the tables)."""
    if not figures:
        return {}
    return {
        "mode_switches_max_hz": max(max(f["mode_switches_hz"], default=0.0) for f in figures.values()),
        "torque_ripple_max_N_m": max(max(f["torque_ripple_rms_N_m"], default=0.0) for f in figures.values()),
        "penetration_ripple_p2p_max_m": max(f["penetration_ripple_p2p_m"] for f in figures.values()),
        "penetration_ripple_std_max_m": max(f["penetration_ripple_std_m"] for f in figures.values()),
        "penetration_ripple_true_p2p_max_m": max((f["penetration_ripple_true_p2p_m"] for f in figures.values()
                                                  if f.get("penetration_ripple_true_p2p_m") is not None), default=None),
    }
