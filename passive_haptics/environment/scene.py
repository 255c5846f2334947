"""A scene of walls from a plain mapping, and the contact of the endpoint with it (Eq. 1 generalised).

Per wall in contact, the desired force is the wall spring of Eq. 1 with an
optional damper that only resists motion into the wall (it never pulls the
hand in, and it is zero while the hand moves out):

    F_i = k_i Δx_i n_i + b_i max(0, −v · n_i) n_i,   so F_i · n_i ≥ 0.

Eq. 1 is the spring term as a brake torque for one link of length l against a
wall whose outward normal is −y: τ_Cd = Jᵀ (k Δx n_s) = −(k Δx)(l cos θ)
(Eq. 5 with J = (−l sin θ, l cos θ)ᵀ); the planner maps F_Cd to τ_Cd this way
for any arm (see ``contact``'s example).

Corner rule (several walls in contact at once): the desired force is the sum
of the per-wall forces (overlapping springs, continuous as the endpoint enters
a second wall); the reported wall is the one with the largest force (ties:
the deeper, then the first in the scene), and ``wall_id``, ``penetration_m``,
``normal`` and ``closest_point_m`` are that wall's. For up to two walls this
keeps F_Cd · n_s ≥ 0 for the reported normal; all walls in contact are in ``hits``.

Scene tables (what ``tomllib`` gives), e.g.::

    stiffness_N_m = 2000.0          # defaults for every wall (optional)
    [[walls]]
    id = "floor"
    type = "half_plane"             # half_plane | segment | polyline | polygon | circle
    point_m = [0.0, 0.25]
    normal = [0.0, 1.0]
    damping_N_s_m = 5.0

Keys per type: half_plane ``point_m``, ``normal``; segment ``points_m`` (2
points) and polyline ``points_m`` (≥ 2, not crossing or folding back on itself), both with ``normal_side``, the side the
outward normal points to ('left' or 'right' of the direction first → last point,
default 'left'; the solid is on the other side); polygon
``points_m`` (≥ 3, simple, no zero-width spike); circle ``center_m``, ``radius_m``, ``inside``
(default false). Every wall: ``id`` (default ``wall<i>``, unique),
``stiffness_N_m`` (> 0, default 2000), ``damping_N_s_m`` (≥ 0, default 0),
``max_depth_m`` (> 0; default 0.05 m for segments and polylines, unlimited otherwise), and its motion:
``velocity_m_s`` [vx, vy] from ``move_from_s`` (default 0) until ``move_until_s`` (default: for ever), in
scene time (``scene_at`` gives the static table at a time; the wall node publishes it).
``scene_from_toml_file`` is the one I/O helper: it reads such a table from a file.
"""

from __future__ import annotations

import math
import tomllib
from operator import mul
from typing import Any, Mapping, NamedTuple, Sequence

from passive_haptics.device.config import ConfigError, check_keys, check_number, check_point
from passive_haptics.mechanism import endpoint_and_jacobian

from .walls import Circle, HalfPlane, Polygon, Polyline, Wall

DEFAULT_STIFFNESS_N_M = 2000.0
DEFAULT_THIN_WALL_DEPTH_M = 0.05
WALL_TYPES = ("half_plane", "segment", "polyline", "polygon", "circle")
_COMMON = ("id", "type", "stiffness_N_m", "damping_N_s_m", "max_depth_m")
# A wall's motion (the wall node's, which owns the scene): translated at velocity_m_s from move_from_s
# (default 0) until move_until_s (default: for ever), in scene time; see ``scene_at``.
MOTION_KEYS = ("velocity_m_s", "move_from_s", "move_until_s")
_GEOMETRY_KEYS = {"half_plane": "point_m", "circle": "center_m"}  # the others: points_m
_TYPE_KEYS = {
    "half_plane": ("point_m", "normal"),
    "segment": ("points_m", "normal_side"),
    "polyline": ("points_m", "normal_side"),
    "polygon": ("points_m",),
    "circle": ("center_m", "radius_m", "inside"),
}
_SCENE_KEYS = ("walls", "stiffness_N_m", "damping_N_s_m", "max_depth_m")


class SceneError(ConfigError):
    """A bad scene table; ``key`` names the offending entry (``walls[1].radius_m``)."""


class WallHit(NamedTuple):
    """One wall in contact: id, Δx (m), outward normal n_s, closest surface point (m), its force F_i (N)."""

    wall_id: str
    penetration_m: float
    normal: tuple
    closest_point_m: tuple
    force_N: tuple


