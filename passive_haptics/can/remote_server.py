"""The emulated CAN bus's server: python-can-remote's, admitting only the run's own processes.

``python -m passive_haptics.can.remote_server --interface virtual --channel phd --host 127.0.0.1 --port PORT``
serves one python-can bus to websocket clients as ``python -m can_remote`` does, with one difference: a
client must open ``ws://HOST:PORT/<secret>``, where the secret is the run's (made by the launcher for each
run and given to every process it starts through an inherited pipe: ``graph/runsecret.py``; outside a
launcher, ``PHD_RUN_SECRET``). Any other request (another path, the trace web page) gets HTTP 403 before a
bus is opened for it, so it reads no frame and sends none; it is counted and logged without the path.

The secret is never on a command line (``/proc/PID/cmdline`` is readable by every local user) nor, from a
launcher, in the environment (``/proc/PID/environ``: every process of the same user). :func:`run_channel`
adds it to a ``remote`` channel; ``open_bus`` does that for every node of the run.
"""

from __future__ import annotations

import argparse
import hmac
import logging
import os
import sys
import threading
import time
from urllib.parse import urlsplit, urlunsplit

from passive_haptics.graph.runsecret import RUN_SECRET_ENV, RUN_SECRET_FD_ENV, given_secret

logger = logging.getLogger("passive_haptics.can.remote_server")


def run_channel(channel: str, environ=os.environ) -> str:
    """A python-can-remote channel with the run's secret as its path (unchanged outside a run, or when it
    names a path of its own)."""
    secret = given_secret(environ)
    if not secret:
        return channel
    parts = urlsplit(channel if "://" in channel else "ws://" + channel)
    if parts.path not in ("", "/"):
        return channel
    return urlunsplit((parts.scheme, parts.netloc, "/" + secret, "", ""))


def make_server(host: str, port: int, secret: str, **config):
    """A python-can-remote ``RemoteServer`` whose clients must ask for ``/<secret>``. ``server.refused``
    counts the requests turned away."""
    from can_remote.server import ClientRequestHandler, RemoteServer

    admitted = ("/" + secret).encode()

    class RunOnlyHandler(ClientRequestHandler):
        def do_GET(self):
            if not hmac.compare_digest(self.path.encode(errors="replace"), admitted):
                self.server.refused += 1
                logger.warning("refused a request from %s: not this run's secret (%d refused)",
                               self.address_string(), self.server.refused)
                self.send_error(403)
                return
            super().do_GET()

        def log_request(self, code="-", size="-"):
            logger.info("%s: HTTP %s", self.address_string(), code)  # never the path: it is the secret

    server = RemoteServer(host, port, **config)
    server.RequestHandlerClass = RunOnlyHandler
    server.refused = 0
    return server


def run_secret(environ=os.environ) -> str:
    """The run's secret as given to this process (``given_secret``); RuntimeError when it is missing or too
    short to guard the bus."""
    secret = given_secret(environ)
    if len(secret) < 16:
        raise RuntimeError(f"no run secret given (${RUN_SECRET_FD_ENV} from a launcher, or ${RUN_SECRET_ENV}; at least "
                           f"16 characters): start the server from a launch file, whose launcher gives it the run's secret")
    return secret


def clients_left(server, timeout_s: float) -> bool:
    """Wait until every client of ``server`` has left (at most ``timeout_s``): a client's thread leaves the list
    once it has read its connection to the end, so every frame it sent has been put on the bus."""
    end = time.monotonic() + timeout_s
    while server.clients and time.monotonic() < end:
        time.sleep(0.005)
    return not server.clients


class ServedBus:
    """A run's emulated bus served from a thread of this process (:func:`serve_bus`)."""

    def __init__(self, server, virtual_channel: str):
        self.server = server
        self.virtual_channel = virtual_channel
        self.thread = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.2},
                                       name="can-server", daemon=True)
        self.thread.start()

    def stop(self, clients_leave_s: float = 3.0) -> None:
        """Stop serving once the clients have left (or after ``clients_leave_s``): when the emulated device
        ends a run, the host's nodes are being stopped and close their buses; the wire stays up till then,
        so their last frames (the brakes' release) reach it and none of them sees the bus vanish."""
        clients_left(self.server, clients_leave_s)
        self.server.shutdown()
        self.server.server_close()


def serve_bus(channel: str, environ=os.environ) -> ServedBus:
    """Serve a ``virtual`` bus of this process to the run's python-can-remote clients at ``channel``
    (``ws://HOST:PORT/``, the remote channel the clients open).

    The device emulator does this with ``serve_bus``: its boards' frames go onto the in-process virtual
    bus directly, and only the host's side (can_sensing, the brake node) crosses the websocket, as the
    host's side alone crosses the wire to a real device's boards."""
    secret = run_secret(environ)
    parts = urlsplit(channel if "://" in channel else "ws://" + channel)
    if parts.scheme != "ws" or not parts.hostname or not parts.port:
        raise ValueError(f"cannot serve the emulated bus at {channel!r}: expected ws://HOST:PORT/")
    virtual = f"phd-{os.getpid()}-{parts.port}"  # the virtual interface's channels are this process's own
    return ServedBus(make_server(parts.hostname, parts.port, secret, channel=virtual, bustype="virtual"), virtual)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m passive_haptics.can.remote_server",
                                 description="python-can-remote's server for one run: only clients with the "
                                             f"run's secret (${RUN_SECRET_ENV}) are served")
    ap.add_argument("--interface", "-i", required=True, help="python-can interface of the served bus (virtual)")
    ap.add_argument("--channel", "-c", required=True)
    ap.add_argument("--host", "-H", default="127.0.0.1")
    ap.add_argument("--port", "-p", type=int, required=True)
    args = ap.parse_args(argv)
    try:
        secret = run_secret()
    except RuntimeError as exc:
        print(f"remote_server: error: {exc}", file=sys.stderr)
        return 2
    logging.basicConfig(format="%(asctime)-15s %(message)s", level=logging.INFO)
    server = make_server(args.host, args.port, secret, channel=args.channel, bustype=args.interface)
    from passive_haptics.graph import outlive

    outlive.before_end(lambda timeout_s: clients_left(server, timeout_s))  # the brake's last frames relayed
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    server.server_close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
