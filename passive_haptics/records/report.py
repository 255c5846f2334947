"""The report of an experiment run: figures of merit from its MCAP log, and plots.

``run_summary(run_dir)`` reads ``log.mcap`` (and ``graph.json`` for the wall
geometry) and returns plain numbers; ``write_plots`` draws the endpoint path
against the walls, the penetration, desired vs displayed force, brake torques
and modes, and histograms of the loop period and the sensing-to-brake latency.
``phd report RUN_DIR`` prints and plots; the launcher calls it at exit when
the launch file says ``report = true``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections import Counter

import numpy as np

from passive_haptics.errors import PassiveHapticsError
from passive_haptics.records.mcaplog import LogFileError, LogReader
from passive_haptics.environment import contact
from passive_haptics.records.rendering import rendering_figures, worst
from passive_haptics.messages import REGISTRY, BrakeMode

TOPICS = ("joint_state", "wall_contact", "brake_command", "brake_drive", "brake_status", "device_truth",
          "planner_diagnostics", "events")
# the topics that make an experiment of a namespace: its device's states, the planner's commands
EXPERIMENT_TOPICS = ("joint_state", "brake_command")


# Beyond this no logged quantity is physical (N·m, rad/s, m, A, s): a product of two would overflow.
MAX_MAGNITUDE = 1e9


class ReportError(PassiveHapticsError):
    """A log the report cannot be computed from: ``path`` (the file), ``key`` (``topic.field``, '' for the
    whole file) and ``reason``."""

    def __init__(self, path: str, key: str, reason: str):
        super().__init__(path, key, reason)
        self.path, self.key, self.reason = path, key, reason

    def __str__(self) -> str:
        return f"{self.path}: {self.key}: {self.reason}" if self.key else f"{self.path}: {self.reason}"


def _check_columns(path: str, data: dict, types: dict) -> None:
    """What the figures assume of a log (``data``: columns by topic, ``types``: type names by topic):
    one joint count, physical magnitudes."""
    joints = None
    for topic, cols in data.items():
        mtype = REGISTRY.get(types.get(topic, ""))
        fields = mtype.fields if mtype is not None else ()
        for f in fields:
            col = cols.get(f.name)
            if f.length == "joints":
                if not isinstance(col, np.ndarray) or (col.ndim != 2 and len(col)):  # ragged: a list of rows
                    raise ReportError(path, f"{topic}.{f.name}", "the joint count changes within the log")
                if col.ndim == 2 and joints is None:
                    joints = (col.shape[1], f"{topic}.{f.name}")
                elif col.ndim == 2 and col.shape[1] != joints[0]:
                    raise ReportError(path, f"{topic}.{f.name}", f"{col.shape[1]} joints, but {joints[1]} has {joints[0]}")
            if isinstance(col, np.ndarray) and col.dtype == np.float64 and col.size:
                top = float(np.abs(col).max())
                if top > MAX_MAGNITUDE:
                    raise ReportError(path, f"{topic}.{f.name}", f"|value| up to {top:g}, beyond any physical value "
                                                                 f"(≤ {MAX_MAGNITUDE:g})")


def _percentiles(x_us: np.ndarray) -> dict:
    if len(x_us) == 0:
        return {"n": 0}
    p50, p99 = np.percentile(x_us, [50, 99])
    return {"n": int(len(x_us)), "p50_us": float(p50), "p99_us": float(p99), "max_us": float(x_us.max()),
            "mean_us": float(x_us.mean())}


def namespaces(topics) -> list[str]:
    """The namespaces holding an experiment (:data:`EXPERIMENT_TOPICS`): '' for the top one, ``left`` for
    ``left/joint_state`` (an experiment included with ``namespace = "left"``), sorted."""
    found = set()
    for t in topics:
        ns, _, name = t.rpartition("/")
        if name in EXPERIMENT_TOPICS:
            found.add(ns)
    return sorted(found)


def _in(namespace: str, name: str) -> str:
    return f"{namespace}/{name}" if namespace else name


def _relative(namespace: str, names: dict) -> dict:
    """The entries of ``names`` (keyed by topic or node name) inside ``namespace``, keyed by their own name."""
    if not namespace:
        return {k: v for k, v in names.items() if "/" not in k}
    return {k[len(namespace) + 1:]: v for k, v in names.items() if k.startswith(namespace + "/")
            and "/" not in k[len(namespace) + 1:]}


def log_namespaces(run_dir: str, log_name: str = "log.mcap") -> list[str]:
    """:func:`namespaces` of a run's log."""
    path = os.path.join(run_dir, log_name)
    try:
        return namespaces(LogReader(path).topics())
    except LogFileError as exc:
        raise ReportError(path, "", exc.reason) from None


