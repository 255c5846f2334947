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


@pytest.mark.parametrize("path", files("passive_haptics/device/*.py"), ids=os.path.basename)
def test_the_device_library_imports_neither_the_runtime_nor_the_bus(path):
    bad = sorted(m for m in imports(path) if m.startswith(IO_LAYERS + ("passive_haptics.can",)))
    assert not bad, f"device/{os.path.basename(path)} imports {bad}: a back-end on the bus lives in can/"
