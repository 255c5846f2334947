"""The node base without processes: parameters, timers on absolute deadlines, latest-value dispatch."""

import dataclasses

import pytest

from passive_haptics.graph.bus import topic_frame
from passive_haptics.graph.node import Node, NodeConfig, NodeParams, Param, ParameterError, Pub, Sub, Timer, param
from passive_haptics.messages import JointState, encode

from nodeharness import TEST_ENDPOINT, NodeHarness


class Probe(Node):
    publishes = {"out": Pub(JointState)}
    subscribes = {"state": Sub(JointState), "events": Sub(JointState, latest=False)}
    parameters = {"gain": Param(float, 1.0, unit="N/m", minimum=0.0), "names": Param(list, [], item_kind=str),
                  "mode": Param(str, "a", choices=("a", "b")), "vec": Param(list, [0.0, 0.0], length=2)}

    def setup(self):
        self.seen = []

    def on_state(self, msg):
        self.seen.append(("state", msg["seq"]))

    def on_events(self, msg):
        self.seen.append(("events", msg["seq"]))


def test_params_defaults_and_coercion():
    p = Probe.validate_params({"gain": 2})
    assert p["gain"] == 2.0 and isinstance(p["gain"], float) and p["mode"] == "a"


@pytest.mark.parametrize("values,fragment", [
    ({"gian": 1.0}, "parameter 'gian': not a parameter of this node"),
    ({"gain": "x"}, "parameter 'gain': expected a number"),
    ({"gain": -1.0}, "≥ 0.0"),
    ({"gain": float("nan")}, "expected a number"),
    ({"mode": "c"}, "one of 'a', 'b'"),
    ({"vec": [1.0]}, "of length 2"),
    ({"names": [1]}, "parameter 'names'"),
    ({"gain": True}, "expected a number"),
])
def test_params_rejected(values, fragment):
    with pytest.raises(ParameterError, match=fragment):
        Probe.validate_params(values)


class TypedProbe(Node):
    """Probe's parameters, declared as a dataclass."""

    class Params(NodeParams):
        gain: float = param(1.0, unit="N/m", minimum=0.0)
        names: list[str] = param([])
        mode: str = param("a", choices=("a", "b"))
        vec: list[float] = param([0.0, 0.0], length=2)

    params: Params


def test_typed_params_declare_the_same_table():
    assert list(TypedProbe.parameters) == ["gain", "names", "mode", "vec"]
    assert TypedProbe.parameters == Probe.parameters  # kinds, defaults, units and checks from the fields
    assert TypedProbe.parameters["names"].item_kind is str and TypedProbe.parameters["vec"].item_kind is float


@pytest.mark.parametrize("cls", [TypedProbe, Probe])
def test_params_of_is_a_frozen_typed_instance(cls):
    """Either form of declaration: self.params is a frozen dataclass of the node's Params class; graph.json
    gets the same values as a table, in declaration order."""
    p = cls.params_of({"gain": 2, "names": ["x"]})
    assert isinstance(p, cls.Params) and isinstance(p, NodeParams) and dataclasses.is_dataclass(p)
    assert p.gain == 2.0 and type(p.gain) is float and p.names == ["x"] and p.vec == [0.0, 0.0]
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.gain = 3.0
    assert cls.validate_params({"gain": 2, "names": ["x"]}) == {"gain": 2.0, "names": ["x"], "mode": "a", "vec": [0.0, 0.0]}
    assert list(cls.validate_params({})) == ["gain", "names", "mode", "vec"]
    assert cls.Params().names == [] and cls.Params().names is not cls.Params().names  # no shared mutable default


@pytest.mark.parametrize("values,fragment", [
    ({"gian": 1.0}, "parameter 'gian': not a parameter of this node (declared: gain, mode, names, vec)"),
    ({"gain": -1.0}, "parameter 'gain': expected a number ≥ 0.0 [N/m], got -1.0"),
    ({"names": [1]}, "parameter 'names': expected a list of strings, got [1]"),
    ({"vec": [1.0]}, "parameter 'vec': expected a list of numbers of length 2, got [1.0]"),
])
def test_typed_params_rejected_as_before(values, fragment):
    for cls in (TypedProbe, Probe):
        with pytest.raises(ParameterError) as info:
            cls.params_of(values)
        assert str(info.value) == fragment and info.value.key == fragment.split("'")[1]


