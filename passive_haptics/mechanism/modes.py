"""The brake modes of the passive constraint (Eqs. 3-4), defined once.

The mechanism library returns them per joint, ``BrakeCommand.mode`` carries
them (the same ints on the wire), the report counts and plots them. The
mechanism imports nothing of the graph, so the messages can import this.
"""

from __future__ import annotations

from enum import IntEnum


class BrakeMode(IntEnum):
    """What one brake does this tick."""

    FREE = 0  # nothing to render on this joint (τ_Cd = 0): brake off
    SLIP = 1  # joint moving (or breaking away), brake applies τ_Cd against the motion (Eq. 3)
    STICK = 2  # joint at rest, brake holds against the user's push, τ_C = −τ_H (Eq. 4)
    RELEASED = 3  # brake released: τ_Cd would push along the motion (Eq. 3), the user pulls back (Eq. 4),
    # or released on purpose (pullback guard, invalid or stale data)

    @property
    def label(self) -> str:
        """The mode's name in reports and docs: ``free``, ``slip``, ``stick``, ``released``."""
        return self.name.lower()


# code -> label, the plain-int view for tables and plots
MODE_NAMES = {m.value: m.label for m in BrakeMode}
