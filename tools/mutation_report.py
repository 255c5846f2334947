"""Kill rate per module of a `make mutate` run, from mutmut's result files (mutants/**/*.py.meta).

    python tools/mutation_report.py [build/mutate] [--survivors] [--json]

Only the safety-critical scope counts (``SCOPE``: the mutant-name patterns `make mutate` runs). Killed: a test
failed, or the mutant hung (timeout) or crashed; survived: every selected test passed; no tests: no selected test
reaches the mutated function (a gap too: it counts against the rate). Exit 1 when the total is below ``--min``.
"""

from __future__ import annotations

import argparse
import fnmatch
import glob
import json
import os
import sys

# the mutant names `make mutate` runs (mutmut: module.x_function or module.xǁClassǁmethod, then __mutmut_N)
SCOPE = (
    "passive_haptics.device.brakes.*",
    "passive_haptics.mechanism.guard.*",
    "passive_haptics.can.cycle.*",
    "passive_haptics.messages.schema.*",
    "passive_haptics.mechanism.passive.x_passive_constraint__mutmut_*",
    "passive_haptics.mechanism.passive.x_velocity_pattern__mutmut_*",
)
KILLED = {1, 3, 36, -24, 24, 152, 255, -11, -9}
SURVIVED = {0}
NO_TESTS = {5, 33}


def results(stage: str) -> dict[str, int | None]:
    """mutant name -> exit code of its test run (None: not run yet), for the names in SCOPE."""
    out = {}
    root = os.path.join(stage, "mutants")
    for meta in glob.glob(os.path.join(root, "**", "*.py.meta"), recursive=True):
        with open(meta) as fh:
            try:
                codes = json.load(fh)["exit_code_by_key"]
            except ValueError:  # being rewritten by a run in progress
                continue
        out.update({k: v for k, v in codes.items() if any(fnmatch.fnmatchcase(k, p) for p in SCOPE)})
    return out


def module_of(name: str) -> str:
    head = name.split("__mutmut_")[0]
    return head.rsplit(".", 1)[0]


def function_of(name: str) -> str:
    mangled = name.split("__mutmut_")[0].rsplit(".", 1)[1]
    return mangled[2:] if mangled.startswith("x_") else mangled[1:].strip("ǁ").replace("ǁ", ".")


def summary(codes: dict[str, int | None]) -> dict[str, dict]:
    table: dict[str, dict] = {}
    for name, code in codes.items():
        row = table.setdefault(module_of(name), {"mutants": 0, "killed": 0, "survived": [], "no_tests": [], "not_run": 0})
        row["mutants"] += 1
        if code is None:
            row["not_run"] += 1
        elif code in SURVIVED:
            row["survived"].append(name)
        elif code in NO_TESTS:
            row["no_tests"].append(name)
        else:
            row["killed"] += 1
    for row in table.values():
        judged = row["mutants"] - row["not_run"]
        row["kill_rate"] = row["killed"] / judged if judged else float("nan")
    return dict(sorted(table.items()))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("stage", nargs="?", default="build/mutate", help="the staged tree `make mutate` ran in")
    ap.add_argument("--survivors", action="store_true", help="list the surviving and untested mutants")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--min", type=float, default=0.90, help="the kill rate below which the exit code is 1")
    ap.add_argument("--scope", action="store_true", help="print the mutant-name patterns of the scope (for mutmut run)")
    args = ap.parse_args()
    if args.scope:
        print(" ".join(SCOPE))  # globs for mutmut: the Makefile turns off the shell's own (set -f)
        return
    codes = results(args.stage)
    if not codes:
        sys.exit(f"no mutmut results under {args.stage}/mutants: run `make mutate` first")
    table = summary(codes)
    killed = sum(r["killed"] for r in table.values())
    judged = sum(r["mutants"] - r["not_run"] for r in table.values())
    total = killed / judged if judged else 0.0
    if args.json:
        print(json.dumps({"modules": table, "killed": killed, "judged": judged, "kill_rate": total}, indent=1))
    else:
        print(f"{'module':<38} {'mutants':>7} {'killed':>6} {'survived':>8} {'no tests':>8} {'kill rate':>9}")
        for module, r in table.items():
            print(f"{module:<38} {r['mutants']:>7} {r['killed']:>6} {len(r['survived']):>8} {len(r['no_tests']):>8} "
                  f"{r['kill_rate'] * 100:8.1f} %" + (f"  ({r['not_run']} not run)" if r["not_run"] else ""))
        print(f"{'total':<38} {judged:>7} {killed:>6} {'':>8} {'':>8} {total * 100:8.1f} %")
        if args.survivors:
            for module, r in table.items():
                for kind in ("survived", "no_tests"):
                    for name in sorted(r[kind], key=lambda n: (function_of(n), int(n.rsplit("_", 1)[1]))):
                        print(f"{kind:<9} {name}")
    sys.exit(0 if total >= args.min else 1)


if __name__ == "__main__":
    main()
