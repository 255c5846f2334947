"""The design study of Section 6 in closed loop: the same tasks on every design, lockstep, fixed seed.

    python benchmarks/design_study.py [--out DIR] [--designs 2link,3link,cvt:1,cvt:2,cvt:1:planner] [--jobs 2]
                                      [--update-docs | --figure PATH] [--json] [--workspace] [--orientations]
                                      [--tasks fig7a,virtual_wall]

Tasks: ``path_guidance.toml case=a`` (the wall of Fig. 7(a), where the plain 2-link locks) and
``virtual_wall.toml`` (press into a wall above, slide along it), each with the locking guard
off and on. Every run is ``phd launch ... clock=lockstep seed=3`` with ``design=`` (and
``cvt_ratio=`` for ``cvt:K``, and ``cvt_mode=planner`` for ``cvt:K:planner``: the planner sets
the ratio live from K on, ``docs/designs.md``), so the table is reproducible message for message; the
figures per run are the experiment report's (``report.json`` in ``DIR/<task>-<design>-guard_<on|off>``).

Per run: longest lock (every brake stuck in the wall while the hand pushes along it), slide
along the wall (length of the path in contact), displayable fraction of the contact samples,
mean angle error between desired and displayed force, peak penetration, guard activations, and
the rendering quality (worst over brakes and contact phases: mode switches per second, penetration
ripple peak to peak, logged and true, torque ripple; docs/experiments.md, "Rendering quality"). The runs render
with the experiments' default, ``rendering=smooth``; ``--args rendering=paper``: the same study with the planner as
the paper writes it (Eqs. 3-4 on each sample).
``--workspace``: also the displayable fraction over each design's workspace beside its brake count
(``phd workspace --json`` at the design's links, a 21 × 21 grid: the mean over reachable points of the
fraction of force directions in the passive FME, averaged over velocity directions; the analysis, not a
run; a ``cvt:K:planner`` design, whose k moves, has none). ``fivebar:IJ...`` is the five-bar braked on the
joints of those digits (``fivebar:0123``: brakes 0,1,2,3). With ``--workspace`` a second figure,
``design_pareto.png`` beside the first: capability (displayable over the workspace; runs without a lock)
against brake count.
``2link:ratio=R`` and ``fivebar:IJ...:ratio=R`` are link-ratio variants (``arm``): the 2-link's are launched through
a generated launch file (``variant_launch``), the five-bar's only analysed (``--workspace``, ``--orientations``). ``--orientations``: straight walls at 8 orientations through 3 places, each
followed by the quasi-static guidance loop of ``phd guide`` (``follow_wall``), per design the walls followed without
locking, mean slide, peak penetration and angle error (a third table, and a third panel of ``design_pareto.png``).
``--tasks ''`` runs no closed-loop task (the run figure is then not redrawn).
Prints a Markdown table (the one in docs/designs.md) and draws one figure: ``DIR/design_study.png``
(``--out``, default ``runs/design_study``), or the tracked ``docs/figures/design_study.png`` with
``--update-docs`` (the figure docs/designs.md shows). ``--update-docs`` also merges the rows into the tracked
``docs/figures/design_study.json`` (a row per task, design and guard; the runs of the designs given replace theirs,
the others stay) and renders docs/designs.md's two tables from that file, so a study of one design updates its rows
and the figures show every row (``tests/test_design_study.py`` checks the page against the file).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor

from passive_haptics.device.designs import launch_args

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TASKS = {"fig7a": ["launch/path_guidance.toml", "case=a"], "virtual_wall": ["launch/virtual_wall.toml"]}
SEED = "seed=3"
DOCS_FIGURE = "docs/figures/design_study.png"
DOCS_JSON = "docs/figures/design_study.json"  # the rows docs/designs.md's tables render (written with --update-docs)
DOCS_PAGE = "docs/designs.md"
ROW_KEYS = ("task", "design", "guard")
LOCK_S = 0.05  # a run "without a lock": its longest lock shorter than the guard's hold (50 samples at 1 kHz)
COLUMNS = (("longest_lock_s", "longest lock [s]", 1.0, "{:.3f}"), ("slide_m", "slide [mm]", 1e3, "{:.1f}"),
           ("displayable_fraction_in_contact", "displayable [%]", 100.0, "{:.0f}"),
           ("angle_error_mean_deg", "angle error [°]", 1.0, "{:.1f}"),
           ("penetration_max_m", "peak penetration [mm]", 1e3, "{:.2f}"), ("guard_activations", "guard activations", 1, "{:d}"),
           ("mode_switches_max_hz", "mode switches [/s]", 1.0, "{:.0f}"),
           ("torque_ripple_max_N_m", "torque ripple [mN·m]", 1e3, "{:.1f}"),
           ("penetration_ripple_p2p_max_m", "penetration ripple p-p [mm]", 1e3, "{:.2f}"),
           ("penetration_ripple_true_p2p_max_m", "true ripple p-p [mm]", 1e3, "{:.2f}"))


def run(out: str, task: str, spec: str, guard: bool, reuse: bool = False, added: tuple = ()) -> dict:
    base, _, ratio = spec.partition(":ratio=")
    name = base.replace(":", "_b", 1) if base.startswith("fivebar:") else base.replace(":", "_k", 1).replace(":", "_")
    name += f"_ratio{ratio}" if ratio else ""
    run_dir = os.path.join(out, f"{task}-{name}-guard_{'on' if guard else 'off'}")
    report_file = os.path.join(run_dir, "report.json")
    if not (reuse and os.path.isfile(report_file)):
        file, *case = TASKS[task]
        if ratio:
            file = variant_launch(spec, os.path.join(REPO, file), run_dir + ".toml")
        launched([sys.executable, "-m", "passive_haptics.cli", "launch", file, *case, "clock=lockstep", SEED,
                  f"guard={'true' if guard else 'false'}", *launch_args(base), *added, "--run-dir", run_dir, "--quiet",
                  "--no-console"])
    report = complete_report(run_dir)
    return {"task": task, "design": spec, "guard": guard, "run_dir": run_dir,
            **{k: report.get(k) for k, *_ in COLUMNS}, "lockstep_timeouts": report.get("lockstep_timeouts", 0)}


def launched(cmd: list[str]) -> None:
    """Run a ``phd launch`` command line from the checkout; its failure ends the study, naming it."""
    proc = subprocess.run(cmd, cwd=REPO, text=True, capture_output=True)
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)}: exit {proc.returncode}\n{proc.stderr}")


def complete_report(run_dir: str) -> dict:
    """The run's report.json; a lockstep run answers every state, so a log without some of them (a logger that
    fell behind) is no result: refused, naming the run."""
    with open(os.path.join(run_dir, "report.json")) as f:
        report = json.load(f)
    if report.get("commands_traced_to_state") != 1.0 or report.get("lockstep_timeouts"):
        raise SystemExit(f"{run_dir}: only {report.get('commands_traced_to_state', 0) * 100:.1f} % of the commands trace to a "
                         f"logged state ({report.get('lockstep_timeouts', 0)} lockstep timeouts): the log is incomplete, "
                         f"run it again")
    return report


START_M = (0.0, 0.4243)  # every design's initial endpoint (device/designs.py), kept by the link-ratio variants


def arm(spec: str):
    """The ``Design`` of a spec: ``NAME``, ``cvt:K[:planner]``, ``fivebar:IJ...``, and the link-ratio variants
    ``2link:ratio=R`` (l2/l1 = R, l1 + l2 the 2-link's 0.6 m) and ``fivebar:IJ...:ratio=R`` (distal/proximal = R,
    their sum the five-bar's 0.5 m), whose initial pose puts the endpoint at ``START_M`` as the designs do. The 2-link's
    run through ``variant_launch``; the five-bar's are analysed only (``live``)."""
    from dataclasses import replace

    import numpy as np

    from passive_haptics.device.designs import design
    from passive_haptics.mechanism import fivebar, inverse_kinematics_2link

    parts = spec.split(":")
    ratio = float(parts.pop()[len("ratio="):]) if parts[-1].startswith("ratio=") else None  # ValueError: not a number
    name, rest = parts[0], parts[1:]
    if name == "fivebar":
        d = design(name, 1.0, [], 0.0, ",".join(rest[0]) if rest else None)
    else:
        d = design(name, float(rest[0]) if rest else 1.0)
    if ratio is None:
        return d
    if not ratio > 0 or (name, rest[1:]) not in (("2link", []), ("fivebar", [])):
        raise ValueError(f"a link ratio > 0 is for 2link:ratio=R and fivebar:IJ...:ratio=R, got {spec!r}")
    if name == "2link":
        l1 = sum(d.link_lengths_m) / (1 + ratio)
        links = (round(l1, 12), round(ratio * l1, 12))
        return replace(d, link_lengths_m=links, q0_rad=tuple(float(x) for x in inverse_kinematics_2link(*links, START_M, +1)))
    p = round((d.link_lengths_m[0] + d.link_lengths_m[2]) / (1 + ratio), 12)
    q = round(ratio * p, 12)
    fb = fivebar.make_fivebar(d.base_m, (p, p), (q, q))
    q0 = tuple(float(x) for x in fivebar.inverse_kinematics(fb, np.array(START_M)).theta[:2])
    return replace(d, link_lengths_m=(p, p, q, q), q0_rad=q0)


def live(spec: str) -> bool:
    """A spec the closed-loop tasks can launch: every design, and the 2-link's link-ratio variants (``variant_launch``);
    not the five-bar's (its planner takes its elbow modes from the design's own initial pose)."""
    return not (spec.startswith("fivebar:") and ":ratio=" in spec)


def variant_launch(spec: str, task_file: str, path: str) -> str:
    """A launch file running ``task_file`` with the link-ratio variant ``spec``: the variant's link lengths
    (``link_lengths_m``, taken by every node that serves the arm) and initial pose (the device's ``q0_rad``) as
    global parameters, the task file included (its arguments given on the command line reach it). Written to
    ``path`` (beside the run directory); returns it."""
    d = arm(spec)
    import tomllib

    with open(task_file, "rb") as f:
        task = tomllib.load(f)
    # the top file's global wins whole: the task's own device table goes in with the pose
    device = {**task.get("params", {}).get("device", {}), "q0_rad": list(d.q0_rad)}
    table = ", ".join(f"{k} = {json.dumps(v)}" for k, v in device.items())
    text = (f'# {spec}: written by benchmarks/design_study.py\n[launch]\nname = "{task.get("launch", {}).get("name", "task")}"\n'
            f'clock = "lockstep"\nreport = true\n\n[params]\nlink_lengths_m = {list(d.link_lengths_m)}\n'
            f'device = {{ {table} }}\n\n[[include]]\nfile = "{task_file}"\nargs = {{ clock = "lockstep" }}\n')
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, "w") as f:
        f.write(text)
    return path


