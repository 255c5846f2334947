"""The packaged experiments: the launch files installed as ``passive_haptics.launch``.

The repository's top-level ``launch/`` is that package (``[tool.setuptools.package-dir]``), so a
checkout, an editable install and a wheel find the same files. An experiment is a ``*.toml`` at
the top of it (``virtual_wall``, ``path_guidance``, ...); its subdirectories hold the parts the
experiments include (devices, faults, Fig. 7 cases, viz), found relative to the including file.
"""

from __future__ import annotations

import os
import shutil
import tomllib

import passive_haptics.launch

from passive_haptics.errors import CliError

SUFFIX = ".toml"


def packaged_dir() -> str:
    """The directory of the packaged launch files."""
    return os.path.dirname(os.path.abspath(passive_haptics.launch.__file__))


def experiments() -> dict[str, str]:
    """Experiment name -> path of its launch file, sorted by name."""
    root = packaged_dir()
    return {f[:-len(SUFFIX)]: os.path.join(root, f) for f in sorted(os.listdir(root)) if f.endswith(SUFFIX)}


def description(path: str) -> str:
    """``[launch] description`` of a launch file ('' when it has none or cannot be read)."""
    try:
        with open(path, "rb") as fh:
            launch = tomllib.load(fh).get("launch", {})
    except (OSError, tomllib.TOMLDecodeError):
        return ""
    text = launch.get("description", "") if isinstance(launch, dict) else ""
    return text if isinstance(text, str) else ""


def resolve(file_or_name: str) -> str:
    """The launch file to run: ``file_or_name`` itself when it exists (a path wins), else the packaged
    experiment of that name (``virtual_wall`` or ``virtual_wall.toml``). ``CliError`` naming both otherwise."""
    if os.path.exists(file_or_name):
        return file_or_name
    name = file_or_name[:-len(SUFFIX)] if file_or_name.endswith(SUFFIX) else file_or_name
    found = experiments()
    if os.sep not in name and name in found:
        return found[name]
    raise CliError(f"FILE {file_or_name!r}: no such file, and no packaged experiment of that name "
                   f"(packaged: {', '.join(found)}; 'phd launch --list' describes them)")


def launch_files() -> list[str]:
    """Every packaged launch file, relative to :func:`packaged_dir`, sorted."""
    root = packaged_dir()
    out = []
    for here, dirs, files in os.walk(root):
        dirs[:] = sorted(d for d in dirs if not d.startswith(("_", ".")))
        out += [os.path.relpath(os.path.join(here, f), root) for f in files if f.endswith(SUFFIX)]
    return sorted(out)


def _same_file(a: str, b: str) -> bool:
    try:
        with open(a, "rb") as fa, open(b, "rb") as fb:
            return fa.read() == fb.read()
    except OSError:
        return False


def copy_to(dest: str, force: bool = False) -> list[str]:
    """Copy every packaged launch file into ``dest`` (keeping the tree, so includes still resolve);
    the paths written. Refuses (``CliError``) to overwrite an existing file unless ``force``."""
    root = packaged_dir()
    files = launch_files()
    if os.path.exists(dest) and not os.path.isdir(dest):
        raise CliError(f"DIR {dest}: exists and is not a directory")
    existing = [f for f in files if os.path.exists(os.path.join(dest, f))]
    if existing and not force:
        # the files a user edited first: what --force would lose
        edited = [f for f in existing if not _same_file(os.path.join(dest, f), os.path.join(root, f))]
        named = edited + [f for f in existing if f not in edited]
        raise CliError(f"DIR {dest}: would overwrite {len(existing)} file(s), {len(edited)} of them edited "
                       f"({', '.join(named[:3])}{', ...' if len(named) > 3 else ''}); give --force to replace them")
    written = []
    try:
        for f in files:
            target = os.path.join(dest, f)
            os.makedirs(os.path.dirname(target), exist_ok=True)
            shutil.copyfile(os.path.join(root, f), target)
            written.append(target)
    except OSError as exc:
        raise CliError(f"DIR {dest}: cannot write there ({exc.strerror or exc})") from None
    return written