def test_check_params_gets_the_typed_instance(tmp_path):
    class Checked(TypedProbe):
        @classmethod
        def check_params(cls, p):
            if len(p.names) > p.gain:
                raise ParameterError("names", f"at most gain = {p.gain:g} names")

    with pytest.raises(ParameterError, match="parameter 'names': at most gain = 1 names"):
        Checked.params_of({"names": ["a", "b"]})
    with NodeHarness(Checked, {"gain": 2.0, "names": ["a", "b"]}, run_dir=str(tmp_path)) as h:
        assert isinstance(h.node.params, TypedProbe.Params) and h.node.params.names == ["a", "b"]


def test_bad_declarations_are_refused_at_class_definition():
    with pytest.raises(TypeError, match="declare the parameters once"):
        class Both(Node):  # noqa: F841
            parameters = {"a": Param(float, 1.0)}

            class Params(NodeParams):
                a: float = param(1.0)
    with pytest.raises(TypeError, match="not a parameter kind|a parameter is a float"):
        class Odd(NodeParams):  # noqa: F841
            when: complex = param(1j)
    with pytest.raises(TypeError, match="declare a parameter with param"):
        class Bare(NodeParams):  # noqa: F841
            gain: float = 1.0


def test_timer_stays_on_its_grid():
    t = Timer(0.001, lambda: None)
    t.start(now_ns=0)
    assert not t.due(999_999)
    assert t.due(1_000_000) and t.next_ns == 2_000_000
    # 3.5 periods late: the missed deadlines are counted and skipped, the grid is kept
    assert t.due(5_500_000) and t.next_ns == 6_000_000 and t.overruns == 3
    assert not t.due(5_900_000)


def make_msg(seq):
    msg = JointState.make(q_rad=[0.0], qdot_rad_s=[0.0], tau_h_N_m=[0.0], valid=[True])
    msg.update(type="JointState", version=1, stamp_ns=seq, seq=seq, source_stamp_ns=seq)
    return encode(msg)


def test_latest_value_dispatch_acts_on_newest_only(tmp_path):
    h = NodeHarness(Probe, run_dir=str(tmp_path))
    node = h.node
    state, events = topic_frame("state"), topic_frame("events")
    batch = [(state, make_msg(0)), (events, make_msg(0)), (state, make_msg(1)), (events, make_msg(1)),
             (state, make_msg(2)), (state, b"\xc1garbage"), (topic_frame("other"), make_msg(9))]
    node.dispatch(batch)
    # the newest 'state' sample is malformed: it is rejected, and the stale ones are not acted on
    assert node.seen == [("events", 0), ("events", 1)]
    assert node.counters["decode_errors"] == 1
    assert node.counters["dropped"] == 3 + 1  # three superseded state samples and one unknown topic
    node.dispatch([(state, make_msg(3)), (state, make_msg(4))])
    assert node.seen[-1] == ("state", 4) and ("state", 3) not in node.seen
    # published by a peer and delivered by the in-process executor: the same rule
    for seq in (5, 6):
        h.bus.send(TEST_ENDPOINT, state, make_msg(seq))
    h.deliver()
    assert node.seen[-1] == ("state", 6) and ("state", 5) not in node.seen
    h.close()


def test_sim_device_drivers_zero_the_current_when_commands_stop(tmp_path):
    """A dead brake node cannot leave the simulated brakes on: the drivers time out to zero current."""
    from passive_haptics.graph.bus import ipc_endpoint
    from passive_haptics.nodes.sim_device import SimDeviceNode

    node = SimDeviceNode(NodeConfig(name="sim", module="sim_device", run_dir=str(tmp_path),
                                    pub_endpoint=ipc_endpoint(str(tmp_path), "sim"), clock="realtime",
                                    params={"driver_timeout_s": 0.02}))
    node.setup()
    node.on_start()
    node.pending = {"current_A": [1.0, 1.0], "enable": [True, True]}
    node.tick()
    for _ in range(15):  # commands still 'fresh': the current rises through the lag
        node.tick()
    assert min(node.sim.state().brake_capacity_N_m) > 0.5
    for _ in range(200):  # no command for 200 ms
        node.tick()
    assert node.counters["driver_timeouts"] == 1
    assert max(node.sim.state().brake_capacity_N_m) < 1e-3
    node.close()


