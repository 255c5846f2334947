"""The bus: peer-to-peer ZeroMQ PUB/SUB carrying msgpack messages.

Every node binds one publishing socket (XPUB, so it can see its subscribers
arrive) and connects one SUB socket to the publishers of the topics it needs.
A message is two frames: ``topic + b"\\0"`` and the msgpack payload. The NUL
terminator makes ZeroMQ's prefix filtering exact: ``joint_state`` never
receives ``joint_state_raw``. There is no broker in the data path.

A graph with a viewer in it (the Foxglove bridge: a display needs 30-60 Hz,
not the loop's 1 kHz) also gives each publisher a *sampled feed*: a second,
plain PUB socket that carries, per topic, the first message published after
each boundary of a grid of ``sample_period_ns`` (DDS's TIME_BASED_FILTER,
applied where the message is written). The viewer reads that instead of every
message: ZeroMQ filters by subscription on the publishing side, so a topic
nobody watches costs its publisher one comparison per message, and a watched
one a copy of the same frames at the sample rate. The grid is common to every
publisher of a host (monotonic time), so the samples of one boundary come
from the same turn of the loop: the arm, its contact and the planner's forces
drawn together. The socket is never polled: subscriptions to it wake nobody.
"""

from __future__ import annotations

import os
import socket
import struct
import threading
import time
from collections import defaultdict

import msgpack
import zmq

from passive_haptics.messages import MessageError, MessageType, encode
from passive_haptics.messages.schema import NAME_MAX_BYTES

TOPIC_END = b"\0"
_int = msgpack.Packer().pack  # one integer, as encode packs it
# plain ints: pyzmq's enum arithmetic costs 0.7 µs a message (and an IntFlag test per frame in the in-process handover)
_EVENTS, _POLLIN, _SNDMORE, _NOBLOCK, _RCVMORE = (int(f) for f in (zmq.EVENTS, zmq.POLLIN, zmq.SNDMORE, zmq.NOBLOCK, zmq.RCVMORE))
# Messages queued per peer (each pipe of a socket) before ZeroMQ drops: the default of a graph without a recorder.
# A recorder sizes the queues toward it in seconds of traffic instead (``buffer_hwm``; the launcher applies it).
DEFAULT_HWM = 10000
SAMPLE_HWM = 100  # samples queued per viewer: a second or more of a display's rate
BACKLOG_LINGER_MS = 2000  # the logger's drain_on_stop_s: what it takes in after the others stopped


def buffer_hwm(buffer_s: float, rate_hz: float) -> int:
    """The high-water mark (messages per peer) that holds ``buffer_s`` seconds of one publisher's traffic at ``rate_hz``."""
    return max(1, int(buffer_s * rate_hz + 0.5))


# A subscription notice longer than any topic name can be disconnects its peer: ZeroMQ keeps every
# notice it reads in a table of its own, so their length bounds what each costs. ZMTP 3.1 sends a
# subscription as a SUBSCRIBE command (its name, length-prefixed: 10 bytes), then the topic frame.
SUBSCRIPTION_MAX_BYTES = len(b"\x09SUBSCRIBE") + NAME_MAX_BYTES + len(TOPIC_END)
# On CURVE the bound applies to what is on the wire: the handshake's commands (HELLO 200 bytes, INITIATE
# about 300 with its metadata) and every message boxed in a MESSAGE command (name, nonce, MAC, flags).
CURVE_HANDSHAKE_MAX_BYTES = 1024
CURVE_MESSAGE_OVERHEAD_BYTES = 64
# Foreign subscriptions a peer process may hold on one publisher before its connections are cut: above a
# recorder's (every topic of the graph) and a tool's. ZeroMQ keeps each in XPUB_MANUAL's table (about 6 kB for
# a 115-byte name), freed only when its connection ends. A notice names its process on ipc (ZeroMQ's
# Peer-Address property, ":uid:gid:pid" from SO_PEERCRED).
FOREIGN_PER_PEER = 256
# Connections one process may hold to a publisher (a node has two SUB sockets, a tool one or two, a test a few): the
# rest are cut as they are accepted, before they subscribe (each costs ZeroMQ about 23 kB). Notices queued per
# connection: more wait in the peer (ZeroMQ's back-pressure from SUB to XPUB loses no subscription). ZeroMQ moves
# what is queued into its table whenever the node polls, before the node has read a notice or seen the connection:
# a flood whose connections all arrive while the node is not running (a loaded machine) brings NOTICES_QUEUED
# notices per connection into the table at once, about 900 x 8 x 6 kB = 43 MB for 900 connections (with 64, the
# whole flood: +212 MB in one CI run).
CONNECTIONS_PER_PEER = 32
NOTICES_QUEUED = 64
# A notice from a banned process searches the descriptors for its connections at most this often (about 5 ms a
# search with 1,000 descriptors open).
SEARCH_PERIOD_NS = 100_000_000
NOTICES_PER_DRAIN = 512  # notices read per pass of the loop: a flood is read between the node's timers
_UCRED = struct.Struct("3i")  # struct ucred: pid, uid, gid