def load_run(run_dir: str, log_name: str = "log.mcap", namespace: str = "") -> dict:
    """Columns of the report's topics (``LogReader.arrays``), the manifest and the reader's summary;
    ``namespace``: of the experiment included under it (its topics, nodes and counters, by their own names)."""
    path = os.path.join(run_dir, log_name)
    try:
        reader = LogReader(path)
        present = _relative(namespace, reader.topics())
        wanted = [t for t in TOPICS if t in present]
        try:
            columns = reader.columns([_in(namespace, t) for t in wanted])  # one scan of the log for every topic
        except OverflowError:  # numpy's int64 columns: a stamp or an integer ≥ 2⁶³; which topic, one at a time
            for t in wanted:
                try:
                    reader.arrays(_in(namespace, t))
                except OverflowError:
                    raise ReportError(path, _in(namespace, t), "an integer (a stamp, a sequence number) ≥ 2⁶³") from None
            raise
        data = {t: columns[_in(namespace, t)] for t in wanted if _in(namespace, t) in columns}
    except LogFileError as exc:
        raise ReportError(path, "", exc.reason) from None
    _check_columns(path, data, present)
    counters: dict = {}
    counters_at: dict = {}  # log time of each node's last heartbeat
    if "node_status" in reader.topics():  # each node's last heartbeat holds its final counters
        for _, t, msg in reader.messages(["node_status"]):
            counters[msg["node"]] = msg["counters"]
            counters_at[msg["node"]] = t
    manifest = None
    gj = os.path.join(run_dir, "graph.json")
    if os.path.isfile(gj):
        with open(gj) as fh:
            manifest = json.load(fh)
    log = reader.summary()
    log = dict(log, topics=_relative(namespace, log.get("topics", {})))
    return {"data": data, "manifest": manifest, "log": log, "path": path, "namespace": namespace,
            "node_counters": _relative(namespace, counters), "node_counters_at_ns": _relative(namespace, counters_at)}


def _node_params(manifest: dict | None, module_suffix: str, namespace: str = "") -> dict:
    for n in (manifest or {}).get("nodes", []):
        if (n.get("module") or "").endswith("." + module_suffix) and _relative(namespace, {n.get("name", ""): 1}):
            return n.get("params", {})
    return {}