class Contact(NamedTuple):
    """Contact of the endpoint with a scene: the fields of a ``WallContact`` message.

    Out of contact: ``wall_id`` '', penetration 0, normal (0, 0), closest point = the endpoint, force (0, 0).
    force_N: desired force F_Cd (N), the sum over ``hits``; the other fields are the reported wall's.
    """

    in_contact: bool
    wall_id: str
    penetration_m: float
    normal: tuple
    closest_point_m: tuple
    force_N: tuple
    hits: tuple

    def message_fields(self, endpoint_m) -> dict:
        """The fields of the ``WallContact`` message of this contact at ``endpoint_m``."""
        return dict(endpoint_m=list(endpoint_m), in_contact=self.in_contact, wall_id=self.wall_id,
                    penetration_m=self.penetration_m, normal=list(self.normal),
                    closest_point_m=list(self.closest_point_m), force_desired_N=list(self.force_N))


class Scene(NamedTuple):
    """The walls of a virtual environment, in order."""

    walls: tuple

    def wall(self, wall_id: str) -> Wall:
        """The wall with this id (KeyError if none)."""
        for w in self.walls:
            if w.id == wall_id:
                return w
        raise KeyError(wall_id)


def contact(scene: Scene, x_m, v_m_s=(0.0, 0.0)) -> Contact:
    """Contact of the endpoint at ``x_m`` (m) moving at ``v_m_s`` (m/s) with ``scene``, and F_Cd (N).

    Eq. 1 generalised per wall, summed over the walls in contact (see the module docstring).

    Example: a floor at y = 0.25 m, k = 2000 N/m, b = 5 N·s/m, the endpoint
    1 cm deep: k Δx = 20 N, plus b·0.1 = 0.5 N while moving in at 0.1 m/s, and
    no damping while moving out:

    >>> from passive_haptics.environment import contact, scene_from_dict
    >>> floor = scene_from_dict({"walls": [{"id": "floor", "type": "half_plane", "point_m": [0.0, 0.25],
    ...                                     "normal": [0.0, 1.0], "stiffness_N_m": 2000.0,
    ...                                     "damping_N_s_m": 5.0}]})
    >>> c = contact(floor, (0.1, 0.24), (0.0, -0.1))
    >>> c.wall_id, round(c.penetration_m, 6), [round(f, 6) for f in c.force_N]
    ('floor', 0.01, [0.0, 20.5])
    >>> [round(f, 6) for f in contact(floor, (0.1, 0.24), (0.0, 0.1)).force_N]
    [0.0, 20.0]

    Eq. 1 itself: one link of l = 1 m at θ = 30° pressing 1 cm into a wall
    above it (normal −y); Jᵀ F_Cd (Eq. 5) is −(k Δx)(l cos θ):

    >>> import math
    >>> from passive_haptics.mechanism import forward_kinematics, jacobian
    >>> theta = [math.radians(30)]
    >>> ceiling = scene_from_dict({"walls": [{"type": "half_plane", "point_m": [0.0, 0.49],
    ...                                       "normal": [0.0, -1.0]}], "stiffness_N_m": 2000.0})
    >>> c = contact(ceiling, forward_kinematics([1.0], theta))
    >>> tau_cd = jacobian([1.0], theta).T @ c.force_N
    >>> round(float(tau_cd[0]), 3), round(-(2000.0 * c.penetration_m) * (1.0 * math.cos(theta[0])), 3)
    (-17.321, -17.321)
    """
    x, y = float(x_m[0]), float(x_m[1])
    vx, vy = float(v_m_s[0]), float(v_m_s[1])
    hits = []
    best = None
    fx_sum = fy_sum = 0.0
    for wall in scene.walls:
        hit = wall.probe(x, y)
        if hit is None:
            continue
        d, nx, ny, cx, cy = hit
        vn = vx * nx + vy * ny
        f = wall.stiffness_N_m * d + (wall.damping_N_s_m * -vn if vn < 0.0 else 0.0)
        fx, fy = f * nx, f * ny
        fx_sum += fx
        fy_sum += fy
        hits.append(WallHit(wall.id, d, (nx, ny), (cx, cy), (fx, fy)))
        if best is None or (f, d) > best[0]:
            best = ((f, d), len(hits) - 1)
    if best is None:
        return Contact(False, "", 0.0, (0.0, 0.0), (x, y), (0.0, 0.0), ())
    top = hits[best[1]]
    return Contact(True, top.wall_id, top.penetration_m, top.normal, top.closest_point_m, (fx_sum, fy_sum), tuple(hits))