def topic_frame(topic: str) -> bytes:
    return topic.encode() + TOPIC_END


def ipc_endpoint(directory: str, name: str) -> str:
    """An ipc endpoint for ``name`` in ``directory`` (which must be short: ipc paths are ≤ 107 bytes)."""
    path = os.path.join(directory, name.replace("/", ".") + ".sock")
    if len(path.encode()) > 100:
        raise ValueError(f"ipc path too long ({len(path)} bytes): {path}")
    return "ipc://" + path


_SEQ_KEY, _STAMP_KEY, _SOURCE_KEY = (encode(k) for k in ("seq", "stamp_ns", "source_stamp_ns"))
_HEADER_TAIL_MAX_BYTES = len(_STAMP_KEY) + len(_SOURCE_KEY) + 3 * 9  # three uint64 values, their keys


def pack_body(mtype: MessageType, body: dict) -> bytes:
    """A checked message body (its fields, no header) packed once for :meth:`Publisher.publish_packed`, which
    appends a fresh header: the same payload :meth:`Publisher.publish` sends for it, for one encode and no
    check per publication (a replay sends a recorded, validated body many times, or fast)."""
    fields = {k: v for k, v in body.items() if k not in ("type", "version", "seq", "stamp_ns", "source_stamp_ns")}
    fields["type"] = mtype.name
    fields["version"] = mtype.version
    packed = encode(fields)
    n = len(fields) + 3  # seq, stamp_ns, source_stamp_ns follow
    head = bytes([0x80 | n]) if n < 16 else b"\xde" + n.to_bytes(2, "big")
    skip = 1 if packed[0] & 0xF0 == 0x80 else 3  # fixmap or map16 (a body has fewer than 65,536 fields)
    out = head + packed[skip:] + _SEQ_KEY
    if len(out) + _HEADER_TAIL_MAX_BYTES > mtype.max_size_bytes:
        raise MessageError("", f"{len(out)} bytes packed, more than the largest valid {mtype.name}", mtype.name)
    return out


def process_start_ticks(pid: int) -> int | None:
    """When process ``pid`` started (clock ticks since boot, /proc/PID/stat field 22); None if there is none.
    With the pid it names one process for good: a pid reused by a later process has another start time."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return int(fh.read().rsplit(")", 1)[1].split()[19])
    except (OSError, ValueError, IndexError):
        return None


ZAP_ENDPOINT = "inproc://zeromq.zap.01"  # ZeroMQ's: one ZAP handler per context
_GATE_PEERS = False


def gate_peers(on: bool = True) -> None:
    """Let this process's ipc publishers admit each connection in its handshake (:class:`PeerGate`). A node
    process turns it on (graph.runner, graph.container); off elsewhere, since a context takes one ZAP handler and a
    CURVE graph's authenticator needs it."""
    global _GATE_PEERS
    _GATE_PEERS = on


