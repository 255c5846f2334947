"""Print pip constraints pinning every dependency of pyproject.toml to its declared lower bound.

`make check-min` installs the project with these constraints into .venv-min and runs the tests there, so a
lower bound that is too low (an API the code uses is missing from that version) fails there, not in a lab.
Extras are included (``--extras viz,analysis``; default: every extra but ``bench``).
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import tomllib

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
_REQ = re.compile(r"^\s*([A-Za-z0-9][A-Za-z0-9._-]*)\s*(?:\[[^\]]*\])?\s*>=\s*([0-9][^,;\s]*)")


def lower_bounds(project: dict, extras: list[str]) -> dict[str, str]:
    """name -> the version of its ``>=`` bound, for the dependencies and the given extras."""
    reqs = list(project.get("dependencies", []))
    for extra in extras:
        reqs += project.get("optional-dependencies", {}).get(extra, [])
    out = {}
    for req in reqs:
        m = _REQ.match(req)
        if m and m.group(1).lower() != project["name"]:
            out[m.group(1)] = m.group(2)
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--extras", default=None, help="comma-separated extras (default: all but bench and test)")
    args = parser.parse_args()
    with open(os.path.join(REPO, "pyproject.toml"), "rb") as fh:
        project = tomllib.load(fh)["project"]
    extras = (args.extras.split(",") if args.extras is not None
              else [e for e in project.get("optional-dependencies", {}) if e not in ("bench", "test")])
    for name, version in sorted(lower_bounds(project, extras).items(), key=lambda kv: kv[0].lower()):
        print(f"{name}=={version}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