def state_contact(scene: Scene, links_m, q_rad, qdot_rad_s, transmission=None):
    """Contact of an arm's endpoint with ``scene`` for one device state (brake angles β, velocities β̇):
    (endpoint (x, y) m, J_β, Contact), the endpoint velocity being v = J_β β̇ (the per-sample call of
    whoever renders the scene: plain floats, ``mechanism.endpoint_and_jacobian``)."""
    (x, y), J = endpoint_and_jacobian(links_m, q_rad, transmission)
    v = (sum(map(mul, J[0], qdot_rad_s)), sum(map(mul, J[1], qdot_rad_s)))  # the same sums, no generator
    return (x, y), J, contact(scene, (x, y), v)


# --------------------------------------------------------------------------- scene tables
def _points(value: Any, key: str, minimum: int) -> tuple:
    if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, Sequence) or len(value) < minimum:
        raise SceneError(key, f"expected a list of at least {minimum} points [x, y] in m, got {value!r}")
    pts = tuple(check_point(p, f"{key}[{i}]", SceneError) for i, p in enumerate(value))
    for i, (a, b) in enumerate(zip(pts, pts[1:])):
        if a == b:
            raise SceneError(f"{key}[{i + 1}]", f"repeats the previous point {list(a)}: edges need a length > 0")
    return pts


def _segments_cross(a, b, c, d) -> bool:
    def orient(p, q, r):
        v = (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])
        return (v > 0) - (v < 0)

    def on(p, q, r):  # r on segment pq, given collinear
        return min(p[0], q[0]) <= r[0] <= max(p[0], q[0]) and min(p[1], q[1]) <= r[1] <= max(p[1], q[1])

    o1, o2, o3, o4 = orient(a, b, c), orient(a, b, d), orient(c, d, a), orient(c, d, b)
    if o1 != o2 and o3 != o4:
        return True
    return ((o1 == 0 and on(a, b, c)) or (o2 == 0 and on(a, b, d)) or (o3 == 0 and on(c, d, a))
            or (o4 == 0 and on(c, d, b)))


def _check_simple_polygon(pts: tuple, key: str) -> None:
    n = len(pts)
    if pts[0] == pts[-1]:
        raise SceneError(f"{key}[{n - 1}]", "repeats the first point: a polygon closes itself, list each corner once")
    edges = [(pts[i], pts[(i + 1) % n]) for i in range(n)]
    for i in range(n):
        for j in range(i + 1, n):
            if j == i + 1 or (i == 0 and j == n - 1):
                continue  # neighbours share a corner
            if _segments_cross(*edges[i], *edges[j]):
                raise SceneError(key, f"polygon edges {i} and {j} cross: expected a simple polygon")
    area2 = sum(ax * by - bx * ay for (ax, ay), (bx, by) in zip(pts, pts[1:] + pts[:1]))
    scale = max(max(abs(c) for p in pts for c in p), 1e-300) ** 2
    if abs(area2) <= 1e-12 * scale:
        raise SceneError(key, "polygon has no area (its points are collinear)")
    for i in range(n):
        if _folds_back(pts[i - 1], pts[i], pts[(i + 1) % n]):
            raise SceneError(key, f"polygon edges meeting at point {i} fold back onto each other: expected a simple polygon")


#: Two edges meeting at a corner fold back onto each other when they turn by 180° within this (sin of
#: the angle left between them): a spike of no width, whose two faces are the same line.
FOLD_SIN = 1e-6


def _folds_back(a, b, c) -> bool:
    """Edges a→b and b→c turn back onto each other (180° within FOLD_SIN)."""
    ux, uy, vx, vy = b[0] - a[0], b[1] - a[1], c[0] - b[0], c[1] - b[1]
    return ux * vx + uy * vy < 0.0 and abs(ux * vy - uy * vx) <= FOLD_SIN * math.hypot(ux, uy) * math.hypot(vx, vy)


