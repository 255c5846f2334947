"""The experiment as Foxglove sees it: a 3D scene, frame transforms, joint states and log lines.

Pure functions from the graph's messages to messages of Foxglove's well-known
schemas, in their JSON form (the field names of the ``foxglove.*`` schemas;
enums as integers, times as ``{"sec", "nsec"}``), each with a JSON Schema under
the well-known name (``foxglove.SceneUpdate``, ...) so that Foxglove's 3D, log
and plot panels take them. The live bridge (``nodes/foxglove_bridge.py``)
sends them over the Foxglove WebSocket; :func:`export_foxglove` writes them
into an MCAP file beside the graph's topics as JSON (``phd log export
--format foxglove``). JSON rather than the SDK's protobuf classes: the export
needs no native SDK, and every message can be checked against its schema.

The scene lies in the plane z = 0 of the frame ``world``, the arm's base at
the origin, x and y as in the paper (m). Forces are drawn from the endpoint
as arrows of ``FORCE_SCALE_M_PER_N`` m per N (10 N is 0.1 m). Entities:

- ``arm``: the links as a line strip through the base, the joints and the
  endpoint (``mechanism.joint_points``: the positions of θ = T β), joints and endpoint as spheres;
  a five-bar (``FiveBarDrawing``): both legs, base → elbow → endpoint ← elbow ← base, its pose read as
  the planner reads it (``fivebar.SensedFiveBar``);
- ``walls``: each wall's outline (``environment.wall_outline``), clipped to
  the arm's reach, with ticks along its outward normal;
- ``forces``: the desired force F_Cd (``wall_contact.force_desired_N``, red)
  and the displayed force (``planner_diagnostics.force_displayed_N``, green);
- ``passive_fme``: the FME of the state (Eq. 6, per N·m of brake torque, on
  the same force scale), the reference forces (thin grey arrows: one brake
  released, ‖τ‖ = 1 N·m) and the passive FME, the sector of the FME between the
  cone's bounding reference forces (``planner_diagnostics.cone_edges_N``, orange).
"""

from __future__ import annotations

import functools
import json
import math
import os
from typing import Iterable

import numpy as np

from passive_haptics.device.designs import arm_of, design
from passive_haptics.environment import SceneError, scene_from_dict, scene_from_toml_file, wall_outline
from passive_haptics.environment.walls import outline_normals
from passive_haptics.mechanism import endpoint_and_jacobian, fme_axes, joint_points, theta_of

FORCE_SCALE_M_PER_N = 0.01  # arrow length per newton of force
WORLD_FRAME = "world"
HATCH_SPACING_M = 0.03  # ticks on a wall's solid side
SCENE_TOPIC, TF_TOPIC, JOINTS_TOPIC, LOG_TOPIC = "/scene", "/tf", "/joint_states", "/log"
DEFAULT_RATE_HZ = 30.0
LAYOUT_FILE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "foxglove_layout.json")  # Foxglove: Import layout

# Foxglove's enums, as integers in the JSON form
LINE_STRIP, LINE_LOOP, LINE_LIST = 0, 1, 2
LOG_DEBUG, LOG_INFO, LOG_WARNING, LOG_ERROR = 1, 2, 3, 4

_COLORS = {
    "link": (0.55, 0.57, 0.60, 1.0), "joint": (0.20, 0.22, 0.25, 1.0), "endpoint": (0.10, 0.45, 0.90, 1.0),
    "wall": (0.60, 0.30, 0.15, 1.0), "desired": (0.90, 0.15, 0.15, 1.0), "displayed": (0.10, 0.70, 0.25, 1.0),
    "reference": (0.50, 0.50, 0.50, 0.8), "fme": (0.35, 0.60, 0.95, 0.8), "passive": (1.00, 0.55, 0.00, 1.0),
}


# -- the well-known schemas (JSON Schema of their JSON form) -----------------------------
def _obj(props: dict, required: Iterable[str] | None = None, title: str | None = None) -> dict:
    out = {"type": "object", "properties": props, "required": list(props if required is None else required)}
    if title:
        out["title"] = title
    return out


