"""A scripted human operator: a hand as a spring-damper pulling the endpoint toward a moving target.

The target moves through waypoints (t_s, x_m, y_m) with linear interpolation,
held at the first point before the first time and at the last after the last:
the experiment's phases (approach the wall, slide along it, pull back) are
waypoints, optionally labelled. The hand force is

    F_hand = k (x_target − x) + b (v_target − v),   |F_hand| ≤ F_max,

and enters the arm as the joint torque τ_H = Jᵀ F_hand (Eq. 5).
"""

from __future__ import annotations

import bisect
import math
from typing import Any, Mapping, NamedTuple, Sequence

from passive_haptics.mechanism import endpoint_and_jacobian

from .config import DeviceConfigError, check_keys, check_number


class Waypoint(NamedTuple):
    """Target of the hand at time ``t_s`` (s): position (``x_m``, ``y_m``) in m; ``label`` names the phase it starts."""

    t_s: float
    x_m: float
    y_m: float
    label: str = ""


_WAYPOINT_KEYS = ("t_s", "x_m", "y_m", "label")
_OPERATOR_KEYS = ("waypoints", "stiffness_N_m", "damping_N_s_m", "force_limit_N")


def parse_waypoints(waypoints: Any, key: str = "waypoints") -> tuple[Waypoint, ...]:
    """Waypoints from a list of tables ``{t_s, x_m, y_m[, label]}`` (or ``Waypoint``s), times strictly increasing."""
    if isinstance(waypoints, (str, bytes, Mapping)) or not isinstance(waypoints, Sequence):
        raise DeviceConfigError(key, f"expected a list of {{t_s, x_m, y_m}} tables, got {waypoints!r}")
    if len(waypoints) == 0:
        raise DeviceConfigError(key, "expected at least one waypoint")
    out: list[Waypoint] = []
    for i, w in enumerate(waypoints):
        where = f"{key}[{i}]"
        if isinstance(w, Waypoint):
            w = w._asdict()
        if not isinstance(w, Mapping):
            raise DeviceConfigError(where, f"expected a table {{t_s, x_m, y_m}}, got {w!r}")
        check_keys(w, _WAYPOINT_KEYS, f"{where}.", "waypoint key")
        for name in ("t_s", "x_m", "y_m"):
            if name not in w:
                raise DeviceConfigError(f"{where}.{name}", "missing")
        label = w.get("label", "")
        if not isinstance(label, str):
            raise DeviceConfigError(f"{where}.label", f"expected a string, got {label!r}")
        wp = Waypoint(check_number(w["t_s"], f"{where}.t_s"), check_number(w["x_m"], f"{where}.x_m"),
                      check_number(w["y_m"], f"{where}.y_m"), label)
        if out and wp.t_s <= out[-1].t_s:
            raise DeviceConfigError(f"{where}.t_s", f"expected a time after {key}[{i - 1}].t_s = {out[-1].t_s:g} s, "
                                    f"got {wp.t_s:g} s (times must increase strictly)")
        out.append(wp)
    return tuple(out)