def run_summary(run_dir: str, run: dict | None = None) -> dict:
    """Figures of merit of a run (SI units; times in µs where named so)."""
    run = run or load_run(run_dir)
    d = run["data"]
    js, wc, bc, bd = (d.get(t) for t in ("joint_state", "wall_contact", "brake_command", "brake_drive"))
    out: dict = {"run_dir": os.path.abspath(run_dir), "log": run["path"]}
    ns = run.get("namespace", "")
    if ns:
        out["namespace"] = ns
    m = run["manifest"] or {}
    out["name"], out["args"] = m.get("name"), m.get("args", {})
    clock = m.get("clock")  # the graph's clock (an included experiment's clock argument is not the top file's)
    out["clock"] = clock.get("clock") if isinstance(clock, dict) else out["args"].get("clock")
    # nodes that exited while the graph ran (the launcher's record, graph.json), and the launcher's own errors
    out["lost_nodes"] = [{k: n.get(k) for k in ("name", "exit_code", "at_s", "respawned", "required")} for n in m.get("lost_nodes", [])]
    out["launcher_errors"] = list(m.get("errors", []))
    if js is not None and len(js["stamp_ns"]):
        st = js["stamp_ns"]
        out["ticks"] = int(len(st))
        out["loop_period"] = _percentiles(np.diff(st) / 1e3)
        if len(st) > 2:
            out["loop_period"]["std_us"] = float(np.std(np.diff(st) / 1e3))
    truth = d.get("device_truth")
    if truth is not None and len(truth["sim_time_s"]):
        out["sim_time_s"] = float(truth["sim_time_s"][-1])
        power = truth["brake_torque_N_m"] * truth["qdot_rad_s"]
        out["brake_power_max_W"] = float(power.max())  # ≤ 0: brakes never add energy
        out["brake_power_max_W_per_brake"] = [float(x) for x in power.max(axis=0)]  # τ_β,i β̇_i, every brake
        dt = np.diff(truth["sim_time_s"], prepend=truth["sim_time_s"][0])
        out["brake_energy_dissipated_J"] = float(-(power.sum(axis=1) * dt).sum())
    if wc is not None and len(wc["penetration_m"]):
        pen = wc["penetration_m"]
        contact = wc["in_contact"]
        out["penetration_max_m"] = float(pen.max())
        out["contact_fraction"] = float(contact.mean())
        out["penetration_mean_in_contact_m"] = float(pen[contact].mean()) if contact.any() else 0.0
    if bc is not None and len(bc["stamp_ns"]):
        reasons = Counter(r for r in bc["release_reason"] if r)
        out["release_reasons"] = dict(reasons)
        rel = np.array([r == "locking_guard" for r in bc["release_reason"]])
        out["guard_activations"] = int(np.count_nonzero(rel[1:] & ~rel[:-1]) + (1 if len(rel) and rel[0] else 0))
        modes = bc["mode"]
        out["modes"] = {f"brake{j + 1}": {m.label: int(np.count_nonzero(modes[:, j] == m)) for m in BrakeMode}
                        for j in range(modes.shape[1])}
        if js is not None:
            index = {s: i for i, s in enumerate(js["stamp_ns"].tolist())}
            src = [index.get(s, -1) for s in bc["source_stamp_ns"].tolist()]
            found = np.array([i >= 0 for i in src])
            out["commands_traced_to_state"] = float(found.mean())
            delta = float(_node_params(m, "planner", ns).get("stick_velocity_rad_s", 0.0))
            qd = js["qdot_rad_s"][[i for i in src if i >= 0]]
            tau = bc["torque_N_m"][found]
            moving = np.abs(qd) >= delta
            p = np.where(moving, tau * qd, 0.0)
            out["command_power_max_W"] = float(p.max()) if p.size else 0.0  # outside the stick band
        if wc is not None:
            incontact = wc["in_contact"]
            disp = bc["displayable"][: len(incontact)]
            out["displayable_fraction_in_contact"] = float(disp[incontact[: len(disp)]].mean()) if incontact.any() else None
    if bd is not None and js is not None:
        states = set(js["stamp_ns"].tolist())
        keep = np.array([s in states for s in bd["source_stamp_ns"].tolist()], dtype=bool)
        out["sensing_to_brake"] = _percentiles((bd["stamp_ns"][keep] - bd["source_stamp_ns"][keep]) / 1e3)
    scene = _scene_of(_node_params(m, "wall"))
    if bc is not None and wc is not None and truth is not None and len(truth["sim_time_s"]) > 1:
        out.update(lock_metrics(bc, wc, truth, scene=scene))
    rendering = rendering_figures(d, scene=scene)
    if rendering:
        out["rendering"] = rendering
        out.update(worst(rendering))
    diag = d.get("planner_diagnostics")
    if diag is not None and len(diag["angle_error_rad"]):
        out["angle_error_mean_deg"] = float(np.degrees(diag["angle_error_rad"]).mean())
    out["seq_gaps"] = {t: info.get("seq_gaps", 0) for t, info in run["log"].get("topics", {}).items()}
    gaps = int(sum(out["seq_gaps"].get(t, 0) for t in ("joint_state", "wall_contact", "brake_command", "brake_drive")))
    unanswered = 0
    if js is not None and bd is not None and len(js["stamp_ns"]):
        answered = set(bd["source_stamp_ns"].tolist())
        last = max((s for s in js["stamp_ns"].tolist() if s in answered), default=None)
        # states after the last answered one were in flight when the graph stopped
        unanswered = sum(1 for s in js["stamp_ns"].tolist() if s not in answered and last is not None and s < last)
    # lost: gone in transport (seq gaps); superseded: a node acted on a newer sample of a burst (latest value)
    out["superseded_states"] = unanswered
    out["lost_control_messages"] = gaps
    log = run["log"]
    out["log_truncated"] = bool(log.get("truncated"))
    out["log_bytes_read"], out["log_file_size"] = log.get("bytes_read", 0), log.get("file_size", 0)
    counters = run.get("node_counters") or {}
    out["node_counters"] = counters
    out["lockstep_timeouts"] = int(sum(c.get("lockstep_timeouts", 0) for c in counters.values()))
    # a timer's deadlines missed by more than a period are skipped (graph/timer.py): a realtime device that
    # cannot keep its rate loses those ticks, its simulated time falling behind the wall clock
    out["timer_overruns"] = {n: int(c["timer_overruns"]) for n, c in counters.items() if c.get("timer_overruns")}
    releases = Counter({k[len("watchdog_"):]: v for c in counters.values() for k, v in c.items() if k.startswith("watchdog_")})
    bs = d.get("brake_status")
    if bs is not None and js is not None and len(js["log_time_ns"]) and len(bs["log_time_ns"]):
        # the device's end leaves the brake without states: that release is the end of the run, not a fault
        end = js["log_time_ns"][-1]
        at = run.get("node_counters_at_ns") or {}
        counted_until = max((at.get(node, 0) for node, c in counters.items() if any(k.startswith("watchdog_") for k in c)),
                            default=0)
        prev = None
        for w, t in zip(bs["watchdog"], bs["log_time_ns"].tolist()):
            # end <= t: a lockstep log puts what came after the last state at that state's time
            if w != "ok" and prev == "ok" and end <= t <= counted_until:  # only what the counters include
                releases[w] -= 1
            prev = w
    out["watchdog_releases"] = {k: v for k, v in releases.items() if v > 0}
    return out