_NUM, _INT, _STR, _BOOL = {"type": "number"}, {"type": "integer"}, {"type": "string"}, {"type": "boolean"}
_TIME = _obj({"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}})
_DURATION = _obj({"sec": _INT, "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}})
_VEC3 = _obj({"x": _NUM, "y": _NUM, "z": _NUM})
_QUAT = _obj({"x": _NUM, "y": _NUM, "z": _NUM, "w": _NUM})
_POSE = _obj({"position": _VEC3, "orientation": _QUAT})
_COLOR = _obj({k: {"type": "number", "minimum": 0, "maximum": 1} for k in "rgba"})
_ARROW = _obj({"pose": _POSE, "shaft_length": _NUM, "shaft_diameter": _NUM, "head_length": _NUM,
               "head_diameter": _NUM, "color": _COLOR})
_SPHERE = _obj({"pose": _POSE, "size": _VEC3, "color": _COLOR})
_LINE = _obj({"type": {"type": "integer", "enum": [LINE_STRIP, LINE_LOOP, LINE_LIST]}, "pose": _POSE, "thickness": _NUM,
              "scale_invariant": _BOOL, "points": {"type": "array", "items": _VEC3}, "color": _COLOR,
              "colors": {"type": "array", "items": _COLOR}, "indices": {"type": "array", "items": _INT}})
_ANY = {"type": "array", "items": {"type": "object"}}  # primitives this project does not draw
_ENTITY = _obj({"timestamp": _TIME, "frame_id": _STR, "id": _STR, "lifetime": _DURATION, "frame_locked": _BOOL,
                "metadata": {"type": "array", "items": _obj({"key": _STR, "value": _STR})},
                "arrows": {"type": "array", "items": _ARROW}, "cubes": _ANY,
                "spheres": {"type": "array", "items": _SPHERE}, "cylinders": _ANY,
                "lines": {"type": "array", "items": _LINE}, "triangles": _ANY, "texts": _ANY, "models": _ANY})
_DELETION = _obj({"timestamp": _TIME, "type": {"type": "integer", "enum": [0, 1]}, "id": _STR})
_TRANSFORM = _obj({"timestamp": _TIME, "parent_frame_id": _STR, "child_frame_id": _STR, "translation": _VEC3,
                   "rotation": _QUAT})
_JOINT = _obj({"name": _STR, "position": _NUM, "velocity": _NUM, "acceleration": _NUM, "effort": _NUM},
              required=("name", "position", "velocity", "effort"))

WELL_KNOWN_SCHEMAS: dict[str, dict] = {
    "foxglove.SceneUpdate": _obj({"deletions": {"type": "array", "items": _DELETION},
                                  "entities": {"type": "array", "items": _ENTITY}}),
    "foxglove.FrameTransforms": _obj({"transforms": {"type": "array", "items": _TRANSFORM}}),
    "foxglove.JointStates": _obj({"timestamp": _TIME, "joints": {"type": "array", "items": _JOINT}}),
    "foxglove.Log": _obj({"timestamp": _TIME, "level": {"type": "integer", "enum": [0, 1, 2, 3, 4, 5]},
                          "message": _STR, "name": _STR, "file": _STR, "line": {"type": "integer", "minimum": 0}}),
}
for _name, _schema in WELL_KNOWN_SCHEMAS.items():
    _schema.update({"$schema": "https://json-schema.org/draft/2020-12/schema", "title": _name})
TOPIC_SCHEMAS = {SCENE_TOPIC: "foxglove.SceneUpdate", TF_TOPIC: "foxglove.FrameTransforms",
                 JOINTS_TOPIC: "foxglove.JointStates", LOG_TOPIC: "foxglove.Log"}


def schema_bytes(name: str) -> bytes:
    return json.dumps(WELL_KNOWN_SCHEMAS[name], separators=(",", ":")).encode()


# -- graph topics as a viewer reads them ---------------------------------------------
def pair_fields(mtype) -> tuple[str, ...]:
    """The fields of ``mtype`` that hold a list of [x, y] pairs (``float[][2]``: reference forces, cone edges)."""
    return tuple(f.name for f in mtype.fields if f.kind == "float[][2]")


def viewer_schema(mtype) -> bytes:
    """The JSON Schema of a graph topic's channel for a Foxglove-protocol viewer: ``mcaplog.json_schema`` with
    each list of [x, y] pairs as a list of ``{x, y}`` objects, as Foxglove's Vector2 is. Foxglove's and
    Lichtblick's schema readers take no array of arrays ("Unsupported type array for array item"): the
    channel would not decode, and no panel could plot a reference force."""
    from passive_haptics.records.mcaplog import json_schema

    schema = json_schema(mtype)
    for name in pair_fields(mtype):
        prop = schema["properties"][name]
        prop["items"] = {"type": "object", "properties": {"x": {"type": "number"}, "y": {"type": "number"}},
                         "required": ["x", "y"]}
        prop["description"] = prop["description"].replace("[[fx, fy], ...]", "[{x, y}, ...]")
    return json.dumps(schema, ensure_ascii=False).encode()


def viewer_message(msg: dict, pairs: tuple[str, ...]) -> dict:
    """A graph message in its viewer form (:func:`viewer_schema`): the ``pairs`` fields as ``{x, y}`` objects."""
    if not pairs:
        return msg
    out = dict(msg)
    for name in pairs:
        out[name] = [{"x": p[0], "y": p[1]} for p in msg[name]]
    return out


# -- small builders -------------------------------------------------------------
def timestamp(wall_ns: int) -> dict:
    sec, nsec = divmod(int(wall_ns), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def _vec(x: float, y: float, z: float = 0.0) -> dict:
    return {"x": float(x), "y": float(y), "z": float(z)}


def _yaw(angle_rad: float) -> dict:
    return {"x": 0.0, "y": 0.0, "z": math.sin(angle_rad / 2), "w": math.cos(angle_rad / 2)}


# The constant parts of the primitives, built once and shared by every message (never mutated: a
# message is encoded, drawn or checked, then dropped): a scene is built 30 times a second live.
_NO_TURN = _yaw(0.0)
_ORIGIN_POSE = {"position": _vec(0.0, 0.0), "orientation": _NO_TURN}
_COLOR_OF = {name: {"r": r, "g": g, "b": b, "a": a} for name, (r, g, b, a) in _COLORS.items()}


def _pose(x: float = 0.0, y: float = 0.0, yaw_rad: float = 0.0) -> dict:
    return {"position": _vec(x, y), "orientation": _yaw(yaw_rad)}


def _color(name: str) -> dict:
    return _COLOR_OF[name]


def _line(points, color: str, thickness_m: float, kind: int = LINE_STRIP) -> dict:
    if isinstance(points, np.ndarray):
        # Python floats already: a tenth of the cost of iterating the array's rows, and no float() per point
        pts = [{"x": x, "y": y, "z": 0.0} for x, y in points.tolist()]
    else:
        pts = [{"x": float(x), "y": float(y), "z": 0.0} for x, y in points]
    return {"type": kind, "pose": _ORIGIN_POSE, "thickness": thickness_m, "scale_invariant": False,
            "points": pts, "color": _COLOR_OF[color], "colors": [], "indices": []}


def _sphere(x: float, y: float, diameter_m: float, color: str) -> dict:
    return {"pose": {"position": _vec(x, y), "orientation": _NO_TURN},
            "size": _vec(diameter_m, diameter_m, diameter_m), "color": _COLOR_OF[color]}


def arrow(origin_m, force_N, color: str, shaft_diameter_m: float = 0.006) -> dict | None:
    """An arrow from ``origin_m`` along ``force_N``, FORCE_SCALE_M_PER_N m per N; None for a zero force."""
    fx, fy = float(force_N[0]), float(force_N[1])
    length = math.hypot(fx, fy) * FORCE_SCALE_M_PER_N
    if not length > 1e-6:
        return None
    head = min(0.3 * length, 3 * shaft_diameter_m)
    return {"pose": _pose(origin_m[0], origin_m[1], math.atan2(fy, fx)), "shaft_length": length - head,
            "shaft_diameter": shaft_diameter_m, "head_length": head, "head_diameter": 2 * shaft_diameter_m,
            "color": _color(color)}


_PRIMITIVE_KINDS = ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models")


def entity(entity_id: str, wall_ns: int, **primitives) -> dict:
    """A scene entity in ``world`` that lives until replaced (lifetime 0) by the next one of its id."""
    meta = primitives.pop("metadata", None)
    out = {"timestamp": timestamp(wall_ns), "frame_id": WORLD_FRAME, "id": entity_id, "lifetime": {"sec": 0, "nsec": 0},
           "frame_locked": False, "metadata": [{"key": k, "value": str(v)} for k, v in meta.items()] if meta else []}
    for kind in _PRIMITIVE_KINDS:
        given = primitives.get(kind)
        out[kind] = [p for p in given if p is not None] if given else []
    return out


# -- geometry of a run ---------------------------------------------------------------
class SerialDrawing:
    """How a serial arm is drawn: its links from the base through each joint (``mechanism.joint_points`` of
    θ = T β; a CVT's T at each sample's ratio), the FME of its Jacobian, a frame per link turned by its θ."""

    def __init__(self, links, transmission=None, design=None):
        self.links, self.transmission, self.design = links, transmission, design
        self.joint_names = [f"joint{i + 1}" for i in range(len(links))]

    def transmission_of(self, joint_state: dict):
        """T of one sample: a CVT's at the sample's ``cvt_ratio`` (the ratio its brake coordinates are in)."""
        if self.design is None:
            return self.transmission
        return self.design.transmission_rows_at(joint_state.get("cvt_ratio", 0.0))

    def _T(self, T):
        return T if T is not None else self.transmission

    def outline(self, q_rad, T=None):
        """(polylines, joints, endpoint): the links as one polyline, the joints' points, the endpoint (m)."""
        pts = joint_points(self.links, q_rad, self._T(T))
        return [pts], pts[:-1], pts[-1]

    def fme_jacobian(self, q_rad, T=None):
        """((x, y), J): the endpoint and the Jacobian whose FME is drawn (Eq. 6)."""
        return endpoint_and_jacobian(self.links, q_rad, self._T(T))

    def frames(self, joint_state: dict):
        """[(parent, child, (x, y) in the parent, yaw)]: world → link1 → link2 ... → endpoint."""
        theta = theta_of(joint_state["q_rad"], self.transmission_of(joint_state))
        out, parent, offset = [], WORLD_FRAME, 0.0
        for i, angle in enumerate(theta):
            child = f"link{i + 1}"
            out.append((parent, child, (offset, 0.0), float(angle)))
            parent, offset = child, self.links[i]
        return out + [(parent, "endpoint", (offset, 0.0), 0.0)]


class FiveBarDrawing:
    """How a five-bar is drawn, from the planner's own reading of its sensors (``fivebar.SensedFiveBar``:
    the pose by forward kinematics of the base encoders): both legs B_k → E_k → P as one polyline
    B_0 E_0 P E_1 B_1, the FME of its description (``description.metric_jacobian``: Ĵ Ĵᵀ = (KᵀK)⁻¹, the
    forces Σ τ_i g_i of ‖τ‖ ≤ 1), a frame per link (each proximal link from its base turned by α_k, its
    distal link from the elbow turned by the elbow angle; the endpoint on the left leg's distal link).
    A pose that is not regular is drawn without links (nothing to read it by)."""

    def __init__(self, d):
        from passive_haptics.mechanism.fivebar import JOINTS, SensedFiveBar

        self.fb = d.geometry()
        self.sensed = SensedFiveBar(self.fb, d.braked_joints)
        self.transmission = None
        self.joint_names = [JOINTS[i].replace(" ", "_") for i in d.braked_joints]

    def transmission_of(self, joint_state: dict):
        return None

    def _pose(self, q_rad):
        from passive_haptics.mechanism.kernels import fivebar as kernel

        fb = self.fb
        pose = kernel.forward(fb.base_m, fb.proximal_m, fb.distal_m, fb.assembly, float(q_rad[0]), float(q_rad[1]))
        if pose is None:
            return None
        (x, y), (a0, a1, _, _) = pose
        b0, b1 = -0.5 * fb.base_m, 0.5 * fb.base_m
        e0 = (b0 + fb.proximal_m[0] * math.cos(a0), fb.proximal_m[0] * math.sin(a0))
        e1 = (b1 + fb.proximal_m[1] * math.cos(a1), fb.proximal_m[1] * math.sin(a1))
        return (b0, 0.0), e0, (x, y), e1, (b1, 0.0), pose[1]

    def outline(self, q_rad, T=None):
        pose = self._pose(q_rad)
        if pose is None:
            return [], [], (math.nan, math.nan)
        B0, E0, P, E1, B1, _ = pose
        return [np.array([B0, E0, P, E1, B1])], [B0, E0, E1, B1], P

    def fme_jacobian(self, q_rad, T=None):
        from passive_haptics.mechanism.description import metric_jacobian

        s = self.sensed.sense(q_rad, [0.0] * len(q_rad))
        if s is None:
            return (math.nan, math.nan), None
        return (float(s.endpoint[0]), float(s.endpoint[1])), metric_jacobian(s.desc).tolist()

    def frames(self, joint_state: dict):
        from passive_haptics.mechanism.kernels import fivebar as kernel

        pose = self._pose(joint_state["q_rad"])
        if pose is None:
            return []
        B0, _, _, _, B1, legs = pose
        theta = kernel.joint_angles(legs)
        (a0, a1), (b0, _) = self.fb.proximal_m, self.fb.distal_m
        return [(WORLD_FRAME, "left_proximal", B0, theta[0]), ("left_proximal", "left_distal", (a0, 0.0), theta[2]),
                ("left_distal", "endpoint", (b0, 0.0), 0.0),
                (WORLD_FRAME, "right_proximal", B1, theta[1]), ("right_proximal", "right_distal", (a1, 0.0), theta[3])]


class Geometry:
    """What the scene needs to know of a run: the arm's drawing (``SerialDrawing`` or ``FiveBarDrawing``,
    picked once from the design), walls, the drawing's extent."""

    def __init__(self, link_lengths_m, transmission=None, scene=None, design=None, drawing=None):
        self.links = [float(x) for x in link_lengths_m]
        self.transmission = [[float(x) for x in row] for row in transmission] if transmission else None
        self.design = design  # a CVT's T turns with each sample's ratio (``transmission_of``)
        self.arm = drawing or SerialDrawing(self.links, self.transmission, design)
        self.walls = tuple(scene.walls) if scene is not None else ()
        reach = 1.25 * sum(self.links)
        self.extent = (-reach, reach, -reach, reach)
        self.joint_names = self.arm.joint_names

    @functools.cached_property
    def wall_lines(self) -> tuple[list[dict], dict]:
        """``wall_lines(self)``, drawn once: a third of a scene's cost when drawn per frame."""
        return wall_lines(self)

    def transmission_of(self, joint_state: dict):
        """T of one sample (``SerialDrawing.transmission_of``; the five-bar: None)."""
        return self.arm.transmission_of(joint_state)


def geometry_from_manifest(manifest: dict, run_dir: str = "") -> Geometry:
    """The geometry of a run from its ``graph.json``: the wall node's parameters (links, walls or scene file).

    The node whose parameters hold ``walls`` or ``scene_file`` is the wall; without one the
    arm is drawn from any node's ``link_lengths_m`` and there are no walls.
    """
    nodes = manifest.get("nodes", [])
    params_of = [n.get("params") or {} for n in nodes]
    wall = next((p for p in params_of if "walls" in p or "scene_file" in p), None)
    arm = wall or next((p for p in params_of if "link_lengths_m" in p), {})
    scene = None
    if wall is not None:
        scene = _scene(wall, run_dir or manifest.get("run_dir", ""))
    links, transmission = arm_of(arm)  # the node's design (its links and transmission), as it resolved them
    cvt, drawing = None, None
    if "design" in arm:
        d = design(arm["design"], arm.get("cvt_ratio", 1.0), brakes=arm.get("brakes") or None)
        cvt = d if d.cvt_ratio is not None else None
        drawing = FiveBarDrawing(d) if d.mechanism == "fivebar" else None
    return Geometry(links, transmission, scene, cvt, drawing)


def _scene(params: dict, run_dir: str):
    path = params.get("scene_file") or ""
    try:
        if path:
            for candidate in (path, os.path.join(run_dir, path)):
                if os.path.isfile(candidate):
                    return scene_from_toml_file(candidate)
            return None
        return scene_from_dict({"walls": params.get("walls", [])})
    except SceneError:
        return None  # the launcher checked it; a log from elsewhere may not hold a valid one


# -- messages of one moment ---------------------------------------------------------------
def arm_entity(geo: Geometry, q_rad, wall_ns: int, transmission=None) -> dict:
    lines, joints, end = geo.arm.outline(q_rad, transmission)
    spheres = [_sphere(x, y, 0.025, "joint") for x, y in joints] + ([_sphere(*end, 0.02, "endpoint")] if lines else [])
    return entity("arm", wall_ns, lines=[_line(pts, "link", 0.012) for pts in lines], spheres=spheres)


def walls_entity(geo: Geometry, wall_ns: int) -> dict:
    lines, meta = geo.wall_lines
    return entity("walls", wall_ns, lines=lines, metadata=meta)


def wall_lines(geo: Geometry) -> tuple[list[dict], dict]:
    """The walls' outlines and hatching (line primitives) and their metadata: the same in every frame."""
    lines, meta = [], {}
    for w in geo.walls:
        pts = wall_outline(w, geo.extent)
        if len(pts) < 2:
            continue
        lines.append(_line(pts, "wall", 0.006))
        _, normals = outline_normals(w, geo.extent)
        ticks = []
        for a, b, (nx, ny) in zip(pts[:-1], pts[1:], normals):
            k = max(1, int(np.hypot(*(b - a)) / HATCH_SPACING_M))
            for s in (np.arange(k) + 0.5) / k:
                mx, my = a + s * (b - a)
                ticks += [(mx, my), (mx - 0.015 * nx, my - 0.015 * ny)]  # hatching on the solid side
        lines.append(_line(ticks, "wall", 0.003, LINE_LIST))
        meta[w.id] = f"{type(w).__name__} k={w.stiffness_N_m:g} N/m"
    return lines, meta


def forces_entity(endpoint_m, wall_ns: int, wall_contact: dict | None, diagnostics: dict | None) -> dict:
    arrows = []
    if wall_contact is not None:
        arrows.append(arrow(endpoint_m, wall_contact["force_desired_N"], "desired"))
    if diagnostics is not None:
        arrows.append(arrow(endpoint_m, diagnostics["force_displayed_N"], "displayed"))
    return entity("forces", wall_ns, arrows=arrows, metadata={"scale_m_per_N": FORCE_SCALE_M_PER_N})


@functools.lru_cache(maxsize=4)
def _unit_circle(samples: int) -> tuple[np.ndarray, np.ndarray]:
    phi = np.linspace(0.0, 2 * np.pi, samples, endpoint=False)
    return np.cos(phi), np.sin(phi)


def fme_outline(jacobian, samples: int = 72) -> np.ndarray:
    """Points (k, 2) of the FME boundary Fᵀ J Jᵀ F = 1 (Eq. 6), N per N·m."""
    a, b, major, minor = fme_axes(jacobian.tolist() if isinstance(jacobian, np.ndarray) else jacobian)  # one J: plain floats
    cos_phi, sin_phi = _unit_circle(samples)
    return np.outer(a * cos_phi, major) + np.outer(b * sin_phi, minor)


def passive_sector(outline: np.ndarray, edges) -> np.ndarray:
    """The part of the FME ``outline`` inside the cone of two bounding forces, as a closed sector (N)."""
    e1, e2 = np.asarray(edges[0], dtype=float), np.asarray(edges[1], dtype=float)
    span = e1[0] * e2[1] - e1[1] * e2[0]
    side1 = (e1[0] * outline[:, 1] - e1[1] * outline[:, 0]) * span
    side2 = (outline[:, 0] * e2[1] - outline[:, 1] * e2[0]) * span
    inside = outline[(side1 >= 0) & (side2 >= 0)]
    order = np.argsort(np.arctan2(e1[0] * inside[:, 1] - e1[1] * inside[:, 0], inside @ e1))
    return np.vstack([[0.0, 0.0], e1, inside[order], e2, [0.0, 0.0]])


def fme_entity(geo: Geometry, q_rad, wall_ns: int, diagnostics: dict | None, transmission=None) -> dict:
    (x, y), J = geo.arm.fme_jacobian(q_rad, transmission)
    return _fme_entity_at(x, y, J, wall_ns, diagnostics)


def _fme_entity_at(x: float, y: float, J, wall_ns: int, diagnostics: dict | None) -> dict:
    if J is None:  # a pose that is not regular: no FME
        return entity("passive_fme", wall_ns)
    s = FORCE_SCALE_M_PER_N
    outline = fme_outline(J)
    lines = [_line(np.array([x, y]) + s * outline, "fme", 0.002, LINE_LOOP)]
    arrows = []
    if diagnostics is not None:
        arrows = [arrow((x, y), f, "reference", 0.002) for f in diagnostics["reference_forces_N"]]
        edges = diagnostics["cone_edges_N"]
        if len(edges) == 2:
            sector = passive_sector(outline, edges)
            lines.append(_line(np.array([x, y]) + s * sector, "passive", 0.004))
        else:  # one brake moving: a half-plane; none: the whole FME (Section 4)
            arrows += [arrow((x, y), f, "passive", 0.003) for f in edges]
    return entity("passive_fme", wall_ns, lines=lines, arrows=arrows)


def scene_update(geo: Geometry, wall_ns: int, joint_state: dict, wall_contact: dict | None = None,
                 diagnostics: dict | None = None) -> dict:
    """The ``foxglove.SceneUpdate`` of one moment: arm, walls, force arrows, FME and passive FME."""
    T = geo.transmission_of(joint_state)
    (x, y), J = geo.arm.fme_jacobian(joint_state["q_rad"], T)
    if J is None:  # a five-bar pose that is not regular: no endpoint to draw forces from
        wall_contact = diagnostics = None
    return {"deletions": [], "entities": [
        arm_entity(geo, joint_state["q_rad"], wall_ns, T), walls_entity(geo, wall_ns),
        forces_entity((x, y), wall_ns, wall_contact, diagnostics), _fme_entity_at(x, y, J, wall_ns, diagnostics),
    ]}


def frame_transforms(geo: Geometry, wall_ns: int, joint_state: dict) -> dict:
    """``foxglove.FrameTransforms`` of the arm's frames (``SerialDrawing.frames``: world → link1 → link2 ... →
    endpoint, each link's frame turned by its θ; ``FiveBarDrawing.frames``: both legs' links)."""
    ts = timestamp(wall_ns)
    return {"transforms": [{"timestamp": ts, "parent_frame_id": parent, "child_frame_id": child,
                            "translation": _vec(*offset), "rotation": _yaw(float(yaw))}
                           for parent, child, offset, yaw in geo.arm.frames(joint_state)]}


def joint_states(geo: Geometry, wall_ns: int, joint_state: dict) -> dict:
    """``foxglove.JointStates`` of the brake coordinates: position rad, velocity rad/s, effort = human torque N·m."""
    return {"timestamp": timestamp(wall_ns), "joints": [
        {"name": name, "position": float(q), "velocity": float(v), "effort": float(t)}
        for name, q, v, t in zip(geo.joint_names, joint_state["q_rad"], joint_state["qdot_rad_s"], joint_state["tau_h_N_m"])]}


def log_line(wall_ns: int, level: int, name: str, message: str) -> dict:
    return {"timestamp": timestamp(wall_ns), "level": level, "message": message, "name": name, "file": "", "line": 0}


class LogLines:
    """Log lines from the graph's events, node status changes and brake watchdog changes.

    Events are logged one each (WARNING when their name says fault, release or error);
    a node's heartbeat is logged only when its state or its info text changes; the brake
    watchdog when it leaves or returns to 'ok'.
    """

    def __init__(self):
        self._status: dict[str, tuple[str, str]] = {}
        self._lines: dict[str, dict] = {}  # node -> its latest status line
        self._watchdog = "ok"

    def current(self) -> list[dict]:
        """The latest status line of every node: what a viewer that connects late is shown first."""
        return list(self._lines.values())

    def of(self, topic: str, msg: dict, wall_ns: int) -> list[dict]:
        kind = msg.get("type")
        if kind == "Event":
            values = " ".join(f"{k}={v:g}" for k, v in msg.get("values", {}).items())
            text = " ".join(t for t in (msg["name"], msg.get("detail", ""), values) if t)
            bad = any(w in msg["name"] for w in ("fault", "release", "error", "timeout"))
            return [log_line(wall_ns, LOG_WARNING if bad else LOG_INFO, topic, text)]
        if kind == "NodeStatus":
            now = (msg["state"], msg.get("info", ""))
            before = self._status.get(msg["node"])
            self._status[msg["node"]] = now
            if now == before:
                return []
            errors = sum(msg["counters"].get(k, 0) for k in ("handler_errors", "decode_errors"))
            text = f"{now[0]}" + (f": {now[1]}" if now[1] else "") + (f" ({errors} errors)" if errors else "")
            line = self._lines[msg["node"]] = log_line(wall_ns, LOG_WARNING if errors else LOG_INFO, msg["node"], text)
            return [line]
        if kind == "BrakeStatus" and msg["watchdog"] != self._watchdog:
            self._watchdog = msg["watchdog"]
            level = LOG_INFO if msg["watchdog"] == "ok" else LOG_ERROR
            return [log_line(wall_ns, level, topic, f"watchdog {msg['watchdog']}" + (" (brakes released)" if msg["released"] else ""))]
        return []


class Frames:
    """The newest message of each topic, and the Foxglove messages of a displayed frame.

    ``take`` every message (cheap: it keeps a reference); ``frame(wall_ns)`` gives the
    (foxglove topic, message) pairs of one frame: the scene, transforms and joint
    states when a joint_state is known. Live and export share it, so they show the same.
    """

    def __init__(self, geo: Geometry, state_topic: str = "joint_state", contact_topic: str = "wall_contact",
                 diagnostics_topic: str = "planner_diagnostics"):
        self.geo = geo
        self.topics = (state_topic, contact_topic, diagnostics_topic)
        self.latest: dict[str, dict] = {}
        self.log = LogLines()

    def take(self, topic: str, msg: dict) -> None:
        self.latest[topic] = msg

    def frame(self, wall_ns: int) -> list[tuple[str, dict]]:
        js = self.latest.get(self.topics[0])
        if js is None:
            return []
        wc, diag = (self.latest.get(t) for t in self.topics[1:])
        return [(SCENE_TOPIC, scene_update(self.geo, wall_ns, js, wc, diag)),
                (TF_TOPIC, frame_transforms(self.geo, wall_ns, js)),
                (JOINTS_TOPIC, joint_states(self.geo, wall_ns, js))]


def draw_scene(scene: dict, ax) -> None:
    """Draw a ``foxglove.SceneUpdate`` (this module's entities) on a matplotlib axis, top view in m.

    What Foxglove's 3D panel shows from above, drawn from the same entities: lines,
    spheres as dots, arrows with their heads. For documentation and for a look at a
    frame without Foxglove; not a screenshot of Foxglove.
    """
    def rgba(c):
        return (c["r"], c["g"], c["b"], c["a"])

    for e in scene["entities"]:
        for line in e["lines"]:
            pts = [(p["x"], p["y"]) for p in line["points"]]
            if line["type"] == LINE_LIST:
                segments = list(zip(pts[::2], pts[1::2]))
            else:
                segments = [pts + pts[:1]] if line["type"] == LINE_LOOP else [pts]
            for seg in segments:
                xs, ys = zip(*seg)
                ax.plot(xs, ys, color=rgba(line["color"]), lw=max(0.6, line["thickness"] * 300), solid_capstyle="round")
        for sph in e["spheres"]:
            p = sph["pose"]["position"]
            ax.plot(p["x"], p["y"], "o", color=rgba(sph["color"]), ms=sph["size"]["x"] * 400, zorder=5)
        for a in e["arrows"]:
            p, q = a["pose"]["position"], a["pose"]["orientation"]
            yaw = 2 * math.atan2(q["z"], q["w"])
            length = a["shaft_length"] + a["head_length"]
            ax.arrow(p["x"], p["y"], length * math.cos(yaw), length * math.sin(yaw), width=a["shaft_diameter"] * 0.6,
                     head_width=a["head_diameter"] * 1.4, head_length=a["head_length"], length_includes_head=True,
                     color=rgba(a["color"]), zorder=6)
    ax.set_aspect("equal")


# -- the export ---------------------------------------------------------------------
def export_foxglove(reader, out_path: str, topics=None, start_ns=None, end_ns=None, rate_hz: float = DEFAULT_RATE_HZ,
                    progress=None) -> dict:
    """An MCAP that Foxglove opens with the live view's layout: the scene, transforms, joint states and
    log lines at ``rate_hz`` (well-known schemas), beside every graph topic as JSON with its schema.

    Every log time is wall-clock time (ns since 1970) through the log's clock mapping; the
    frames lie on the grid first message + k / rate_hz, each from the newest messages
    received by then (one scene per displayed frame, as the live bridge sends them).
    """
    from mcap.writer import CompressionType, Writer

    from passive_haptics.records.frames import clock_of, publish_on_axis
    from passive_haptics.records.mcaplog import LIBRARY, SCHEMA_ENCODING, _json_bytes

    if not rate_hz > 0:
        raise ValueError(f"rate_hz must be > 0, got {rate_hz!r}")
    clock = clock_of(reader)
    graph = reader.attachment("graph.json")
    try:
        manifest = json.loads(graph) if graph else {}
    except ValueError:
        manifest = {}
    frames = Frames(geometry_from_manifest(manifest, os.path.dirname(reader.path)))
    period_ns = int(round(1e9 / rate_hz))
    counts = {t: 0 for t in TOPIC_SCHEMAS}
    n = 0
    with open(out_path, "wb") as fh:
        w = Writer(fh, compression=CompressionType.ZSTD)
        w.start(profile="", library=LIBRARY)
        fox = {}
        for topic, name in TOPIC_SCHEMAS.items():
            sid = w.register_schema(name, SCHEMA_ENCODING, schema_bytes(name))
            fox[topic] = w.register_channel(topic, "json", sid, {})
        graph_channels, schema_ids = {}, {}
        for topic in reader.topics():
            ch = next(c for c in reader.channels.values() if c.topic == topic)
            if ch.mtype is None or (topics is not None and topic not in topics):
                continue
            sid = schema_ids.get(ch.mtype.name)
            if sid is None:
                sid = schema_ids[ch.mtype.name] = w.register_schema(ch.mtype.name, SCHEMA_ENCODING, viewer_schema(ch.mtype))
            graph_channels[topic] = (w.register_channel(topic, "json", sid, {"type": ch.mtype.name, "version": str(ch.mtype.version)}),
                                     pair_fields(ch.mtype))

        def put(topic: str, msg: dict, wall_ns: int) -> None:
            w.add_message(fox[topic], wall_ns, _json_bytes(msg), wall_ns, counts[topic] & 0xFFFFFFFF)
            counts[topic] += 1

        next_frame_ns = None
        on_axis = publish_on_axis(reader)
        for topic, log_ns, pub_ns, msg in reader.timed_messages(None, start_ns, end_ns):
            if next_frame_ns is None:
                next_frame_ns = log_ns
            while log_ns > next_frame_ns:  # the frames due before this message, from what came before it
                for ftopic, fmsg in frames.frame(clock.wall_ns(next_frame_ns)):
                    put(ftopic, fmsg, clock.wall_ns(next_frame_ns))
                next_frame_ns += period_ns
            frames.take(topic, msg)
            wall_ns = clock.wall_ns(log_ns)
            for line in frames.log.of(topic, msg, wall_ns):
                put(LOG_TOPIC, line, wall_ns)
            if topic in graph_channels:
                cid, pairs = graph_channels[topic]
                w.add_message(cid, wall_ns, _json_bytes(viewer_message(msg, pairs)),
                              pub_ns if on_axis else clock.stamp_wall_ns(msg["stamp_ns"]), msg["seq"] & 0xFFFFFFFF)
                n += 1
            if progress is not None:
                progress()
        if next_frame_ns is not None:  # the frame of the last messages
            for ftopic, fmsg in frames.frame(clock.wall_ns(next_frame_ns)):
                put(ftopic, fmsg, clock.wall_ns(next_frame_ns))
        for a in reader.attachments:
            w.add_attachment(a.create_time_ns, clock.wall_ns(a.log_time_ns), a.name, a.media_type, a.data)
        for name, values in reader.metadata.items():
            w.add_metadata(name, values)
        w.add_metadata("foxglove_export", {"rate_hz": repr(float(rate_hz)), "force_scale_m_per_N": repr(FORCE_SCALE_M_PER_N),
                                           "clock_offset_ns": str(clock.offset_ns), "clock_source": clock.source})
        w.finish()
    return {"file": out_path, "messages": n, "frames": counts[SCENE_TOPIC], "log_lines": counts[LOG_TOPIC],
            "clock": clock.source}
