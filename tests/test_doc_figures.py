"""The deterministic figures of README.md and docs/ are what their commands print (tools/doc_figures.py).

The generated blocks (``<!-- figures: NAME -->`` ... ``<!-- /figures -->``) are regenerated from their lockstep
runs, each run once, and compared with the files: a figure edited by hand or drifted with the code fails here,
with the diff and the command that rewrites it. So do the figures quoted in prose and hand-written tables
(``QUOTES``), from the same runs. docs/experiments.md, "Figures in the docs"."""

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


def test_quotes_make_no_run_of_their_own():
    """The CI budget: a quoted figure comes from a run that a block makes anyway."""
    block_runs = {r for b in TOOL.BLOCKS.values() for r in b.runs}
    assert {r for q in TOOL.QUOTES for r in q.runs} <= block_runs


def test_every_quote_is_found_outside_the_blocks():
    for q in TOOL.QUOTES:
        with open(os.path.join(REPO, q.file), encoding="utf-8") as fh:
            text = fh.read()
        spans = [(b.start, b.end) for b in TOOL.find_blocks(q.file, text)]
        found = [m for m in q.regex().finditer(text) if not any(a <= m.start() < b for a, b in spans)]
        assert found, (q.file, q.text)
        assert len(found[0].groups()) == q.text.count("{}")


def test_a_changed_quoted_figure_is_found_and_rewritten(tmp_path):
    run = TOOL.Run("launch/x.toml")
    quote = TOOL.Quote("docs/x.md", "locks for {} s with every brake {} stuck", (run,),
                       lambda s: (f"{s[0]['longest_lock_s']:.3f}", "still"), pattern=r"[-+\d.]+|\w+")
    (tmp_path / "docs").mkdir()
    doc = tmp_path / "docs" / "x.md"
    block = "<!-- figures: peak -->\nlocks for 0.500 s with every brake still stuck\n<!-- /figures -->\n"
    doc.write_text(block + "The arm locks for 0.662 s with\nevery brake still stuck.\n")
    blocks = {"peak": TOOL.Block((run,), lambda s: "locks for 0.500 s with every brake still stuck\n")}
    runs = FakeRuns({run: {"longest_lock_s": 0.662}})
    assert TOOL.check(runs, blocks, str(tmp_path), quotes=(quote,)) == []
    runs.summaries[run] = {"longest_lock_s": 0.674}
    diff = TOOL.check(runs, blocks, str(tmp_path), quotes=(quote,))
    assert len(diff) == 1 and "-The arm locks for 0.662 s with" in diff[0] and "+The arm locks for 0.674 s with" in diff[0]
    assert "+locks for" not in diff[0] and "-locks for" not in diff[0]  # the block's own text is the block's, never a quote's
    TOOL.check(runs, blocks, str(tmp_path), update=True, quotes=(quote,))
    assert doc.read_text() == block + "The arm locks for 0.674 s with\nevery brake still stuck.\n"  # the line break kept
    doc.write_text(block + "The arm locks for 0.662 s with a brake stuck.\n")
    with pytest.raises(SystemExit, match="x.md: quoted figures not found"):
        TOOL.check(runs, blocks, str(tmp_path), quotes=(quote,))


def test_timing_is_shown_as_dots():
    assert TOOL._untimed("  loop period        p50 1000 µs, p99 1000 µs") == "  loop period        ..."
    assert TOOL._untimed("  sensing → brake    p50 0 µs") == "  sensing → brake    ..."
    assert TOOL._untimed("  lockstep           0 timeouts") == "  lockstep           0 timeouts"


@pytest.mark.process
@pytest.mark.timeout(1200)
def test_the_documented_figures_are_what_their_commands_print(tmp_path):
    diffs = TOOL.check(TOOL.Runs(str(tmp_path)), quotes=TOOL.QUOTES)
    assert not diffs, ("figures in the docs differ from what their commands print (if the change is meant: "
                       "python tools/doc_figures.py --update):\n" + "".join(diffs))
