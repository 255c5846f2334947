"""A node for the container tests: keeps every joint_state it is handed (the map itself), and publishes what a
test gives it (a device's states, a planner's commands)."""

from passive_haptics.graph.node import Node, Pub, Sub
from passive_haptics.messages import BrakeCommand, JointState


class Probe(Node):
    description = "keeps what it receives, publishes what it is given (tests)"
    publishes = {"state": Pub(JointState, "states a test publishes"), "command": Pub(BrakeCommand, "commands a test publishes")}
    subscribes = {"joint_state": Sub(JointState, "what it keeps", latest=False, optional=True)}

    def setup(self) -> None:
        self.got: list[dict] = []

    def on_joint_state(self, msg: dict) -> None:
        self.got.append(msg)


NODE = Probe