def _brake(tmp_path, clock, **params):
    from passive_haptics.graph.bus import ipc_endpoint
    from passive_haptics.nodes.brake import Brake

    node = Brake(NodeConfig(name="brake", module="brake", run_dir=str(tmp_path), pub_endpoint=ipc_endpoint(str(tmp_path), "brake"),
                            clock=clock, rate_hz=1000.0,
                            params={"command_timeout_s": 0.01, "state_timeout_s": 0.01, **params}))
    node.setup()
    return node


def _state(stamp_ns):
    return {"stamp_ns": stamp_ns, "q_rad": [0.0, 0.0], "qdot_rad_s": [0.0, 0.0], "tau_h_N_m": [0.0, 0.0], "valid": [True, True]}


def _command(source_ns):
    return {"source_stamp_ns": source_ns, "torque_N_m": [0.5, -0.5]}


@pytest.mark.parametrize("clock", ["realtime", "lockstep"])
def test_brake_watchdog_runs_on_the_devices_clock(tmp_path, clock):
    """A stalled machine (50 ms between a state and its command, longer than the 10 ms timeouts) releases
    the brakes on the realtime clock; on the lockstep clock no device time passed, so the command holds.
    There, 10 device samples without a command are the timeout."""
    import time

    node = _brake(tmp_path, clock)
    t0 = time.monotonic_ns()
    node.on_joint_state(_state(t0))
    node.on_brake_command(_command(t0))
    assert not node.watchdog.released and node.current[0] > 0
    for _k in range(1, 4):
        time.sleep(0.05)  # the stall
        node.check_watchdog()
        stamp = time.monotonic_ns()
        node.on_joint_state(_state(stamp))
        node.on_brake_command(_command(stamp))
    if clock == "realtime":
        assert node.counters.get("watchdog_command_timeout", 0) + node.counters.get("watchdog_stale_state", 0) >= 1
    else:
        assert not node.watchdog.released and node.current[0] > 0 and not any(k.startswith("watchdog_") for k in node.counters)
        for _k in range(10):  # the planner stops answering: the device moves on for 10 samples, held
            node.on_joint_state(_state(time.monotonic_ns()))
            assert not node.watchdog.released
        drives = []
        node.publish = lambda port, msg, source_stamp_ns=None: drives.append((port, source_stamp_ns))
        tripping = time.monotonic_ns()
        node.on_joint_state(_state(tripping))  # the 11th: more than 10 ms of device time
        assert node.watchdog.released and node.current == [0.0, 0.0] and node.counters["watchdog_command_timeout"] == 1
        assert ("brake_drive", tripping) in drives  # the release answers the state that tripped it
        for _k in range(5):
            node.on_joint_state(_state(time.monotonic_ns()))
        assert [d for d in drives if d[0] == "brake_drive"] == [("brake_drive", tripping)]  # no repeated zeros
    node.close()


def _planner(tmp_path, clock="realtime", rate_hz=1000.0, **params):
    params.setdefault("contact_node", "wall")  # these tests hand it the wall node's contacts
    from passive_haptics.graph.bus import ipc_endpoint
    from passive_haptics.nodes.planner import Planner

    node = Planner(NodeConfig(name="planner", module="planner", run_dir=str(tmp_path), pub_endpoint=ipc_endpoint(str(tmp_path), "pl"),
                              clock=clock, rate_hz=rate_hz, params=params))
    node.setup()
    out = []
    node.publish = lambda topic, msg, source_stamp_ns=None: out.append((topic, msg))
    return node, out


def _contact(stamp, force=(0.0, -5.0)):
    return {"source_stamp_ns": stamp, "in_contact": True, "penetration_m": 0.002, "normal": [0.0, -1.0],
            "force_desired_N": list(force), "endpoint_m": [0.6, 0.0], "wall_id": "w", "closest_m": [0.6, 0.0]}


