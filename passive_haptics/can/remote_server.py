"""The emulated CAN bus's server: python-can-remote's, admitting only the run's own processes.

``python -m passive_haptics.can.remote_server --interface virtual --channel phd --host 127.0.0.1 --port PORT``
serves one python-can bus to websocket clients as ``python -m can_remote`` does, with one difference: a
client must open ``ws://HOST:PORT/<secret>``, where the secret is the run's (``PHD_RUN_SECRET``, made by
the launcher for each run and given to every process it starts, in the environment). Any other request
(another path, the trace web page) gets HTTP 403 before a bus is opened for it, so it reads no frame and
sends none; it is counted and logged without the path.

The secret travels in the environment, never on a command line: ``/proc/PID/cmdline`` is readable by every
local user, ``/proc/PID/environ`` only by the process's owner. :func:`run_channel` adds it to a
``remote`` channel; ``open_bus`` does that for every node of the run.
"""

from __future__ import annotations

import argparse
import hmac
import logging
import os
import sys
from urllib.parse import urlsplit, urlunsplit

RUN_SECRET_ENV = "PHD_RUN_SECRET"  # set by the launcher (graph/launcher.py) for each run

logger = logging.getLogger("passive_haptics.can.remote_server")


def run_channel(channel: str, environ=os.environ) -> str:
    """A python-can-remote channel with the run's secret as its path (unchanged outside a run, or when it
    names a path of its own)."""
    secret = environ.get(RUN_SECRET_ENV, "")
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


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m passive_haptics.can.remote_server",
                                 description="python-can-remote's server for one run: only clients with the "
                                             f"run's secret (${RUN_SECRET_ENV}) are served")
    ap.add_argument("--interface", "-i", required=True, help="python-can interface of the served bus (virtual)")
    ap.add_argument("--channel", "-c", required=True)
    ap.add_argument("--host", "-H", default="127.0.0.1")
    ap.add_argument("--port", "-p", type=int, required=True)
    args = ap.parse_args(argv)
    secret = os.environ.get(RUN_SECRET_ENV, "")
    if len(secret) < 16:
        print(f"remote_server: error: ${RUN_SECRET_ENV} is not set (or shorter than 16 characters): "
              f"start the server from a launch file, whose launcher gives it the run's secret", file=sys.stderr)
        return 2
    logging.basicConfig(format="%(asctime)-15s %(message)s", level=logging.INFO)
    server = make_server(args.host, args.port, secret, channel=args.channel, bustype=args.interface)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    server.server_close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
