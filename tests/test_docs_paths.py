"""No tracked text file names a folder of one machine.

The rule, on every file ``git ls-files`` lists ending in .md, .py, .toml, .txt, .cfg, .ini, .sh, .yml or
.yaml, and the Makefile: an absolute path (a ``/`` not preceded by a letter, digit, ``.``, ``~``, ``-`` or
``_``, so not the middle of a URL or of a relative path) whose first component is ``work``, ``root``,
``home``, ``Users``, ``mnt`` or ``media`` is refused, and so is one under ``/tmp`` whose next component
does not start with ``phd-``. ``/tmp/phd-*`` names what the project's code makes at run time (the ipc
socket directories, ``/tmp/phd-ipc-*``) and stays allowed; system paths (``/usr/bin/chromium``,
``/dev/shm``, ``/proc``) are not a developer's folder and are not checked. A folder that differs per
machine comes from an argument or an environment variable (``$LICHTBLICK_DIR``, a baseline directory
given to ``tools/lockstep_logs.py check DIR``). This file's own examples of the rule are not scanned.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

from graphutil import REPO

SUFFIXES = (".md", ".py", ".toml", ".txt", ".cfg", ".ini", ".sh", ".yml", ".yaml")
MACHINE_PATH = re.compile(r"(?<![\w.~-])(?:/(?:work|root|home|Users|mnt|media)/|[/]tmp/(?!phd-))")


def machine_paths(text: str) -> list[tuple[int, str]]:
    """(line number, line) of each line naming a machine path by the rule above."""
    return [(n, line.strip()) for n, line in enumerate(text.splitlines(), 1) if MACHINE_PATH.search(line)]


def test_the_rule():
    refused = ["python tools/viewer_screenshot.py /work/lichtblick-src/web/.webpack",
               "tools/lockstep_logs.py check /work/baseline", "cd /home/alice/src", "see /tmp/baseline",
               "`/root/.cache`", "(/Users/bob/x)"]
    allowed = ["the sockets go to /tmp/phd-ipc-*", "https://example.org/home/page", "runs/work/log.mcap",
               "/usr/bin/chromium", "~/work/x", '"$LICHTBLICK_DIR/web/.webpack"', "docs/work/x.md"]
    assert [s for s in refused if not machine_paths(s)] == []
    assert [s for s in allowed if machine_paths(s)] == []


def test_no_tracked_file_names_a_machine_path():
    files = subprocess.run(["git", "ls-files"], cwd=REPO, capture_output=True, text=True, check=True).stdout.split()
    checked = [f for f in files if (f.endswith(SUFFIXES) or f.rsplit("/", 1)[-1] == "Makefile")
               and f != "tests/test_docs_paths.py"]
    assert len(checked) > 100  # the listing worked
    found = []
    for name in checked:
        path = Path(REPO) / name
        if not path.is_file():  # deleted in the work tree, not yet committed
            continue
        found += [f"{name}:{n}: {line}" for n, line in machine_paths(path.read_text(errors="replace"))]
    assert found == [], "machine paths (give an argument or an environment variable instead):\n" + "\n".join(found)
