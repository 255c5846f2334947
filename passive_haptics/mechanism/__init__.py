"""Mechanism math for planar brake-based haptic devices (pure numpy, no I/O).

Reference. The mechanism math follows the paper "Performance analysis of a
2-link haptic device with electric brakes": a 2-link passive haptic device
with electric brakes, its passive constraint (Section 2), the force
manipulability ellipsoid (FME, Section 3) and its passive form with the
reference forces (Section 4), path guidance along a virtual wall (Section 5)
and design issues (Section 6). The title is the one the project's design
card gives; the text of the paper the project works from begins at its
abstract and states no authors, venue or year, so none are given here.
Equation, figure and section numbers in the docstrings ("Eq. 8", "Fig. 7(a)",
"Section 5") are that paper's, as restated in the project's notes on it;
``docs/analysis.md`` (Reference) lists which function implements which.
The docstring examples use the paper's own worked example, θ = (45°, 90°),
l1 = l2 = 1 m, moving in region 2 (θ̇1 < 0, θ̇2 > 0), and are run as doctests
by ``tests/test_docstring_examples.py``.

Angles in rad, lengths in m, forces in N, torques in N·m, time in s.
Every function is vectorised over leading axes: configurations (..., n),
Jacobians (..., 2, n) w.r.t. the brake coordinates.

- ``kinematics``: forward kinematics, Jacobians, transmissions (CVT, Eq. 10).
- ``fme``: the force manipulability ellipsoid (Eq. 6), isotropy, manipulability.
- ``passive``: the passive constraint (Eqs. 3-4), reference forces, the
  passive FME of a velocity sign pattern, displayability (Eq. 8), force approximation.
- ``planner``: one planner tick, ``plan_brake_torques`` (Eqs. 3-5, 8).
- ``guidance``: SDOF lines, Eq. 9, the Fig. 9 verdict, the quasi-static wall simulation (Fig. 7).
- ``workspace``: design indices over the workspace (Section 6).
- ``description``: the mechanism description (J, K) any of the above takes besides a bare serial J.
- ``fivebar``: the planar five-bar with brakes on any of its joints (Section 5's parallel mechanism).
- ``cvt``: adjustable reference forces, the CVT ratio that turns the pulley brake's toward a force (Eq. 10, Fig. 11).
- ``kernels``: the per-tick formulas of one configuration in plain floats, one module per mechanism
  (``serial``, ``two_link``, ``sdof``, ``two_brakes``, ``fivebar``, ``coulomb``), agreeing with the numpy functions within ``kernels.BOUND``.

Input checks. The entry points that take a mechanism — ``forward_kinematics``,
``joint_positions``, ``jacobian``, ``brake_coordinates``, ``cvt_transmission``,
``simulate_guidance``, ``workspace_grid``, ``inverse_kinematics_2link`` —
validate it and raise ``MechanismError`` naming the argument (a link ≤ 0, NaN
or inf, the wrong number of angles, a transmission of the wrong shape or a
singular one). Everything downstream of a Jacobian (``fme``, ``passive``,
``planner``, ``guidance_verdict``, the workspace indices) takes J from
``jacobian`` and assumes it is valid, and so do the per-tick helpers of the
1 kHz loops, which must not pay for checks on every call:
``endpoint_and_jacobian``, ``joint_jacobian``, ``joint_angles``,
``sdof_acceleration`` and ``plan_brake_torques``. Their callers validate once,
at start-up, with ``validate_links``, ``validate_angles`` and
``validate_transmission``.
"""

from .errors import MechanismError, SingularConfigurationError
from . import fivebar
from .description import BrakeKinematics
from .cvt import cvt_ratio_toward, line_angle, pulley_reference_line
from .fme import FME, fme, fme_axes, force_metric, isotropy, manipulability
from .guidance import (GuidanceRun, GuidanceVerdict, SDOFLines, guidance_verdict, sdof_coefficients,
                       sdof_tangents, simulate_guidance)
from .kernels.serial import endpoint_and_jacobian, joint_points, theta_of
from .kinematics import (brake_coordinates, cvt_transmission, forward_kinematics, jacobian, joint_angles, joint_jacobian,
                         joint_positions, require_regular, sdof_acceleration, validate_angles, validate_links,
                         validate_transmission)
from .passive import (FREE, MODE_NAMES, RELEASED, SLIP, STICK, STRATEGIES, Approximation, PassiveCone,
                      PassiveConstraint, ReferenceForces, approximate_force, is_displayable, passive_constraint,
                      passive_cone, reference_forces, reference_labels, velocity_pattern)
from .modes import BrakeMode
from .planner import BrakePlan, plan_brake_torques, plan_brake_torques_batch
from .workspace import (INDEXES, displayable_directions, displayable_fraction, inverse_kinematics_2link, realisable_velocities,
                        velocity_patterns, workspace_grid, worst_angle)

__all__ = [name for name in dir() if not name.startswith("_")]
