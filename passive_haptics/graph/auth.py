"""Authenticated ZeroMQ transport: CURVE key pairs and a ZAP allow-list of public keys.

A graph that leaves loopback over tcp must not be readable or writable by
whoever reaches the port. ZeroMQ's CURVE (CurveZMQ: Curve25519 keys, every
frame encrypted and authenticated) with a ZAP handler that admits only the
public keys in an allow-list directory gives that: a peer with an unknown key,
or a plain-tcp peer, completes no handshake, so it receives nothing and
injects nothing.

- :func:`create_keypair` / :func:`list_keys`: ``phd keys create NAME`` and
  ``phd keys list`` (``zmq.auth.create_certificates``: ``NAME.key`` public,
  ``NAME.key_secret`` secret, mode 0600).
- :func:`start_authenticator`: the ZAP handler of a context
  (``zmq.auth.thread.ThreadAuthenticator``) admitting the public keys of a
  directory.
- :func:`curve_server` / :func:`curve_client`: a socket's role and keys. Every
  binding socket of the graph is a server; a connecting socket is a client and
  needs the server's public key.

- :class:`GraphCurve`: one process's CURVE set-up for the graph's sockets, from the
  ``curve`` table the launcher writes into each node's config (the graph's key
  pair, the allow-list directory, the server key of each external endpoint).
- :class:`SocketWatch`: ZeroMQ socket monitors counting refused peers (a failed
  CURVE or ZAP handshake, a plain-tcp peer on a CURVE socket) and lost
  publisher connections (an oversized message drops one; so does a publisher
  that stopped: ZeroMQ gives no reason).

``--transport tcp --bind ADDRESS`` and the launch-file keys (``[launch]
curve_key``, ``allowed_keys``, ``insecure_plain_tcp``; ``[[external]]
server_key``) are described in docs/launch.md; what they promise in docs/safety.md.
"""

from __future__ import annotations

import itertools
import os
import struct
import threading
import time
from typing import TYPE_CHECKING, NamedTuple

import zmq

if TYPE_CHECKING:
    from zmq.auth.thread import ThreadAuthenticator


_EVENT = struct.Struct("=hi")  # a monitor event's first frame: event id, value (ZeroMQ's zmq_socket_monitor)


def parse_monitor_message(frames: list[bytes]) -> dict:
    """A monitor event as ``{"event", "value", "endpoint"}``: what ``zmq.utils.monitor`` gives, whose module
    imports asyncio (0.03-0.07 s of every node's start) for its own asynchronous helpers."""
    if len(frames) != 2 or len(frames[0]) != _EVENT.size:
        raise ValueError(f"not a monitor event: {frames!r}")
    event, value = _EVENT.unpack(frames[0])
    return {"event": event, "value": value, "endpoint": frames[1]}


def _auth():
    """``zmq.auth``, imported when a key is first made or read: with its ZAP thread it imports asyncio and ssl
    (30-70 ms of every process's start), which a graph without CURVE never uses."""
    import zmq.auth

    return zmq.auth


class KeyFiles(NamedTuple):
    name: str
    public_file: str
    secret_file: str  # '' when only the public key is there (a peer's)
    public_key: bytes  # Z85


def create_keypair(directory: str, name: str) -> KeyFiles:
    """A new CURVE key pair ``name`` in ``directory`` (created 0700; the secret file 0600).
    FileExistsError when the pair exists: a key is never overwritten."""
    if not name or os.sep in name or name.startswith("."):
        raise ValueError(f"key name: expected a plain file name, got {name!r}")
    os.makedirs(directory, mode=0o700, exist_ok=True)
    for suffix in (".key", ".key_secret"):
        if os.path.exists(os.path.join(directory, name + suffix)):
            raise FileExistsError(os.path.join(directory, name + suffix))
    public_file, secret_file = _auth().create_certificates(directory, name)
    os.chmod(secret_file, 0o600)
    public, _ = _auth().load_certificate(public_file)
    return KeyFiles(name, public_file, secret_file, public)


def list_keys(directory: str) -> list[KeyFiles]:
    """The key pairs and public keys in ``directory``, by name."""
    out = []
    if not os.path.isdir(directory):
        return out
    for f in sorted(os.listdir(directory)):
        if not f.endswith(".key"):
            continue
        name = f[:-len(".key")]
        public, _ = _auth().load_certificate(os.path.join(directory, f))
        secret = os.path.join(directory, name + ".key_secret")
        out.append(KeyFiles(name, os.path.join(directory, f), secret if os.path.exists(secret) else "", public))
    return out


def load_secret(secret_file: str) -> tuple[bytes, bytes]:
    """(public, secret) of a ``.key_secret`` file."""
    public, secret = _auth().load_certificate(secret_file)
    if secret is None:
        raise ValueError(f"{secret_file}: no secret key in it")
    return public, secret


def start_authenticator(ctx: zmq.Context, allowed_dir: str) -> ThreadAuthenticator:
    """ZAP for every CURVE server socket of ``ctx``: only the public keys in ``allowed_dir`` (``*.key``)
    are admitted. Stop it with ``.stop()`` before the context terminates."""
    from zmq.auth.thread import ThreadAuthenticator

    auth = ThreadAuthenticator(ctx)
    auth.start()
    auth.configure_curve(domain="*", location=allowed_dir)
    return auth


