"""The rendering study of docs/experiments.md: each shipped experiment, each rendering variant, seeds 1-4, lockstep.

    python benchmarks/rendering_study.py [--out DIR] [--jobs 2] [--seeds 1,2,3,4] [--variants smooth,paper]
                                         [--update-docs] [--json] [--reuse]

Every run is ``phd launch FILE clock=lockstep seed=S VARIANT --inproc`` (one process, the same control topics as
one process per node, ``tests/test_inproc.py``), so each row is reproducible message for message; its figures are
the experiment report's (``report.json`` in ``DIR/<experiment>-<variant>-seed<S>``): per the experiment's main
contact phase (virtual_wall's slide, path_guidance's push, wall_corner's slide) the mode switches and torque ripple
of the worst brake, the logged and true penetration ripple, and over the run the worst of every contact phase, the
peak penetration, the mean angle error, the slide (logged and true), the longest lock, the brakes' largest power
and the passivity monitor's releases (docs/experiments.md, "Rendering quality", defines each).

The variants are launch arguments: ``smooth`` (the default, launch/rendering/smooth.toml), ``paper`` (the paper's
Eqs. 3-4 on each sample, launch/rendering/paper.toml) and the steps between them. Prints the tables of
docs/experiments.md and, per seed, every figure of path_guidance and wall_corner on which ``smooth`` is worse than
``paper``. ``--update-docs`` writes the rows to the tracked ``docs/figures/rendering_study.json`` and renders
docs/experiments.md's tables from it (``tests/test_rendering_study.py`` checks the page against the file and runs
one row again).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from concurrent.futures import ThreadPoolExecutor

from design_study import complete_report, launched, merged, replace_table, write_tracked

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DOCS_JSON = "docs/figures/rendering_study.json"
DOCS_PAGE = "docs/experiments.md"
#: experiment -> (launch file and its arguments, the main contact phase)
EXPERIMENTS = {
    "virtual_wall": (["launch/virtual_wall.toml"], "slide"),
    "path_guidance": (["launch/path_guidance.toml", "case=a"], "push"),
    "wall_corner": (["launch/wall_corner.toml"], "slide"),
}
#: variant -> its launch arguments (docs/experiments.md, "Rendering quality")
VARIANTS = {
    "paper": ("rendering=paper",),
    "paper stick_filter=window": ("rendering=paper", "stick_filter=window"),
    "paper stick_filter=window brake_lag=0.01 subcount=true": ("rendering=paper", "stick_filter=window",
                                                               "brake_lag=0.01", "subcount=true"),
    "smooth rest_capacity=0": ("rest_capacity=0",),
    "smooth brake_lag=0.01": ("brake_lag=0.01",),
    "smooth": (),
}
SEEDS = (1, 2, 3, 4)
ROW_KEYS = ("experiment", "variant", "seed")
#: the figures of a row: key, column header, scale, format; "lower is better" for every one but the slide
FIGURES = (
    ("switches_hz", "switches, worst brake [/s]", 1.0, "{:.1f}"),
    ("torque_ripple_N_m", "torque ripple, worst brake [mN·m]", 1e3, "{:.1f}"),
    ("ripple_p2p_m", "ripple p-p [mm]", 1e3, "{:.3f}"),
    ("ripple_true_p2p_m", "true ripple p-p [mm]", 1e3, "{:.3f}"),
    ("ripple_true_std_m", "true ripple std [µm]", 1e6, "{:.2f}"),
    ("switches_max_hz", "switches, worst phase [/s]", 1.0, "{:.1f}"),
    ("torque_ripple_max_N_m", "torque ripple, worst phase [mN·m]", 1e3, "{:.1f}"),
    ("ripple_true_p2p_max_m", "true ripple p-p, worst phase [mm]", 1e3, "{:.3f}"),
    ("penetration_max_m", "peak penetration [mm]", 1e3, "{:.3f}"),
    ("angle_error_mean_deg", "angle error [°]", 1.0, "{:.2f}"),
    ("slide_m", "slide [mm]", 1e3, "{:.1f}"),
    ("slide_true_m", "true slide [mm]", 1e3, "{:.1f}"),
    ("longest_lock_s", "longest lock [s]", 1.0, "{:.3f}"),
    ("brake_power_max_W", "brake power max [W] (0: ≤ 0, only dissipating)", 1.0, "{:.3f}"),
    ("active_power_releases", "active-power releases", 1, "{:d}"),
)
FIGURE = {f[0]: f for f in FIGURES}  # key -> (key, header, scale, format)
#: figures a larger value of which is no worse (the path along the wall the hand got)
MORE_IS_BETTER = ("slide_m", "slide_true_m")


def row_of(report: dict, experiment: str, variant: str, seed: int) -> dict:
    """The study's figures of one run's report.json."""
    phase = report["rendering"][EXPERIMENTS[experiment][1]]
    return {"experiment": experiment, "variant": variant, "seed": seed,
            "switches_hz": max(phase["mode_switches_hz"]), "torque_ripple_N_m": max(phase["torque_ripple_rms_N_m"]),
            "ripple_p2p_m": phase["penetration_ripple_p2p_m"], "ripple_true_p2p_m": phase["penetration_ripple_true_p2p_m"],
            "ripple_true_std_m": phase["penetration_ripple_true_std_m"],
            "switches_max_hz": report["mode_switches_max_hz"], "torque_ripple_max_N_m": report["torque_ripple_max_N_m"],
            "ripple_true_p2p_max_m": report["penetration_ripple_true_p2p_max_m"],
            **{k: report[k] for k in ("penetration_max_m", "angle_error_mean_deg", "slide_m", "slide_true_m",
                                      "longest_lock_s", "brake_power_max_W")},
            "active_power_releases": int(report.get("release_reasons", {}).get("active_power", 0))}


def command(experiment: str, variant: str, seed: int) -> list[str]:
    """The run's ``phd launch`` arguments (after ``phd``)."""
    files, _ = EXPERIMENTS[experiment]
    return ["launch", *files, "clock=lockstep", f"seed={seed}", *VARIANTS[variant]]


