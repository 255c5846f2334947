"""The layering rules of docs/architecture.md, checked on the source: a node imports no other node,
the runtime (graph/) imports neither the command line nor the records, the maths imports no I/O layer,
the device library (device/: the brake drivers' interface among it) imports neither the runtime nor the bus."""

import ast
import glob
import os

import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def imports(path: str) -> set[str]:
    tree = ast.parse(open(path).read(), path)
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
            out.update(f"{node.module}.{a.name}" for a in node.names)
    return out


# what neither the maths nor the device library may import
IO_LAYERS = ("passive_haptics.graph", "passive_haptics.cli", "passive_haptics.records", "passive_haptics.nodes", "zmq", "can")


def files(pattern: str) -> list[str]:
    found = sorted(glob.glob(os.path.join(REPO, pattern)))
    assert found, pattern
    return found


@pytest.mark.parametrize("path", files("nodes/*.py"), ids=os.path.basename)
def test_a_node_imports_no_other_node(path):
    own = "passive_haptics.nodes." + os.path.basename(path)[:-3]
    bad = sorted(m for m in imports(path) if m.startswith("passive_haptics.nodes") and m != own
                 and m != "passive_haptics.nodes")
    assert not bad, f"{os.path.basename(path)} imports {bad}: a node is a thin adapter over the library"


@pytest.mark.parametrize("path", files("passive_haptics/graph/*.py"), ids=os.path.basename)
def test_the_runtime_imports_no_tool(path):
    bad = sorted(m for m in imports(path)
                 if m.startswith(("passive_haptics.cli", "passive_haptics.records", "passive_haptics.plots",
                                  "passive_haptics.nodes")))
    assert not bad, f"graph/{os.path.basename(path)} imports {bad}: the runtime sits below the tools"


@pytest.mark.parametrize("path", files("passive_haptics/mechanism/*.py"), ids=os.path.basename)
def test_the_maths_imports_no_io_layer(path):
    bad = sorted(m for m in imports(path) if m.startswith(IO_LAYERS + ("matplotlib",)))
    assert not bad, f"mechanism/{os.path.basename(path)} imports {bad}: the maths is pure numpy"


@pytest.mark.parametrize("path", files("passive_haptics/mechanism/kernels/*.py"), ids=os.path.basename)
def test_a_kernel_imports_only_math_and_other_kernels(path):
    tree = ast.parse(open(path).read(), path)
    bad = sorted({a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names} - {"math"}
                 | {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.level == 0}
                 - {"__future__", "math"})
    assert not bad, f"mechanism/kernels/{os.path.basename(path)} imports {bad}: a kernel is plain floats and math"


@pytest.mark.parametrize("path", files("passive_haptics/device/*.py"), ids=os.path.basename)
def test_the_device_library_imports_neither_the_runtime_nor_the_bus(path):
    bad = sorted(m for m in imports(path) if m.startswith(IO_LAYERS + ("passive_haptics.can",)))
    assert not bad, f"device/{os.path.basename(path)} imports {bad}: a back-end on the bus lives in can/"


def node_private_names() -> set[str]:
    """The private members of ``Node`` (graph/node.py): its ``self._x`` attributes and ``_x`` methods."""
    tree = ast.parse(open(os.path.join(REPO, "passive_haptics", "graph", "node.py")).read())
    cls = next(n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == "Node")
    out = set()
    for n in ast.walk(cls):
        if isinstance(n, ast.Attribute) and isinstance(n.value, ast.Name) and n.value.id == "self":
            out.add(n.attr)
        elif isinstance(n, ast.FunctionDef):
            out.add(n.name)
    return {name for name in out if name.startswith("_") and not name.startswith("__")}


NODE_PRIVATE = node_private_names()
NODE_DIR = os.path.join(REPO, "nodes") + os.sep


@pytest.mark.parametrize("path", [p for p in files("passive_haptics/*.py") + files("passive_haptics/*/*.py") + files("nodes/*.py")
                                  if not p.endswith(os.path.join("graph", "node.py"))],
                         ids=lambda p: os.path.relpath(p, REPO))
def test_only_the_node_module_touches_node_privates(path):
    """Executors (graph/executors.py, graph/inproc.py) and everything else use Node's public interface; a
    node's own module may use only the private names it assigns itself (``self._x = ...``)."""
    tree = ast.parse(open(path).read(), path)
    own = {t.attr for n in ast.walk(tree) if isinstance(n, (ast.Assign, ast.AnnAssign, ast.AugAssign))
           for t in (n.targets if isinstance(n, ast.Assign) else [n.target])
           if isinstance(t, ast.Attribute) and isinstance(t.value, ast.Name) and t.value.id == "self"}
    own |= {n.name for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)}
    bad = sorted({f"{ast.unparse(n)} (line {n.lineno})" for n in ast.walk(tree)
                  if isinstance(n, ast.Attribute) and n.attr in NODE_PRIVATE
                  and not (isinstance(n.value, ast.Name) and n.value.id in ("self", "cls") and n.attr in own)}
                 | {f"{ast.unparse(n)} (line {n.lineno})" for n in ast.walk(tree)  # by name: getattr(node, "_sub")
                    if isinstance(n, ast.Call) and isinstance(n.func, ast.Name) and n.func.id in ("getattr", "hasattr")
                    and len(n.args) >= 2 and isinstance(n.args[1], ast.Constant) and isinstance(n.args[1].value, str)
                    # in a node module any private name it does not own is the runtime's (renamed or gone)
                    and (n.args[1].value in NODE_PRIVATE or (path.startswith(NODE_DIR) and n.args[1].value.startswith("_")))
                    and n.args[1].value not in own})
    assert not bad, f"{os.path.relpath(path, REPO)} touches Node's private members {bad}: use its public interface"


def test_the_node_privates_rule_sees_them():
    assert {"_table", "_routes", "_on_control", "_peer_clocks"} <= NODE_PRIVATE
    assert not NODE_PRIVATE & {"dispatch", "wired", "run_timers", "publisher", "subscriber", "timers"}