def _check_simple_polyline(pts: tuple, key: str) -> None:
    # A crossing polyline has no consistent inside: a step out of one face lands behind another.
    n = len(pts) - 1
    for i in range(n):
        for j in range(i + 1, n):
            a, b, c, d = pts[i], pts[i + 1], pts[j], pts[j + 1]
            if j == i + 1:  # neighbours share b == c: only folding back onto each other is wrong
                if _folds_back(a, b, d):
                    raise SceneError(key, f"polyline segments {i} and {j} fold back onto each other: expected a "
                                          f"polyline that does not cross itself")
                continue
            if _segments_cross(a, b, c, d):
                raise SceneError(key, f"polyline segments {i} and {j} cross: expected a polyline that does not cross itself")


def wall_from_dict(table: Mapping[str, Any], key: str = "walls[0].", defaults: Mapping[str, Any] | None = None,
                   default_id: str = "wall0") -> Wall:
    """One wall from its table; ``key`` prefixes error names; ``defaults`` fills the common keys."""
    if not isinstance(table, Mapping):
        raise SceneError(key.rstrip("."), f"expected a table describing a wall, got {table!r}")
    kind = table.get("type")
    if kind not in WALL_TYPES:
        raise SceneError(f"{key}type", f"expected one of {', '.join(WALL_TYPES)}, got {kind!r}")
    check_keys(table, _COMMON + MOTION_KEYS + _TYPE_KEYS[kind], key, f"key for a {kind} wall", SceneError)
    _motion(table, key)
    merged = {**(defaults or {}), **table}
    wall_id = merged.get("id", default_id)
    if not isinstance(wall_id, str) or not wall_id:
        raise SceneError(f"{key}id", f"expected a non-empty string, got {wall_id!r}")
    thin = kind in ("segment", "polyline")
    common = dict(
        id=wall_id,
        stiffness_N_m=check_number(merged.get("stiffness_N_m", DEFAULT_STIFFNESS_N_M), f"{key}stiffness_N_m",
                                   minimum=0.0, strict=True, error=SceneError),
        damping_N_s_m=check_number(merged.get("damping_N_s_m", 0.0), f"{key}damping_N_s_m", minimum=0.0, error=SceneError),
        # A scene-wide max_depth_m is the default of thin walls; solids are unlimited unless they set one.
        max_depth_m=math.inf if not (thin or "max_depth_m" in table) else check_number(
            merged.get("max_depth_m", DEFAULT_THIN_WALL_DEPTH_M), f"{key}max_depth_m", minimum=0.0, strict=True,
            error=SceneError),
    )
    for name in _TYPE_KEYS[kind]:
        if name not in table and name not in ("normal_side", "inside"):
            raise SceneError(f"{key}{name}", f"missing (a {kind} wall needs {', '.join(_TYPE_KEYS[kind])})")
    if kind == "half_plane":
        nx, ny = check_point(table["normal"], f"{key}normal", SceneError)
        norm = math.hypot(nx, ny)
        if norm == 0.0:
            raise SceneError(f"{key}normal", "expected a non-zero vector (the outward normal)")
        return HalfPlane(**common, point_m=check_point(table["point_m"], f"{key}point_m", SceneError),
                         normal=(nx / norm, ny / norm))
    if kind == "circle":
        inside = table.get("inside", False)
        if not isinstance(inside, bool):
            raise SceneError(f"{key}inside", f"expected true or false, got {inside!r}")
        return Circle(**common, center_m=check_point(table["center_m"], f"{key}center_m", SceneError),
                      radius_m=check_number(table["radius_m"], f"{key}radius_m", minimum=0.0, strict=True,
                                            error=SceneError), inside=inside)
    if kind == "polygon":
        pts = _points(table["points_m"], f"{key}points_m", 3)
        _check_simple_polygon(pts, f"{key}points_m")
        return Polygon(**common, points_m=pts)
    side = table.get("normal_side", "left")
    if side not in ("left", "right"):
        raise SceneError(f"{key}normal_side", f"expected 'left' or 'right' (of the direction first → last point), got {side!r}")
    pts = _points(table["points_m"], f"{key}points_m", 2)
    if kind == "segment" and len(pts) != 2:
        raise SceneError(f"{key}points_m", f"a segment has exactly 2 points, got {len(pts)} (use a polyline)")
    _check_simple_polyline(pts, f"{key}points_m")
    return Polyline(**common, points_m=pts, normal_side=side)