def run(out: str, experiment: str, variant: str, seed: int, reuse: bool = False) -> dict:
    run_dir = os.path.join(out, f"{experiment}-{variant.replace(' ', '_').replace('=', '')}-seed{seed}")
    if not (reuse and os.path.isfile(os.path.join(run_dir, "report.json"))):
        launched([sys.executable, "-m", "passive_haptics.cli", *command(experiment, variant, seed), "--inproc",
                  "--run-dir", run_dir, "--quiet", "--no-console", "--plots", "none"])
    return row_of(complete_report(run_dir), experiment, variant, seed)


def cell(row: dict, key: str) -> str:
    _, _, scale, fmt = FIGURE[key]
    v = row[key]
    if key == "brake_power_max_W" and v is not None:
        v = 0.0 if v <= 0.0 else v  # ≤ 0 W: the brakes only took energy out; its rounding's sign is no figure
    return "–" if v is None else fmt.format(int(v) if fmt == "{:d}" else v * scale)


def seed_table(rows: list[dict], seed: int = 3) -> str:
    """Every figure of every experiment and variant at one seed."""
    head = f"| run (seed {seed}) | rendering | " + " | ".join(f[1] for f in FIGURES) + " |"
    lines = [head, "|" + "---|" * (2 + len(FIGURES))]
    for r in rows:
        if r["seed"] == seed:
            lines.append(f"| {r['experiment']} | `{r['variant']}` | " + " | ".join(cell(r, f[0]) for f in FIGURES) + " |")
    return "\n".join(lines)


SEEDS_FIGURES = ("switches_hz", "ripple_true_p2p_m", "penetration_max_m", "angle_error_mean_deg")


def seeds_table(rows: list[dict]) -> str:
    """The main figures per seed: the phase's worst switches and true ripple, the peak penetration, the angle error."""
    seeds = sorted({r["seed"] for r in rows})
    head = "| run | rendering | " + " | ".join(f"{FIGURE[k][1]}, seeds {', '.join(map(str, seeds))}"
                                               for k in SEEDS_FIGURES) + " |"
    lines = [head, "|" + "---|" * (2 + len(SEEDS_FIGURES))]
    for (experiment, variant) in dict.fromkeys((r["experiment"], r["variant"]) for r in rows):
        by_seed = {r["seed"]: r for r in rows if (r["experiment"], r["variant"]) == (experiment, variant)}
        cells = [" / ".join(cell(by_seed[s], k) if s in by_seed else "–" for s in seeds) for k in SEEDS_FIGURES]
        lines.append(f"| {experiment} | `{variant}` | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def worse(rows: list[dict], new: str = "smooth", old: str = "paper",
          experiments: tuple = ("path_guidance", "wall_corner")) -> list[tuple]:
    """(experiment, seed, figure key, old value, new value) of every figure on which ``new`` is worse than ``old``
    (larger; smaller for the slide) at the precision the tables print."""
    index = {(r["experiment"], r["variant"], r["seed"]): r for r in rows}
    out = []
    for (experiment, variant, seed), r in index.items():
        base = index.get((experiment, old, seed))
        if variant != new or experiment not in experiments or base is None:
            continue
        for key, *_ in FIGURES:
            a, b = cell(base, key), cell(r, key)
            if a == b or "–" in (a, b):
                continue
            if (float(b) < float(a)) if key in MORE_IS_BETTER else (float(b) > float(a)):
                out.append((experiment, seed, key, a, b))
    return out


