"""Kill rate per module of a `make mutate` run, from mutmut's result files (mutants/**/*.py.meta).

    python tools/mutation_report.py [build/mutate] [--survivors] [--json] [--modules guard,passive]

Only the safety-critical scope counts (``SCOPE``: per module, the mutant-name patterns `make mutate` runs; a
module's functions are named, not its whole file, where only some of them are on the safety path). Killed: a
test failed, or the mutant hung (timeout) or crashed; survived: every selected test passed; no tests: no
selected test reaches the mutated function (a gap too: it counts against the rate); equivalent: a survivor read and
listed in ``EQUIVALENT`` (left out of the rate: killed / (run − equivalent)). Exit 1 when any module's
kill rate is below ``--min`` (each module on its own: a good total cannot hide a weak module).
"""

from __future__ import annotations

import argparse
import fnmatch
import glob
import json
import os
import sys

# module (its path in the package, as named in docs/safety.md) -> the mutant names `make mutate` runs (mutmut:
# module.x_function or module.xǁClassǁmethod, then __mutmut_N)
P = "passive_haptics."
SCOPE = {
    "device/brakes.py": (P + "device.brakes.*",),
    "mechanism/guard.py": (P + "mechanism.guard.*",),
    # the locking guard's two-brake verdict (Fig. 9) and the curvature it reads
    "mechanism/kernels/sdof.py": (P + "mechanism.kernels.sdof.*",),
    "mechanism/kernels/two_link.py": (P + "mechanism.kernels.two_link.x_sdof_curvature__mutmut_*",),
    # Eqs. 3-4, from which every brake torque comes (the cone and the approximation only choose F_Cd)
    "mechanism/passive.py": (P + "mechanism.passive.x_passive_constraint__mutmut_*",
                             P + "mechanism.passive.x_velocity_pattern__mutmut_*"),
    "can/cycle.py": (P + "can.cycle.*",),
    "messages/schema.py": (P + "messages.schema.*",),
    "nodes/can_sensing.py": (P + "nodes.can_sensing.*",),
    "nodes/planner.py": (P + "nodes.planner.*",),
    "nodes/brake.py": (P + "nodes.brake.*",),
    # the launch checks that keep a graph safe: wiring (one publisher a topic, the reserved node_status, types,
    # subscribers without a publisher), one file per writer, graph-wide parameters alike, bounded numbers
    "graph/launch.py": (P + "graph.launch.x__wire__mutmut_*", P + "graph.launch.x__check_graph_wide__mutmut_*",
                        P + "graph.launch.x__check_topic_length__mutmut_*", P + "graph.launch.x__finite__mutmut_*"),
}
# survivors read and found equivalent (no input can tell them from the code), each with its reason in
# docs/safety.md ("Surviving mutants"): left out of the score's denominator. mutmut numbers a function's mutants in
# source order, so a change to that function renumbers them: re-read its survivors and update these names.
EQUIVALENT = frozenset(P + n for n in (
    *(f"device.brakes.{f}" for f in ("xǁBrakeSupervisorǁ__init____mutmut_7", "xǁBrakeSupervisorǁcommanded__mutmut_14",
                                     "xǁPassivityMonitorǁstate__mutmut_15", "xǁWatchdogǁ__init____mutmut_9",
                                     "xǁWatchdogǁ__init____mutmut_17", "xǁWatchdogǁ__init____mutmut_34",
                                     "x_velocity_noise_bound_rad_s__mutmut_6")),
    *(f"mechanism.passive.x_passive_constraint__mutmut_{i}" for i in (4, 6, 9, 11, 14, 16, 77, 79, 80, 82)),
    *(f"mechanism.guard.x_hand_force_N__mutmut_{i}" for i in (7, 9, 11, 13)),
    *(f"mechanism.passive.x_velocity_pattern__mutmut_{i}" for i in (4, 6)),
    *(f"can.cycle.xǁCycleAssemblerǁ{f}" for f in ("__init____mutmut_14", "__init____mutmut_16", "__init____mutmut_18",
                                                  "__init____mutmut_19", "__init____mutmut_24", "__init____mutmut_31",
                                                  "__init____mutmut_34", "complete__mutmut_19", "complete__mutmut_21",
                                                  "complete__mutmut_33", "join_cycle__mutmut_9", "join_cycle__mutmut_15",
                                                  "join_cycle__mutmut_16")),
    *(f"messages.schema.{f}" for f in ("x_clip_text__mutmut_2", "x_clip_text__mutmut_4", "xǁMessageTypeǁvalidate__mutmut_2",
                                       "x__check_scalar__mutmut_22", "x_decode__mutmut_5", "x_decode__mutmut_13",
                                       "x_decode__mutmut_29", "x__unrolled__mutmut_7",
                                       *(f"x__generate_fast_check__mutmut_{i}" for i in (89, 90, 91, 92, 96, 98, 128, 131)))),
    *(f"nodes.can_sensing.xǁCanSensingǁ{f}" for f in ("check_timeouts__mutmut_20", "check_timeouts__mutmut_21",
                                                       "read__mutmut_22", "setup__mutmut_32", "setup__mutmut_33",
                                                       "setup__mutmut_34", "setup__mutmut_37", "setup__mutmut_39",
                                                       "setup__mutmut_87", "read__mutmut_13", "read__mutmut_14",
                                                       "setup__mutmut_31")),
    # nodes/brake.py: a warning's key renamed (each key is its warning's own: no other warning shares it), and the
    # rest as docs/safety.md says
    *(f"nodes.brake.xǁBrakeǁ{f}" for f in ("check_watchdog__mutmut_14", "check_watchdog__mutmut_15",
                                             "on_brake_command__mutmut_6", "on_brake_command__mutmut_7",
                                             "on_brake_fault__mutmut_51", "on_brake_fault__mutmut_52",
                                             "set_released__mutmut_16", "set_released__mutmut_17",
                                             "drive__mutmut_24", "drive__mutmut_25",
                                             "on_brake_fault__mutmut_60", "on_brake_fault__mutmut_62",
                                             "on_brake_fault__mutmut_76", "on_brake_fault__mutmut_77",
                                             "heartbeat_state__mutmut_4", "heartbeat_state__mutmut_6",
                                             "heartbeat_state__mutmut_7", "on_brake_measured__mutmut_1",
                                             "on_brake_measured__mutmut_5", "on_brake_measured__mutmut_6",
                                             "publish_brake_status__mutmut_27", "setup__mutmut_9", "setup__mutmut_11")),
    "graph.launch.x__wire__mutmut_147", "graph.launch.x__check_graph_wide__mutmut_33",
    "graph.launch.x__check_graph_wide__mutmut_35",
    *(f"nodes.planner.xǁPlannerǁ{f}" for f in (
        "on_publisher_lost__mutmut_10", "on_publisher_lost__mutmut_11", "plan__mutmut_10", "plan__mutmut_11",
        "plan__mutmut_67", "plan__mutmut_69", "plan__mutmut_72", "plan__mutmut_90", "plan__mutmut_92",
        "plan__mutmut_133", "plan__mutmut_135", "plan__mutmut_138", "plan__mutmut_141",
        "plan__mutmut_234", "plan__mutmut_236", "plan__mutmut_241", "plan__mutmut_243", "plan__mutmut_255",
        "plan__mutmut_256", "render_serial__mutmut_17", "render_serial__mutmut_19", "render_serial__mutmut_27",
        "render_serial__mutmut_30", "contact_angles__mutmut_30", "contact_angles__mutmut_32",
        "contact_angles__mutmut_35", "command__mutmut_33", "render_closed_chain__mutmut_101",
        "render_closed_chain__mutmut_103", "render_closed_chain__mutmut_173", "render_closed_chain__mutmut_174",
        "plan__mutmut_143", "setup__mutmut_65", "setup__mutmut_83", "setup__mutmut_92", "setup__mutmut_100", "setup__mutmut_136",
        "setup__mutmut_137", "setup__mutmut_138", "setup__mutmut_139", "command__mutmut_53", "command__mutmut_54",
        "closed_chain_diagnostics__mutmut_10", "closed_chain_diagnostics__mutmut_13",
        "closed_chain_diagnostics__mutmut_19", "closed_chain_diagnostics__mutmut_24",
        "closed_chain_diagnostics__mutmut_51")),
))
KILLED = {1, 3, 36, -24, 24, 152, 255, -11, -9}
SURVIVED = {0}
NO_TESTS = {5, 33}