def test_planner_at_a_singular_configuration_sends_one_command_and_no_nan_diagnostics(tmp_path):
    """Stretched arm (θ2 = 0): reference forces are undefined. The command goes out once; the diagnostics
    are skipped and counted, never a NaN message, never a second 'planner_error' command."""
    import time

    node, out = _planner(tmp_path, clock="lockstep")
    stamp = time.monotonic_ns()
    node.on_joint_state({"stamp_ns": stamp, "q_rad": [0.3, 0.0], "qdot_rad_s": [0.0, 0.0], "tau_h_N_m": [0.0, 0.0],
                         "valid": [True, True]})
    node.on_wall_contact(_contact(stamp))
    commands = [m for t, m in out if t == "brake_command"]
    assert len(commands) == 1 and commands[0]["release_reason"] != "planner_error"
    assert not [m for t, m in out if t == "planner_diagnostics"]
    assert node.counters["diagnostics_singular"] == 1


def test_planner_diagnostics_in_lockstep_come_every_nth_state(tmp_path):
    import time

    node, out = _planner(tmp_path, clock="lockstep", diagnostics_rate_hz=100.0, rate_hz=1000.0)
    for _k in range(35):
        stamp = time.monotonic_ns()
        node.on_joint_state({"stamp_ns": stamp, "q_rad": [0.785, 1.571], "qdot_rad_s": [0.0, 0.0],
                             "tau_h_N_m": [0.0, 0.0], "valid": [True, True]})
        node.on_wall_contact(_contact(stamp))
    diag = [k for k, (t, _) in enumerate([o for o in out if o[0] in ("brake_command", "planner_diagnostics")]) if t == "planner_diagnostics"]
    assert len(diag) == 4  # states 1, 11, 21, 31: by sample count, not by the wall clock


def test_brake_calibration_tables_per_brake(tmp_path):
    import time

    node = _brake(tmp_path, "lockstep", lut_torque_N_m=[[0.0, 1.0, 2.0], []], lut_current_A=[[0.0, 0.2, 1.0], []],
                  gain_N_m_A=[1.0, 0.5])
    t0 = time.monotonic_ns()
    node.on_joint_state(_state(t0))
    node.on_brake_command({"source_stamp_ns": t0, "torque_N_m": [1.5, -0.5]})
    assert node.current == pytest.approx([0.6, 1.0])  # brake 0 from its table, brake 1 linear (0.5 N·m / 0.5 N·m/A)
    node.close()


@pytest.mark.parametrize("torques, currents, fragment", [
    ([[0.0, 1.0], [0.0]], [[0.0, 1.0], [0.0, 1.0]], "brake 1"),
    ([[0.0, 1.0]], [[0.0, 1.0]], "list of 2 lists"),
    ([0.0, 2.0, 1.0], [0.0, 1.0, 2.0], "must increase"),
])
def test_brake_calibration_tables_rejected(tmp_path, torques, currents, fragment):
    with pytest.raises(ParameterError, match=fragment):
        _brake(tmp_path, "realtime", lut_torque_N_m=torques, lut_current_A=currents)


def _bad_msg(seq, drop=None, **fields):
    msg = JointState.make(q_rad=[0.0], qdot_rad_s=[0.0], tau_h_N_m=[0.0], valid=[True])
    msg.update(type="JointState", version=1, stamp_ns=seq, seq=seq, source_stamp_ns=seq, **fields)
    msg.pop(drop, None)
    return encode(msg)


def test_decode_warnings_are_rate_limited_per_wrong_field(tmp_path, capsys):
    """One warning per port and field a second: a field missing and the same field bad are one
    kind of mistake; two different fields missing are two."""
    node = Probe(NodeConfig(name="probe", module="x", run_dir=str(tmp_path)))
    node.setup()
    events = topic_frame("events")
    node.dispatch([(events, _bad_msg(0, drop="q_rad")), (events, _bad_msg(1, q_rad=[float("nan")])),
                    (events, _bad_msg(2, drop="valid")), (events, _bad_msg(3, drop="tau_h_N_m"))])
    assert node.counters["decode_errors"] == 4
    warned = [line for line in capsys.readouterr().err.splitlines() if "rejected message" in line]
    assert warned == ["[probe] rejected message on 'events': JointState: missing field 'q_rad'",
                      "[probe] rejected message on 'events': JointState: missing field 'valid'",
                      "[probe] rejected message on 'events': JointState: missing field 'tau_h_N_m'"]
    node.close()