def worse_table(rows: list[dict]) -> str:
    head = "| run | seed | figure | `paper` | `smooth` |"
    lines = [head, "|---|---|---|---|---|"]
    for experiment, seed, key, a, b in worse(rows):
        lines.append(f"| {experiment} | {seed} | {FIGURE[key][1]} | {a} | {b} |")
    return "\n".join(lines)


def docs_page(text: str, data: dict) -> str:
    """docs/experiments.md with the study's three tables rendered from ``data`` (docs/figures/rendering_study.json)."""
    rows = data["runs"]
    text = replace_table(text, seed_table([]).splitlines()[0], seed_table(rows))
    text = replace_table(text, seeds_table(rows).splitlines()[0], seeds_table(rows))
    return replace_table(text, worse_table([]).splitlines()[0], worse_table(rows))


def update_docs(repo: str, rows: list[dict]) -> dict:
    path = os.path.join(repo, DOCS_JSON)
    data = {"runs": []}
    if os.path.isfile(path):
        with open(path) as f:
            data = json.load(f)
    data["runs"] = merged(data["runs"], rows, ROW_KEYS)
    order = {v: i for i, v in enumerate(VARIANTS)}
    data["runs"].sort(key=lambda r: (list(EXPERIMENTS).index(r["experiment"]), order.get(r["variant"], 99), r["seed"]))
    write_tracked(data, path, os.path.join(repo, DOCS_PAGE), docs_page)
    return data


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="runs/rendering_study", help="run directories go here")
    ap.add_argument("--jobs", type=int, default=2, help="runs at the same time (lockstep: the results do not depend on it)")
    ap.add_argument("--seeds", default=",".join(map(str, SEEDS)), help="comma-separated seeds")
    ap.add_argument("--variants", default=",".join(VARIANTS), help=f"comma-separated, of: {', '.join(VARIANTS)}")
    ap.add_argument("--experiments", default=",".join(EXPERIMENTS), help=f"comma-separated, of {','.join(EXPERIMENTS)}")
    ap.add_argument("--update-docs", action="store_true", help=f"merge the rows into {DOCS_JSON} and render {DOCS_PAGE}'s tables")
    ap.add_argument("--json", action="store_true", help="print the rows as JSON instead of the tables")
    ap.add_argument("--reuse", action="store_true", help="take a run whose report.json is already in --out")
    args = ap.parse_args(argv)
    try:
        seeds = [int(s) for s in args.seeds.split(",") if s]
    except ValueError:
        ap.error(f"--seeds: expected comma-separated integers, got {args.seeds!r}")
    variants = [v for v in args.variants.split(",") if v]
    experiments = [e for e in args.experiments.split(",") if e]
    for name, given, known in (("--variants", variants, VARIANTS), ("--experiments", experiments, EXPERIMENTS)):
        unknown = [v for v in given if v not in known]
        if unknown:
            ap.error(f"{name}: unknown {unknown[0]!r} (known: {', '.join(known)})")
    jobs = [(e, v, s) for e in experiments for v in variants for s in seeds]
    done = 0
    with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        futures = [pool.submit(run, args.out, *job, args.reuse) for job in jobs]
        rows = []
        for fut in futures:
            rows.append(fut.result())
            done += 1
            print(f"\r[rendering_study] {done}/{len(jobs)} runs", end="", file=sys.stderr, flush=True)
    print(file=sys.stderr)
    if args.update_docs:
        rows = update_docs(REPO, rows)["runs"]
    if args.json:
        print(json.dumps(rows, indent=1))
        return 0
    print(seed_table(rows, 3 if 3 in seeds else seeds[0]), "", seeds_table(rows), "", worse_table(rows), sep="\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
