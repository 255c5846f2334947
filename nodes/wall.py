"""Wall: the virtual environment. Per joint_state, the endpoint's contact and the desired force.

Forward kinematics of the state (the mechanism library), the endpoint velocity
v = J β̇, then ``environment.contact``: penetration Δx, outward normal n_s,
closest point and F_Cd = k Δx n_s (+ damping into the wall), Eq. 1
generalised. The scene is the ``walls`` parameter (a list of wall tables) or a
scene TOML file; see ``passive_haptics.environment.scene``.
"""

from __future__ import annotations

import os

from passive_haptics.environment import SceneError, contact, scene_from_dict, scene_from_toml_file
from passive_haptics.graph.node import Node, ParameterError, Pub, Sub, param
from passive_haptics.mechanism import endpoint_and_jacobian
from passive_haptics.messages import JointState, WallContact
from passive_haptics.parameters import MechanismParams, check_mechanism, resolve_design


def load_scene(p):
    """The scene of the parameters: a file if ``scene_file`` is set, else the ``walls`` list."""
    if p.scene_file:
        if p.walls:
            raise ParameterError("scene_file", "give either scene_file or walls, not both")
        if not os.path.isfile(p.scene_file):
            raise ParameterError("scene_file", f"no such file {p.scene_file}")
        try:
            return scene_from_toml_file(p.scene_file)
        except SceneError as exc:
            raise ParameterError("scene_file", f"{p.scene_file}: {exc}") from None
    table = {"walls": p.walls}
    try:
        return scene_from_dict(table)
    except SceneError as exc:
        raise ParameterError.of(exc, default="walls") from None


class Wall(Node):
    description = "Contact of the endpoint with the walls and the desired force F_Cd = k Δx n_s (Eq. 1)."
    publishes = {"wall_contact": Pub(WallContact, "one per joint_state, source stamp = that state's stamp")}
    subscribes = {"joint_state": Sub(JointState, "device state")}

    class Params(MechanismParams):
        walls: list[dict] = param([], doc="wall tables: id, type (half_plane|segment|polyline|polygon|circle), geometry, "
                                                "stiffness_N_m, damping_N_s_m")
        scene_file: str = param("", doc="a scene TOML file with [[walls]] tables (instead of walls)")

    params: Params

    @classmethod
    def check_params(cls, p) -> None:
        check_mechanism(p)
        load_scene(p)

    def setup(self) -> None:
        self.scene = load_scene(self.params)
        arm = resolve_design(self.params)
        self.links, self.T = list(arm.link_lengths_m), arm.transmission_rows

    def on_joint_state(self, js: dict) -> None:
        (x, y), J = endpoint_and_jacobian(self.links, js["q_rad"], self.T)
        qd = js["qdot_rad_s"]
        v = (sum(a * b for a, b in zip(J[0], qd)), sum(a * b for a, b in zip(J[1], qd)))
        c = contact(self.scene, (x, y), v)
        self.publish("wall_contact", WallContact.make(
            endpoint_m=[x, y], in_contact=c.in_contact, wall_id=c.wall_id, penetration_m=c.penetration_m,
            normal=list(c.normal), closest_point_m=list(c.closest_point_m), force_desired_N=list(c.force_N),
        ), source_stamp_ns=js["stamp_ns"])


NODE = Wall