def workspace_args(spec: str) -> list[str] | None:
    """``phd workspace`` arguments of a design spec at the design's links (None: a CVT whose k moves)."""
    d = arm(spec)
    if d.mechanism == "fivebar":
        return ["--design", "fivebar", "--links", ",".join(str(x) for x in (d.base_m, *d.link_lengths_m)),
                "--brakes", ",".join(str(j) for j in d.braked_joints)]
    k = spec.split(":")[1] if spec.startswith("cvt:") else ""
    if spec.count(":") > 1 and spec.startswith("cvt:"):
        return None
    return ["--links", ",".join(str(x) for x in d.link_lengths_m)] + (["--cvt", k] if k else [])


def workspace_row(spec: str, grid: int = 21) -> dict:
    """Brake count and displayable fraction over the workspace of one design (``phd workspace --json``)."""
    args = workspace_args(spec)
    row = {"design": spec, "brakes": arm(spec).brakes, "workspace_displayable": None, "reachable": None}
    if args is None:
        return row
    proc = subprocess.run([sys.executable, "-m", "passive_haptics.cli", "workspace", *args, "--grid", str(grid), "--json"],
                          cwd=REPO, text=True, capture_output=True)
    if proc.returncode != 0:
        raise SystemExit(f"phd workspace {' '.join(args)}: exit {proc.returncode}\n{proc.stderr}")
    summary = json.loads(proc.stdout)["summary"]
    return {**row, "workspace_displayable": summary["mean"], "reachable": summary["reachable_fraction"]}