def free_push_N(force_N, normals) -> float:
    """The hand force's push along a wall that the walls would let the endpoint follow: the largest |F · t_j|
    over the walls j in contact (t_j the tangent (−n_y, n_x) of wall j's outward normal n_j) whose direction of
    push, sgn(F · t_j) t_j, runs into no other wall in contact (d · n_k ≥ 0 for every k ≠ j). One wall: |F · t|.
    In a corner, a push along one wall into the other is a hold, not a lock (0).

    >>> free_push_N((2.0, 1.0), [(0.0, -1.0)])
    2.0
    >>> free_push_N((-2.0, 1.0), [(0.0, -1.0), (0.866, 0.5)])  # wall_corner's corner: either way runs into the other
    0.0
    """
    fx, fy = float(force_N[0]), float(force_N[1])
    best = 0.0
    for j, (nx, ny) in enumerate(normals):
        along = -ny * fx + nx * fy
        dx, dy = (-ny, nx) if along >= 0 else (ny, -nx)
        if all(dx * mx + dy * my >= -1e-9 for k, (mx, my) in enumerate(normals) if k != j):
            best = max(best, abs(along))
    return best


def _along(n, x, last) -> float:
    """|t · (x − last)|, t = (−n_y, n_x) the wall's tangent at outward normal n."""
    return abs(-n[1] * (x[0] - last[0]) + n[0] * (x[1] - last[1]))


