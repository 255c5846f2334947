"""The message types of the graph. One definition each: fields, units, shapes.

``docs/messages.md`` is generated from these definitions (``phd msg doc``) and a
test keeps the two in agreement. Units are SI and appear in every field name:
``_m``, ``_rad``, ``_rad_s`` (rad/s), ``_N``, ``_N_m`` (N·m), ``_A``, ``_s``, ``_ns``.
Per-joint arrays have the message's length ``joints`` (brake coordinates: for a
directly driven arm the joint angles θ, for a coupled arm the brake angles β).
"""

from __future__ import annotations

from .schema import Field, MessageError, MessageType, register

from passive_haptics.mechanism.modes import MODE_NAMES, BrakeMode  # noqa: F401 - re-exported

# Brake mode codes in BrakeCommand.mode (the passive constraint's cases, Eqs. 3-4), as plain ints:
# the names nodes use; BrakeMode is the definition.
MODE_FREE = BrakeMode.FREE.value
MODE_SLIP = BrakeMode.SLIP.value
MODE_STICK = BrakeMode.STICK.value
MODE_RELEASED = BrakeMode.RELEASED.value

JointState = register(MessageType(
    "JointState", 1,
    "Joint angles, velocities and human torques of the device, one sample.",
    (
        Field("q_rad", "float[]", "rad", "brake-coordinate angles", length="joints"),
        Field("qdot_rad_s", "float[]", "rad/s", "brake-coordinate velocities", length="joints"),
        Field("tau_h_N_m", "float[]", "N·m", "human torque at each joint, from the torque sensors", length="joints"),
        Field("valid", "bool[]", "", "per joint: false when its sensor data is missing, stale or inconsistent", length="joints"),
        Field("cvt_ratio", "float", "", "pulley ratio k of Eq. 10 the sample's brake coordinates are in and the device "
              "moved with over the step (the tendon arm with a CVT); 0: no CVT, or a sensing path that does not know "
              "it (the design's cvt_ratio)", default=0.0),
    ),
))

WallContact = register(MessageType(
    "WallContact", 1,
    "Contact of the endpoint with the virtual environment, and the wall's desired force (Eq. 1).",
    (
        Field("endpoint_m", "float[]", "m", "endpoint position [x, y]", length=2),
        Field("in_contact", "bool", "", "true while the endpoint penetrates a wall"),
        Field("wall_id", "str", "", "id of the wall in contact, '' when none"),
        Field("penetration_m", "float", "m", "penetration depth Δx ≥ 0"),
        Field("normal", "float[]", "", "outward unit normal n_s of the wall in contact [nx, ny]", length=2),
        Field("closest_point_m", "float[]", "m", "closest point on the wall surface [x, y]", length=2),
        Field("force_desired_N", "float[]", "N", "desired endpoint force F_Cd = k Δx n_s (+ damping) [fx, fy]", length=2),
    ),
))

Scene = register(MessageType(
    "Scene", 2,
    "The virtual environment as the wall node has it now: published when it changes, while a wall moves every "
    "update_period_s, and as a heartbeat. Who renders contact at the servo rate reads it (the planner). One entry "
    "per wall in each per-wall array (length walls), in the scene's order; the walls' points in one list "
    "(environment.scene_fields / scene_of_fields).",
    (
        Field("scene_version", "int", "", "counts the scene's changes: the same version, the same walls"),
        Field("wall_id", "str[]", "", "each wall's id", length="walls"),
        Field("wall_type", "str[]", "", "each wall's type: half_plane, segment, polyline, polygon, circle", length="walls"),
        Field("stiffness_N_m", "float[]", "N/m", "each wall's stiffness k (Eq. 1)", length="walls"),
        Field("damping_N_s_m", "float[]", "N·s/m", "each wall's damping b (only against motion into it)", length="walls"),
        Field("max_depth_m", "float[]", "m", "each wall's deepest penetration still in contact (0: unlimited)",
              length="walls"),
        Field("point_count", "int[]", "", "how many of points_m are each wall's (half_plane and circle: 1)",
              length="walls"),
        Field("points_m", "float[][2]", "m", "the walls' points in order: a half-plane's point, a circle's centre, "
              "the points of a segment, polyline or polygon [[x, y], ...]"),
        Field("normal", "float[][2]", "", "a half-plane's outward normal as given (not normalised); [0, 0] for "
              "the others", length="walls"),
        Field("normal_side", "str[]", "", "a segment's or polyline's outward side, left or right of first → last "
              "point; '' for the others", length="walls"),
        Field("radius_m", "float[]", "m", "a circle's radius; 0 for the others", length="walls"),
        Field("inside", "bool[]", "", "a circle's solid lies outside it (an enclosure); false for the others",
              length="walls"),
        Field("t_s", "float", "s", "scene time of this scene: since the wall node's start"),
        Field("moving", "bool", "", "true while a wall moves: the next scene follows within update_period_s"),
        Field("update_period_s", "float", "s", "the republishing period while a wall moves (the scene's age is at most "
              "this plus one hop)"),
        Field("heartbeat_period_s", "float", "s", "the republishing period while nothing moves (0: not declared); a "
              "renderer judges a scene stale past a few of the periods it declares", default=0.0),
    ),
))


