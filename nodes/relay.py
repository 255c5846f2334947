"""Relay: republishes each ``joint_state`` on ``output``, with its source stamp.

The smallest node with an input and an output: for latency chains, remapping
checks and as a template for a new node.
"""

from __future__ import annotations

from passive_haptics.graph.node import Node, Param, Pub, Sub
from passive_haptics.messages import JointState


class Relay(Node):
    description = "Republishes joint_state on output (same fields, source stamp kept)."
    publishes = {"output": Pub(JointState, "the input, republished")}
    subscribes = {"joint_state": Sub(JointState, "input samples")}
    parameters = {
        "keep_all": Param(bool, False, doc="relay every message instead of only the newest of a burst"),
    }

    def on_joint_state(self, msg: dict) -> None:
        out = JointState.make(q_rad=msg["q_rad"], qdot_rad_s=msg["qdot_rad_s"], tau_h_N_m=msg["tau_h_N_m"], valid=msg["valid"])
        self.publish("output", out, source_stamp_ns=msg["stamp_ns"])


class RelayAll(Relay):
    subscribes = {"joint_state": Sub(JointState, "input samples", latest=False)}


NODE = Relay
