"""passive-haptics: control and analysis stack for planar haptic devices with electric brakes.

- ``passive_haptics.mechanism``: pure-numpy mechanism math (kinematics, FME,
  passive constraint, reference forces, guidance). No I/O, no graph imports.
- ``passive_haptics.graph``: the node-graph runtime (bus, node base, launcher, logs).
- ``passive_haptics.messages``: message definitions (from the top-level ``messages/``).
- ``passive_haptics.nodes``: one module per process (from the top-level ``nodes/``).
"""

__version__ = "0.1.0"