class PeerGate(threading.Thread):
    """The ZAP handler of one context, for its publishers' plain ipc endpoints (ZAP domain: the endpoint).

    ZeroMQ asks it in each connection's handshake, before reading anything the peer sends, whether to admit it;
    on ipc the request names the peer's process (``Address`` = ``localhost:UID:GID:PID``, ``SO_PEERCRED``). A
    connection of a banned process, or beyond CONNECTIONS_PER_PEER live connections of one process, is refused
    there (:meth:`Publisher.admits`), so a flood's subscriptions never reach ZeroMQ's table, whether or not the
    node was running when its connections came: the node's own cut comes after ZeroMQ has read what they queued.
    A request it cannot judge (no process named, an error) is admitted: the node's cut still applies."""

    _of: dict[int, "PeerGate"] = {}
    _lock = threading.Lock()

    @classmethod
    def of(cls, ctx: zmq.Context) -> "PeerGate | None":
        """The context's gate, started at its first publisher; None if the context has a ZAP handler of its own."""
        with cls._lock:
            gate = cls._of.get(id(ctx))
            if gate is None or not gate.is_alive():
                try:
                    gate = cls(ctx)
                except zmq.ZMQError:  # ZAP_ENDPOINT bound already: CURVE's authenticator
                    return None
                cls._of[id(ctx)] = gate
                gate.start()
            return gate

    def __init__(self, ctx: zmq.Context):
        super().__init__(name="phd-peer-gate", daemon=True)
        self.publishers: dict[bytes, Publisher] = {}
        self.sock = ctx.socket(zmq.REP)  # handed to the thread at start (a full barrier), used there only
        self.sock.setsockopt(zmq.LINGER, 0)
        self.sock.bind(ZAP_ENDPOINT)
        wake = f"inproc://phd-peer-gate-{id(self)}"
        self._wake_r = ctx.socket(zmq.PAIR)
        self._wake_r.bind(wake)
        self._wake_w = ctx.socket(zmq.PAIR)
        self._wake_w.connect(wake)
        self.ctx = ctx

    def add(self, domain: bytes, publisher: "Publisher") -> None:
        self.publishers[domain] = publisher

    def remove(self, domain: bytes) -> None:
        """A publisher closed; the last one stops the gate (before its context is terminated)."""
        with PeerGate._lock:
            self.publishers.pop(domain, None)
            if self.publishers:
                return
            PeerGate._of.pop(id(self.ctx), None)
        self._wake_w.send(b"")
        self.join(timeout=2.0)
        self._wake_w.close(linger=0)

    def run(self) -> None:
        poller = zmq.Poller()
        poller.register(self.sock, zmq.POLLIN)
        poller.register(self._wake_r, zmq.POLLIN)
        try:
            while True:
                events = dict(poller.poll())
                if self._wake_r in events:
                    return
                request = self.sock.recv_multipart()
                self.sock.send_multipart(self.reply(request))
        finally:
            self.sock.close(linger=0)
            self._wake_r.close(linger=0)

    def reply(self, request: list[bytes]) -> list[bytes]:
        """The ZAP reply (RFC 27) to one request: 200, or 400 for a connection its publisher refuses."""
        version, request_id = (request + [b"1.0", b""])[:2]
        admitted = True
        try:
            domain, address = request[2], request[3]
            publisher = self.publishers.get(domain)
            if publisher is not None and address.count(b":") == 3:
                admitted = publisher.admits(int(address.rsplit(b":", 1)[1]))
        except Exception:  # a request it cannot read, or an error: never a handshake left unanswered
            pass
        return [version, request_id, b"200" if admitted else b"400", b"OK" if admitted else b"beyond its limits",
                b"", b""]


