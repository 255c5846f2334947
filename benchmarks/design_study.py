"""The design study of Section 6 in closed loop: the same tasks on every design, lockstep, fixed seed.

    python benchmarks/design_study.py [--out DIR] [--designs 2link,3link,cvt:1,cvt:2,cvt:1:planner] [--jobs 2]
                                      [--update-docs | --figure PATH] [--json]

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
ripple peak to peak; docs/experiments.md, "Rendering quality"). ``--args stick_filter=window``: the
same study with the opt-in stick/slip decision of issue 25 (the default, ``none``, is the paper's literal split).
``--workspace``: also the displayable fraction over each design's workspace beside its brake count
(``phd workspace --json`` at the design's links, a 21 × 21 grid: the mean over reachable points of the
fraction of force directions in the passive FME, averaged over velocity directions; the analysis, not a
run; a ``cvt:K:planner`` design, whose k moves, has none). ``fivebar:IJ...`` is the five-bar braked on the
joints of those digits (``fivebar:0123``: brakes 0,1,2,3). With ``--workspace`` a second figure,
``design_pareto.png`` beside the first: capability (displayable over the workspace; runs without a lock)
against brake count.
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
           ("penetration_ripple_p2p_max_m", "penetration ripple p-p [mm]", 1e3, "{:.2f}"))


def run(out: str, task: str, spec: str, guard: bool, reuse: bool = False, added: tuple = ()) -> dict:
    name = spec.replace(":", "_b", 1) if spec.startswith("fivebar:") else spec.replace(":", "_k", 1).replace(":", "_")
    run_dir = os.path.join(out, f"{task}-{name}-guard_{'on' if guard else 'off'}")
    report_file = os.path.join(run_dir, "report.json")
    if not (reuse and os.path.isfile(report_file)):
        cmd = [sys.executable, "-m", "passive_haptics.cli", "launch", *TASKS[task], "clock=lockstep", SEED,
               f"guard={'true' if guard else 'false'}", *launch_args(spec), *added, "--run-dir", run_dir, "--quiet", "--no-console"]
        proc = subprocess.run(cmd, cwd=REPO, text=True, capture_output=True)
        if proc.returncode != 0:
            raise SystemExit(f"{' '.join(cmd)}: exit {proc.returncode}\n{proc.stderr}")
    with open(report_file) as f:
        report = json.load(f)
    # a lockstep run answers every state; a log without some of them (a logger that fell behind) is no result
    if report.get("commands_traced_to_state") != 1.0 or report.get("lockstep_timeouts"):
        raise SystemExit(f"{run_dir}: only {report.get('commands_traced_to_state', 0) * 100:.1f} % of the commands trace to a "
                         f"logged state ({report.get('lockstep_timeouts', 0)} lockstep timeouts): the log is incomplete, "
                         f"run it again")
    return {"task": task, "design": spec, "guard": guard, "run_dir": run_dir,
            **{k: report.get(k) for k, *_ in COLUMNS}, "lockstep_timeouts": report.get("lockstep_timeouts", 0)}


def workspace_args(spec: str) -> list[str] | None:
    """``phd workspace`` arguments of a design spec at the design's links (None: a CVT whose k moves)."""
    from passive_haptics.device.designs import design

    name, _, rest = spec.partition(":")
    if name == "fivebar":
        d = design(name, 1.0, [], 0.0, ",".join(rest))
        return ["--design", "fivebar", "--links", ",".join(str(x) for x in (d.base_m, *d.link_lengths_m)),
                "--brakes", ",".join(str(j) for j in d.braked_joints)]
    k, _, mode = rest.partition(":")
    if mode:
        return None
    d = design(name, float(k or 1.0))
    return ["--links", ",".join(str(x) for x in d.link_lengths_m)] + (["--cvt", k] if k else [])