def lock_metrics(bc: dict, wc: dict, truth: dict, min_push_N: float = 1.0, scene=None) -> dict:
    """Locking (Section 5): the longest stretch of samples with every brake stuck (in the device's truth, every
    brake coordinate at rest with its brake engaged; without it the commands' modes, all STICK), the endpoint in a
    wall and the hand pushing along it (≥ ``min_push_N``; with the ``scene``, along a wall in a direction no
    other wall in contact blocks, ``free_push_N``); and how far the endpoint slid along the wall:
    the length of its path in contact, Σ |t · Δx| over consecutive samples in contact (t the wall's tangent
    at the sample), so a corner or a curved wall counts the path, not a projection on one tangent; with the
    device's truth also ``slide_true_m``, the same path of the true endpoint (``endpoint_m`` of the truth): the
    logged endpoint, from the encoders' counts, steps back and forth by a count as a joint creeps, which the
    path adds up (virtual_wall: 103.4 mm logged, 86.7 mm true); None without it."""
    t_of = dict(zip(truth["source_stamp_ns"].tolist(), range(len(truth["sim_time_s"]))))
    truth_stamps = truth["stamp_ns"]

    def truth_index(src):
        # sim_device stamps its truth with the state's stamp; the CAN emulator's truth has its own stamps, so
        # the state's is the newest truth published before the state was
        i = t_of.get(src)
        if i is None:
            i = int(np.searchsorted(truth_stamps, src, side="right")) - 1
        return i if i >= 0 else None

    w_of = dict(zip(wc["source_stamp_ns"].tolist(), range(len(wc["penetration_m"]))))
    physical = "qdot_rad_s" in truth and "brake_capacity_N_m" in truth
    best = cur = 0.0
    period = float(np.median(np.diff(truth["sim_time_s"])))
    slide, last = 0.0, None  # last: the previous endpoint in contact
    true_xy = truth.get("endpoint_m")
    slide_true, last_true = (0.0 if true_xy is not None else None), None
    for k, src in enumerate(bc["source_stamp_ns"].tolist()):
        i, j = truth_index(src), w_of.get(src)
        if i is None or j is None:
            continue
        n = wc["normal"][j]
        f = truth["hand_force_N"][i]
        push = abs(-n[1] * f[0] + n[0] * f[1])
        if physical:  # the device's truth: every brake holds its joint (velocity exactly 0, the brake engaged)
            held = bool((truth["qdot_rad_s"][i] == 0.0).all() and (truth["brake_capacity_N_m"][i] > 0.0).all())
        else:
            held = bool((bc["mode"][k] == BrakeMode.STICK).all())
        locked = wc["in_contact"][j] and held and push >= min_push_N
        if locked and scene is not None:
            hits = contact(scene, wc["endpoint_m"][j]).hits
            locked = len(hits) < 2 or free_push_N(f, [h.normal for h in hits]) >= min_push_N
        cur = cur + period if locked else 0.0
        best = max(best, cur)
        if wc["in_contact"][j]:
            x = wc["endpoint_m"][j]
            if last is not None:
                slide += _along(n, x, last)
                if slide_true is not None:
                    slide_true += _along(n, true_xy[i], last_true)
            last = x
            last_true = None if true_xy is None else true_xy[i]
        else:
            last = None
    return {"longest_lock_s": best, "slide_m": float(slide),
            "slide_true_m": None if slide_true is None else float(slide_true)}


