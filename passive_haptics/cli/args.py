"""Argument types and option builders shared by every ``phd`` command module.

Two kinds of checks, one per moment a value can be judged:

- ``type=`` callables for argparse (``int_at_least``, ``positive_seconds``): the
  value alone decides; argparse reports ``argument --opt: ...`` with the usage, exit 2.
- checks after parsing (``numbers``, ``matrix``, ``in_range``, ``positive``,
  ``int_between``, ``nonnegative_seconds``, ``count_at_least``, ``plot_path``):
  the value needs the others (how many joints ``--links`` gives, ``--rad``) or
  must be judged after a file was opened; each raises ``CliError`` whose message
  starts with the option and the value as given (``phd`` prints it, exit 2).

Builders add the options several commands share, with one spelling and help:
``add_run_dir`` (``--run-dir``, ``--runs``), ``add_json``, ``add_plot``.
"""

from __future__ import annotations

import argparse
import math
import os

import numpy as np

from passive_haptics.errors import CliError

# Magnitude bound for forces (N), torques (N·m), positions (m), angles and velocities
# (deg or rad): far beyond any device, far below where products of them overflow.
LIMIT = 1e6


# -- argparse type= callables ---------------------------------------------------------------
def int_at_least(low: int):
    """``type=int_at_least(2)``: an integer ≥ ``low``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer ≥ {low}, got {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"expected an integer ≥ {low}, got {value}")
        return value

    return parse


def positive_seconds(text: str) -> float:
    """``type=positive_seconds``: a finite number of seconds > 0 (a duration, a period)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds > 0, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a finite number of seconds > 0, got {text!r}")
    return value


# -- checks after parsing: CliError naming the option --------------------------------------
def numbers(text: str, option: str, count: int | None = None, what: str = "values",
            limit: float | None = LIMIT, shown: str | None = None) -> list[float]:
    """``--q 45,90``: comma-separated finite numbers, |x| ≤ ``limit``; ``count`` checks how many.

    ``shown`` is the whole option value quoted in errors (a row of a matrix is part of one).
    """
    shown = text if shown is None else shown
    try:
        values = [float(tok) for tok in text.split(",")]
    except ValueError:
        raise CliError(f"{option} {shown!r}: expected comma-separated numbers") from None
    if not all(math.isfinite(v) for v in values):
        raise CliError(f"{option} {shown!r}: values must be finite (no NaN or inf)")
    if count is not None and len(values) != count:
        raise CliError(f"{option} {shown!r}: expected {count} {what}, got {len(values)}")
    if limit is not None and any(abs(v) > limit for v in values):
        raise CliError(f"{option} {shown!r}: values must be at most {limit:g} in magnitude")
    return values


def matrix(text: str, option: str, n: int) -> list[list[float]]:
    """``--transmission "-1,0;0,-1"``: an n x n matrix, rows separated by ';', entries by ','."""
    rows = text.split(";")
    if len(rows) != n:
        raise CliError(f"{option} {text!r}: expected {n} rows separated by ';' "
                       f"(a {n}x{n} matrix for {n} joints), got {len(rows)}")
    return [numbers(r, option, n, f"entries per row ({n}x{n} matrix)", shown=text) for r in rows]


def in_range(value: float, option: str, low: float, high: float, unit: str = "", low_open: bool = False) -> float:
    """A finite number in [low, high] (or (low, high] with ``low_open``)."""
    ok = math.isfinite(value) and (value > low if low_open else value >= low) and value <= high
    if not ok:
        lo = f"> {low:g}" if low_open else f"≥ {low:g}"
        raise CliError(f"{option} {value:g}: must be a finite number {lo} and ≤ {high:g}{' ' + unit if unit else ''}")
    return value


def positive(value: float, option: str, high: float = LIMIT, unit: str = "") -> float:
    """A finite number in (0, high]."""
    return in_range(value, option, 0.0, high, unit, low_open=True)


def int_between(value: int, option: str, low: int, high: int) -> int:
    """An integer in [low, high] (a grid size, a step count)."""
    if not low <= value <= high:
        raise CliError(f"{option} {value}: must be between {low} and {high}")
    return value


def nonnegative_seconds(value: float, option: str, since: str = "from the start of the log") -> float:
    """Seconds ≥ 0 counted from a start (NaN refused)."""
    if not value >= 0:
        raise CliError(f"{option} {value}: expected seconds ≥ 0 {since}")
    return value


def count_at_least(value: int, option: str, low: int = 1) -> int:
    """A message count ≥ ``low``."""
    if value < low:
        raise CliError(f"{option} {value}: expected a count ≥ {low}")
    return value


def require_finite(option: str, *arrays) -> None:
    """The last guard against a silent NaN: results of bounded inputs must be finite."""
    for a in arrays:
        if a is not None and not np.all(np.isfinite(np.asarray(a, dtype=float))):
            raise CliError(f"{option}: the result is not finite (overflow); use smaller values")


def plot_path(path: str | None, option: str = "--plot") -> str | None:
    """``--plot FILE.png``, checked before any work: PNG only, a file in an existing directory."""
    if path is None:
        return None
    if not path.strip():
        raise CliError(f"{option} '': expected a file name ending in .png")
    if os.path.isdir(path):
        raise CliError(f"{option} {path!r}: is a directory; expected a file name ending in .png")
    if not path.lower().endswith(".png") or os.path.basename(path).lower() == ".png":
        raise CliError(f"{option} {path!r}: only PNG figures are written; the file name must end in .png")
    parent = os.path.dirname(path) or "."
    if not os.path.isdir(parent):
        raise CliError(f"{option} {path!r}: directory {parent!r} does not exist")
    return path


def split_list(values: list[str] | None) -> list[str]:
    """``--topics a,b c``: the values of an ``nargs`` option, each also split at commas."""
    return [t for v in (values or []) for t in v.split(",") if t]


# -- builders -------------------------------------------------------------------------------
def add_run_dir(p: argparse.ArgumentParser,
                runs_help: str = "where to look for running graphs (default: ./runs)") -> None:
    """``--run-dir`` and ``--runs``: which running graph a tool attaches to (``graph.client.load_manifest``)."""
    p.add_argument("--run-dir", help="run directory of the graph (default: the newest running graph under ./runs)")
    p.add_argument("--runs", default="runs", help=runs_help)


def add_json(p: argparse.ArgumentParser, help: str | None = None) -> None:
    """``--json``: machine-readable output on stdout."""
    p.add_argument("--json", action="store_true", help=help)


def add_plot(p: argparse.ArgumentParser) -> None:
    """``--plot FILE.png``; check the value with ``plot_path`` before any work."""
    p.add_argument("--plot", metavar="FILE.png", help="write a figure; PNG only, the name must end in .png")