class ScriptedOperator:
    """The hand: spring (``stiffness_N_m``, N/m) and damper (``damping_N_s_m``, N·s/m) toward the waypoint target.

    ``force_limit_N``: largest hand force magnitude, N (None: unlimited).
    """

    def __init__(self, waypoints, stiffness_N_m: float = 200.0, damping_N_s_m: float = 5.0,
                 force_limit_N: float | None = None):
        self.waypoints = parse_waypoints(waypoints)
        self.stiffness_N_m = check_number(stiffness_N_m, "stiffness_N_m", minimum=0.0)
        self.damping_N_s_m = check_number(damping_N_s_m, "damping_N_s_m", minimum=0.0)
        self.force_limit_N = None if force_limit_N is None else check_number(
            force_limit_N, "force_limit_N", minimum=0.0, strict=True)
        self._times = [w.t_s for w in self.waypoints]
        # per segment i (index i + 1: −1 before the first waypoint), what force() reads of it, formed once:
        # (t_a, x_a, y_a, t_b − t_a, x_b − x_a, y_b − y_a, v_x, v_y), the same floats _target_in and
        # _velocity_in form; a hold (before the first, after the last) as (None, x, y, ...) with v = 0
        w = self.waypoints
        self._legs = [(None, w[0].x_m, w[0].y_m, 0.0, 0.0, 0.0, 0.0, 0.0)]
        for a, b in zip(w, w[1:]):
            dt, dx, dy = b.t_s - a.t_s, b.x_m - a.x_m, b.y_m - a.y_m
            self._legs.append((a.t_s, a.x_m, a.y_m, dt, dx, dy, dx / dt, dy / dt))
        self._legs.append((None, w[-1].x_m, w[-1].y_m, 0.0, 0.0, 0.0, 0.0, 0.0))

    @classmethod
    def from_config(cls, config: Mapping[str, Any], key: str = "") -> "ScriptedOperator":
        """From a plain mapping (TOML table): ``waypoints`` (required), ``stiffness_N_m``, ``damping_N_s_m``,
        ``force_limit_N``. ``key`` prefixes the names in error messages (e.g. ``"operator."``)."""
        if not isinstance(config, Mapping):
            raise DeviceConfigError(key.rstrip(".") or "operator", f"expected a table, got {config!r}")
        check_keys(config, _OPERATOR_KEYS, key, "operator parameter")
        if "waypoints" not in config:
            raise DeviceConfigError(f"{key}waypoints", "missing: the target's path, a list of {t_s, x_m, y_m} tables")
        try:
            return cls(parse_waypoints(config["waypoints"], f"{key}waypoints"),
                       **{k: v for k, v in config.items() if k != "waypoints"})
        except DeviceConfigError as err:
            if err.key.startswith(f"{key}waypoints"):
                raise
            raise err.under(key) from None

    @property
    def duration_s(self) -> float:
        """Time of the last waypoint, s (the target rests there afterwards)."""
        return self._times[-1]

    def _segment(self, t_s: float) -> int:
        # Index i of the segment [w_i, w_{i+1}] holding t; −1 before the first, len−1 after the last.
        return bisect.bisect_right(self._times, t_s) - 1

    def target(self, t_s: float) -> tuple[float, float]:
        """Target position at ``t_s`` (s), m."""
        return self._target_in(self._segment(t_s), t_s)

    def target_velocity(self, t_s: float) -> tuple[float, float]:
        """Target velocity at ``t_s`` (s), m/s (piecewise constant; 0 outside the script)."""
        return self._velocity_in(self._segment(t_s))

    def _target_in(self, i: int, t_s: float) -> tuple[float, float]:
        w = self.waypoints
        if i < 0:
            return w[0].x_m, w[0].y_m
        if i >= len(w) - 1:
            return w[-1].x_m, w[-1].y_m
        a, b = w[i], w[i + 1]
        f = (t_s - a.t_s) / (b.t_s - a.t_s)
        return a.x_m + f * (b.x_m - a.x_m), a.y_m + f * (b.y_m - a.y_m)

    def _velocity_in(self, i: int) -> tuple[float, float]:
        w = self.waypoints
        if i < 0 or i >= len(w) - 1:
            return 0.0, 0.0
        a, b = w[i], w[i + 1]
        dt = b.t_s - a.t_s
        return (b.x_m - a.x_m) / dt, (b.y_m - a.y_m) / dt

    def phase(self, t_s: float) -> str:
        """Label of the latest waypoint reached at ``t_s`` ('' before the first or when unlabelled)."""
        i = self._segment(t_s)
        return self.waypoints[i].label if i >= 0 else ""

    def force(self, t_s: float, endpoint_m, endpoint_velocity_m_s) -> tuple[float, float]:
        """Hand force on the endpoint, N, for the endpoint position (m) and velocity (m/s)."""
        # one search for the target and its velocity: _target_in and _velocity_in on the segment's constants
        t_a, tx, ty, dt, dx, dy, tvx, tvy = self._legs[bisect.bisect_right(self._times, t_s)]
        if t_a is not None:
            f = (t_s - t_a) / dt
            tx, ty = tx + f * dx, ty + f * dy
        k, b = self.stiffness_N_m, self.damping_N_s_m
        fx = k * (tx - endpoint_m[0]) + b * (tvx - endpoint_velocity_m_s[0])
        fy = k * (ty - endpoint_m[1]) + b * (tvy - endpoint_velocity_m_s[1])
        limit = self.force_limit_N
        if limit is not None:
            mag = math.hypot(fx, fy)
            if mag > limit:
                fx, fy = fx * limit / mag, fy * limit / mag
        return fx, fy

    def joint_torque(self, t_s: float, links_m, q_rad, qdot_rad_s) -> tuple[tuple[float, ...], tuple[float, float]]:
        """(τ_H, F_hand): joint torques τ_H = Jᵀ F_hand (N·m, Eq. 5) and the hand force (N) at state (q, q̇)."""
        (x, y), (jx, jy) = endpoint_and_jacobian(links_m, q_rad)
        vx = sum(a * w for a, w in zip(jx, qdot_rad_s))
        vy = sum(a * w for a, w in zip(jy, qdot_rad_s))
        fx, fy = self.force(t_s, (x, y), (vx, vy))
        return tuple(a * fx + c * fy for a, c in zip(jx, jy)), (fx, fy)