def curve_server(sock: zmq.Socket, public: bytes, secret: bytes) -> None:
    """``sock`` (before bind) accepts only CURVE peers the context's authenticator admits."""
    sock.curve_publickey, sock.curve_secretkey = public, secret
    sock.curve_server = True


def curve_client(sock: zmq.Socket, public: bytes, secret: bytes, server_public: bytes) -> None:
    """``sock`` (before connect) talks CURVE to a server whose public key is ``server_public``."""
    sock.curve_publickey, sock.curve_secretkey = public, secret
    sock.curve_serverkey = server_public


def load_public(public_file: str) -> bytes:
    """The Z85 public key of a ``.key`` (or ``.key_secret``) file; ValueError when it holds none."""
    public, _ = _auth().load_certificate(public_file)
    if not public:
        raise ValueError(f"{public_file}: no public key in it")
    return public


def write_public(path: str, public: bytes) -> str:
    """A ``.key`` file holding only ``public`` (the format ``zmq.auth.load_certificate`` reads): for a
    ZAP allow-list directory."""
    with open(path, "w") as fh:
        fh.write(f'#   ZeroMQ CURVE public key (passive-haptics)\nmetadata\ncurve\n    public-key = "{public.decode()}"\n')
    return path


_AUTHENTICATORS: dict[int, tuple[zmq.Context, ThreadAuthenticator, str]] = {}
_AUTH_LOCK = threading.Lock()


def ensure_authenticator(ctx: zmq.Context, allowed_dir: str) -> ThreadAuthenticator:
    """The one ZAP handler of ``ctx`` (ZeroMQ takes one per context: nodes that share a context share it)."""
    with _AUTH_LOCK:
        entry = _AUTHENTICATORS.get(id(ctx))
        if entry is not None and entry[0] is ctx:
            if entry[2] != allowed_dir:
                raise ValueError(f"this context admits the keys of {entry[2]}, not {allowed_dir}")
            return entry[1]
        auth = start_authenticator(ctx, allowed_dir)
        _AUTHENTICATORS[id(ctx)] = (ctx, auth, allowed_dir)
        return auth


def stop_authenticator(ctx: zmq.Context) -> None:
    """Stop the ZAP handler of ``ctx``, if it has one: before ``ctx.term()``, which waits for its sockets."""
    with _AUTH_LOCK:
        entry = _AUTHENTICATORS.pop(id(ctx), None)
    if entry is not None and entry[0] is ctx:
        entry[1].stop()


class GraphCurve:
    """CURVE for every socket of one process of the graph: its binding sockets are servers with the graph's
    key pair (admitting the public keys of ``allowed_dir``); its connections are clients with that pair,
    toward the graph's own public key, or the server key an external endpoint declares (``server_keys``).
    ``graph_public``: the graph's public key when ``secret_file`` is another pair (a tool with a key of the
    graph's allowed_keys); by default the pair's own."""

    def __init__(self, ctx: zmq.Context, secret_file: str, allowed_dir: str, server_keys: dict | None = None,
                 graph_public: str | bytes | None = None):
        self.public, self.secret = load_secret(secret_file)
        self.graph_public = (graph_public.encode() if isinstance(graph_public, str) else graph_public) or self.public
        self.server_keys = {ep: k.encode() if isinstance(k, str) else k for ep, k in (server_keys or {}).items()}
        ensure_authenticator(ctx, allowed_dir)

    @classmethod
    def from_config(cls, ctx: zmq.Context, curve: dict) -> "GraphCurve | None":
        """From a node config's ``curve`` table ({} when the graph runs without CURVE)."""
        if not curve:
            return None
        return cls(ctx, curve["secret_file"], curve["allowed_dir"], curve.get("server_keys"), curve.get("graph_public"))

    def server(self, sock: zmq.Socket) -> None:
        curve_server(sock, self.public, self.secret)

    def client(self, sock: zmq.Socket, endpoint: str) -> None:
        curve_client(sock, self.public, self.secret, self.server_keys.get(endpoint, self.graph_public))


_REFUSED = {int(zmq.EVENT_HANDSHAKE_FAILED_AUTH), int(zmq.EVENT_HANDSHAKE_FAILED_PROTOCOL),
            int(zmq.EVENT_HANDSHAKE_FAILED_NO_DETAIL)}
_WATCHED = int(zmq.EVENT_HANDSHAKE_FAILED_AUTH | zmq.EVENT_HANDSHAKE_FAILED_PROTOCOL
               | zmq.EVENT_HANDSHAKE_FAILED_NO_DETAIL | zmq.EVENT_DISCONNECTED
               | zmq.EVENT_HANDSHAKE_SUCCEEDED | zmq.EVENT_CONNECT_RETRIED | zmq.EVENT_ACCEPTED)
