"""Every figure ``phd`` draws: the mechanism analyses, ``phd log plot`` and the run report.

matplotlib is imported inside the functions (Agg backend, no display): importing this
module costs nothing. Each function writes one PNG (or the format of the file name where
said) at 110 dpi and closes its figure; errors writing the file (``OSError``, matplotlib's
``ValueError``) propagate to the caller, which names the option.

- ``fme_figure``: Fig. 4 (allowed brake torques) and Fig. 5 (FME, passive FME, reference
  forces, desired force), or the reference forces vs the CVT ratio (Fig. 11).
- ``guide_figure``: Figs. 7-9, the wall, the SDOF lines, the endpoint path, penetration and modes.
- ``workspace_figure``: a design index over the workspace (Section 6).
- ``log_series_figure``: fields of logged topics over time.
- ``report_figures``: report_path.png, report_forces.png, report_timing.png of a run.
"""

from __future__ import annotations

import math
import os

import numpy as np

from passive_haptics import mechanism as mech
from passive_haptics.mechanism.analysis import FmeAnalysis, GuidanceAnalysis, WorkspaceMap


def vector_text(v, digits=4) -> str:
    """``[0.7071, 1.707]``: a vector in ``digits`` significant digits, rounding noise shown as 0."""
    arr = np.atleast_1d(np.asarray(v, dtype=float))
    # Rounding noise (1e-16 beside 1) reads as a real component; show it as 0.
    arr = np.where(np.abs(arr) < 1e-12 * max(1.0, float(np.abs(arr).max(initial=0.0))), 0.0, arr)
    return "[" + ", ".join(f"{x:.{digits}g}" for x in arr) + "]"


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _figure(ncols: int = 1, size=(6.0, 5.5)):
    plt = _pyplot()
    fig, axes = plt.subplots(1, ncols, figsize=(size[0] * ncols, size[1]), squeeze=False)
    return plt, fig, axes[0]


def _save(plt, fig, path: str, format: str | None = "png") -> None:
    """tight_layout, write at 110 dpi, close; ``format`` None: from the file name. Written to a temporary name
    and renamed: a figure file that exists is whole (the report's figures may be drawn in the background)."""
    fig.tight_layout()
    part = f"{path}.part"
    try:
        fig.savefig(part, dpi=110, format=format or os.path.splitext(path)[1][1:] or "png")
        os.replace(part, path)
    finally:
        plt.close(fig)
        if os.path.exists(part):
            os.unlink(part)


def _arc_runs(ok: np.ndarray) -> list[np.ndarray]:
    """Index runs of True in a circular boolean array."""
    if ok.all():
        return [np.arange(ok.size + 1) % ok.size]
    start = int(np.argmin(ok))
    rolled = np.roll(ok, -start)
    runs, cur = [], []
    for i, flag in enumerate(rolled):
        if flag:
            cur.append((i + start) % ok.size)
        elif cur:
            runs.append(np.array(cur))
            cur = []
    if cur:
        runs.append(np.array(cur))
    return runs


def _ellipse(J, phis):
    u = np.stack([np.cos(phis), np.sin(phis)], -1)
    r = 1.0 / np.sqrt(np.einsum("ki,ij,kj->k", u, J @ J.T, u))
    return u * r[:, None]


REGION_PATTERNS = ((1, 1), (-1, 1), (-1, -1), (1, -1))  # the paper's regions 1-4
REGION_COLOURS = ("#9ecae1", "#fdd0a2", "#c7e9c0", "#dadaeb")


