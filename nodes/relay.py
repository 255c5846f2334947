"""Relay: republishes each ``joint_state`` on ``output``, with its source stamp.

The smallest node with an input and an output: for latency chains, remapping
checks and as a template for a new node. By default it relays the newest sample
of a burst only (a state topic: the superseded ones are counted ``dropped``);
``keep_all = true`` relays every message, in order.
"""

from __future__ import annotations

from dataclasses import replace

from passive_haptics.graph.node import Node, NodeParams, Pub, Sub, param
from passive_haptics.messages import JointState


class Relay(Node):
    description = "Republishes joint_state on output (same fields, source stamp kept)."
    publishes = {"output": Pub(JointState, "the input, republished")}
    subscribes = {"joint_state": Sub(JointState, "input samples")}

    class Params(NodeParams):
        keep_all: bool = param(False, doc="relay every message instead of only the newest of a burst")

    params: Params

    @classmethod
    def ports_for(cls, p: Params) -> tuple[dict, dict]:
        return dict(cls.publishes), {"joint_state": replace(cls.subscribes["joint_state"], latest=not p.keep_all)}

    def on_joint_state(self, msg: dict) -> None:
        out = JointState.make(q_rad=msg["q_rad"], qdot_rad_s=msg["qdot_rad_s"], tau_h_N_m=msg["tau_h_N_m"], valid=msg["valid"])
        self.publish("output", out, source_stamp_ns=msg["stamp_ns"])


NODE = Relay
