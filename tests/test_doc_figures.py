"""The deterministic figures of README.md and docs/ are what their commands print (tools/doc_figures.py).

The generated blocks (``<!-- figures: NAME -->`` ... ``<!-- /figures -->``) are regenerated from their lockstep
runs, each run once, and compared with the files: a figure edited by hand or drifted with the code fails here,
with the diff and the command that rewrites it. docs/experiments.md, "Figures in the docs"."""

import importlib.util
import os

import pytest

from graphutil import REPO


def load_tool():
    spec = importlib.util.spec_from_file_location("doc_figures", os.path.join(REPO, "tools", "doc_figures.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


TOOL = load_tool()


def blocks_in_docs() -> list:
    out = []
    for file in TOOL.doc_files():
        with open(os.path.join(REPO, file), encoding="utf-8") as fh:
            out += TOOL.find_blocks(file, fh.read())
    return out


def test_every_block_is_known_and_used_once():
    names = [b.name for b in blocks_in_docs()]
    assert sorted(names) == sorted(TOOL.BLOCKS), names


class FakeRuns:
    """Summaries given, no run made: the rewriting alone."""

    def __init__(self, summaries):
        self.summaries, self.asked = summaries, []

    def summary(self, run):
        self.asked.append(run)
        return self.summaries[run]


def test_a_changed_figure_is_found_and_rewritten(tmp_path):
    run = TOOL.Run("launch/x.toml", ("a=1",))
    blocks = {"peak": TOOL.Block((run, run), lambda s: f"peak {s[0]['penetration_max_m'] * 1e3:.2f} mm\n")}
    (tmp_path / "docs").mkdir()
    doc = tmp_path / "docs" / "x.md"
    doc.write_text("before\n<!-- figures: peak -->\npeak 3.90 mm\n<!-- /figures -->\nafter\n")
    runs = FakeRuns({run: {"penetration_max_m": 0.0039}})
    assert TOOL.check(runs, blocks, str(tmp_path)) == [] and runs.asked == [run, run]
    runs.summaries[run] = {"penetration_max_m": 0.0041}
    diff = TOOL.check(runs, blocks, str(tmp_path))
    assert len(diff) == 1 and "-peak 3.90 mm" in diff[0] and "+peak 4.10 mm" in diff[0]
    assert "3.90" in doc.read_text()  # checked, not written
    TOOL.check(runs, blocks, str(tmp_path), update=True)
    assert doc.read_text() == "before\n<!-- figures: peak -->\npeak 4.10 mm\n<!-- /figures -->\nafter\n"
    doc.write_text("<!-- figures: other -->\n<!-- /figures -->\n")
    with pytest.raises(SystemExit, match="x.md: unknown block 'other'"):
        TOOL.check(runs, blocks, str(tmp_path))
    doc.write_text("<!-- figures: peak -->\npeak\n")
    with pytest.raises(SystemExit, match="block 'peak' has no closing"):
        TOOL.check(runs, blocks, str(tmp_path))


def test_timing_is_shown_as_dots():
    assert TOOL._untimed("  loop period        p50 1000 µs, p99 1000 µs") == "  loop period        ..."
    assert TOOL._untimed("  sensing → brake    p50 0 µs") == "  sensing → brake    ..."
    assert TOOL._untimed("  lockstep           0 timeouts") == "  lockstep           0 timeouts"


@pytest.mark.process
@pytest.mark.timeout(1200)
def test_the_documented_figures_are_what_their_commands_print(tmp_path):
    diffs = TOOL.check(TOOL.Runs(str(tmp_path)))
    assert not diffs, ("figures in the docs differ from what their commands print (if the change is meant: "
                       "python tools/doc_figures.py --update):\n" + "".join(diffs))