def fme_figure(a: FmeAnalysis, path: str, q_shown, angle_unit: str, sweep=None) -> None:
    """Fig. 4 (allowed brake torques) and Fig. 5 (FME, passive FME, reference forces, desired force);
    with ``sweep`` (``analysis.cvt_sweep`` rows) the reference forces vs the CVT ratio (Fig. 11).
    ``q_shown``, ``angle_unit``: the joint angles for the title, in the unit the user gave."""
    J = np.asarray(a.jacobian_m_rad, dtype=float)
    have_qdot = a.passive_fme is not None
    two = J.shape[-1] == 2
    plt, fig, axes = _figure(2 if (two and not sweep) else 1)
    phis = np.linspace(0, 2 * np.pi, 721)[:-1]
    pts = _ellipse(J, phis)
    refs = a.reference_forces
    if sweep:
        ax = axes[0]
        cmap = plt.get_cmap("viridis")
        for j, row in enumerate(sweep):
            colour = cmap(j / max(1, len(sweep) - 1))
            e = _ellipse(row.jacobian_m_rad, phis)
            ax.plot(*np.vstack([e, e[:1]]).T, color=colour, lw=0.8, alpha=0.5)
            for r in row.reference_forces:
                f = np.asarray(r.force_N)
                ax.annotate("", xy=f, xytext=(0, 0), arrowprops=dict(arrowstyle="->", color=colour, lw=1.4))
                ax.text(*(f * 1.06), r.label, color=colour, fontsize=8, ha="center", va="center")
            ax.plot([], [], color=colour, label=f"k = {row.ratio:g}")
        ax.set_title("Reference forces of the Eq. 10 arm vs CVT ratio k (Fig. 11)\n"
                     "A, C (brake θ1 released) turn with k; B, D keep their direction")
        ax.legend(loc="best", fontsize=8)
        _force_axes(ax)
        _save(plt, fig, path)
        return
    ax_f = axes[-1]
    ax_f.plot(*np.vstack([pts, pts[:1]]).T, color="0.3", lw=1.2, label="FME (Eq. 6)")
    if have_qdot:
        pattern = np.asarray(a.passive_fme.pattern, dtype=float)
        ok = mech.is_displayable(J, pattern, np.stack([np.cos(phis), np.sin(phis)], -1))
        for run in _arc_runs(ok):
            poly = np.vstack([[0, 0], pts[run], [0, 0]])
            ax_f.fill(*poly.T, color="#fdae6b", alpha=0.7, lw=0)
        ax_f.fill([], [], color="#fdae6b", alpha=0.7, label=f"passive FME, pattern {list(map(int, pattern))}")
        v = np.asarray(a.passive_fme.endpoint_velocity_m_s, dtype=float)
        if np.hypot(*v) > 0:
            vv = v / np.hypot(*v) * 0.5 * float(np.max(np.abs(pts)))
            ax_f.annotate("", xy=vv, xytext=(0, 0), arrowprops=dict(arrowstyle="-|>", color="tab:green", lw=2))
            ax_f.text(*(vv * 1.12), "v", color="tab:green", fontsize=11, ha="center")
    elif two:
        for k, pat in enumerate(REGION_PATTERNS):
            ok = mech.is_displayable(J, np.array(pat, float), np.stack([np.cos(phis), np.sin(phis)], -1))
            for run in _arc_runs(ok):
                ax_f.fill(*np.vstack([[0, 0], pts[run], [0, 0]]).T, color=REGION_COLOURS[k], alpha=0.55, lw=0)
                mid = pts[run[len(run) // 2]] * 0.55
                ax_f.text(*mid, str(k + 1), fontsize=12, ha="center", va="center", weight="bold")
    for r in refs:
        f = np.asarray(r.force_N)
        ax_f.annotate("", xy=f, xytext=(0, 0), arrowprops=dict(arrowstyle="->", color="k", lw=1.3))
        ax_f.text(*(f * 1.1), r.label, fontsize=11, ha="center", va="center")
    if a.desired is not None:
        d = a.desired
        F = np.asarray(d.force_N, dtype=float)
        ax_f.annotate("", xy=F, xytext=(0, 0), arrowprops=dict(arrowstyle="-|>", color="tab:red", lw=2))
        ax_f.plot([], [], color="tab:red", lw=2, label=f"F_Cd ({'displayable' if d.displayable else 'not displayable'})")
        styles = {"nearest_reference": ("tab:purple", "--"), "projection": ("tab:blue", ":")}
        for name, s in d.strategies.items():
            f = np.asarray(s.force_N, dtype=float)
            if not d.displayable and np.hypot(*f) > 0:
                col, ls = styles[name]
                ax_f.plot([0, f[0]], [0, f[1]], color=col, ls=ls, lw=2.2, marker="o", markevery=[1], ms=7,
                          label=f"{name}: {math.degrees(s.angle_error_rad):.0f}° off, |F| {np.hypot(*f):.2f} N")
    title = "Passive FME (Fig. 5)" if have_qdot else ("FME and passive FMEs of regions 1-4 (Fig. 5(a))" if two else "FME and reference forces")
    ax_f.set_title(f"{title}\nq = {vector_text(q_shown, 3)} {angle_unit}")
    _force_axes(ax_f)
    ax_f.legend(loc="lower left", fontsize=8)
    if two:
        _plot_torque_plane(axes[0], a)
    _save(plt, fig, path)


def _force_axes(ax) -> None:
    ax.axhline(0, color="0.8", lw=0.6)
    ax.axvline(0, color="0.8", lw=0.6)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("F_x (N)")
    ax.set_ylabel("F_y (N)")


def _plot_torque_plane(ax, a: FmeAnalysis) -> None:
    """Fig. 4: brake torques allowed by the passive constraint, inside ‖τ‖ ≤ 1."""
    have_qdot = a.passive_fme is not None
    phis = np.linspace(0, 2 * np.pi, 721)[:-1]
    circle = np.stack([np.cos(phis), np.sin(phis)], -1)
    ax.plot(*np.vstack([circle, circle[:1]]).T, color="0.3", lw=1.2)
    patterns = [np.asarray(a.passive_fme.pattern, float)] if have_qdot else [np.array(p, float) for p in REGION_PATTERNS]
    for k, pat in enumerate(patterns):
        ok = np.all(pat * circle <= 1e-12, axis=-1)
        colour = "#fdae6b" if have_qdot else REGION_COLOURS[k]
        for run in _arc_runs(ok):
            ax.fill(*np.vstack([[0, 0], circle[run], [0, 0]]).T, color=colour, alpha=0.6, lw=0)
            if not have_qdot:
                ax.text(*(circle[run[len(run) // 2]] * 0.55), str(k + 1), fontsize=12, ha="center", weight="bold")
    for r in a.reference_forces:
        t = np.asarray(r.torque_N_m)
        ax.plot(*t, "ko")
        ax.text(*(t * 1.15), r.label, fontsize=11, ha="center", va="center")
    if a.desired is not None:
        t = np.asarray(a.desired.desired_torque_N_m, float)
        if np.hypot(*t) > 0:
            t = t / max(1.0, np.hypot(*t))
            ax.annotate("", xy=t, xytext=(0, 0), arrowprops=dict(arrowstyle="-|>", color="tab:red", lw=2))
            ax.text(*(t * 1.12), "τ_Cd", color="tab:red")
    ax.axhline(0, color="0.8", lw=0.6)
    ax.axvline(0, color="0.8", lw=0.6)
    ax.set_aspect("equal")
    ax.set_xlim(-1.35, 1.35)
    ax.set_ylim(-1.35, 1.35)
    ax.set_xlabel("τ_C1 (N·m)")
    ax.set_ylabel("τ_C2 (N·m)")
    ax.set_title("Allowed brake torques, ‖τ‖ ≤ 1 (Fig. 4)" + (
        f"\npattern {list(map(int, a.passive_fme.pattern))}" if have_qdot else "\nregions 1-4 of joint-velocity signs"))


def _sdof_path(links, transmission, theta, i: int, span: float = math.pi) -> np.ndarray:
    """SDOF_i (Fig. 8): the endpoint path with every brake coordinate but β_i held."""
    beta = mech.brake_coordinates(theta, transmission)
    s = np.linspace(-span, span, 361)
    b = np.repeat(beta[None, :], s.size, 0)
    b[:, i] += s
    return mech.forward_kinematics(links, mech.joint_angles(b, transmission))


def guide_figure(a: GuidanceAnalysis, path: str, verdict_word: str) -> None:
    """Figs. 7-9: the wall, the arm, the SDOF lines with t_i and n_i, the endpoint path; penetration and
    brake modes per step. ``verdict_word``: the Fig. 9 verdict as the title names it (possible, ...)."""
    plt, fig, axes = _figure(2, size=(6.0, 5.5))
    ax = axes[0]
    run, sdof, theta, links, transmission, dt = a.run, a.verdict, a.theta_rad, a.links_m, a.transmission, a.dt_s
    n = links.size
    locked_time = run.locked_step * dt if run.locked else None
    point = np.asarray(a.wall_point_m, float)
    normal = np.asarray(a.wall_normal, float)
    reach = float(links.sum())
    along = np.array([-normal[1], normal[0]])
    w = np.array([point - along * 2 * reach, point + along * 2 * reach])
    inside = np.array([w[0], w[1], w[1] - normal * 3 * reach, w[0] - normal * 3 * reach])
    ax.fill(*inside.T, color="0.85", label="wall W (inside)")
    ax.plot(*w.T, color="k", lw=1.5)
    ax.annotate("", xy=point + normal * 0.25 * reach, xytext=point,
                arrowprops=dict(arrowstyle="-|>", color="tab:red", lw=2))
    ax.text(*(point + normal * 0.3 * reach), "n_s", color="tab:red")
    colours = ("tab:blue", "tab:orange", "tab:green", "tab:purple")
    p0 = run.endpoint[0]
    for i in range(n):
        c = colours[i % 4]
        ax.plot(*_sdof_path(links, transmission, theta, i).T, color=c, lw=1, ls="--", label=f"SDOF{i + 1} (brake {i + 1} free)")
        t = np.asarray(sdof.signed_tangents[i], float)
        t = t if np.hypot(*t) > 0 else np.asarray(sdof.tangents[i], float)
        ax.annotate("", xy=p0 + t * 0.3 * reach, xytext=p0, arrowprops=dict(arrowstyle="-|>", color=c, lw=2))
        ax.text(*(p0 + t * 0.36 * reach), f"{'−' if sdof.signs[i] < 0 else ''}t{i + 1}", color=c)
        nrm = np.asarray(sdof.normals[i], float)
        ax.annotate("", xy=p0 + nrm * 0.15 * reach, xytext=p0, arrowprops=dict(arrowstyle="->", color=c, lw=1))
        ax.text(*(p0 + nrm * 0.2 * reach), f"n{i + 1}", color=c, fontsize=8)
    arm0 = mech.joint_positions(links, theta)
    arm1 = mech.joint_positions(links, mech.joint_angles(run.beta[-1] + run.velocity[-1] * dt, transmission))
    ax.plot(*arm0.T, "o-", color="0.2", lw=3, ms=5, label="arm at start")
    ax.plot(*arm1.T, "o-", color="0.6", lw=2, ms=4, label="arm at end")
    ax.plot(*run.endpoint.T, color="tab:red", lw=2, label="endpoint path")
    verdict = f"guidance {verdict_word}"
    state = f"LOCKED at t = {locked_time:.3f} s" if run.locked else "no locking"
    ax.set_title(f"Path guidance on a virtual wall (Figs. 7-9)\n{state}; Fig. 9: {verdict}")
    ax.set_aspect("equal")
    ax.set_xlim(-1.1 * reach, 1.1 * reach)
    ax.set_ylim(-1.1 * reach, 1.1 * reach)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(loc="lower left", fontsize=7)
    ax2 = axes[1]
    t = np.arange(run.penetration.size) * dt
    ax2.plot(t, run.penetration * 1000, color="tab:red", label="penetration (mm)")
    ax2.set_xlabel("t (s)")
    ax2.set_ylabel("penetration (mm)")
    ax3 = ax2.twinx()
    for i in range(n):
        ax3.step(t, run.modes[:, i] + 0.08 * i, where="post", color=colours[i % 4], lw=1, label=f"mode brake {i + 1}")
    ax3.set_yticks(list(mech.MODE_NAMES), [mech.MODE_NAMES[k] for k in mech.MODE_NAMES])
    if run.locked:
        ax2.axvline(locked_time, color="k", ls=":", label="locked")
    ax2.set_title("Penetration and brake modes per step")
    h1, l1 = ax2.get_legend_handles_labels()
    h2, l2 = ax3.get_legend_handles_labels()
    ax2.legend(h1 + h2, l1 + l2, loc="center right", fontsize=8)
    _save(plt, fig, path)


def workspace_figure(links, w: WorkspaceMap, values_shown, unit: str, design: str, path: str) -> None:
    """Heat map of a design index over the reachable workspace (Section 6); ``values_shown`` are
    ``w.values`` in the unit named by ``unit`` (degrees for worst_angle unless --rad)."""
    links = np.asarray(links, dtype=float)
    index = w.index
    plt, fig, axes = _figure(1, size=(6.4, 5.5))
    ax = axes[0]
    mesh = ax.pcolormesh(w.x_m, w.y_m, np.ma.masked_invalid(values_shown), shading="nearest", cmap="viridis")
    fig.colorbar(mesh, ax=ax, label=f"{index} ({unit})")
    phis = np.linspace(0, 2 * np.pi, 361)
    reach = links.sum()
    inner = max(0.0, links.max() - (links.sum() - links.max()))
    for r in (reach, inner):
        if r > 0:
            ax.plot(r * np.cos(phis), r * np.sin(phis), color="0.4", lw=0.8)
    ax.plot(0, 0, "k+", ms=10)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"{index} over the workspace\n{design}, links {vector_text(links, 3)} m")
    _save(plt, fig, path)


REPORT_FIGURES = ("report_path.png", "report_forces.png", "report_timing.png")
RIPPLE_FIGURE = "report_ripple.png"


def report_figure_files(run_dir: str, summary: dict) -> list[str]:
    """The files ``report_figures`` writes for a run whose report is ``summary`` (``records.report.run_summary``):
    the ripple figure when the run has a contact phase."""
    return [os.path.join(run_dir, f) for f in REPORT_FIGURES + ((RIPPLE_FIGURE,) if summary.get("rendering") else ())]


def report_figures(run_dir: str, data: dict, walls) -> list[str]:
    """report_path.png, report_forces.png, report_timing.png (and report_ripple.png, ``ripple_figure``) in
    ``run_dir``; returns their paths.

    ``data``: columns per topic (``records.report.load_run``); ``walls``: the wall node's scene
    (a ``Scene``, or a ``walls`` list of wall tables; drawn on the path), or None / [].
    """
    from passive_haptics.environment import scene_from_dict, wall_outline
    from passive_haptics.messages import MODE_NAMES

    plt = _pyplot()
    d = data
    js, wc, bc, bd = (d.get(t) for t in ("joint_state", "wall_contact", "brake_command", "brake_drive"))
    truth, diag, events = d.get("device_truth"), d.get("planner_diagnostics"), d.get("events")
    t0 = int(js["stamp_ns"][0]) if js is not None and len(js["stamp_ns"]) else 0
    sim = truth is not None and len(truth["sim_time_s"]) > 1

    def t(cols):
        """Simulated time when the device reports it (a lockstep run is not wall-clock paced), else stamps."""
        if sim:
            return np.interp(cols["stamp_ns"], truth["source_stamp_ns"], truth["sim_time_s"])
        return (cols["stamp_ns"] - t0) / 1e9

    paths = []

    def phases(ax):
        if events is None:
            return
        for ts, name, detail in zip(t(events), events["name"], events["detail"]):
            if name == "phase":
                ax.axvline(ts, color="0.7", lw=0.8, ls=":")
                ax.text(ts, ax.get_ylim()[1], f" {detail}", rotation=90, va="top", ha="left", fontsize=7, color="0.4")

    scene = walls if hasattr(walls, "walls") else scene_from_dict({"walls": walls or []})
    # 1. path and penetration
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 5))
    if wc is not None and len(wc["endpoint_m"]):
        xy = wc["endpoint_m"]
        pad = 0.05
        extent = (xy[:, 0].min() - pad, xy[:, 0].max() + pad, xy[:, 1].min() - pad, xy[:, 1].max() + pad)
        for w in scene.walls:
            pts = wall_outline(w, extent)
            ax1.plot(pts[:, 0], pts[:, 1], "k-", lw=2)
            ax1.text(pts[0, 0], pts[0, 1], f" {w.id}", fontsize=8)
        if truth is not None:
            ax1.plot(truth["hand_target_m"][:, 0], truth["hand_target_m"][:, 1], color="tab:orange", lw=1, ls="--", label="hand target")
        contact = wc["in_contact"]
        ax1.plot(xy[:, 0], xy[:, 1], color="tab:blue", lw=1, label="endpoint")
        ax1.plot(xy[contact, 0], xy[contact, 1], ".", color="tab:red", ms=2, label="in contact")
        ax1.set_xlim(extent[0], extent[1])
        ax1.set_ylim(extent[2], extent[3])
        ax1.set_aspect("equal")
        ax1.set_xlabel("x (m)")
        ax1.set_ylabel("y (m)")
        ax1.legend(fontsize=8)
        ax1.set_title("endpoint path and walls")
        ax2.plot(t(wc), wc["penetration_m"] * 1e3, color="tab:red")
        ax2.set_xlabel("simulated time (s)" if sim else "t (s)")
        ax2.set_ylabel("penetration Δx (mm)")
        ax2.set_title("penetration")
        phases(ax2)
    paths.append(os.path.join(run_dir, REPORT_FIGURES[0]))
    _save(plt, fig, paths[-1], format=None)

    # 2. forces, torques, modes
    fig, axes = plt.subplots(3, 1, figsize=(11, 9), sharex=True)
    if diag is not None and len(diag["stamp_ns"]):
        td = t(diag)
        for k, c in ((0, "tab:blue"), (1, "tab:green")):
            axes[0].plot(td, diag["force_desired_N"][:, k], color=c, lw=1.2, label=f"desired F_{'xy'[k]}")
            axes[0].plot(td, diag["force_displayed_N"][:, k], color=c, lw=1, ls="--", label=f"displayed F_{'xy'[k]}")
        axes[0].set_ylabel("force (N)")
        axes[0].legend(fontsize=8, ncol=4)
        axes[0].set_title("desired vs displayed endpoint force (planner diagnostics)")
    if bc is not None and len(bc["stamp_ns"]):
        tb = t(bc)
        for j in range(bc["torque_N_m"].shape[1]):
            axes[1].plot(tb, bc["torque_N_m"][:, j], lw=1, label=f"command, brake {j + 1}")
            axes[2].step(tb, bc["mode"][:, j] + 0.08 * j, where="post", lw=1, label=f"brake {j + 1}")
        if truth is not None:
            for j in range(truth["brake_torque_N_m"].shape[1]):
                axes[1].plot(t(truth), truth["brake_torque_N_m"][:, j], lw=0.8, alpha=0.6, label=f"applied, brake {j + 1}")
        axes[1].set_ylabel("brake torque (N·m)")
        axes[1].legend(fontsize=8, ncol=4)
        axes[2].set_yticks(list(MODE_NAMES), [MODE_NAMES[k] for k in MODE_NAMES])
        axes[2].set_ylabel("mode")
        axes[2].legend(fontsize=8)
    axes[2].set_xlabel("simulated time (s)" if sim else "t (s)")
    for ax in axes:
        phases(ax)
    paths.append(os.path.join(run_dir, REPORT_FIGURES[1]))
    _save(plt, fig, paths[-1], format=None)

    # 3. timing
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    if js is not None and len(js["stamp_ns"]) > 1:
        period = np.diff(js["stamp_ns"]) / 1e3
        ax1.hist(period, bins=100, color="tab:blue")
        ax1.set_yscale("log")
        ax1.set_xlabel("loop period (µs)")
        ax1.set_ylabel("samples")
        ax1.set_title(f"joint_state period: mean {period.mean():.0f} µs, std {period.std():.0f} µs")
    if bd is not None and js is not None:
        states = set(js["stamp_ns"].tolist())
        keep = np.array([s in states for s in bd["source_stamp_ns"].tolist()], dtype=bool)
        lat = (bd["stamp_ns"][keep] - bd["source_stamp_ns"][keep]) / 1e3
        if len(lat):
            ax2.hist(lat, bins=100, color="tab:red")
            ax2.set_yscale("log")
            p50, p99 = np.percentile(lat, [50, 99])
            ax2.set_title(f"sensing → brake latency: p50 {p50:.0f} µs, p99 {p99:.0f} µs")
            ax2.set_xlabel("brake_drive stamp − joint_state stamp (µs)")
    paths.append(os.path.join(run_dir, REPORT_FIGURES[2]))
    _save(plt, fig, paths[-1], format=None)
    ripple = ripple_figure(run_dir, d, scene)
    return paths + ([ripple] if ripple else [])


def ripple_figure(run_dir: str, data: dict, scene=None) -> str | None:
    """report_ripple.png: per contact phase (``records.rendering``), the amplitude spectrum of each brake's
    commanded torque less its slow trend (what the torque ripple measures) and the penetration less its slow
    trend; None when the run has no contact phase. ``scene``: the run's walls, which cut a phase where the walls in
    contact change, as the report's figures are (``rendering.rendering_figures``)."""
    from passive_haptics.records.rendering import (RIPPLE_CUTOFF_HZ, TREND_WINDOW_S, detrended, phase_trend_samples,
                                                   rendering_figures, sample_times_s, torque_spectrum, true_penetration)

    figures = rendering_figures(data, scene=scene)
    if not figures:
        return None
    plt = _pyplot()
    bc, wc = data["brake_command"], data["wall_contact"]
    truth, events = data.get("device_truth"), data.get("events")
    t_cmd = sample_times_s(bc["source_stamp_ns"], truth, events)
    t_wc = sample_times_s(wc["source_stamp_ns"], truth, events)
    rate = 1.0 / float(np.median(np.diff(t_cmd[np.isfinite(t_cmd)])))
    fig, axes = plt.subplots(2, len(figures), figsize=(4.5 * len(figures), 6.5), squeeze=False)
    for k, (label, f) in enumerate(figures.items()):
        a, b = f["t_s"]
        cmd = (t_cmd >= a) & (t_cmd <= b)
        tau = bc["torque_N_m"][cmd]
        ripple = detrended(tau, phase_trend_samples(int(round(TREND_WINDOW_S * rate)), len(tau)))
        freq, amp = torque_spectrum(ripple if len(ripple) >= 2 else tau, rate)  # a phase shorter than the window: as is
        ax = axes[0][k]
        ax.set_yscale("log")
        ax.set_ylim(1e-4, max(float(amp.max()) * 1e3, 1e-3) * 2)  # fixed first: a constant torque's line is no axis
        ax.set_autoscaley_on(False)
        for j in range(amp.shape[1]):
            ax.plot(freq[1:], np.maximum(amp[1:, j], 1e-7) * 1e3, lw=0.8,  # 1e-7 N·m: a floor for the log axis
                    label=f"brake {j + 1}: {f['mode_switches_hz'][j]:.0f} switches/s, "
                          f"{f['torque_ripple_rms_N_m'][j] * 1e3:.1f} mN·m > {RIPPLE_CUTOFF_HZ:.0f} Hz")
        ax.axvline(RIPPLE_CUTOFF_HZ, color="0.6", ls=":", lw=0.8)
        ax.set_xlabel("frequency (Hz)")
        ax.set_ylabel("commanded torque − trend, amplitude (mN·m)")
        ax.set_title(f"{label} {a:.1f}-{b:.1f} s: torque spectrum", fontsize=9)
        ax.legend(fontsize=7, loc="upper right")
        sel = (t_wc >= a) & (t_wc <= b) & wc["in_contact"]
        w = phase_trend_samples(int(round(TREND_WINDOW_S * rate)), int(sel.sum()))
        r = detrended(wc["penetration_m"][sel], w)
        ax = axes[1][k]
        ax.plot(t_wc[sel][w // 2: w // 2 + len(r)], r * 1e3, lw=0.8, color="tab:red", label="logged (encoder angles)")
        if f.get("penetration_ripple_true_p2p_m") is not None:  # the true endpoint's, without the count steps
            rt = detrended(true_penetration(wc, truth)[sel], w)
            ax.plot(t_wc[sel][w // 2: w // 2 + len(rt)], rt * 1e3, lw=0.8, color="tab:blue",
                    label=f"true: {f['penetration_ripple_true_p2p_m'] * 1e3:.3f} mm p-p")
            ax.legend(fontsize=7, loc="upper right")
        if len(r) and np.ptp(r) < 1e-9:  # no ripple (a joint at rest): a fixed axis, not a singular one
            ax.set_ylim(-0.01, 0.01)
        ax.set_xlabel("simulated time (s)" if truth is not None else "t (s)")
        ax.set_ylabel("penetration − trend (mm)")
        ax.set_title(f"penetration ripple {f['penetration_ripple_p2p_m'] * 1e3:.3f} mm p-p, "
                     f"{f['penetration_ripple_std_m'] * 1e3:.3f} mm std", fontsize=9)
    path = os.path.join(run_dir, RIPPLE_FIGURE)
    _save(plt, fig, path, format=None)
    return path



def log_series_figure(panels, path: str) -> None:
    """One panel per (topic, field, t_s, values) of ``panels``, ``values`` (len(t_s), k): a line per column.

    The format follows the file name of ``path``.
    """
    plt = _pyplot()
    fig, axes = plt.subplots(len(panels), 1, figsize=(10, 2.6 * len(panels)), sharex=True, squeeze=False)
    for ax, (topic, field, t, y) in zip(axes[:, 0], panels):
        for k in range(y.shape[1]):
            ax.plot(t, y[:, k], lw=1, label=f"{field}[{k}]" if y.shape[1] > 1 else field)
        ax.set_ylabel(f"{topic}\n{field}", fontsize=8)
        ax.legend(fontsize=7, loc="upper right")
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("t (s, from the first message; stamp_ns)")
    _save(plt, fig, path, format=None)


SWEEP_FIGURES = (("penetration_max_m", "peak penetration [mm]", 1e3), ("displayable_fraction_in_contact", "displayable fraction", 1.0),
                 ("angle_error_mean_deg", "mean angle error [°]", 1.0), ("longest_lock_s", "longest lock [s]", 1.0),
                 ("slide_m", "slide along the wall [mm]", 1e3))


def sweep_figure(rows: list[dict], swept: list[str], path: str) -> None:
    """``phd sweep --plot``: each figure of merit (a row of panels) against each swept argument (a column);
    points that share the other arguments are joined, seeds shown as separate marks."""
    plt = _pyplot()
    ok = [r for r in rows if r.get("status") == "ok"]
    fig, axes = plt.subplots(len(SWEEP_FIGURES), len(swept), figsize=(4.0 * len(swept), 2.4 * len(SWEEP_FIGURES)),
                             squeeze=False)
    for j, name in enumerate(swept):
        numeric = all(_is_number(r.get(name)) for r in ok)
        order = sorted({r[name] for r in ok}, key=(float if numeric else str))
        x_of = {v: float(v) for v in order} if numeric else {v: k for k, v in enumerate(order)}
        others = [n for n in swept if n != name]
        groups: dict[tuple, list[dict]] = {}
        for r in ok:
            groups.setdefault(tuple(r.get(n) for n in others), []).append(r)
        for i, (key, label, scale) in enumerate(SWEEP_FIGURES):
            ax = axes[i][j]
            for gkey, members in groups.items():
                pts = sorted(((x_of[r[name]], r[key] * scale) for r in members if r.get(key) is not None))
                if pts:
                    xs, ys = zip(*pts)
                    ax.plot(xs, ys, "o-", ms=3, lw=1, label=", ".join(f"{n}={v}" for n, v in zip(others, gkey)) or None)
            if not numeric:
                ax.set_xticks(range(len(order)), order, rotation=20, fontsize=7)
            ax.set_xlabel(name)
            ax.set_ylabel(label, fontsize=8)
            ax.grid(alpha=0.3)
        if others and len(groups) <= 8:
            axes[0][j].legend(fontsize=6)
    _save(plt, fig, path)


def _is_number(v) -> bool:
    try:
        float(v)
        return True
    except (TypeError, ValueError):
        return False


def log_diff_figure(series, label_a: str, label_b: str, path: str) -> None:
    """``phd log diff --plot``: one panel per (topic, field, t_s, values A, values B) of ``series`` (values
    n×k), A solid and B dashed per element, and B − A below each."""
    plt = _pyplot()
    fig, axes = plt.subplots(2 * len(series), 1, figsize=(10, 2.2 * 2 * len(series)), sharex=True, squeeze=False,
                             gridspec_kw={"height_ratios": [2, 1] * len(series)})
    for n, (topic, field, t, a, b) in enumerate(series):
        ax, dax = axes[2 * n, 0], axes[2 * n + 1, 0]
        a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
        for k in range(a.shape[1]):
            tag = f"[{k}]" if a.shape[1] > 1 else ""
            line, = ax.plot(t, a[:, k], lw=1, label=f"{label_a}{tag}")
            ax.plot(t, b[:, k], lw=1, ls="--", color=line.get_color(), label=f"{label_b}{tag}")
            dax.plot(t, b[:, k] - a[:, k], lw=1, color=line.get_color())
        ax.set_ylabel(f"{topic}\n{field}", fontsize=8)
        dax.set_ylabel("B − A", fontsize=8)
        ax.legend(fontsize=7, loc="upper right")
        for x in (ax, dax):
            x.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("t (s, from A's first message; stamp_ns)")
    _save(plt, fig, path, format=None)
