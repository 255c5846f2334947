"""Wall shapes: penetration depth, outward normal and closest surface point of an endpoint.

Every wall answers ``probe(x, y)`` in plain floats (the 1 kHz path): None out
of contact, else ``(depth_m, nx, ny, cx, cy)`` with depth Δx > 0 (the wall
deflection of the paper's Eq. 1), the outward
unit normal n_s at the closest surface point (cx, cy). Contact is lost beyond
``max_depth_m`` (so an endpoint far behind a thin wall feels nothing).

- ``HalfPlane``: solid behind the outward normal through a point.
- ``Polyline`` (and a segment, two points): a thin wall whose outward normal
  points to ``normal_side`` ('left' or 'right' of the direction first point →
  last point); the solid is the other side, within ``max_depth_m`` of the line; past either
  end there is no wall (the endpoint slides off). At an inner vertex the side is
  decided by the sum of the two edge normals (the pseudo-normal), so a bend
  either way is consistent; behind a reflex bend the normal points at the vertex.
  Limit of the thin-wall model: near a sharp inner vertex the two segments' slabs
  overlap, so a step out of one face along its normal can still be inside the
  other's slab (the contact then passes from one segment to the other).
- ``Polygon``: solid interior of a simple polygon (convex or not, either
  orientation); outward normals from the orientation.
- ``Circle``: solid disc, or with ``inside`` a circular enclosure whose solid is outside.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

# Polygon of a circle outline, points per full turn.
_CIRCLE_POINTS = 128


def _closest_on_segment(px, py, ax, ay, dx, dy, length):
    # (t, cx, cy, squared distance): t ∈ [0, length] along the unit direction (dx, dy) from a.
    t = (px - ax) * dx + (py - ay) * dy
    t = 0.0 if t < 0.0 else (length if t > length else t)
    cx, cy = ax + t * dx, ay + t * dy
    return t, cx, cy, (px - cx) ** 2 + (py - cy) ** 2


@dataclass(frozen=True)
class Wall:
    """Common wall properties: ``id``, ``stiffness_N_m`` k (N/m), ``damping_N_s_m`` b (N·s/m),
    ``max_depth_m`` (m) past which contact is lost."""

    id: str
    stiffness_N_m: float
    damping_N_s_m: float
    max_depth_m: float

    def probe(self, x: float, y: float):
        raise NotImplementedError


@dataclass(frozen=True)
class HalfPlane(Wall):
    """Solid {x : (x − point_m) · normal < 0}; ``normal`` is the unit outward normal n_s.

    Example: a floor at y = 0.25 m probed 1 cm below its surface gives
    (Δx, n_s, closest surface point):

    >>> from passive_haptics.environment import HalfPlane
    >>> floor = HalfPlane("floor", 2000.0, 0.0, 0.05, point_m=(0.0, 0.25), normal=(0.0, 1.0))
    >>> [round(v, 6) for v in floor.probe(0.1, 0.24)], floor.probe(0.1, 0.26)
    ([0.01, 0.0, 1.0, 0.1, 0.25], None)
    """

    point_m: tuple = (0.0, 0.0)
    normal: tuple = (0.0, 1.0)

    def probe(self, x, y):
        nx, ny = self.normal
        d = (self.point_m[0] - x) * nx + (self.point_m[1] - y) * ny
        if d <= 0.0 or d > self.max_depth_m:
            return None
        return d, nx, ny, x + d * nx, y + d * ny


@dataclass(frozen=True)
class Circle(Wall):
    """Solid disc of ``radius_m`` about ``center_m`` (m), or its outside when ``inside`` (an enclosure)."""

    center_m: tuple = (0.0, 0.0)
    radius_m: float = 1.0
    inside: bool = False

    def probe(self, x, y):
        rx, ry = x - self.center_m[0], y - self.center_m[1]
        r = math.hypot(rx, ry)
        d = r - self.radius_m if self.inside else self.radius_m - r
        if d <= 0.0 or d > self.max_depth_m:
            return None
        # At the very centre any direction is as near: take +x.
        ux, uy = (rx / r, ry / r) if r > 0.0 else (1.0, 0.0)
        cx, cy = self.center_m[0] + self.radius_m * ux, self.center_m[1] + self.radius_m * uy
        return (d, -ux, -uy, cx, cy) if self.inside else (d, ux, uy, cx, cy)


@dataclass(frozen=True)
class _Edges(Wall):
    """Shared edge tables of polylines and polygons (``points_m`` as given)."""

    points_m: tuple = ()
    # Per edge: (ax, ay, unit direction dx, dy, length, outward normal nx, ny); filled in __post_init__.
    edges: tuple = field(default=(), init=False, repr=False, compare=False)

    def _outward_sign(self) -> float:
        raise NotImplementedError

    def __post_init__(self):
        pts = self.points_m
        closed = isinstance(self, Polygon)
        pairs = list(zip(pts, pts[1:] + (pts[:1] if closed else ())))
        sign = self._outward_sign()
        edges = []
        for (ax, ay), (bx, by) in pairs:
            length = math.hypot(bx - ax, by - ay)
            dx, dy = (bx - ax) / length, (by - ay) / length
            # The right-hand normal (dy, −dx) times sign: +1 right, −1 left.
            edges.append((ax, ay, dx, dy, length, sign * dy, -sign * dx))
        object.__setattr__(self, "edges", tuple(edges))

    def _nearest(self, x, y):
        # (edge index, t along it, cx, cy, squared distance) of the closest surface point.
        best = None
        for i, (ax, ay, dx, dy, length, _, _) in enumerate(self.edges):
            t, cx, cy, d2 = _closest_on_segment(x, y, ax, ay, dx, dy, length)
            if best is None or d2 < best[4]:
                best = (i, t, cx, cy, d2)
        return best


@dataclass(frozen=True)
class Polyline(_Edges):
    """Thin wall along ``points_m`` (≥ 2 points, m); the outward normal points to ``normal_side``
    ('left' or 'right' of the direction of travel along the points), the solid lies on the other side."""

    normal_side: str = "left"

    def _outward_sign(self) -> float:
        return 1.0 if self.normal_side == "right" else -1.0

    def probe(self, x, y):
        i, t, cx, cy, d2 = self._nearest(x, y)
        edges = self.edges
        ax, ay, dx, dy, length, nx, ny = edges[i]
        if 0.0 < t < length:
            inside = (x - ax) * nx + (y - ay) * ny < 0.0
        else:
            j = i + (t > 0.0)  # vertex index: i at the start of edge i, i + 1 at its end
            if j == 0 or j == len(edges):
                return None  # past an end of the wall
            px, py = edges[j - 1][5] + edges[j][5], edges[j - 1][6] + edges[j][6]
            inside = (x - cx) * px + (y - cy) * py < 0.0
        if not inside:
            return None
        d = math.sqrt(d2)
        if d == 0.0 or d > self.max_depth_m:
            return None
        if 0.0 < t < length:
            return d, nx, ny, cx, cy
        return d, (cx - x) / d, (cy - y) / d, cx, cy


@dataclass(frozen=True)
class Polygon(_Edges):
    """Solid interior of the simple polygon ``points_m`` (≥ 3 points, m, either orientation)."""

    def _outward_sign(self) -> float:
        pts = self.points_m
        area2 = sum(ax * by - bx * ay for (ax, ay), (bx, by) in zip(pts, pts[1:] + pts[:1]))
        return 1.0 if area2 > 0 else -1.0  # counter-clockwise: outward is to the right of each edge

    def contains(self, x: float, y: float) -> bool:
        """Point-in-polygon by the crossing number (even-odd rule)."""
        inside = False
        pts = self.points_m
        for (ax, ay), (bx, by) in zip(pts, pts[1:] + pts[:1]):
            if (ay > y) != (by > y) and x < ax + (y - ay) * (bx - ax) / (by - ay):
                inside = not inside
        return inside

    def probe(self, x, y):
        if not self.contains(x, y):
            return None
        i, t, cx, cy, d2 = self._nearest(x, y)
        d = math.sqrt(d2)
        if d == 0.0 or d > self.max_depth_m:
            return None
        ax, ay, dx, dy, length, nx, ny = self.edges[i]
        if 0.0 < t < length:
            return d, nx, ny, cx, cy
        return d, (cx - x) / d, (cy - y) / d, cx, cy


def penetration(wall: Wall, points) -> np.ndarray:
    """Penetration depth Δx (m, 0 out of contact) of ``wall`` at every point of ``points`` (..., 2), m.

    A loop over ``probe`` (the same code as the control path), a few µs a point:
    meant for plots and tests, not for the 1 kHz loop.
    """
    pts = np.asarray(points, dtype=float)
    if pts.ndim == 0 or pts.shape[-1] != 2:
        raise ValueError(f"points: expected shape (..., 2), got {pts.shape}")
    flat = pts.reshape(-1, 2).tolist()
    out = np.array([(hit[0] if (hit := wall.probe(x, y)) is not None else 0.0) for x, y in flat])
    return out.reshape(pts.shape[:-1])


def _clip_line(px, py, dx, dy, extent):
    # Liang-Barsky: the part of the line p + s d inside the box (xmin, xmax, ymin, ymax).
    xmin, xmax, ymin, ymax = extent
    lo, hi = -math.inf, math.inf
    for p0, d, a, b in ((px, dx, xmin, xmax), (py, dy, ymin, ymax)):
        if d == 0.0:
            if not a <= p0 <= b:
                return np.zeros((0, 2))
            continue
        s1, s2 = (a - p0) / d, (b - p0) / d
        lo, hi = max(lo, min(s1, s2)), min(hi, max(s1, s2))
    if lo > hi:
        return np.zeros((0, 2))
    return np.array([[px + lo * dx, py + lo * dy], [px + hi * dx, py + hi * dy]])


def wall_outline(wall: Wall, extent=(-1.0, 1.0, -1.0, 1.0)) -> np.ndarray:
    """Surface of ``wall`` as polyline points (k, 2), m, for plotting.

    ``extent`` (xmin, xmax, ymin, ymax) in m clips the unbounded half-plane
    (an empty (0, 2) array when its line misses the box); closed shapes repeat
    their first point at the end.
    """
    if isinstance(wall, HalfPlane):
        nx, ny = wall.normal
        return _clip_line(wall.point_m[0], wall.point_m[1], -ny, nx, extent)
    if isinstance(wall, Circle):
        a = np.linspace(0.0, 2 * np.pi, _CIRCLE_POINTS + 1)
        return np.stack([wall.center_m[0] + wall.radius_m * np.cos(a),
                         wall.center_m[1] + wall.radius_m * np.sin(a)], axis=-1)
    pts = np.array(wall.points_m, dtype=float)
    return np.vstack([pts, pts[:1]]) if isinstance(wall, Polygon) else pts


def outline_normals(wall: Wall, extent=(-1.0, 1.0, -1.0, 1.0)) -> tuple[np.ndarray, np.ndarray]:
    """(midpoints (k, 2) m, outward unit normals (k, 2)) of the outline's pieces: ticks on the solid's face."""
    pts = wall_outline(wall, extent)
    if len(pts) < 2:
        return np.zeros((0, 2)), np.zeros((0, 2))
    mid = 0.5 * (pts[1:] + pts[:-1])
    if isinstance(wall, HalfPlane):
        return mid, np.tile(wall.normal, (len(mid), 1))
    if isinstance(wall, Circle):
        radial = (mid - np.asarray(wall.center_m)) / np.linalg.norm(mid - np.asarray(wall.center_m), axis=-1)[:, None]
        return mid, -radial if wall.inside else radial
    return mid, np.array([[e[5], e[6]] for e in wall.edges])