def _scene_v1_to_v2(msg: dict) -> dict:
    """Scene version 1 carried the scene table as JSON text (``scene_json``); version 2 its walls as fields."""
    import json

    from passive_haptics.environment.scene import scene_fields  # the geometry's own conversion, only when needed

    try:
        table = json.loads(msg.pop("scene_json"))
        msg.update(scene_fields(table))
    except (KeyError, TypeError, ValueError) as exc:
        raise MessageError("scene_json", f"a version 1 scene that is not a scene table ({exc})", "Scene") from None
    msg["version"] = 2
    return msg


Scene.upgrades[1] = _scene_v1_to_v2

BrakeCommand = register(MessageType(
    "BrakeCommand", 1,
    "Brake torques chosen by the passive-force planner.",
    (
        Field("torque_N_m", "float[]", "N·m", "signed brake torque τ_C per brake; never the sign of the velocity", length="joints"),
        Field("mode", "int[]", "", "per brake: " + ", ".join(f"{m.value} {m.label}" for m in BrakeMode), length="joints"),
        Field("displayable", "bool", "", "F_Cd lies in the passive cone of the current velocity"),
        Field("release_reason", "str", "", "why all brakes are released ('' when not)", default=""),
    ),
))

BrakeDrive = register(MessageType(
    "BrakeDrive", 1,
    "Per-brake current set-points sent to the (simulated) brake drivers.",
    (
        Field("current_A", "float[]", "A", "commanded brake current ≥ 0", length="joints"),
        Field("enable", "bool[]", "", "driver enable per brake", length="joints"),
    ),
))

BrakeStatus = register(MessageType(
    "BrakeStatus", 1,
    "Brake actuation state: currents, faults and the watchdog.",
    (
        Field("current_A", "float[]", "A", "current per brake (measured on CAN, commanded in simulation)", length="joints"),
        Field("fault", "int[]", "", "fault bits per brake (0: none)", length="joints"),
        Field("watchdog", "str", "", "'ok' or the release reason: 'command_timeout', 'stale_state', 'future_stamp', 'driver_lost' (CAN: a driver's status frames stopped), 'brake_fault' (a driver's fault or a current nothing commanded), 'active_power'"),
        Field("released", "bool", "", "all brakes released by the watchdog"),
        Field("command_age_s", "float", "s", "age of the newest brake command"),
    ),
))

BrakeMeasurement = register(MessageType(
    "BrakeMeasurement", 1,
    "What the brake drivers measure: coil current and fault bits per brake (the simulated device's drivers; "
    "on CAN the BRAKE_STATUS frames carry the same).",
    (
        Field("current_A", "float[]", "A", "measured coil current per brake", length="joints"),
        Field("fault", "int[]", "", "fault bits per brake, as BRAKE_STATUS.fault (0: none)", length="joints"),
    ),
))