def _motion(table: Mapping[str, Any], key: str) -> tuple | None:
    """(velocity (vx, vy) m/s, from s, until s or inf) of a wall table, None when it does not move."""
    if "velocity_m_s" not in table:
        for k in MOTION_KEYS[1:]:
            if k in table:
                raise SceneError(f"{key}{k}", "a wall's motion needs velocity_m_s")
        return None
    v = check_point(table["velocity_m_s"], f"{key}velocity_m_s", SceneError)
    start = check_number(table.get("move_from_s", 0.0), f"{key}move_from_s", minimum=0.0, error=SceneError)
    until = math.inf
    if "move_until_s" in table:
        until = check_number(table["move_until_s"], f"{key}move_until_s", minimum=start, strict=True, error=SceneError)
    return v, start, until


def scene_at(table: Mapping[str, Any], t_s: float) -> dict:
    """The scene table at scene time ``t_s``: every moving wall translated by v·(clamp(t, from, until) − from),
    the motion keys removed, so the result is a static scene (what a ``Scene`` message carries).

    >>> table = {"walls": [{"id": "w", "type": "half_plane", "point_m": [0.0, 0.45], "normal": [0.0, -1.0],
    ...                     "velocity_m_s": [0.0, 0.01], "move_from_s": 1.0, "move_until_s": 3.0}]}
    >>> [round(scene_at(table, t)["walls"][0]["point_m"][1], 6) for t in (0.5, 2.0, 9.0)]
    [0.45, 0.46, 0.47]
    """
    walls = []
    for i, w in enumerate(table["walls"]):
        motion = _motion(w, f"walls[{i}].")
        w = {k: v for k, v in w.items() if k not in MOTION_KEYS}
        if motion is not None:
            (vx, vy), start, until = motion
            dt = min(max(t_s, start), until) - start
            name = _GEOMETRY_KEYS.get(w["type"], "points_m")
            move = lambda p: [p[0] + vx * dt, p[1] + vy * dt]  # noqa: E731, B023  (used at once)
            w[name] = [move(p) for p in w[name]] if name == "points_m" else move(w[name])
        walls.append(w)
    return {**table, "walls": walls}


def moving_at(table: Mapping[str, Any], t_s: float) -> bool:
    """True while a wall of the scene table moves at scene time ``t_s`` (from ≤ t < until)."""
    for i, w in enumerate(table["walls"]):
        motion = _motion(w, f"walls[{i}].")
        if motion is not None and motion[0] != (0.0, 0.0) and motion[1] <= t_s < motion[2]:
            return True
    return False


SCENE_PERIODS_LATE = 3.0  # a scene this many of its declared periods old: two republications missed


def scene_max_age_s(moving: bool, update_period_s: float, heartbeat_period_s: float,
                    periods: float = SCENE_PERIODS_LATE) -> float:
    """The age [s] past which a scene message is stale: ``periods`` of the interval it declares to the next
    one (``update_period_s`` while a wall moves, else ``heartbeat_period_s``); ∞ when it declares none (0 s).

    >>> scene_max_age_s(False, 0.01, 0.5), scene_max_age_s(True, 0.01, 0.5), scene_max_age_s(False, 0.01, 0.0)
    (1.5, 0.03, inf)
    """
    period = update_period_s if moving else heartbeat_period_s
    return periods * period if period > 0 else math.inf


def read_scene_table(path) -> dict:
    """The table of a scene TOML file (a top-level ``walls`` array and optional defaults), checked; errors name the file."""
    with open(path, "rb") as f:
        try:
            table = tomllib.load(f)
        except tomllib.TOMLDecodeError as err:
            raise SceneError(str(path), f"not valid TOML: {err}") from None
    try:
        scene_from_dict(table)
    except SceneError as err:
        raise SceneError(f"{path}: {err.key}", err.reason) from None
    return table


def scene_from_dict(table: Mapping[str, Any], key: str = "") -> Scene:
    """A ``Scene`` from ``{"walls": [...], [stiffness_N_m, damping_N_s_m, max_depth_m defaults]}``.

    ``key`` prefixes error names (e.g. ``"nodes.wall.scene."``). Wall ids must be unique.
    """
    if not isinstance(table, Mapping):
        raise SceneError(key.rstrip(".") or "scene", f"expected a table with a 'walls' list, got {table!r}")
    check_keys(table, _SCENE_KEYS, key, "scene key", SceneError)
    walls = table.get("walls")
    if isinstance(walls, (str, bytes, Mapping)) or not isinstance(walls, Sequence):
        raise SceneError(f"{key}walls", f"expected a list of wall tables, got {walls!r}")
    defaults = {k: table[k] for k in _SCENE_KEYS[1:] if k in table}
    out = []
    seen: dict[str, int] = {}
    for i, w in enumerate(walls):
        wall = wall_from_dict(w, f"{key}walls[{i}].", defaults, f"wall{i}")
        if wall.id in seen:
            raise SceneError(f"{key}walls[{i}].id", f"duplicate id {wall.id!r} (also walls[{seen[wall.id]}])")
        seen[wall.id] = i
        out.append(wall)
    return Scene(tuple(out))


