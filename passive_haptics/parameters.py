"""Parameter groups several nodes declare, and what is built from them.

A node module imports the library, never another node: what two nodes share
lives here. ``DesignParams`` (the mechanism every node of a launch serves:
``design`` and ``cvt_ratio``, see ``passive_haptics.device.designs``) with
:func:`resolve_design`, ``MechanismParams`` (the planner's and the wall's arm),
``CanBusParams`` (every CAN node's bus; the launch file sets them globally),
``SimDeviceParams`` (the simulated device, which the CAN device emulator
plays too) with :func:`build_device`, :func:`truth_message` and
:class:`ExperimentEvents`. The graph's clock and rate are no parameters: every
node has them from the launcher (``Node.clock``, ``passive_haptics.graph.clock``).
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

from passive_haptics.device import DeviceConfigError, DeviceParams, ScriptedOperator, SimDevice
from passive_haptics.device.cvt import CvtActuator, parse_schedule
from passive_haptics.device.designs import DESIGNS, Design, DesignError, design
from passive_haptics.graph.node import NodeParams, ParameterError, param
from passive_haptics.mechanism import MechanismError, validate_links
from passive_haptics.messages import DeviceTruth, Event


CVT_MODES = ("fixed", "schedule", "planner", "topic")


class DesignParams(NodeParams):
    design: str = param("2link", doc="the mechanism (passive_haptics.device.designs): 2link, 3link (redundant, six "
                        "reference forces) or cvt (tendon-coupled, Eq. 10); it sets the links, brakes, transmission and pose",
                        choices=tuple(DESIGNS))
    cvt_ratio: float = param(1.0, doc="pulley ratio k of Eq. 10 (design cvt only; any other design takes 1); with a "
                             "CVT the ratio at the start")
    cvt_mode: str = param("fixed", doc="design cvt: who sets k during the run: fixed (nobody), schedule (the device "
                          "follows cvt_schedule), planner (the planner turns a reference force toward the desired "
                          "force), topic (anyone publishing on cvt_ratio, e.g. phd topic pub)", choices=CVT_MODES)
    cvt_schedule: str = param("", doc="cvt_mode schedule: set-points 'T:K,T:K' (from simulated time T s on, ratio K)")
    cvt_ratio_range: list[float] = param([], doc="[min, max] of k the CVT's actuator reaches ([]: the design's, 0.5-4)")
    cvt_rate_limit_per_s: float = param(0.0, unit="1/s", doc="the CVT actuator's largest |dk/dt| (0: the design's, 4)",
                                        minimum=0.0)
    brakes: str = param("", doc="design fivebar: the braked joints 'I,J,...' (0 left base, 1 right base, 2 left elbow, "
                        "3 right elbow, 4 endpoint; both base joints among them); '': the design's, 0,1,2,3")
    # every node of a graph serves one arm: a launch where two nodes resolve any of these differently is refused
    graph_wide: ClassVar[tuple] = ("design", "cvt_ratio", "cvt_mode", "cvt_schedule", "cvt_ratio_range",
                                   "cvt_rate_limit_per_s", "brakes")


def resolve_design(p) -> Design:
    """The design of node parameters ``p`` (``design``, ``cvt_ratio`` and, if it has one, ``link_lengths_m``).

    ``link_lengths_m`` [] takes the design's; given, it must have one length per brake of the design
    and replaces its lengths. ParameterError naming the parameter that disagrees.
    """
    try:
        d = design(p.design, p.cvt_ratio, p.cvt_ratio_range, p.cvt_rate_limit_per_s, p.brakes)
        schedule = parse_schedule(p.cvt_schedule)
    except DesignError as exc:
        raise ParameterError(exc.key, exc.reason) from None
    if p.cvt_mode != "fixed" and d.cvt_ratio is None:
        raise ParameterError("cvt_mode", f"the {d.name} design has no CVT: cvt_mode {p.cvt_mode!r} is for design = \"cvt\"")
    if p.cvt_mode != "fixed" and not d.cvt_ratio_range[0] <= d.cvt_ratio <= d.cvt_ratio_range[1]:
        raise ParameterError("cvt_ratio", f"cvt_mode {p.cvt_mode!r} turns k within the CVT's range "
                                          f"{list(d.cvt_ratio_range)}: start it there, got {d.cvt_ratio:g}")
    if bool(schedule) != (p.cvt_mode == "schedule"):
        raise ParameterError("cvt_schedule", "cvt_mode schedule takes its set-points from cvt_schedule ('T:K,T:K'), "
                                             "and only it" if schedule else "cvt_mode schedule needs set-points 'T:K,T:K'")
    links = list(getattr(p, "link_lengths_m", []) or [])
    if not links:
        return d
    if d.mechanism == "fivebar" and len(links) != 4:
        raise ParameterError("link_lengths_m", f"the five-bar has 4 links (left, right proximal; left, right distal), "
                                               f"link_lengths_m gives {len(links)}")
    if d.mechanism != "fivebar" and len(links) != d.brakes:
        raise ParameterError("link_lengths_m", f"design {d.name!r} has {d.brakes} links (one brake each), "
                                               f"link_lengths_m gives {len(links)}: set design, or leave "
                                               f"link_lengths_m out to take the design's")
    try:
        validate_links(links)
    except MechanismError as exc:
        raise ParameterError("link_lengths_m", exc.reason) from None
    return dataclasses.replace(d, link_lengths_m=tuple(float(x) for x in links))


def require_fixed_cvt(p) -> None:
    """The CAN path has no CVT: its frames (the DBC) carry no ratio, so k cannot change during a run there."""
    if p.cvt_mode != "fixed":
        raise ParameterError("cvt_mode", f"device=can runs the tendon arm at a fixed ratio (the CAN frames carry "
                                         f"no CVT ratio): cvt_mode {p.cvt_mode!r} needs device=sim")


def brake_count(p) -> int:
    """The design's number of brakes (= encoders), checked against a node's ``joints`` (0: the design's)."""
    n = resolve_design(p).brakes
    if p.joints and p.joints != n:
        raise ParameterError("joints", f"design {p.design!r} has {n} brakes and encoders, joints = {p.joints} "
                                       f"(leave joints out to take the design's)")
    return n


class MechanismParams(DesignParams):
    link_lengths_m: list[float] = param([], unit="m", doc="link lengths l1, l2, ... ([]: the design's)")


def check_mechanism(p) -> None:
    """The design and ``link_lengths_m`` describe one arm (ParameterError naming the one that does not)."""
    resolve_design(p)


class CanBusParams(NodeParams):
    can_interface: str = param("remote", doc="python-can interface: socketcan, remote (python-can-remote), virtual, pcan, ...")
    can_channel: str = param("ws://127.0.0.1:54701/", doc="python-can channel: can0, or ws://127.0.0.1:PORT/ for remote")
    can_bitrate: int = param(1_000_000, unit="bit/s", doc="bus bitrate", minimum=10_000)
    dbc_file: str = param("", doc="DBC of the boards ('' = the packaged passive_haptics/can/device.dbc); a relative path "
                          "is relative to the launch file that sets it", path=True)
    can_connect_timeout_s: float = param(10.0, unit="s", doc="keep trying to open the bus this long (a server may still be starting)", minimum=0.0)


class SimDeviceParams(DesignParams):
    link_lengths_m: list[float] = param([], unit="m", doc="link lengths ([]: the design's)")
    sim_duration_s: float = param(0.0, unit="s", doc="stop at this simulated time (0: run until stopped)", minimum=0.0)
    seed: int = param(0, doc="seed of the sensor noise")
    driver_timeout_s: float = param(0.02, unit="s", doc="the brake drivers zero their current when no command "
                                    "came for this long (simulated time): a dead brake node cannot leave the brakes on",
                                    minimum=0.001)
    device: dict = param({}, doc="DeviceParams fields (masses, brakes, sensors, q0_rad...); see passive_haptics.device.params")
    operator: dict = param({}, doc="scripted hand: waypoints [{t_s, x_m, y_m, label}], stiffness_N_m, damping_N_s_m, force_limit_N")

    def device_facts(self) -> dict:
        """What this node says of the device that another must say alike (the launch checks it):
        name -> (value, parameter). The drivers' saturation, per brake: the brake node's max_current_A."""
        return {"drive_max_current_A": (device_params(self).max_current_A, "device.max_current_A")}


def device_params(p) -> DeviceParams:
    """The DeviceParams of the node parameters: the design's, ``device`` over them."""
    d = resolve_design(p)
    for key in ("transmission", "mechanism", "base_m", "brakes"):
        if key in p.device:
            raise DeviceConfigError(key, f"the {key} is the design's (design, cvt_ratio, brakes), not a device field")
    # the design gives the masses, the transmission and the initial pose; 'device' may override the first and last
    table = {"link_masses_kg": d.link_masses_kg, "q0_rad": d.q0_rad, **p.device, **d.device_fields()}
    params = DeviceParams(link_lengths_m=d.link_lengths_m, seed=p.seed, **table)
    return params


def build_device(p) -> SimDevice:
    """The SimDevice of the node parameters (DeviceConfigError naming the key on a mistake)."""
    params = device_params(p)
    operator = ScriptedOperator.from_config(p.operator, "operator.") if p.operator else None
    if params.mechanism == "fivebar":  # the design picks the physics: the closed chain (device.fivebar)
        from passive_haptics.device.fivebar import FiveBarSimDevice

        return FiveBarSimDevice(params, operator)
    return SimDevice(params, operator)


def build_cvt(p) -> CvtActuator | None:
    """The CVT actuator of the node parameters' design (None: a design without a CVT), at its initial k."""
    d = resolve_design(p)
    return None if d.cvt_ratio is None else CvtActuator(d.cvt_ratio, d.cvt_ratio_range, d.cvt_rate_limit_per_s)


def check_sim_device(p) -> None:
    """The simulated device of ``SIM_DEVICE_PARAMS`` can be built (ParameterError naming the parameter)."""
    resolve_design(p)
    try:
        build_device(p)
    except DeviceConfigError as exc:
        own = {k: k for k in ("operator", "link_lengths_m", "seed")}  # the rest are fields of 'device'
        raise ParameterError.of(exc, own, default="device") from None
    except TypeError as exc:  # an unknown DeviceParams field
        raise ParameterError("device", str(exc)) from None


def truth_message(s, cvt_ratio: float = 0.0) -> dict:
    """A DeviceTruth from a ``DeviceState`` (``cvt_ratio``: the k it moved with, 0 without a CVT)."""
    return DeviceTruth.make(cvt_ratio=cvt_ratio,
        sim_time_s=s.t_s, q_rad=list(s.q_rad), qdot_rad_s=list(s.qdot_rad_s), brake_torque_N_m=list(s.brake_torque_N_m),
        brake_capacity_N_m=list(s.brake_capacity_N_m), tau_h_N_m=list(s.tau_h_N_m), endpoint_m=list(s.endpoint_m),
        hand_force_N=list(s.hand_force_N), hand_target_m=list(s.hand_target_m))


class ExperimentEvents:
    """The ``events`` a simulated device publishes: start, the hand script's phases, stop.

    ``node``: the device node (its ``publish``, ``clock``, ``seed`` and ``sim_duration_s`` parameters).
    """

    def __init__(self, node, sim: SimDevice, detail: str):
        self.node, self.sim, self.phase = node, sim, None
        node.publish("events", Event.make(name="experiment_start", detail=detail,
                                          values={"rate_hz": node.clock.rate_hz, "seed": float(node.params.seed)}))

    def sample(self, t_s: float) -> None:
        if self.sim.operator is None:
            return
        phase = self.sim.operator.phase(t_s)
        if phase != self.phase and phase:
            self.node.publish("events", Event.make(name="phase", detail=phase, values={"sim_time_s": t_s}))
        self.phase = phase

    def stop(self) -> bool:
        """True (and the stop event published) once sim_duration_s is reached."""
        end = self.node.params.sim_duration_s
        if end and self.sim.t_s >= end - 1e-12:
            self.node.publish("events", Event.make(name="experiment_stop", detail="sim_duration_s reached",
                                                   values={"sim_time_s": self.sim.t_s}))
            return True
        return False


CONTACT_NODES = ("planner", "wall")


class ContactParams(NodeParams):
    """Where the contact of each sample with the scene is computed (the wall node and the planner agree on it)."""

    contact_node: str = param("planner", doc="'planner': the planner renders contact against the wall node's scene "
                              "(device → planner → brake, two hops); 'wall': the wall node computes it per joint_state "
                              "and sends wall_contact to the planner (three hops, the earlier loop)", choices=CONTACT_NODES)
