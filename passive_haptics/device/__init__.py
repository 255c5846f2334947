"""Device models shared by the simulated device and the CAN device emulator: arm dynamics, brakes, sensors, operator.

- ``params``: ``DeviceParams``, every constant of the simulated arm with defaults and units.
- ``dynamics``: M(q), h(q, q̇) (Eq. 2 generalised) and the implicit Coulomb brake step (Eqs. 3-4 as physics).
- ``sensors``: ``Encoder``, ``VelocityEstimator`` (finite difference + first-order low-pass), ``TorqueSensor``.
- ``operator``: ``ScriptedOperator``, the spring-damper hand following timed waypoints.
- ``sim``: ``SimDevice``, what the ``sim_device`` node steps at 1 kHz.
- ``brakes``: ``BrakeCalibration`` (torque to driver current, limits) and the brake ``Watchdog`` (on a clock passed in).
Pure computation: no I/O, no graph imports.
"""

from .config import ConfigError, DeviceConfigError
from .dynamics import ArmDynamics, brake_step, brake_step_2
from .operator import ScriptedOperator, Waypoint, parse_waypoints
from .params import DeviceParams
from .sensors import Encoder, TorqueSensor, VelocityEstimator
from .sim import DeviceState, Measurement, SimDevice

__all__ = [name for name in dir() if not name.startswith("_")]