def format_summary(s: dict) -> str:
    def us(k):
        v = s.get(k) or {}
        return f"p50 {v['p50_us']:.0f} µs, p99 {v['p99_us']:.0f} µs, max {v['max_us']:.0f} µs (n = {v['n']})" if v.get("n") else "–"

    lines = [f"run {s.get('name')}" + (f" (namespace {s['namespace']})" if s.get("namespace") else "")
             + f": {s['run_dir']}"]
    if s.get("log_truncated"):
        lines.append(f"  log                TRUNCATED (no footer: the logger was killed or the file cut); read up to "
                     f"byte {s.get('log_bytes_read', 0)} of {s.get('log_file_size', 0)}: the figures below cover only "
                     f"that. 'phd log repair' rewrites it complete")
    if "sim_time_s" in s:
        lines.append(f"  simulated time     {s['sim_time_s']:.3f} s, {s.get('ticks', 0)} samples")
    if "penetration_max_m" in s:
        lines.append(f"  penetration        max {s['penetration_max_m'] * 1e3:.2f} mm, mean in contact "
                     f"{s['penetration_mean_in_contact_m'] * 1e3:.2f} mm, in contact {s['contact_fraction'] * 100:.0f} % of samples")
    if "brake_power_max_W" in s:
        per = s.get("brake_power_max_W_per_brake") or []
        lines.append(f"  brake power        max {s['brake_power_max_W'] + 0.0:.3g} W (≤ 0: brakes only dissipate"
                     + (": " + ", ".join(f"brake {i + 1} {w + 0.0:.3g} W" for i, w in enumerate(per)) if len(per) > 1 else "")
                     + f"), dissipated {s['brake_energy_dissipated_J']:.3g} J")
    if s.get("displayable_fraction_in_contact") is not None:
        lines.append(f"  displayable        {s['displayable_fraction_in_contact'] * 100:.0f} % of contact samples; "
                     f"mean angle error {s.get('angle_error_mean_deg', float('nan')):.1f}°")
    if "modes" in s:
        lines.append("  brake modes        " + "; ".join(f"{b}: " + ", ".join(f"{k} {v}" for k, v in m.items() if v)
                                                     for b, m in s["modes"].items()))
    if s.get("release_reasons"):
        lines.append("  released           " + ", ".join(f"{k} ×{v}" for k, v in s["release_reasons"].items())
                     + f"; guard activations {s.get('guard_activations', 0)}")
    if "longest_lock_s" in s:
        lines.append(f"  locking            longest lock {s['longest_lock_s']:.3f} s (every brake stuck in a wall while the "
                     f"hand pushes along it); slid {s['slide_m'] * 1e3:.1f} mm along the wall")
    for label, f in (s.get("rendering") or {}).items():
        lines.append(f"  rendering {label:<8} {f['t_s'][0]:.1f}-{f['t_s'][1]:.1f} s: mode switches "
                     + ", ".join(f"{x:.0f}" for x in f["mode_switches_hz"]) + " /s; torque ripple (> 20 Hz) "
                     + ", ".join(f"{x * 1e3:.1f}" for x in f["torque_ripple_rms_N_m"]) + " mN·m rms; penetration ripple "
                     f"{f['penetration_ripple_p2p_m'] * 1e3:.3f} mm p-p, {f['penetration_ripple_std_m'] * 1e3:.3f} mm std")
    lines.append(f"  loop period        {us('loop_period')}")
    lines.append(f"  sensing → brake    {us('sensing_to_brake')}")
    if s.get("watchdog_releases"):
        lines.append("  watchdog           " + ", ".join(f"{k.replace('_', ' ')} ×{v}" for k, v in s["watchdog_releases"].items())
                     + " (brakes released)")
    lockstep = "lockstep" in (s.get("clock"), (s.get("args") or {}).get("clock"))
    if s.get("timer_overruns") and not lockstep:
        lines.append("  timer overruns     " + ", ".join(f"{n} ×{k}" for n, k in sorted(s["timer_overruns"].items()))
                     + " (ticks skipped: the node could not keep its rate; a device's simulated time fell that many "
                       "periods behind the wall clock)")
    if lockstep:
        lines.append(f"  lockstep           {s.get('lockstep_timeouts', 0)} timeouts"
                     + (" (the device moved on without a command: not reproducible)" if s.get("lockstep_timeouts") else ""))
    for n in s.get("lost_nodes", []):
        lines.append(f"  lost node          {n['name']}: exit code {n['exit_code']} at {n['at_s']:.2f} s after launch"
                     + (" (required: the run stopped)" if n.get("required") else
                        " (respawned)" if n["respawned"] else " (the graph went on without it)"))
    for e in s.get("launcher_errors", []):
        lines.append(f"  launcher error     {e}")
    lines.append(f"  lost messages      {s['lost_control_messages']} on control topics (seq gaps); "
                 f"{s.get('superseded_states', 0)} states superseded by a newer sample; "
                 f"commands traced to their state {s.get('commands_traced_to_state', 0) * 100:.1f} %")
    return "\n".join(lines)


def write_plots(run_dir: str, run: dict | None = None) -> list[str]:
    """report_path.png, report_forces.png, report_timing.png in ``run_dir``; returns their paths
    (drawn by ``passive_haptics.plots.report_figures``)."""
    from passive_haptics.plots import report_figures

    run = run or load_run(run_dir)
    return report_figures(run_dir, run["data"], _scene_of(_node_params(run["manifest"], "wall", run.get("namespace", ""))))