def patterns(modules: list[str] | None = None) -> tuple[str, ...]:
    """The mutant-name patterns of ``modules`` (names as in SCOPE, or their file's stem; None: all)."""
    chosen = [m for m in SCOPE if modules is None or m in modules or os.path.splitext(os.path.basename(m))[0] in modules]
    if modules is not None and not chosen:
        sys.exit(f"no module of the scope in {modules} (the scope: {', '.join(SCOPE)})")
    return tuple(p for m in chosen for p in SCOPE[m])


def results(stage: str, scope: tuple[str, ...]) -> dict[str, int | None]:
    """mutant name -> exit code of its test run (None: not run yet), for the names in ``scope``."""
    out = {}
    root = os.path.join(stage, "mutants")
    for meta in glob.glob(os.path.join(root, "**", "*.py.meta"), recursive=True):
        with open(meta) as fh:
            try:
                codes = json.load(fh)["exit_code_by_key"]
            except ValueError:  # being rewritten by a run in progress
                continue
        out.update({k: v for k, v in codes.items() if any(fnmatch.fnmatchcase(k, p) for p in scope)})
    return out


def scope_module(name: str) -> str:
    """The SCOPE module a mutant name belongs to."""
    return next(m for m, pats in SCOPE.items() if any(fnmatch.fnmatchcase(name, p) for p in pats))