class Publisher:
    """The node's one publishing socket. Stamps the header of every message.

    ``seq`` counts per topic, so a gap on any topic shows a lost message.
    """

    def __init__(self, ctx: zmq.Context, endpoint: str, validate: bool = True, hwm: int = DEFAULT_HWM, curve=None,
                 nodrop: bool = False, sample_endpoint: str = "", sample_period_ns: int = 0):
        if sample_endpoint and not sample_period_ns > 0:
            raise ValueError(f"sample_period_ns must be > 0 with a sample endpoint, got {sample_period_ns!r}")
        self.sock = ctx.socket(zmq.XPUB)
        if curve is not None:  # a CURVE server (graph/auth.py GraphCurve): only admitted keys connect
            curve.server(self.sock)
        self.sock.setsockopt(zmq.XPUB_VERBOSE, 1)  # every subscription, even a repeated one
        if nodrop:  # a full queue toward a subscriber makes a send wait instead of dropping (back-pressure)
            self.sock.setsockopt(zmq.XPUB_NODROP, 1)
        self.sock.setsockopt(zmq.SNDHWM, hwm)
        self.sock.setsockopt(zmq.RCVHWM, NOTICES_QUEUED)
        # how long a closing publisher still delivers what it queued: 200 ms for the 1 kHz topics; one that
        # holds a recorder's backlog (a queue above the default, or back-pressure) gets the recorder's own drain
        # time, else the end of a busy run is lost at close (332 messages of a replay at rate 0 on the loaded machine)
        self.sock.setsockopt(zmq.LINGER, BACKLOG_LINGER_MS if nodrop or hwm > DEFAULT_HWM else 200)
        # before bind: accepted peers take it (a CURVE peer has passed the allow-list before it subscribes)
        self.sock.setsockopt(zmq.MAXMSGSIZE, SUBSCRIPTION_MAX_BYTES if curve is None else CURVE_HANDSHAKE_MAX_BYTES)
        self._gate: PeerGate | None = None
        self._handshakes: dict[int, int] = {}  # the gate's: process -> connections admitted (its thread only)
        self._live_counted: dict[int, tuple[int, int]] = {}  # the gate's: process -> (when, live connections)
        if _GATE_PEERS and curve is None and endpoint.startswith("ipc://"):
            self._gate = PeerGate.of(ctx)
            if self._gate is not None:
                domain = endpoint.encode()
                self.sock.setsockopt(zmq.ZAP_DOMAIN, domain)
                self._gate.add(domain, self)
        self.sock.bind(endpoint)
        self.endpoint = self.sock.getsockopt_string(zmq.LAST_ENDPOINT) if endpoint.endswith(":*") else endpoint
        self.validate = validate
        self.time_ns = time.monotonic_ns  # the header stamps' clock
        self._seq: dict[str, int] = defaultdict(int)
        self._frames: dict[str, bytes] = {}
        self.sent: dict[str, int] = defaultdict(int)
        self.subscriptions: dict[str, int] = defaultdict(int)  # topic -> subscriptions seen
        self._honoured: tuple[bytes, ...] | None = None  # honour_only: the topic frames subscriptions may match
        self.foreign_subscriptions = 0
        self.peers_cut = 0  # connections cut: of a process beyond FOREIGN_PER_PEER or CONNECTIONS_PER_PEER
        self._ipc_path = self.endpoint[len("ipc://"):] if self.endpoint.startswith("ipc://") else ""
        self._peer_pid: dict[int, int] = {}  # accepted connection (fd) -> its process (ipc)
        self._conns_of: dict[int, int] = defaultdict(int)  # process -> its connections
        self._foreign_of: dict[int, int] = defaultdict(int)  # process -> foreign subscriptions of its connections
        # processes beyond FOREIGN_PER_PEER, as (pid, start ticks): every connection of theirs is cut, and a later
        # process that reuses the pid is not
        self._banned: set[tuple[int, int | None]] = set()
        self._searched_ns = 0  # when the descriptors were last searched for a banned process's connections
        self.sample_sock: zmq.Socket | None = None  # the sampled feed (module docstring), when the graph has a viewer
        self.sample_endpoint = ""
        self.sampled: dict[str, int] = defaultdict(int)
        if sample_endpoint:
            self._open_samples(ctx, sample_endpoint, sample_period_ns, curve)

    def _open_samples(self, ctx: zmq.Context, endpoint: str, period_ns: int, curve) -> None:
        sock = ctx.socket(zmq.PUB)
        if curve is not None:
            curve.server(sock)
        sock.setsockopt(zmq.SNDHWM, SAMPLE_HWM)
        sock.setsockopt(zmq.LINGER, 0)  # a display's copy: nothing to deliver after the run
        sock.setsockopt(zmq.MAXMSGSIZE, SUBSCRIPTION_MAX_BYTES if curve is None else CURVE_HANDSHAKE_MAX_BYTES)
        sock.bind(endpoint)
        self.sample_sock = sock
        self.sample_endpoint = sock.getsockopt_string(zmq.LAST_ENDPOINT) if endpoint.endswith(":*") else endpoint
        self._sample_period_ns = int(period_ns)
        self._sample_due: dict[str, int] = defaultdict(int)  # topic -> the next grid boundary it samples after

    def _sample(self, topic: str, frame: bytes, payload: bytes, stamp: int) -> None:
        """Copy a message to the sampled feed if it is the first of its topic past a grid boundary."""
        if stamp < self._sample_due[topic]:
            return
        period = self._sample_period_ns
        self._sample_due[topic] = (stamp // period + 1) * period
        # PUB drops at a viewer's high-water mark: one that falls behind loses samples, never stalls the loop
        self.sample_sock.send(frame, _SNDMORE)
        self.sample_sock.send(payload)
        self.sampled[topic] += 1

    def publish(self, topic: str, mtype: MessageType, msg: dict, source_stamp_ns: int | None = None) -> dict:
        seq = self._seq[topic]
        msg["type"] = mtype.name
        msg["version"] = mtype.version
        msg["seq"] = seq
        msg["stamp_ns"] = msg["source_stamp_ns"] = 0
        if self.validate:
            mtype.validate(msg)  # a bug in a node is caught here, not in every subscriber
        stamp = self.time_ns()  # after the check: the stamp is the moment of publication
        msg["stamp_ns"] = stamp
        msg["source_stamp_ns"] = stamp if source_stamp_ns is None else source_stamp_ns
        payload = encode(msg)
        if len(payload) > mtype.max_size_bytes:  # its subscribers would refuse it (Subscriber.limit_message_size)
            raise MessageError("", f"{len(payload)} bytes encoded, more than the largest valid {mtype.name} "
                                   f"({mtype.max_size_bytes} bytes)", mtype.name)
        frame = self._frames.get(topic)
        if frame is None:
            frame = self._frames[topic] = topic_frame(topic)
        self.sock.send(frame, _SNDMORE)
        self.sock.send(payload)
        self._seq[topic] = seq + 1
        self.sent[topic] += 1
        if self.sample_sock is not None:
            self._sample(topic, frame, payload, stamp)
        return msg

    def publish_packed(self, topic: str, packed: bytes, source_stamp_ns: int | None = None) -> int:
        """Publish a body from :func:`pack_body` with a fresh header (seq, stamp, source stamp); its stamp."""
        seq = self._seq[topic]
        stamp = time.monotonic_ns()
        frame = self._frames.get(topic)
        if frame is None:
            frame = self._frames[topic] = topic_frame(topic)
        payload = b"".join((packed, _int(seq), _STAMP_KEY, _int(stamp), _SOURCE_KEY,
                            _int(stamp if source_stamp_ns is None else source_stamp_ns)))
        self.sock.send(frame, _SNDMORE)
        self.sock.send(payload)
        self._seq[topic] = seq + 1
        self.sent[topic] += 1
        if self.sample_sock is not None:
            self._sample(topic, frame, payload, stamp)
        return stamp

    def drain_subscriptions(self, limit: int = NOTICES_PER_DRAIN) -> None:
        """Read subscription notices (b'\\x01topic\\0' / b'\\x00topic\\0') off the XPUB socket, at most ``limit``
        (the rest wake the next pass of the loop)."""
        for _ in range(limit):
            try:
                frame = self.sock.recv(zmq.NOBLOCK, copy=False)
            except zmq.Again:
                return
            note = frame.bytes
            if self._honoured is not None and not self._honour(note):
                if note[:1] == b"\x01" and self._ipc_path:
                    self._foreign_from(frame)
                continue
            if len(note) >= 2 and note.endswith(TOPIC_END):
                topic = note[1:-1].decode(errors="replace")
                if note[0] == 1:
                    self.subscriptions[topic] += 1

    def _is_banned(self, pid: int) -> bool:
        return bool(self._banned) and (pid, process_start_ticks(pid)) in self._banned

    def _foreign_from(self, frame: zmq.Frame) -> None:
        """Count a foreign subscription against its process; beyond FOREIGN_PER_PEER, cut its connections."""
        try:
            pid = int(frame.get("Peer-Address").rsplit(":", 1)[1])
        except (zmq.ZMQError, ValueError, IndexError):
            return  # no process named (an unsubscription ZeroMQ made for a closed connection)
        self._foreign_of[pid] += 1
        if self._is_banned(pid):  # a connection of a banned process is still up: one whose accept went unseen
            if time.monotonic_ns() - self._searched_ns >= SEARCH_PERIOD_NS:
                self._cut_process(pid)
        elif self._foreign_of[pid] > FOREIGN_PER_PEER:
            self._banned.add((pid, process_start_ticks(pid)))
            self._cut_process(pid)

    def _cut_process(self, pid: int) -> None:
        """End every connection of process ``pid`` to our endpoint, found among this process's descriptors: the
        monitor drops events once its queue is full (a flood of connections on a loaded machine), so a connection
        it never reported would keep its notices in ZeroMQ's table (+212 MB in one such run)."""
        self._searched_ns = time.monotonic_ns()
        for fd in self._descriptors():
            self._cut_if(fd, lambda p: p == pid)

    def _descriptors(self) -> list[int]:
        """This process's open descriptors (``/proc/self/fd``); without /proc, the connections the monitor reported."""
        try:
            return [int(name) for name in os.listdir("/proc/self/fd")]
        except OSError:
            return list(self._peer_pid)

    def peer_event(self, fd: int, accepted: bool) -> None:
        """A connection accepted or ended (the socket monitor's ACCEPTED / DISCONNECTED, with its descriptor):
        one of a banned process, or beyond CONNECTIONS_PER_PEER of its process, is cut at once."""
        if not self._ipc_path:
            return
        if accepted:
            self._cut_if(fd, lambda pid: self._is_banned(pid) or self._conns_of[pid] > CONNECTIONS_PER_PEER)
            return
        pid = self._peer_pid.pop(fd, None)
        if pid is not None:
            self._conns_of[pid] -= 1
            if not self._conns_of[pid]:
                del self._conns_of[pid]
                if not self._is_banned(pid):
                    self._foreign_of.pop(pid, None)  # its last connection ended: ZeroMQ dropped its subscriptions

    def admits(self, pid: int) -> bool:
        """Whether a connection of process ``pid`` may finish its handshake (:class:`PeerGate`, in its thread): not
        when the process is banned, nor when it holds CONNECTIONS_PER_PEER live connections already (counted
        among the descriptors once it has been admitted that often, at most every SEARCH_PERIOD_NS)."""
        if self._is_banned(pid):
            return False
        admitted = self._handshakes[pid] = self._handshakes.get(pid, 0) + 1
        if admitted <= CONNECTIONS_PER_PEER:
            return True
        now = time.monotonic_ns()
        at, live = self._live_counted.get(pid, (0, 0))
        if now - at >= SEARCH_PERIOD_NS:
            at, live = now, self._live_connections(pid)
        if live >= CONNECTIONS_PER_PEER:
            self._live_counted[pid] = (at, live)
            return False
        self._live_counted[pid] = (at, live + 1)
        return True

    def _live_connections(self, pid: int) -> int:
        """The connections process ``pid`` holds to our endpoint now, from this process's descriptors."""
        return sum(self._peer_of(fd) == pid for fd in self._descriptors())

    def _connection(self, fd: int) -> tuple[socket.socket, int] | None:
        """(a duplicate of ``fd``, the process at its other end) if ``fd`` is a connection accepted on our ipc
        endpoint (a descriptor ZeroMQ reported may have been closed and reused since), else None. The caller closes
        the duplicate; ZeroMQ's own descriptor stays open until it sees the end."""
        try:
            dup = os.dup(fd)
        except OSError:
            return None
        try:
            s = socket.socket(fileno=dup)
        except OSError:  # the descriptor names no socket
            os.close(dup)
            return None
        try:
            if s.family == socket.AF_UNIX and s.getsockname() == self._ipc_path:
                s.getpeername()  # the listening socket has no peer (OSError): only accepted connections go on
                return s, _UCRED.unpack(s.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, _UCRED.size))[0]
        except OSError:
            pass
        s.close()
        return None

    def _peer_of(self, fd: int) -> int | None:
        found = self._connection(fd)
        if found is None:
            return None
        found[0].close()
        return found[1]

    def _cut_if(self, fd: int, cut) -> None:
        """Note the process at the other end of ``fd`` (:meth:`_connection`) and end the connection if
        ``cut(pid)``: ZeroMQ reads the end of the stream, ends the connection and frees its subscriptions."""
        found = self._connection(fd)
        if found is None:
            return
        s, pid = found
        try:
            if self._peer_pid.get(fd) != pid:
                if fd in self._peer_pid:  # a reused descriptor whose end we did not see
                    self.peer_event(fd, False)
                self._peer_pid[fd] = pid
                self._conns_of[pid] += 1
            if cut(pid):
                s.shutdown(socket.SHUT_RDWR)
                self.peers_cut += 1
        except OSError:
            pass
        finally:
            s.close()

    def honour_only(self, topics) -> None:
        """Keep only subscriptions that can match these topics (a node's own and ``node_status``).

        ZeroMQ then matches messages against those alone (XPUB_MANUAL); any other subscription is
        counted in ``foreign_subscriptions`` and ignored (a recorder's subscriptions to the graph's
        other topics are counted too). Call right after construction, before peers arrive.
        """
        self.sock.setsockopt(zmq.XPUB_MANUAL, 1)
        self._honoured = tuple(topic_frame(t) for t in topics)

    def _honour(self, note: bytes) -> bool:
        """Apply one (un)subscription notice read in manual mode if it is a prefix of one of our topic
        frames ('' included: a recorder's or a tool's prefix subscription); count it otherwise."""
        prefix = note[1:]
        if not note or note[0] > 1 or not any(f.startswith(prefix) for f in self._honoured):
            self.foreign_subscriptions += note[:1] == b"\x01"
            return False
        try:
            self.sock.setsockopt(zmq.SUBSCRIBE if note[0] == 1 else zmq.UNSUBSCRIBE, prefix)
        except zmq.ZMQError:
            pass  # an unsubscription of a peer that left: ZeroMQ has already removed its subscriptions
        return True

    def close(self) -> None:
        self.sock.close()
        if self._gate is not None:
            self._gate.remove(self.endpoint.encode())
            self._gate = None
        if self.sample_sock is not None:
            self.sample_sock.close()
        for ep in (self.endpoint, self.sample_endpoint):
            if ep.startswith("ipc://"):
                try:  # leave no socket file behind, even when the launcher cannot clean up after us
                    os.unlink(ep[len("ipc://"):])
                except OSError:
                    pass