# The orientation sweep: straight walls through PLACES_M, outward normals at ORIENTATIONS_DEG, each followed
# quasi-statically (``mechanism.guidance_loop``, what ``phd guide`` runs) from the endpoint on the wall.
PLACES_M = ((0.0, 0.4243), (-0.1, 0.38), (0.1, 0.38))
ORIENTATIONS_DEG = tuple(range(0, 360, 45))
SWEEP = {"hand_N": 8.0, "push_deg": 45.0, "stiffness_N_m": 2000.0, "steps": 2000, "every": 20}


def start_pose(d, place):
    """The brake coordinates (serial: β; five-bar: its base angles) putting the endpoint at ``place``, in the
    design's elbow modes (None: out of reach). The 3-link keeps its last link at its initial absolute angle."""
    import numpy as np

    from passive_haptics.mechanism import fivebar, inverse_kinematics_2link

    P = np.asarray(place, dtype=float)
    if d.mechanism == "fivebar":
        pose = fivebar.inverse_kinematics(d.geometry(), P)
        return pose.theta[:2] if np.all(pose.reachable) else None
    L = d.link_lengths_m
    if len(L) == 3:
        phi = sum(d.q0_rad)
        P = P - L[2] * np.array([np.cos(phi), np.sin(phi)])
    theta = inverse_kinematics_2link(L[0], L[1], P, +1 if d.q0_rad[1] >= 0 else -1)
    if not np.all(np.isfinite(theta)):
        return None
    if len(L) == 3:
        theta = np.append(theta, phi - theta.sum())
    return theta if d.transmission is None else np.linalg.solve(np.array(d.transmission), theta)


