"""cli/args.py: the argument types every phd command shares; a bad value names its option."""

import argparse
import math

import numpy as np
import pytest

from passive_haptics.cli import args as A
from passive_haptics.errors import CliError


def refused(option, fn, *a, **kw):
    with pytest.raises(CliError) as e:
        fn(*a, **kw)
    assert str(e.value).startswith((option + " ", option + ":")), str(e.value)
    return str(e.value)


def test_numbers_good():
    assert A.numbers("45,90", "--q", 2) == [45.0, 90.0]
    assert A.numbers("-1e-3", "--desired") == [-0.001]
    assert A.numbers("2e6", "--cvt-sweep", limit=None) == [2e6]


@pytest.mark.parametrize("text, count, expected", [
    ("45,x", None, "expected comma-separated numbers"),
    ("45,", None, "expected comma-separated numbers"),
    ("nan,1", None, "finite"),
    ("inf", None, "finite"),
    ("1,2,3", 2, "expected 2 angles, got 3"),
    ("2e6,0", 2, "at most 1e+06"),
])
def test_numbers_bad(text, count, expected):
    message = refused("--q", A.numbers, text, "--q", count, "angles")
    assert repr(text) in message and expected in message


def test_matrix():
    assert A.matrix("-1,0;0,-1", "--transmission", 2) == [[-1.0, 0.0], [0.0, -1.0]]
    assert "expected 2 rows" in refused("--transmission", A.matrix, "1,0", "--transmission", 2)
    message = refused("--transmission", A.matrix, "1,0;0,1,2", "--transmission", 2)
    assert "'1,0;0,1,2'" in message and "entries per row (2x2 matrix), got 3" in message


def test_ranges():
    assert A.in_range(0.0, "--delta", 0.0, 1.0) == 0.0
    assert A.positive(1e-3, "--dt", 1.0, "s") == 1e-3
    assert "> 0 and ≤ 1 s" in refused("--dt", A.positive, 0.0, "--dt", 1.0, "s")
    assert "finite" in refused("--damping", A.in_range, math.nan, "--damping", 1e-6, 1e6)
    assert "≥ 1e-06" in refused("--damping", A.in_range, 0.0, "--damping", 1e-6, 1e6)
    assert A.int_between(2, "--grid", 2, 400) == 2
    assert refused("--grid", A.int_between, 401, "--grid", 2, 400) == "--grid 401: must be between 2 and 400"
    assert A.nonnegative_seconds(0.0, "--start") == 0.0
    assert "seconds ≥ 0" in refused("--start", A.nonnegative_seconds, -1.0, "--start")
    assert "seconds ≥ 0" in refused("--end", A.nonnegative_seconds, math.nan, "--end")
    assert A.count_at_least(1, "-n") == 1
    assert refused("-n", A.count_at_least, 0, "-n") == "-n 0: expected a count ≥ 1"


def test_require_finite():
    A.require_finite("--q", np.ones(3), None)
    assert "not finite" in refused("--q", A.require_finite, "--q", np.array([1.0, np.inf]))


def test_plot_path(tmp_path):
    assert A.plot_path(None) is None
    good = str(tmp_path / "fig.PNG")
    assert A.plot_path(good) == good
    assert "is a directory" in refused("--plot", A.plot_path, str(tmp_path))
    assert "must end in .png" in refused("--plot", A.plot_path, str(tmp_path / "fig.pdf"))
    assert "must end in .png" in refused("--plot", A.plot_path, str(tmp_path / ".png"))
    assert "does not exist" in refused("--plot", A.plot_path, str(tmp_path / "no" / "fig.png"))
    assert "expected a file name" in refused("--plot", A.plot_path, " ")


def test_split_list():
    assert A.split_list(["a,b", "c", ",d,"]) == ["a", "b", "c", "d"]
    assert A.split_list(None) == []


def parser():
    p = argparse.ArgumentParser(prog="phd x", exit_on_error=False)
    p.add_argument("--window", type=A.int_at_least(2))
    p.add_argument("--every", type=A.positive_seconds)
    A.add_run_dir(p)
    A.add_json(p, "as JSON")
    A.add_plot(p)
    return p


def test_argparse_types_and_builders():
    ns = parser().parse_args(["--window", "2", "--every", "0.5", "--json", "--plot", "f.png"])
    assert (ns.window, ns.every, ns.json, ns.plot, ns.run_dir, ns.runs) == (2, 0.5, True, "f.png", None, "runs")


@pytest.mark.parametrize("argv, expected", [
    (["--window", "1"], "expected an integer ≥ 2, got 1"),
    (["--window", "many"], "expected an integer ≥ 2, got 'many'"),
    (["--every", "0"], "expected a finite number of seconds > 0, got '0'"),
    (["--every", "inf"], "expected a finite number of seconds > 0, got 'inf'"),
    (["--every", "soon"], "expected a number of seconds > 0, got 'soon'"),
])
def test_argparse_types_name_the_option(argv, expected):
    with pytest.raises(argparse.ArgumentError) as e:
        parser().parse_args(argv)
    assert str(e.value) == f"argument {argv[0]}: {expected}"