class Subscriber:
    """One SUB socket, connected to the publishers of the wanted topics."""

    def __init__(self, ctx: zmq.Context, hwm: int = DEFAULT_HWM, curve=None):
        self.sock = ctx.socket(zmq.SUB)
        self.curve = curve  # GraphCurve: every connection a CURVE client toward its endpoint's server key
        self.sock.setsockopt(zmq.RCVHWM, hwm)
        self.sock.setsockopt(zmq.LINGER, 0)
        self.endpoints: set[str] = set()
        self.topics: set[str] = set()

    def connect(self, endpoint: str) -> None:
        if endpoint not in self.endpoints:
            if self.curve is not None:
                self.curve.client(self.sock, endpoint)  # the options a connection takes are those set before it
            self.sock.connect(endpoint)
            self.endpoints.add(endpoint)

    def reconnect(self, endpoint: str) -> bool:
        """Connect again to ``endpoint`` (one of ours) whose connection ZeroMQ ended for good: a message part
        beyond ``limit_message_size`` is a protocol error, and ZeroMQ does not retry after one. False: not ours."""
        if endpoint not in self.endpoints:
            return False
        try:
            self.sock.disconnect(endpoint)
        except zmq.ZMQError:
            pass  # the ended session may have taken the endpoint with it
        if self.curve is not None:
            self.curve.client(self.sock, endpoint)
        self.sock.connect(endpoint)
        return True

    def limit_message_size(self, max_bytes: int) -> None:
        """Refuse any message part larger than ``max_bytes`` (ZeroMQ MAXMSGSIZE; the largest valid
        message of the subscribed types, ``MessageType.max_size_bytes``): ZeroMQ drops the connection
        to a publisher that sends one, before the message is read, and does not reconnect (a protocol error):
        a node's ``SocketWatch.revive`` calls :meth:`reconnect`. Call before connect."""
        if self.endpoints:
            raise RuntimeError("limit_message_size: call it before the first connect")
        if self.curve is not None:
            max_bytes = max(max_bytes + CURVE_MESSAGE_OVERHEAD_BYTES, CURVE_HANDSHAKE_MAX_BYTES)
        self.sock.setsockopt(zmq.MAXMSGSIZE, max_bytes)

    def subscribe(self, topic: str) -> None:
        if topic not in self.topics:
            self.sock.setsockopt(zmq.SUBSCRIBE, topic_frame(topic))
            self.topics.add(topic)

    def unsubscribe(self, topic: str) -> None:
        if topic in self.topics:
            self.sock.setsockopt(zmq.UNSUBSCRIBE, topic_frame(topic))
            self.topics.discard(topic)

    def subscribe_prefix(self, prefix: str) -> None:
        """Every topic whose name starts with ``prefix`` ('' for all): for loggers and tools."""
        self.sock.setsockopt(zmq.SUBSCRIBE, prefix.encode())

    def readable(self) -> bool:
        """A message is queued (without blocking: for a socket the loop drains but does not poll)."""
        return bool(self.sock.getsockopt(_EVENTS) & _POLLIN)

    def recv_pending(self, limit: int = 1000) -> list[tuple[bytes, bytes | None]]:
        """Everything queued, without blocking: (topic frame, payload or None when malformed).

        Call when poll reported the socket readable. Frame by frame with RCVMORE
        checks rather than recv_multipart and a final zmq.Again: a third of the
        cost on the 1 kHz path.
        """
        out = []
        sock = self.sock
        recv, opt = sock.recv, sock.getsockopt
        for i in range(limit):
            if i and not opt(_EVENTS) & _POLLIN:
                break
            try:
                head = recv(_NOBLOCK)
                if not opt(_RCVMORE):
                    out.append((head, None))  # one frame: not ours
                    continue
                payload = recv(_NOBLOCK)
                if opt(_RCVMORE):
                    while opt(_RCVMORE):  # three frames or more: drop the rest of it
                        recv(_NOBLOCK)
                    out.append((head, None))
                    continue
            except zmq.Again:
                break
            out.append((head, payload) if head.endswith(TOPIC_END) else (head, None))
        return out

    def close(self) -> None:
        self.sock.close()


def split_topic(frame: bytes) -> str:
    return frame[:-1].decode(errors="replace")


__all__ = ["Publisher", "pack_body", "Subscriber", "DEFAULT_HWM", "buffer_hwm", "topic_frame", "split_topic", "ipc_endpoint", "MessageError", "TOPIC_END"]