@pytest.mark.parametrize("keep_all", [False, True])
def test_relay_keep_all_relays_every_message_of_a_burst(tmp_path, keep_all):
    """A burst that arrived faster than the relay reads (one batch of the loop): keep_all relays every
    sample in order; by default only the newest, the superseded ones counted dropped."""
    from passive_haptics.nodes.relay import Relay

    with NodeHarness(Relay, {"keep_all": keep_all}, run_dir=str(tmp_path)) as h:
        node = h.node
        assert node.params.keep_all is keep_all and node.subscribes["joint_state"].latest is not keep_all
        for seq in range(5):  # queued before the relay wakes: one batch
            h.bus.send(TEST_ENDPOINT, topic_frame("joint_state"), make_msg(seq))
        h.deliver()
        relayed = [m["source_stamp_ns"] for m in h.published("output")]
        assert relayed == ([0, 1, 2, 3, 4] if keep_all else [4])
        assert node.counters["dropped"] == (0 if keep_all else 4) and node.counters["published"] == len(relayed)


class QuietProbe(Probe):
    subscribes = {"state": Sub(JointState, wakes=False), "events": Sub(JointState, latest=False)}


def test_a_quiet_port_has_its_own_unpolled_socket_and_keeps_the_latest_value_rule(tmp_path):
    """Sub(wakes=False): its messages never reach the polled SUB socket (they cannot wake the node); the loop
    drains them from the second socket, newest sample only, before what woke it."""
    import zmq

    from passive_haptics.graph.bus import Publisher, ipc_endpoint

    ep = ipc_endpoint(str(tmp_path), "src")
    pub = Publisher(zmq.Context.instance(), ep)
    node = QuietProbe(NodeConfig(name="probe", module="x", run_dir=str(tmp_path), connect={"state": [ep], "events": [ep]}))
    node.setup()
    assert node.quiet_subscriber is not None and node.quiet_subscriber.sock is not node.subscriber.sock
    for _ in range(500):  # both subscriptions arrived (bounded: no time asserted)
        pub.drain_subscriptions()
        if pub.subscriptions.get("state") and pub.subscriptions.get("events"):
            break
        zmq.Poller().poll(10)
    sample = JointState.make(q_rad=[0.0], qdot_rad_s=[0.0], tau_h_N_m=[0.0], valid=[True])
    # ZeroMQ reports a subscription before its pipe delivers: the first messages on a fresh connection may be
    # lost. Publish until each socket has received one (bounded), then start from empty sockets.
    for topic, sock in (("events", node.subscriber), ("state", node.quiet_subscriber)):
        for _ in range(500):
            pub.publish(topic, JointState, sample)
            if sock.sock.poll(10):
                break
        assert sock.recv_pending(), f"nothing arrived on {topic}"
        while sock.sock.poll(50):
            sock.recv_pending()
    seqs = [pub.publish("state", JointState, sample)["seq"] for _ in range(3)]
    pub.publish("events", JointState, sample)
    assert node.subscriber.sock.poll(5000)  # the waking message
    woke = node.subscriber.recv_pending()
    assert [f for f, _ in woke] == [topic_frame("events")]  # the state samples are not on the polled socket
    batch = []
    while len(batch) < 3 and node.quiet_subscriber.sock.poll(5000):
        batch += node.quiet_subscriber.recv_pending()
    node.dispatch(batch)
    assert node.seen == [("state", seqs[-1])] and node.counters["dropped"] == 2
    node.close()
    pub.close()


def test_the_harness_publishes_to_a_node_collects_its_output_and_runs_its_timers_on_simulated_time():
    from passive_haptics.nodes.relay import Relay

    state = JointState.make(q_rad=[0.5], qdot_rad_s=[0.0], tau_h_N_m=[0.0], valid=[True])
    with NodeHarness(Relay) as h:
        sent = h.publish("joint_state", state)
        [out] = h.published("output")
        assert out["q_rad"] == [0.5] and out["source_stamp_ns"] == sent["stamp_ns"]  # checked and decoded both ways
        status = next(t for t in h.node.timers if t.active)  # the heartbeat, every 0.5 s of the node's clock
        h.advance(1.0)
        assert status.ticks == 2 and h.node.clock.now_ns() - sent["stamp_ns"] >= 10**9 - 1
    assert not h.bus.subscribers  # the node's sockets and the harness's closed
