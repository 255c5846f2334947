"""Run the shipped experiments on the lockstep clock and compare their logs with a baseline.

    python tools/lockstep_logs.py record DIR      # the four runs into DIR/<name>/ (before a change)
    python tools/lockstep_logs.py check DIR       # the same runs again, each compared with DIR/<name>/log.mcap
    python tools/lockstep_logs.py check DIR stick_filter=window   # ... with launch arguments added to every run

A change that must not alter behaviour (a refactoring) keeps the control topics
identical message for message, header stamps aside (``phd log diff``). Exit code
0 when every run matches.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RUNS = {
    "virtual_wall": ["launch/virtual_wall.toml"],
    "path_guidance_a": ["launch/path_guidance.toml", "case=a"],
    "wall_corner": ["launch/wall_corner.toml"],
    "virtual_wall_can": ["launch/virtual_wall.toml", "device=can"],
}
SEED = "seed=3"


def phd(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "passive_haptics.cli", *args], cwd=REPO, text=True, capture_output=True)


def run(name: str, run_dir: str, added: list[str] = ()) -> str:
    file, *extra = RUNS[name]
    proc = phd("launch", file, "clock=lockstep", SEED, *extra, *added, "--run-dir", run_dir, "--quiet", "--no-console")
    if proc.returncode != 0:
        sys.exit(f"{name}: launch failed ({proc.returncode}):\n{proc.stderr}")
    return os.path.join(run_dir, "log.mcap")


def main(argv: list[str]) -> int:
    if len(argv) < 2 or argv[0] not in ("record", "check") or not all("=" in a for a in argv[2:]):
        print(__doc__, file=sys.stderr)
        return 2
    mode, base, added = argv[0], os.path.abspath(argv[1]), argv[2:]
    failed = 0
    for name in RUNS:
        if mode == "record":
            print(f"{name}: {run(name, os.path.join(base, name), added)}")
            continue
        with tempfile.TemporaryDirectory(prefix="phd-lockstep-") as tmp:
            log = run(name, os.path.join(tmp, name), added)
            diff = phd("log", "diff", os.path.join(base, name, "log.mcap"), log)
            print(f"== {name}\n{diff.stdout}{diff.stderr}", end="")
            failed += diff.returncode != 0
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