# A connection ZeroMQ drops on a protocol error (a message part beyond MAXMSGSIZE) is not retried: the session
# ends, and with it the link to that publisher for the rest of the run. A dropped connection that ZeroMQ retries
# reports CONNECT_RETRIED right after DISCONNECTED (the same I/O thread, microseconds); one without it this long
# after is reconnected by the node (SocketWatch.revive).
RETRY_GRACE_NS = 100_000_000


_MONITOR_IDS = itertools.count()


class SocketWatch:
    """Monitors on a process's sockets, read in its poll loop (events only: nothing per message).

    ``counts["refused_peers"]``: handshakes that failed (a ZAP denial of an unknown key, a plain-tcp peer on a
    CURVE socket, a server whose key is not the one declared); ``counts["publisher_disconnects"]``: connections
    of the subscribing sockets that dropped (an oversized message cuts its publisher off; a publisher that
    stopped counts too: ZeroMQ gives no reason); ``counts["publisher_reconnects"]``: those :meth:`revive` made
    again because ZeroMQ would not (the oversized message's); ``lost``: the endpoints of the dropped connections,
    oldest first, for the node to take (``Node.on_publisher_lost``)."""

    def __init__(self):
        self.monitors: list[tuple[zmq.Socket, bool]] = []  # (monitor socket, of a subscribing socket)
        self.counts = {"refused_peers": 0, "publisher_disconnects": 0, "publisher_reconnects": 0}
        self._reconnect: dict[zmq.Socket, object] = {}  # monitor -> reconnect(endpoint) of its subscribing socket
        self._handshaken: set[tuple[zmq.Socket, bytes]] = set()  # (monitor, endpoint) whose connection is up
        self._lost: dict[tuple[zmq.Socket, bytes], int] = {}  # (monitor, endpoint) -> when it dropped unretried
        self._on_peer: dict[zmq.Socket, object] = {}  # monitor -> on_peer(fd, accepted) of its publishing socket
        self.lost: list[str] = []

    def watch(self, sock: zmq.Socket, subscribing: bool, reconnect=None, on_peer=None) -> zmq.Socket:
        """Monitor ``sock``; ``reconnect(endpoint)`` (a subscribing socket's, e.g. ``Subscriber.reconnect``):
        called by :meth:`revive` for a publisher whose connection ZeroMQ dropped and will not retry;
        ``on_peer(fd, accepted)`` (a publishing socket's, ``Publisher.peer_event``): each connection accepted
        and ended, with its descriptor."""
        # a name of our own: pyzmq's default (the socket's address in memory) can still be bound by the monitor
        # of a socket closed a moment ago at that address (EADDRINUSE in a test process making node after node)
        mon = sock.get_monitor_socket(_WATCHED, addr=f"inproc://phd-monitor-{os.getpid()}-{next(_MONITOR_IDS)}")
        self.monitors.append((mon, subscribing))
        if subscribing and reconnect is not None:
            self._reconnect[mon] = reconnect
        if not subscribing and on_peer is not None:
            self._on_peer[mon] = on_peer
        return mon

    def read(self, mon: zmq.Socket, subscribing: bool) -> None:
        while True:
            try:
                event = parse_monitor_message(mon.recv_multipart(zmq.NOBLOCK))
            except zmq.Again:
                return
            kind = event["event"]
            if kind in _REFUSED:
                self.counts["refused_peers"] += 1
            elif not subscribing:
                if mon in self._on_peer and kind in (zmq.EVENT_ACCEPTED, zmq.EVENT_DISCONNECTED):
                    self._on_peer[mon](event["value"], kind == zmq.EVENT_ACCEPTED)
                continue
            key = (mon, event["endpoint"])
            if kind == zmq.EVENT_DISCONNECTED:
                self.counts["publisher_disconnects"] += 1
                self.lost.append(event["endpoint"].decode(errors="replace"))
                if key in self._handshaken and mon in self._reconnect:  # a refused handshake is never retried
                    self._lost[key] = time.monotonic_ns()
                self._handshaken.discard(key)
            elif kind == zmq.EVENT_HANDSHAKE_SUCCEEDED:
                self._handshaken.add(key)
            elif kind == zmq.EVENT_CONNECT_RETRIED:
                self._lost.pop(key, None)  # ZeroMQ reconnects by itself

    def revive(self) -> int:
        """Reconnect the publishers whose connection dropped without ZeroMQ retrying it (RETRY_GRACE_NS);
        how many. Bounded work, nothing when no connection dropped: call it from a periodic timer."""
        if not self._lost:
            return 0
        for mon, subscribing in self.monitors:  # the retry events read first: only the connections left for good
            if mon in self._reconnect:
                self.read(mon, subscribing)
        now = time.monotonic_ns()
        due = [key for key, at in self._lost.items() if now - at >= RETRY_GRACE_NS]
        for mon, endpoint in due:
            del self._lost[(mon, endpoint)]
            if self._reconnect[mon](endpoint.decode(errors="replace")):
                self.counts["publisher_reconnects"] += 1
        return len(due)

    def close(self) -> None:
        for mon, _ in self.monitors:
            mon.close(linger=0)
        self.monitors.clear()
