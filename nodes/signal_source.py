"""A test-signal source: sinusoidal ``joint_state`` at a fixed rate.

For checking a graph without a device (``phd launch launch/demo.toml``), and
for measuring the bus. Each joint follows q_i = a sin(2π f t + i·π/2).
"""

from __future__ import annotations

import math
import time

from passive_haptics.graph.node import Node, NodeParams, Pub, param
from passive_haptics.messages import JointState


class SignalSource(Node):
    description = "Publishes a sinusoidal JointState at rate_hz."
    in_process = False  # the wall clock
    publishes = {"joint_state": Pub(JointState, "sinusoidal joint angles and velocities")}

    class Params(NodeParams):
        rate_hz: float = param(100.0, unit="Hz", doc="publication rate", minimum=0.1, maximum=20000.0)
        joints: int = param(2, doc="number of joints", minimum=1, maximum=16)
        amplitude_rad: float = param(0.5, unit="rad", doc="amplitude a")
        frequency_hz: float = param(0.5, unit="Hz", doc="frequency f")
        exit_after_s: float = param(0.0, unit="s", doc="exit on its own after this time (0: never)", minimum=0.0)
        exit_code: int = param(0, doc="exit code when exit_after_s ends the node")

    params: Params

    def on_start(self) -> None:
        self.t0 = time.monotonic()
        self.add_timer(1.0 / self.params.rate_hz, self.tick, precise=self.params.rate_hz > 200)

    def tick(self) -> None:
        p = self.params
        t = time.monotonic() - self.t0
        if p.exit_after_s and t >= p.exit_after_s:
            self.exit_code = p.exit_code
            self.request_stop()
            return
        w = 2 * math.pi * p.frequency_hz
        phases = [w * t + i * math.pi / 2 for i in range(p.joints)]
        self.publish("joint_state", JointState.make(
            q_rad=[p.amplitude_rad * math.sin(ph) for ph in phases],
            qdot_rad_s=[p.amplitude_rad * w * math.cos(ph) for ph in phases],
            tau_h_N_m=[0.0] * p.joints,
            valid=[True] * p.joints,
        ))


NODE = SignalSource