def function_of(name: str) -> str:
    mangled = name.split("__mutmut_")[0].rsplit(".", 1)[1]
    return mangled[2:] if mangled.startswith("x_") else mangled[1:].strip("ǁ").replace("ǁ", ".")


def summary(codes: dict[str, int | None]) -> dict[str, dict]:
    table: dict[str, dict] = {}
    for name, code in codes.items():
        row = table.setdefault(scope_module(name), {"mutants": 0, "killed": 0, "survived": [], "equivalent": [],
                                                    "no_tests": [], "not_run": 0})
        row["mutants"] += 1
        if code is None:
            row["not_run"] += 1
        elif code in SURVIVED:
            row["equivalent" if name in EQUIVALENT else "survived"].append(name)
        elif code in NO_TESTS:
            row["no_tests"].append(name)
        else:
            row["killed"] += 1
    for row in table.values():
        judged = row["mutants"] - row["not_run"] - len(row["equivalent"])  # an equivalent mutant cannot be killed
        row["kill_rate"] = row["killed"] / judged if judged else float("nan")
    return {m: table[m] for m in SCOPE if m in table}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("stage", nargs="?", default="build/mutate", help="the staged tree `make mutate` ran in")
    ap.add_argument("--survivors", action="store_true", help="list the surviving and untested mutants")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--min", type=float, default=0.90, help="the kill rate below which a module fails (exit code 1)")
    ap.add_argument("--modules", help="comma-separated modules of the scope (guard, passive, launch, ... or "
                                      "mechanism/guard.py); default: all")
    ap.add_argument("--scope", action="store_true", help="print the mutant-name patterns of the scope (for mutmut run)")
    args = ap.parse_args()
    scope = patterns(args.modules.split(",") if args.modules else None)
    if args.scope:
        print(" ".join(scope))  # globs for mutmut: the Makefile turns off the shell's own (set -f)
        return
    codes = results(args.stage, scope)
    if not codes:
        sys.exit(f"no mutmut results under {args.stage}/mutants: run `make mutate` first")
    table = summary(codes)
    killed = sum(r["killed"] for r in table.values())
    judged = sum(r["mutants"] - r["not_run"] - len(r["equivalent"]) for r in table.values())
    total = killed / judged if judged else 0.0
    below = [m for m, r in table.items() if not r["kill_rate"] >= args.min]  # NaN (nothing judged yet) fails too
    if args.json:
        print(json.dumps({"modules": table, "killed": killed, "judged": judged, "kill_rate": total, "min": args.min,
                          "below_min": below}, indent=1))
    else:
        print(f"{'module':<22} {'mutants':>7} {'killed':>6} {'survived':>8} {'equivalent':>10} {'no tests':>8} {'kill rate':>9}")
        for module, r in table.items():
            print(f"{module:<22} {r['mutants']:>7} {r['killed']:>6} {len(r['survived']):>8} {len(r['equivalent']):>10} {len(r['no_tests']):>8} "
                  f"{r['kill_rate'] * 100:8.1f} %" + (f"  ({r['not_run']} not run)" if r["not_run"] else "")
                  + ("  BELOW" if module in below else ""))
        print(f"{'total':<22} {judged:>7} {killed:>6} {'':>8} {'':>10} {'':>8} {total * 100:8.1f} %")
        if args.survivors:
            for r in table.values():
                for kind in ("survived", "no_tests", "equivalent"):
                    for name in sorted(r[kind], key=lambda n: (function_of(n), int(n.rsplit("_", 1)[1]))):
                        print(f"{kind:<10} {name}")
        if below:
            print(f"below {args.min * 100:g} %: {', '.join(below)}", file=sys.stderr)
    sys.exit(1 if below else 0)


if __name__ == "__main__":
    main()
