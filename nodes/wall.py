"""Wall: the virtual environment. Owns the scene, publishes it; contact is rendered where it is needed.

The two-rate split of haptic rendering (CHAI3D's haptic thread against its
world): this node owns the walls (their geometry, parameters and motion) and
publishes the ``scene`` when it changes, every ``1/update_rate_hz`` while a
wall moves, and every ``1/heartbeat_rate_hz`` as a heartbeat. The planner
computes the contact of each sample with it at the servo rate (the same
library code, ``environment.contact``), so the critical path is device →
planner → brake. The scene is the ``walls`` parameter (a list of wall tables,
each optionally moving: ``velocity_m_s``, ``move_from_s``, ``move_until_s``)
or a scene TOML file; see ``passive_haptics.environment.scene``. Scene time is
wall-clock time since the graph started (``t_s`` of the message); the first
scene goes out when the node is wired, before the first sample.

With ``contact_node = "wall"`` (the three-hop loop, kept for comparison) this
node also computes, per joint_state, the endpoint's contact and the desired
force: forward kinematics of the state (the mechanism library), v = J β̇,
then ``environment.contact`` (penetration Δx, outward normal n_s, closest
point, F_Cd = k Δx n_s + damping into the wall, Eq. 1 generalised), published
as ``wall_contact`` for the planner.
"""

from __future__ import annotations

import os

from passive_haptics.environment import (SceneError, moving_at, read_scene_table, scene_at, scene_fields,
                                         scene_from_dict, state_contact)
from passive_haptics.graph.bus import pack_body
from passive_haptics.graph.node import Node, ParameterError, Pub, Sub, param
from passive_haptics.messages import JointState, MessageError, Scene, WallContact
from passive_haptics.parameters import ContactParams, MechanismParams, check_mechanism, resolve_design


def load_scene_table(p) -> dict:
    """The scene table of the parameters, checked: a file if ``scene_file`` is set, else the ``walls`` list."""
    if p.scene_file:
        if p.walls:
            raise ParameterError("scene_file", "give either scene_file or walls, not both")
        if not os.path.isfile(p.scene_file):
            raise ParameterError("scene_file", f"no such file {p.scene_file}")
        try:
            return read_scene_table(p.scene_file)
        except SceneError as exc:
            raise ParameterError("scene_file", f"{p.scene_file}: {exc}") from None
    table = {"walls": p.walls}
    try:
        scene_from_dict(table)
    except SceneError as exc:
        raise ParameterError.of(exc, default="walls") from None
    return table


def check_scene_fits(p, table: dict) -> None:
    """A scene whose message is larger than the largest valid Scene (messages/schema.py's bounds) would be
    refused at its first publication: a ParameterError before anything starts."""
    body = Scene.make(scene_version=1, **scene_fields(scene_at(table, 0.0)), t_s=0.0, moving=False,
                      update_period_s=1.0, heartbeat_period_s=1.0)
    try:
        pack_body(Scene, body)
    except MessageError as exc:
        raise ParameterError("scene_file" if p.scene_file else "walls", f"too large for a Scene message "
                             f"({len(body['wall_id'])} walls, {len(body['points_m'])} points): {exc.reason}") from None


class Wall(Node):
    description = "The virtual environment: publishes the scene (walls, their motion); contact per state in the three-hop loop."
    publishes = {
        "scene": Pub(Scene, "on a change, every 1/update_rate_hz while a wall moves, every 1/heartbeat_rate_hz"),
        "wall_contact": Pub(WallContact, "contact_node = wall: one per joint_state, source stamp = that state's stamp"),
    }
    subscribes = {"joint_state": Sub(JointState, "contact_node = wall: device state")}

    class Params(MechanismParams, ContactParams):
        walls: list[dict] = param([], doc="wall tables: id, type (half_plane|segment|polyline|polygon|circle), geometry, "
                                                "stiffness_N_m, damping_N_s_m, optionally velocity_m_s, move_from_s, move_until_s")
        scene_file: str = param("", doc="a scene TOML file with [[walls]] tables (instead of walls); a relative path is "
                                "relative to the launch file that sets it", path=True)
        update_rate_hz: float = param(100.0, unit="Hz", doc="scene republished this often while a wall moves", minimum=0.1)
        heartbeat_rate_hz: float = param(2.0, unit="Hz", doc="scene republished this often while nothing moves", minimum=0.1)

    params: Params

    @classmethod
    def ports_for(cls, p) -> tuple[dict, dict]:
        if p.contact_node == "wall":
            return dict(cls.publishes), dict(cls.subscribes)
        return {"scene": cls.publishes["scene"]}, {}

    @classmethod
    def check_params(cls, p) -> None:
        check_mechanism(p)
        check_scene_fits(p, load_scene_table(p))

    def setup(self) -> None:
        p = self.params
        self.table = load_scene_table(p)
        self.moves = any("velocity_m_s" in w for w in self.table["walls"])
        self.version = 0
        self.fields: dict = {}
        self.update(0.0)
        self.t0_ns: int | None = None  # scene time 0: the graph's start
        self.update_period_s = 1.0 / p.update_rate_hz
        self.heartbeat_period_s = 1.0 / p.heartbeat_rate_hz
        self.look_period_s = self.update_period_s if self.moves else self.heartbeat_period_s
        self.since_published_s = 0.0
        self.add_timer(self.look_period_s, self.look)
        if p.contact_node == "wall":
            arm = resolve_design(p)
            self.links, self.T_at = list(arm.link_lengths_m), arm.transmission_rows_at

    def update(self, t_s: float) -> bool:
        """The scene at scene time ``t_s``; True when it changed (a new version)."""
        static = scene_at(self.table, t_s)
        scene = scene_from_dict(static)
        fields = scene_fields(static, scene)
        if fields == self.fields:
            return False
        self.fields, self.version, self.scene = fields, self.version + 1, scene
        return True

    def on_ready(self) -> None:
        self.publish_scene(0.0)  # before the first sample: the planner renders against it from the start

    def on_start(self) -> None:
        self.t0_ns = self.clock.now_ns()

    def look(self) -> None:
        t = 0.0 if self.t0_ns is None else (self.clock.now_ns() - self.t0_ns) / 1e9
        self.since_published_s += self.look_period_s
        changed = self.moves and self.update(t)
        if changed:
            self.count("scene_changes")
        if changed or self.since_published_s >= self.heartbeat_period_s - 1e-9:
            self.publish_scene(t)

    def publish_scene(self, t_s: float) -> None:
        self.since_published_s = 0.0
        self.publish("scene", Scene.make(scene_version=self.version, **self.fields, t_s=t_s,
                                         moving=moving_at(self.table, t_s), update_period_s=self.update_period_s,
                                         heartbeat_period_s=self.heartbeat_period_s))

    def on_joint_state(self, js: dict) -> None:
        # the k of this state's brake coordinates (the tendon arm's CVT): the planner's and the device's
        x, _, c = state_contact(self.scene, self.links, js["q_rad"], js["qdot_rad_s"], self.T_at(js.get("cvt_ratio", 0.0)))
        self.publish("wall_contact", WallContact.make(**c.message_fields(x)), source_stamp_ns=js["stamp_ns"])


NODE = Wall