def workspace_row(spec: str, grid: int = 21) -> dict:
    """Brake count and displayable fraction over the workspace of one design (``phd workspace --json``)."""
    from passive_haptics.device.designs import design

    name, _, rest = spec.partition(":")
    d = design(name, 1.0, [], 0.0, ",".join(rest)) if name == "fivebar" else design(name, 1.0)
    args = workspace_args(spec)
    row = {"design": spec, "brakes": d.brakes, "workspace_displayable": None, "reachable": None}
    if args is None:
        return row
    proc = subprocess.run([sys.executable, "-m", "passive_haptics.cli", "workspace", *args, "--grid", str(grid), "--json"],
                          cwd=REPO, text=True, capture_output=True)
    if proc.returncode != 0:
        raise SystemExit(f"phd workspace {' '.join(args)}: exit {proc.returncode}\n{proc.stderr}")
    summary = json.loads(proc.stdout)["summary"]
    return {**row, "workspace_displayable": summary["mean"], "reachable": summary["reachable_fraction"]}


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
    return text


def update_docs(repo: str, rows: list[dict], space: list[dict]) -> dict:
    """Merge the rows into docs/figures/design_study.json and render docs/designs.md's tables from it; the merged
    rows ({"runs": [...], "workspace": [...]}) are returned, for the figures."""
    path = os.path.join(repo, DOCS_JSON)
    data = {"runs": [], "workspace": []}
    if os.path.isfile(path):
        with open(path) as f:
            data = json.load(f)
    data["runs"] = merged(data["runs"], tracked_rows(rows))
    data["workspace"] = merged(data.get("workspace", []), space, ("design",))
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, "w") as f:
        json.dump(data, f, indent=1)
        f.write("\n")
    page = os.path.join(repo, DOCS_PAGE)
    if os.path.isfile(page):
        with open(page) as f:
            text = f.read()
        with open(page, "w") as f:
            f.write(docs_page(text, data))
    return data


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


def pareto(rows: list[dict], space: list[dict], path: str) -> None:
    """Capability against brake count: displayable over the workspace (analysis) and the share of runs
    (tasks × guard) without a lock (longest lock under ``LOCK_S``), per design, each point labelled; the designs no other beats on both
    axes at no more brakes are joined (the Pareto front)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9.5, 3.8))
    free = {r["design"]: [] for r in rows}
    for r in rows:
        free[r["design"]].append((r["longest_lock_s"] or 0.0) < LOCK_S)
    series = (("displayable over the workspace [%]", {w["design"]: 100 * w["workspace_displayable"] for w in space
                                                       if w["workspace_displayable"] is not None}),
              ("runs without a lock [%]", {d: 100 * sum(v) / len(v) for d, v in free.items()}))
    count = {w["design"]: w["brakes"] for w in space}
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
    fig.suptitle("capability against brake count (benchmarks/design_study.py --workspace)", fontsize=10)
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
                    "(e.g. stick_filter=window: the opt-in stick/slip decision of issue 25)")
    ap.add_argument("--reuse", action="store_true", help="take a run whose report.json is already in --out (a study "
                    "interrupted, or refused for an incomplete log, goes on where it stopped: delete that run's directory)")
    ap.add_argument("--workspace", action="store_true", help="also print each design's brake count and displayable "
                    "fraction over its workspace (phd workspace, 21 x 21)")
    a = ap.parse_args(argv)
    out = os.path.abspath(a.out)
    jobs = [(task, spec, guard) for task in TASKS for spec in a.designs.split(",") for guard in (False, True)]
    with ThreadPoolExecutor(max(1, a.jobs)) as pool:
        added = tuple(x for x in a.args.split(",") if x)
        rows = list(pool.map(lambda j: run(out, *j, reuse=a.reuse, added=added), jobs))
    space = [workspace_row(spec) for spec in a.designs.split(",")] if a.workspace else []
    if a.json:
        print(json.dumps({"runs": rows, "workspace": space} if a.workspace else rows, indent=2))
    else:
        print(table(rows))
        if space:
            print("\n" + workspace_table(space))
    if a.update_docs:
        data = update_docs(REPO, rows, space)
        rows, space = data["runs"], data["workspace"] or space
        path = os.path.join(REPO, DOCS_FIGURE)
    else:  # a study of a few designs must not replace the tracked figure
        path = os.path.join(out, "design_study.png") if a.figure is None else a.figure
    if path:
        figure(rows, path)
        print(f"figure: {path}", file=sys.stderr)
        if space:
            front = os.path.join(os.path.dirname(path), "design_pareto.png")
            pareto(rows, space, front)
            print(f"figure: {front}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