def _scene_of(wall: dict):
    """The wall node's scene: its ``walls`` or its ``scene_file`` (None when neither can be read)."""
    from passive_haptics.environment import SceneError, scene_from_dict, scene_from_toml_file

    try:
        if wall.get("scene_file"):
            return scene_from_toml_file(wall["scene_file"])
        return scene_from_dict({"walls": wall.get("walls", [])})
    except (OSError, SceneError):
        return None


def report_dir(run_dir: str, namespace: str) -> str:
    """Where the report of ``namespace`` goes: the run directory, or its sub-directory ``namespace``."""
    return os.path.join(run_dir, namespace) if namespace else run_dir


# what the background process runs: the figures only (report.json is the parent's, already written)
_DRAW_PLOTS = "import sys; from passive_haptics.records.report import draw_plots; draw_plots(sys.argv[1], sys.argv[2])"
PLOTS_LOG = os.path.join("logs", "report_plots.log")


def draw_plots(run_dir: str, namespace: str = "") -> list[str]:
    """The figures of one experiment of the log, drawn into :func:`report_dir`."""
    return write_plots(report_dir(run_dir, namespace), load_run(run_dir, namespace=namespace))


def plots_in_background(run_dir: str, summary: dict, namespace: str = "") -> tuple[subprocess.Popen, list[str]]:
    """Start a process of its own that draws the report's figures into :func:`report_dir` (its output in
    ``logs/report_plots.log``): (the process, the files it writes). It outlives its caller, in a session of its
    own; each file appears whole (``plots._save``) once drawn."""
    from passive_haptics.plots import report_figure_files

    os.makedirs(os.path.join(run_dir, "logs"), exist_ok=True)
    name = PLOTS_LOG if not namespace else os.path.join("logs", f"report_plots_{namespace.replace('/', '_')}.log")
    with open(os.path.join(run_dir, name), "wb") as log:
        proc = subprocess.Popen([sys.executable, "-c", _DRAW_PLOTS, run_dir, namespace], stdin=subprocess.DEVNULL,
                                stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    return proc, report_figure_files(report_dir(run_dir, namespace), summary)


def report(run_dir: str, plots: bool | str = True, namespace: str | None = None) -> tuple[dict, list[str]]:
    """The report of one experiment: ``namespace`` (None: the log's one experiment, a ReportError if it has
    several or none), its report.json and figures in :func:`report_dir`: ``plots`` True drawn here before it
    returns, ``"background"`` drawn by a process of their own after report.json is written
    (``plots_in_background``; the files are listed at once), False none. Returns (the summary, the figure files)."""
    if namespace is None:
        found = log_namespaces(run_dir)
        if len(found) != 1:
            raise _not_one(run_dir, found)
        namespace = found[0]
    run = load_run(run_dir, namespace=namespace)
    summary = run_summary(run_dir, run)
    out = report_dir(run_dir, namespace)
    os.makedirs(out, exist_ok=True)
    with open(os.path.join(out, "report.json"), "w") as fh:
        json.dump(summary, fh, indent=1)
    if plots == "background":
        return summary, plots_in_background(run_dir, summary, namespace)[1]
    return summary, write_plots(out, run) if plots else []


def reports(run_dir: str, plots: bool | str = True) -> list[tuple[dict, list[str]]]:
    """:func:`report` of every experiment of the log, one per namespace (a ReportError if it has none)."""
    found = log_namespaces(run_dir)
    if not found:
        raise _not_one(run_dir, found)
    return [report(run_dir, plots, ns) for ns in found]


def _not_one(run_dir: str, found: list[str]) -> ReportError:
    path = os.path.join(run_dir, "log.mcap")
    if not found:
        return ReportError(path, "", "no experiment in it: no " + " or ".join(EXPERIMENT_TOPICS)
                           + " topic, at the top or under a namespace")
    return ReportError(path, "", f"{len(found)} experiments in it, under the namespaces "
                       + ", ".join(ns or "(top)" for ns in found) + ": report each (phd report RUN_DIR reports them all)")