def scene_from_toml_file(path) -> Scene:
    """Read a scene TOML file (a top-level ``walls`` array and optional defaults); errors name the file."""
    return scene_from_dict(read_scene_table(path))


# --------------------------------------------------------------------------- the scene as message fields
#: The per-wall fields of the ``Scene`` message (messages/types.py), each one entry per wall, and the
#: points of every wall in one list (``point_count`` of them per wall, in order).
SCENE_FIELDS = ("wall_id", "wall_type", "stiffness_N_m", "damping_N_s_m", "max_depth_m", "point_count", "points_m",
                "normal", "normal_side", "radius_m", "inside")


def scene_fields(table: Mapping[str, Any], scene: Scene | None = None) -> dict:
    """The fields of a ``Scene`` message for a static scene table (``scene_at``'s), checked: every wall's id,
    type and common values with the scene's defaults applied (``max_depth_m`` 0: unlimited), and its geometry
    as the table gives it (a half-plane's normal as written, not normalised), so that
    :func:`scene_of_fields` builds the same walls bit for bit. ``scene``: the table's, when it is at hand.

    >>> f = scene_fields({"walls": [{"id": "w", "type": "half_plane", "point_m": [0, 0.45], "normal": [0, -2]}]})
    >>> f["wall_id"], f["points_m"], f["normal"], f["stiffness_N_m"], f["max_depth_m"]
    (['w'], [[0.0, 0.45]], [[0.0, -2.0]], [2000.0], [0.0])
    """
    scene = scene or scene_from_dict(table)
    out: dict = {name: [] for name in SCENE_FIELDS}
    for w, wall in zip(table["walls"], scene.walls):
        kind = w["type"]
        points = [wall.point_m] if kind == "half_plane" else [wall.center_m] if kind == "circle" else wall.points_m
        for name, value in (("wall_id", wall.id), ("wall_type", kind), ("stiffness_N_m", wall.stiffness_N_m),
                            ("damping_N_s_m", wall.damping_N_s_m),
                            ("max_depth_m", wall.max_depth_m if math.isfinite(wall.max_depth_m) else 0.0),
                            ("point_count", len(points)),
                            ("normal", [float(c) for c in w["normal"]] if kind == "half_plane" else [0.0, 0.0]),
                            ("normal_side", getattr(wall, "normal_side", "")), ("radius_m", getattr(wall, "radius_m", 0.0)),
                            ("inside", getattr(wall, "inside", False))):
            out[name].append(value)
        out["points_m"] += [list(p) for p in points]
    return out


def scene_of_fields(msg: Mapping[str, Any], key: str = "") -> Scene:
    """The ``Scene`` of a ``Scene`` message's fields (:func:`scene_fields`), checked as a scene table is;
    errors name the field (``point_count``) or the wall (``walls[1].radius_m``), after ``key``."""
    counts, points = msg["point_count"], msg["points_m"]
    if any(n < 1 for n in counts) or sum(counts) != len(points):
        raise SceneError(f"{key}point_count", f"expected counts ≥ 1 summing to the {len(points)} points, got {counts}")
    walls, start = [], 0
    for i, kind in enumerate(msg["wall_type"]):
        pts, start = points[start:start + counts[i]], start + counts[i]
        w: dict = {"id": msg["wall_id"][i], "type": kind, "stiffness_N_m": msg["stiffness_N_m"][i],
                   "damping_N_s_m": msg["damping_N_s_m"][i]}
        if msg["max_depth_m"][i] > 0.0:
            w["max_depth_m"] = msg["max_depth_m"][i]
        if kind == "half_plane":
            w.update(point_m=pts[0], normal=msg["normal"][i])
        elif kind == "circle":
            w.update(center_m=pts[0], radius_m=msg["radius_m"][i], inside=msg["inside"][i])
        elif kind in ("segment", "polyline"):
            w.update(points_m=pts, normal_side=msg["normal_side"][i])
        else:
            w["points_m"] = pts
        walls.append(w)
    return scene_from_dict({"walls": walls}, key)
