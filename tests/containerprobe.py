"""A node for the container tests: keeps every joint_state it is handed, the map itself."""

from passive_haptics.graph.node import Node, Sub
from passive_haptics.messages import JointState


class Probe(Node):
    description = "keeps what it receives (tests)"
    subscribes = {"joint_state": Sub(JointState, "what it keeps", latest=False)}

    def setup(self) -> None:
        self.got: list[dict] = []

    def on_joint_state(self, msg: dict) -> None:
        self.got.append(msg)


NODE = Probe