PlannerDiagnostics = register(MessageType(
    "PlannerDiagnostics", 1,
    "What the planner saw and decided, for plots and analysis (published at a reduced rate).",
    (
        Field("reference_labels", "str[]", "", "labels of the reference forces"),
        Field("reference_forces_N", "float[][2]", "N", "reference forces (‖τ‖ = 1 N·m) [[fx, fy], ...]"),
        Field("cone_edges_N", "float[][2]", "N", "forces bounding the passive cone of the current velocity"),
        Field("force_desired_N", "float[]", "N", "desired force F_Cd", length=2),
        Field("force_displayed_N", "float[]", "N", "force the chosen brake torques display", length=2),
        Field("angle_error_rad", "float", "rad", "angle between desired and displayed force"),
        Field("displayable", "bool", "", "F_Cd lies in the passive cone"),
        Field("guidance_possible", "bool", "", "Fig. 9 verdict: the wall can be followed without locking"),
        Field("cvt_ratio", "float", "", "pulley ratio k of Eq. 10 the reference forces were computed with (the state's); "
              "0: no CVT", default=0.0),
    ),
))

DeviceTruth = register(MessageType(
    "DeviceTruth", 1,
    "The simulated device's true state (no sensor error), for analysis and tests; published by sim_device only.",
    (
        Field("sim_time_s", "float", "s", "simulation time"),
        Field("q_rad", "float[]", "rad", "true brake-coordinate angles", length="joints"),
        Field("qdot_rad_s", "float[]", "rad/s", "true brake-coordinate velocities", length="joints"),
        Field("brake_torque_N_m", "float[]", "N·m", "brake torque applied over the last step (τ_B·θ̇ ≤ 0)", length="joints"),
        Field("brake_capacity_N_m", "float[]", "N·m", "friction capacity of each brake (after the current lag)", length="joints"),
        Field("tau_h_N_m", "float[]", "N·m", "true human joint torque", length="joints"),
        Field("endpoint_m", "float[]", "m", "endpoint position [x, y]", length=2),
        Field("hand_force_N", "float[]", "N", "force of the scripted hand on the endpoint [fx, fy]", length=2),
        Field("hand_target_m", "float[]", "m", "where the scripted hand pulls the endpoint to [x, y]", length=2),
        Field("cvt_ratio", "float", "", "pulley ratio k of Eq. 10 applied over the last step (q_rad and qdot_rad_s are in "
              "its brake coordinates); 0: no CVT", default=0.0),
    ),
))

CvtRatio = register(MessageType(
    "CvtRatio", 1,
    "A set-point of the CVT's pulley ratio k (Eq. 10, θ2 = kθ3 − kθ1), on 'cvt_ratio': the planner's (cvt_mode planner, "
    "one per state, source stamp = that state's stamp), the device's scripted schedule (cvt_mode schedule) or anyone's "
    "(cvt_mode topic, e.g. phd topic pub). The device clips it to the actuator's range and moves toward it at the "
    "actuator's rate limit; joint_state.cvt_ratio reports the ratio in use.",
    (
        Field("cvt_ratio", "float", "", "commanded pulley ratio k (dimensionless, > 0)"),
    ),
))

NodeStatus = register(MessageType(
    "NodeStatus", 1,
    "Heartbeat of a node, published on 'node_status' by every node.",
    (
        Field("node", "str", "", "full node name (namespace/name)"),
        Field("state", "str", "", "'starting', 'ready', 'running' or 'stopping'"),
        Field("pid", "int", "", "process id"),
        Field("uptime_s", "float", "s", "time since the node started"),
        Field("counters", "map[str,int]", "", "received, published, dropped, decode_errors, and node-specific counters"),
        Field("rates_hz", "map[str,float]", "Hz", "publication rate per topic over the last status period"),
        Field("info", "str", "", "free text: the latest warning or state detail", default=""),
    ),
))

Event = register(MessageType(
    "Event", 1,
    "A marker in the run: experiment start and stop, phase changes, faults.",
    (
        Field("name", "str", "", "event name, e.g. 'experiment_start'"),
        Field("detail", "str", "", "free text", default=""),
        Field("values", "map[str,float]", "", "numbers that go with the event (SI units, unit in the key)", default=dict),
    ),
))
