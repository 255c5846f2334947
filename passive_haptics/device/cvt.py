"""The CVT of the tendon-coupled arm: the pulley ratio k of Eq. 10 set during a run.

``CvtActuator`` is the actuator that turns the ratio: a set-point (clipped to
its range) and the ratio it has reached, moving toward the set-point at most
``rate_limit_per_s`` · dt per step. ``parse_schedule`` reads a scripted
schedule of set-points, ``"T:K,T:K"`` (simulated seconds : ratio).

What stays continuous when k changes is the arm (θ, θ̇: the links do not jump);
the brake coordinate of the pulley is re-referenced, θ3 = θ1 + θ2/k, so that
θ2 = kθ3 − kθ1 holds at every k (``SimDevice.set_transmission``).
"""

from __future__ import annotations

import math

from .designs import DesignError


class CvtActuator:
    """The ratio ``ratio`` (k in use) and the set-point ``commanded``, in ``ratio_range`` = (min, max)."""

    def __init__(self, ratio: float, ratio_range: tuple, rate_limit_per_s: float):
        self.ratio_range = (float(ratio_range[0]), float(ratio_range[1]))
        self.rate_limit_per_s = float(rate_limit_per_s)
        self.ratio = self.commanded = float(ratio)

    def command(self, ratio: float) -> float:
        """A new set-point, clipped to the range; returns it. A non-finite or non-positive one is refused (ValueError)."""
        if isinstance(ratio, bool) or not isinstance(ratio, (int, float)) or not math.isfinite(ratio) or ratio <= 0:
            raise ValueError(f"cvt_ratio: expected a finite ratio > 0, got {ratio!r}")
        lo, hi = self.ratio_range
        self.commanded = min(max(float(ratio), lo), hi)
        return self.commanded

    def advance(self, dt_s: float) -> bool:
        """Move toward the set-point over ``dt_s`` (s) at the rate limit; True when the ratio changed."""
        step = self.rate_limit_per_s * dt_s
        gap = self.commanded - self.ratio
        if gap == 0.0:
            return False
        self.ratio = self.commanded if abs(gap) <= step else self.ratio + math.copysign(step, gap)
        return True


def parse_schedule(text: str) -> tuple[tuple[float, float], ...]:
    """``"T:K,T:K"`` (set-point K from simulated time T s on, T increasing) as ((T, K), ...); '' is none.

    >>> parse_schedule("0.5:2, 1.5:1")
    ((0.5, 2.0), (1.5, 1.0))
    """
    out: list[tuple[float, float]] = []
    for item in filter(None, (x.strip() for x in text.split(","))):
        t, sep, k = item.partition(":")
        try:
            t_s, ratio = float(t), float(k)
        except ValueError:
            t_s = ratio = math.nan
        if not sep or not (math.isfinite(t_s) and t_s >= 0 and math.isfinite(ratio) and ratio > 0):
            raise DesignError("cvt_schedule", f"expected T:K pairs (time ≥ 0 s : ratio > 0) separated by commas, got {item!r}")
        if out and t_s <= out[-1][0]:
            raise DesignError("cvt_schedule", f"expected increasing times, got {t_s:g} s after {out[-1][0]:g} s")
        out.append((t_s, ratio))
    return tuple(out)