def follow_wall(d, place, normal_deg: float) -> dict | None:
    """One wall of the sweep: through ``place`` with outward normal at ``normal_deg``, the hand's ``SWEEP["hand_N"]``
    pushing ``SWEEP["push_deg"]`` into it from along its tangent, followed quasi-statically for ``SWEEP["steps"]``
    1 ms steps (or until at rest). Returns locked (every brake stuck while penetrating), slide [m] (the path
    length while penetrating), and the mean over contact steps (every ``SWEEP["every"]``-th) of the angle between
    F_Cd = k d n_s and its nearest displayable approximation at that step's pose and velocity pattern
    (``analyse_fme``, the passive FME of Eqs. 3-4, 8); None where the place is out of reach."""
    import math

    import numpy as np

    from passive_haptics.mechanism import MechanismError, fivebar, simulate_guidance
    from passive_haptics.mechanism.analysis import analyse_fme, analyse_fme_fivebar

    q0 = start_pose(d, place)
    if q0 is None:
        return None
    a, b = math.radians(normal_deg), math.radians(SWEEP["push_deg"])
    n = np.array([math.cos(a), math.sin(a)])
    t = np.array([-n[1], n[0]])
    F = SWEEP["hand_N"] * (-math.sin(b) * n + math.cos(b) * t)
    k, steps, delta = SWEEP["stiffness_N_m"], SWEEP["steps"], 1e-3
    if d.mechanism == "fivebar":
        fb = d.geometry()
        run = fivebar.simulate_guidance(fb, q0, d.braked_joints, place, n, F, stiffness=k, steps=steps, delta=delta,
                                        until_rest=True)
    else:
        run = simulate_guidance(d.link_lengths_m, q0, place, n, human_force=F, stiffness=k, steps=steps, delta=delta,
                                transmission=d.transmission, until_rest=True)
    contact = np.flatnonzero(run.penetration > 0)
    errors = []
    for i in contact[::SWEEP["every"]]:
        force = k * run.penetration[i] * n
        rates = run.velocity[i - 1] if i else np.zeros(run.velocity.shape[1])
        try:
            if d.mechanism == "fivebar":
                r = analyse_fme_fivebar(fb, run.beta[i][:2], d.braked_joints, rates[:2], force, delta)
            else:
                theta = run.beta[i] if d.transmission is None else np.array(d.transmission) @ run.beta[i]
                r = analyse_fme(d.link_lengths_m, theta, d.transmission, rates, force, delta)
        except MechanismError:  # a singular pose on the way: no passive FME there
            continue
        errors.append(r.desired.approximation.angle_error_rad)
    path = np.linalg.norm(np.diff(run.endpoint, axis=0), axis=1)
    inside = (run.penetration[:-1] > 0) | (run.penetration[1:] > 0)
    return {"locked": bool(run.locked), "slide_m": float(path[inside].sum()) if path.size else 0.0,
            "angle_error_deg": float(np.degrees(np.mean(errors))) if errors else None,
            "penetration_max_m": float(run.penetration.max()) if run.penetration.size else 0.0}


