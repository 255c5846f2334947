"""One root for the package's errors (passive_haptics/errors.py, docs/architecture.md "Errors"): every exception
class the project defines derives from ``PassiveHapticsError``, no raise site raises a project exception outside
it, and the errors carry their key as data. Checked on the source, as tests/test_layers.py checks the layers."""

import ast
import builtins
import glob
import importlib
import os

import pytest

from passive_haptics.errors import CliError, KeyedError, PassiveHapticsError

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SOURCES = ("passive_haptics/**/*.py", "nodes/*.py", "messages/*.py")
ROOT = "PassiveHapticsError"
# where messages/ and nodes/ are installed (pyproject.toml's package dirs)
INSTALLED = {"messages": "passive_haptics.messages", "nodes": "passive_haptics.nodes"}


def sources() -> list[str]:
    found = sorted({p for pattern in SOURCES for p in glob.glob(os.path.join(REPO, pattern), recursive=True)})
    assert len(found) > 50, found  # the walk found the package
    return found


def name_of(expr: ast.expr) -> str | None:
    """``Foo`` of ``Foo``, ``mod.Foo``, ``Foo(...)``."""
    if isinstance(expr, ast.Call):
        expr = expr.func
    if isinstance(expr, ast.Name):
        return expr.id
    if isinstance(expr, ast.Attribute):
        return expr.attr
    return None


def is_builtin_exception(name: str) -> bool:
    value = getattr(builtins, name, None)
    return isinstance(value, type) and issubclass(value, BaseException)


def classes() -> dict[str, tuple[str, int, list[str]]]:
    """Every class the project defines: name -> (file, line, its bases' names)."""
    out = {}
    for path in sources():
        for node in ast.walk(ast.parse(open(path).read(), path)):
            if isinstance(node, ast.ClassDef):
                out[node.name] = (os.path.relpath(path, REPO), node.lineno, [name_of(b) or "" for b in node.bases])
    return out


def closure(defined: dict, seeds) -> set[str]:
    """The classes of ``defined`` that derive, through project classes, from a name ``seeds`` accepts."""
    found: set[str] = set()
    while True:
        more = {n for n, (_, _, bases) in defined.items() if n not in found and any(b in found or seeds(b) for b in bases)}
        if not more:
            return found
        found |= more


DEFINED = classes()
EXCEPTIONS = closure(DEFINED, is_builtin_exception) | {ROOT}
UNDER_ROOT = closure(DEFINED, lambda b: b == ROOT) | {ROOT}


def test_the_walk_finds_the_known_errors():
    assert {"LaunchError", "ReportError", "LogFileError", "FrameError", "KeyedError", "CliError",
            "MessageError", "GraphNotFound"} <= EXCEPTIONS


def test_every_project_exception_class_derives_from_the_root():
    outside = sorted(f"{DEFINED[n][0]}:{DEFINED[n][1]}: class {n}({', '.join(DEFINED[n][2])})"
                     for n in EXCEPTIONS - UNDER_ROOT)
    assert not outside, f"exception classes outside {ROOT} (passive_haptics/errors.py):\n" + "\n".join(outside)


def test_no_raise_site_raises_a_project_exception_outside_the_root():
    found = []
    for path in sources():
        for node in ast.walk(ast.parse(open(path).read(), path)):
            if isinstance(node, ast.Raise) and node.exc is not None:
                name = name_of(node.exc)
                if name in EXCEPTIONS and name not in UNDER_ROOT:
                    found.append(f"{os.path.relpath(path, REPO)}:{node.lineno}: raise {name}")
    assert not found, f"raise sites of project exceptions outside {ROOT}:\n" + "\n".join(found)


@pytest.mark.parametrize("name", sorted(UNDER_ROOT))
def test_the_classes_found_on_the_source_are_the_imported_ones(name):
    """What the source walk reads is what Python builds: each class imported derives from the root and has a key."""
    file = DEFINED[name][0] if name in DEFINED else "passive_haptics/errors.py"
    top, *rest = file[:-3].split("/")
    module = importlib.import_module(".".join([INSTALLED.get(top, top), *rest]).removesuffix(".__init__"))
    cls = getattr(module, name)
    assert issubclass(cls, PassiveHapticsError) and isinstance(cls.key, str)


def test_a_caller_catches_every_error_by_the_root_and_reads_its_key(tmp_path):
    from passive_haptics.graph.launch import load_launch
    from passive_haptics.records.mcaplog import LogReader

    bad = tmp_path / "bad.toml"
    bad.write_text('[launch]\nname = "x"\nduration_s = "long"\n')
    with pytest.raises(PassiveHapticsError) as launch:
        load_launch(str(bad), {})
    assert launch.value.key == "launch.duration_s" and launch.value.file == str(bad)
    with pytest.raises(PassiveHapticsError) as log:
        LogReader(str(tmp_path / "none.mcap"))
    assert (log.value.path, log.value.reason, log.value.key) == (str(tmp_path / "none.mcap"), "no such file", "")
    assert str(log.value) == f"{tmp_path / 'none.mcap'}: no such file"
    assert issubclass(KeyedError, ValueError) and CliError("--q: expected 2 angles", key="--q").key == "--q"
