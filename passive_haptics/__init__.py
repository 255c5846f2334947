"""passive-haptics: control and analysis stack for planar haptic devices with electric brakes.

Equation, figure and section numbers in docstrings are those of the paper
"Performance analysis of a 2-link haptic device with electric brakes"; see
``passive_haptics.mechanism`` for the reference.

- ``passive_haptics.mechanism``: pure-numpy mechanism math (kinematics, FME,
  passive constraint, reference forces, guidance). No I/O, no graph imports.
- ``passive_haptics.graph``: the node-graph runtime (bus, node base, launcher, logs).
- ``passive_haptics.messages``: message definitions (from the top-level ``messages/``).
- ``passive_haptics.nodes``: one module per process (from the top-level ``nodes/``).
"""

__version__ = "0.1.0"