def orientation_row(spec: str) -> dict:
    """The sweep of one design: walls reached, walls followed without locking, and the means over the walls
    reached of the slide, the peak penetration and the angle error (the quasi-static loop: no ``cvt:K:planner``,
    whose k moves)."""
    import numpy as np

    row = {"design": spec, "brakes": arm(spec).brakes, "walls": len(PLACES_M) * len(ORIENTATIONS_DEG), "reached": None,
           "unlocked": None, "slide_mean_m": None, "penetration_mean_m": None, "angle_error_mean_deg": None}
    if spec.startswith("cvt:") and spec.count(":") > 1:
        return row
    d = arm(spec)
    walls = [w for w in (follow_wall(d, p, o) for p in PLACES_M for o in ORIENTATIONS_DEG) if w is not None]
    errors = [w["angle_error_deg"] for w in walls if w["angle_error_deg"] is not None]
    return {**row, "reached": len(walls), "unlocked": sum(not w["locked"] for w in walls),
            "slide_mean_m": float(np.mean([w["slide_m"] for w in walls])),
            "penetration_mean_m": float(np.mean([w["penetration_max_m"] for w in walls])),
            "angle_error_mean_deg": float(np.mean(errors)) if errors else None}


def orientation_table(rows: list[dict]) -> str:
    lines = ["| design | brakes | walls reached | followed without locking | mean slide [mm] | mean peak penetration [mm] "
             "| mean angle error [°] |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        if r["reached"] is None:
            lines.append(f"| {r['design']} | {r['brakes']} | – | – | – | – | – |")
            continue
        err = "–" if r["angle_error_mean_deg"] is None else f"{r['angle_error_mean_deg']:.1f}"
        lines.append(f"| {r['design']} | {r['brakes']} | {r['reached']}/{r['walls']} | {r['unlocked']}/{r['reached']} | "
                     f"{r['slide_mean_m'] * 1e3:.1f} | {r['penetration_mean_m'] * 1e3:.2f} | {err} |")
    return "\n".join(lines)


def workspace_table(rows: list[dict]) -> str:
    lines = ["| design | brakes | displayable over the workspace [%] | grid points reachable [%] |", "|---|---|---|---|"]
    for r in rows:
        cells = ["–" if r[k] is None else f"{r[k] * 100:.1f}" for k in ("workspace_displayable", "reachable")]
        lines.append(f"| {r['design']} | {r['brakes']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def table(rows: list[dict]) -> str:
    head = "| task | design | guard | " + " | ".join(c[1] for c in COLUMNS) + " |"
    lines = [head, "|" + "---|" * (3 + len(COLUMNS))]
    for r in rows:
        cells = []
        for key, _, scale, fmt in COLUMNS:
            v = r[key]
            cells.append("–" if v is None else fmt.format(int(v) if fmt == "{:d}" else v * scale))
        lines.append(f"| {r['task']} | {r['design']} | {'on' if r['guard'] else 'off'} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def tracked_rows(rows: list[dict]) -> list[dict]:
    """The rows as docs/figures/design_study.json keeps them: the table's fields, no run directory."""
    return [{k: r[k] for k in (*ROW_KEYS, *(c[0] for c in COLUMNS))} for r in rows]


def merged(old: list[dict], new: list[dict], keys=ROW_KEYS) -> list[dict]:
    """``old`` with the rows of ``new`` in place of those of the same keys, the others of ``new`` appended: a study
    of a few designs updates their rows and keeps the rest."""
    fresh = {tuple(r[k] for k in keys): r for r in new}
    out = [fresh.pop(tuple(r[k] for k in keys), r) for r in old]
    return out + list(fresh.values())


def replace_table(text: str, header: str, rendered: str) -> str:
    """``text`` with the Markdown table whose first line is ``header`` replaced by ``rendered``."""
    start = text.find(header + "\n")
    if start < 0:
        raise SystemExit(f"{DOCS_PAGE}: no table starting {header!r}")
    end = start
    while end < len(text) and text.startswith("|", end):
        end = text.find("\n", end) + 1 or len(text)
    return text[:start] + rendered + "\n" + text[end:]


def docs_page(text: str, data: dict) -> str:
    """docs/designs.md with its study tables rendered from ``data`` (docs/figures/design_study.json)."""
    text = replace_table(text, table([]).splitlines()[0], table(data["runs"]))
    if data.get("workspace"):
        text = replace_table(text, workspace_table([]).splitlines()[0], workspace_table(data["workspace"]))
    if data.get("orientations"):
        text = replace_table(text, orientation_table([]).splitlines()[0], orientation_table(data["orientations"]))
    return text


def update_docs(repo: str, rows: list[dict], space: list[dict], sweep: list[dict] = ()) -> dict:
    """Merge the rows into docs/figures/design_study.json and render docs/designs.md's tables from it; the merged
    rows ({"runs": [...], "workspace": [...]}) are returned, for the figures."""
    path = os.path.join(repo, DOCS_JSON)
    data = {"runs": [], "workspace": []}
    if os.path.isfile(path):
        with open(path) as f:
            data = json.load(f)
    data["runs"] = merged(data["runs"], tracked_rows(rows))
    data["workspace"] = merged(data.get("workspace", []), space, ("design",))
    if sweep or data.get("orientations"):
        data["orientations"] = merged(data.get("orientations", []), list(sweep), ("design",))
    write_tracked(data, path, os.path.join(repo, DOCS_PAGE), docs_page)
    return data


def write_tracked(data: dict, path: str, page: str, render) -> None:
    """Write the study's rows to ``path`` (JSON) and the page's tables rendered from them (``render(text, data)``)
    to ``page``, if there is one; the page is rendered before it is opened for writing, so a page it cannot
    render (a table's header changed) stays whole."""
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, "w") as f:
        json.dump(data, f, indent=1)
        f.write("\n")
    if os.path.isfile(page):
        with open(page) as f:
            text = render(f.read(), data)
        with open(page, "w") as f:
            f.write(text)


def figure(rows: list[dict], path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    keys = [c for c in COLUMNS if c[0] != "guard_activations"]
    fig, axes = plt.subplots(len(TASKS), len(keys), figsize=(3.2 * len(keys), 3.2 * len(TASKS)), squeeze=False)
    designs = list(dict.fromkeys(r["design"] for r in rows))
    x = np.arange(len(designs))
    for i, task in enumerate(TASKS):
        for j, (key, label, scale, _) in enumerate(keys):
            ax = axes[i, j]
            for g, (guard, colour) in enumerate(((False, "tab:red"), (True, "tab:green"))):
                vals = [next((r[key] or 0.0) * scale for r in rows if r["task"] == task and r["design"] == d
                             and r["guard"] == guard) for d in designs]
                ax.bar(x + (g - 0.5) * 0.38, vals, 0.38, color=colour, label=f"guard {'on' if guard else 'off'}")
            ax.set_xticks(x, designs, fontsize=7, rotation=35, ha="right")
            ax.set_title(f"{task}: {label}", fontsize=9)
            if i == 0 and j == 0:
                ax.legend(fontsize=7)
    fig.suptitle("design study (benchmarks/design_study.py, lockstep, seed 3)")
    fig.tight_layout()
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    fig.savefig(path, dpi=110)


def pareto(rows: list[dict], space: list[dict], path: str, sweep: list[dict] = ()) -> None:
    """Capability against brake count: displayable over the workspace (analysis) and the share of runs
    (tasks × guard) without a lock (longest lock under ``LOCK_S``), per design, each point labelled; the designs no other beats on both
    axes at no more brakes are joined (the Pareto front)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3 if sweep else 2, figsize=(14.0 if sweep else 9.5, 3.8))
    free = {r["design"]: [] for r in rows}
    for r in rows:
        free[r["design"]].append((r["longest_lock_s"] or 0.0) < LOCK_S)
    series = (("displayable over the workspace [%]", {w["design"]: 100 * w["workspace_displayable"] for w in space
                                                       if w["workspace_displayable"] is not None}),
              ("runs without a lock [%]", {d: 100 * sum(v) / len(v) for d, v in free.items()}))
    if sweep:
        series += (("walls followed without locking [%] (quasi-static)",
                    {w["design"]: 100 * w["unlocked"] / w["reached"] for w in sweep if w["reached"]}),)
    count = {w["design"]: w["brakes"] for w in (*space, *sweep)}
    for ax, (label, values) in zip(axes, series):
        pts = sorted((count[d], v, d) for d, v in values.items() if d in count)
        front, best = [], -1.0
        for n, v, _ in pts:
            if v > best:
                front.append((n, v))
                best = v
        ax.plot([p[0] for p in front], [p[1] for p in front], "-", color="0.7", zorder=1)
        for n, v, d in pts:
            ax.scatter(n, v, color="tab:green" if d.startswith("fivebar") else "tab:blue", zorder=2)
            ax.annotate(d, (n, v), fontsize=7, xytext=(4, 2), textcoords="offset points")
        ax.set_xlabel("brakes")
        ax.set_ylabel(label)
        ax.set_xticks(range(2, 6))
    fig.suptitle("capability against brake count (benchmarks/design_study.py --workspace"
                 + (" --orientations)" if sweep else ")"), fontsize=10)
    fig.tight_layout()
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    fig.savefig(path, dpi=110)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="runs/design_study", help="run directories go here")
    ap.add_argument("--designs", default="2link,3link,cvt:1,cvt:2,cvt:1:planner",
                    help="designs, cvt:K for the cvt at ratio K, cvt:K:planner for its ratio set live by the planner from K")
    ap.add_argument("--jobs", type=int, default=2, help="runs at the same time (lockstep: the results do not depend on it)")
    where = ap.add_mutually_exclusive_group()
    where.add_argument("--figure", help="draw the figure here (default: OUT/design_study.png; '' draws none)")
    where.add_argument("--update-docs", action="store_true", help=f"draw it as {DOCS_FIGURE}, the figure docs/designs.md shows")
    ap.add_argument("--json", action="store_true", help="print the rows as JSON instead of the table")
    ap.add_argument("--args", default="", help="launch arguments added to every run, comma-separated "
                    "(e.g. rendering=paper: the planner as the paper writes it, Eqs. 3-4 on each sample)")
    ap.add_argument("--reuse", action="store_true", help="take a run whose report.json is already in --out (a study "
                    "interrupted, or refused for an incomplete log, goes on where it stopped: delete that run's directory)")
    ap.add_argument("--workspace", action="store_true", help="also print each design's brake count and displayable "
                    "fraction over its workspace (phd workspace, 21 x 21)")
    ap.add_argument("--orientations", action="store_true", help="also follow straight walls at 8 orientations through 3 "
                    "places with each design, quasi-statically (the loop of phd guide), and print walls followed without "
                    "locking, slide, penetration and angle error per design")
    ap.add_argument("--tasks", default=",".join(TASKS), help=f"closed-loop tasks to run, of {','.join(TASKS)} "
                    "('': none, only --workspace and --orientations)")
    a = ap.parse_args(argv)
    out = os.path.abspath(a.out)
    specs = a.designs.split(",")
    tasks = [t for t in a.tasks.split(",") if t]
    for t in tasks:
        if t not in TASKS:
            ap.error(f"--tasks: unknown task {t!r} (expected some of {', '.join(TASKS)})")
    for spec in specs:
        try:
            arm(spec)
        except Exception as exc:  # a design the device module refuses, or a bad ratio: name the spec
            ap.error(f"--designs: {spec!r}: {getattr(exc, 'reason', exc)}")
    skipped = [spec for spec in specs if not live(spec)]
    if skipped and tasks:
        print(f"not launched (the five-bar's link-ratio variants are analysed only): {','.join(skipped)}", file=sys.stderr)
    jobs = [(task, spec, guard) for task in tasks for spec in specs if live(spec) for guard in (False, True)]
    with ThreadPoolExecutor(max(1, a.jobs)) as pool:
        added = tuple(x for x in a.args.split(",") if x)
        rows = list(pool.map(lambda j: run(out, *j, reuse=a.reuse, added=added), jobs))
    space = [workspace_row(spec) for spec in specs] if a.workspace else []
    sweep = [orientation_row(spec) for spec in specs] if a.orientations else []
    if a.json:
        print(json.dumps({"runs": rows, "workspace": space, "orientations": sweep} if space or sweep else rows, indent=2))
    else:
        for rendered in ([table(rows)] if rows else []) + ([workspace_table(space)] if space else []) + \
                        ([orientation_table(sweep)] if sweep else []):
            print(rendered + "\n")
    if a.update_docs:
        data = update_docs(REPO, rows, space, sweep)
        path = os.path.join(REPO, DOCS_FIGURE)
        ran = bool(rows)
        rows, space, sweep = data["runs"], data["workspace"], data.get("orientations", [])
    else:  # a study of a few designs must not replace the tracked figure
        path = os.path.join(out, "design_study.png") if a.figure is None else a.figure
        ran = bool(rows)
    if path:
        if ran:  # the run figure is redrawn only when runs were made
            figure(rows, path)
            print(f"figure: {path}", file=sys.stderr)
        if space or sweep:
            front = os.path.join(os.path.dirname(path), "design_pareto.png")
            pareto(rows, space, front, sweep)
            print(f"figure: {front}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
