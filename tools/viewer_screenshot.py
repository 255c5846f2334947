"""Screenshots of the live view and of an exported log in a Foxglove-protocol viewer (Lichtblick's web app).

    python tools/viewer_screenshot.py "$LICHTBLICK_DIR/web/.webpack" --out-dir docs/figures

What it does, as a person would: serves the built viewer on 127.0.0.1, opens
it in headless Chromium on ``ws://127.0.0.1:8765`` with the project's layout
(``passive_haptics/records/foxglove_layout.json``, imported by the viewer's
``layoutUrl``), starts ``phd launch virtual_wall viz=foxglove`` (realtime) and
screenshots the live view ``--at-s`` into the hand's script, while it slides
along the wall (``foxglove_live.png``); then ``phd log export --format foxglove`` of
that run's log, the export opened as a remote file with the same layout and
seeked to the same moment (``foxglove_log.png``).

The live view goes through a loopback relay (``Relay``) on the viewer's
address to the bridge's own port (``--bridge-port``): it holds the viewer's
connection until the bridge serves, and at the moment stops passing on what
the bridge sends, so that the viewer, which draws seconds behind the stream
on a loaded machine, shows what it was sent by then (``--catch-up-s``). A run
whose view was not up by the moment is run again (``--attempts``).

    python tools/viewer_screenshot.py "$LICHTBLICK_DIR/web/.webpack" --out-dir docs/figures --only live

``LICHTBLICK_DIR`` is where you cloned and built Lichtblick; without the
argument the tool takes ``$LICHTBLICK_DIR/web/.webpack``.

Needs (none of it is a dependency of the project, and this is not run in CI):
- a built web viewer that speaks the Foxglove WebSocket protocol and opens
  MCAP, and takes ``ds``/``ds.url``/``layoutUrl``/``time`` URL parameters:
  Lichtblick (MPL-2.0, the open-source fork of Foxglove Studio), built with
  ``corepack yarn install && corepack yarn web:build:prod``; the argument is
  its ``web/.webpack`` directory (docs/visualization.md);
- Chromium (``/usr/bin/chromium``, Debian's ``chromium``), WebGL on its
  software renderer (SwiftShader) is enough;
- Playwright for Python (``pip install playwright``; it drives that Chromium,
  no browser download) and the project's ``viz`` extra.

``--only live`` takes the live screenshot alone, ``--only log`` the recorded
run's alone (still from a fresh run's log). Exit status 1 when the live view
did not come up in ``--attempts`` runs (the recorded run's screenshot is still
taken, from the last run's log).

Nothing here opens a bare TCP connection to the bridge's port: foxglove-sdk
takes every accepted connection for a WebSocket client, and one that closes
before sending its HTTP upgrade request is logged as ``Dropping client
127.0.0.1:…: handshake failed`` (what an earlier version's readiness probe
did). The bridge is known to be up from the line it prints in its
``logs/foxglove_bridge.stdout``; a port is known to be free by binding it.
"""

from __future__ import annotations

import argparse
import datetime
import functools
import http.server
import os
import shlex
import queue
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
import urllib.parse
from pathlib import Path

from mcap.reader import make_reader

from passive_haptics.records.foxglove import LAYOUT_FILE, SCENE_TOPIC

# As the workplace's Chromium probes run it (root, closed network, no GPU: WebGL on SwiftShader).
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]
PNG_LIMIT_BYTES = 500_000
BRIDGE_UP = "Foxglove WebSocket on ws://"  # the bridge's line once its server listens (nodes/foxglove_bridge.py)
VIEW_UP = ("passive-haptics foxglove_bridge", "INFO]")  # the server's name in the title, a line in the log panel
SLIDE_LINE = "phase slide"  # the hand's script (device/operator.py): slides along the wall from 2 to 3.5 s
SLIDE_START_S = 2.0
LAYOUT_PATH = "/phd/foxglove_layout.json"
EXPORT_PATH = "/phd/foxglove.mcap"


class ViewerHandler(http.server.SimpleHTTPRequestHandler):
    """The viewer's files, the layout and the export, with byte ranges (the viewer reads an MCAP by ranges)."""

    extra_files: dict[str, Path] = {}

    def translate_path(self, path: str) -> str:
        route = urllib.parse.urlsplit(path).path
        if route in self.extra_files:
            return str(self.extra_files[route])
        return super().translate_path(path)

    def send_head(self):  # noqa: ANN201 (the base class's signature)
        range_header = self.headers.get("Range")
        path = Path(self.translate_path(self.path))
        if range_header is None or not path.is_file():
            return super().send_head()
        size_bytes = path.stat().st_size
        first, _, last = range_header.removeprefix("bytes=").partition("-")
        start = int(first) if first else max(0, size_bytes - int(last))
        end = min(int(last), size_bytes - 1) if first and last else size_bytes - 1
        if start >= size_bytes or start > end:
            self.send_error(416, "range not satisfiable")
            return None
        fh = path.open("rb")
        fh.seek(start)
        self.send_response(206)
        self.send_header("Content-Type", self.guess_type(str(path)))
        self.send_header("Content-Range", f"bytes {start}-{end}/{size_bytes}")
        self.send_header("Content-Length", str(end - start + 1))
        self.range_left_bytes = end - start + 1
        self.end_headers()
        return fh

    def copyfile(self, source, outputfile) -> None:  # noqa: ANN001
        left = getattr(self, "range_left_bytes", None)
        if left is None:
            return super().copyfile(source, outputfile)
        while left > 0:
            chunk = source.read(min(left, 1 << 20))
            if not chunk:
                break
            outputfile.write(chunk)
            left -= len(chunk)
        self.range_left_bytes = None

    def end_headers(self) -> None:
        self.send_header("Accept-Ranges", "bytes")
        self.send_header("Cache-Control", "no-cache")
        # As the viewer's own dev server serves it: cross-origin isolated.
        self.send_header("Cross-Origin-Opener-Policy", "same-origin")
        self.send_header("Cross-Origin-Embedder-Policy", "credentialless")
        super().end_headers()

    def log_message(self, format: str, *args) -> None:  # noqa: A002, ANN002 (quiet: the viewer fetches hundreds of files)
        pass


def port_is_free(port: int) -> bool:
    """Whether 127.0.0.1:``port`` can be bound (a bind, not a connect: see the module's docstring)."""
    with socket.socket() as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # a closed server's TIME_WAIT is free
        try:
            sock.bind(("127.0.0.1", port))
        except OSError:
            return False
        return True


def wait_for_bridge(run_dir: Path, run: subprocess.Popen, timeout_s: float) -> float:
    """Monotonic time at which the bridge says it serves its WebSocket (its stdout, in the run directory)."""
    stdout_path = run_dir / "logs" / "foxglove_bridge.stdout"
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if run.poll() is not None:
            raise SystemExit(f"the run ended (exit {run.returncode}) before the bridge served; see {run_dir}")
        if stdout_path.is_file() and BRIDGE_UP in stdout_path.read_text(errors="replace"):
            return time.monotonic()
        time.sleep(0.1)
    raise SystemExit(f"the bridge did not serve within {timeout_s} s; see {stdout_path}")


def page_text(page) -> str:  # noqa: ANN001
    """The page's text without line breaks: the viewer's title splits a long name over two elements
    (truncated in the middle), so ``inner_text`` puts a line break inside "passive-haptics foxglove_bridge"."""
    return page.inner_text("body").replace("\n", "")


def wait_for_mark(relay: "Relay", run: subprocess.Popen, timeout_s: float) -> float | None:
    """Monotonic time at which the relay passed on the bridge's marker line to the viewer, or None (the run ended,
    or the viewer connected too late to be sent it)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and run.poll() is None:
        if relay.marked.wait(0.05):
            return relay.marked_s
    return None


class Relay:
    """A loopback TCP relay between the viewer and the bridge: what the viewer's address is.

    It accepts the viewer's connection at once and holds it (the HTTP upgrade request waits in the socket)
    until a bridge serves (``serve(port)``), so the viewer connects the moment the bridge is up rather than
    at its next retry, up to 3 s later; and ``freeze()`` stops passing on what the bridge sends (it is read
    and dropped: the bridge and the run go on as before), so that headless Chromium on software WebGL,
    seconds behind the stream on a loaded machine, can draw all it was sent by that moment. Bytes pass
    unchanged: the viewer speaks to the bridge itself.
    """

    HOLD_S = 8.0  # the viewer gives up on a connection after 10 s

    def __init__(self, port: int, marker: bytes):
        self.listener = socket.create_server(("127.0.0.1", port))
        self.bridge_port: int | None = None
        self.up = threading.Event()
        self.frozen = threading.Event()
        self.marker = marker  # bytes of a log line the bridge sends (JSON: as they are in its WebSocket frames)
        self.marked = threading.Event()
        self.marked_s = 0.0
        threading.Thread(target=self._accept, daemon=True).start()

    def serve(self, bridge_port: int) -> None:
        self.frozen.clear()
        self.marked.clear()
        self.bridge_port = bridge_port
        self.up.set()

    def down(self) -> None:
        self.up.clear()

    def freeze(self) -> None:
        self.frozen.set()

    def close(self) -> None:
        self.listener.close()

    def _accept(self) -> None:
        while True:
            try:
                viewer, _ = self.listener.accept()
            except OSError:
                return  # closed
            threading.Thread(target=self._connect, args=(viewer,), daemon=True).start()

    def _connect(self, viewer: socket.socket) -> None:
        try:
            if not self.up.wait(self.HOLD_S):
                viewer.close()
                return
            bridge = socket.create_connection(("127.0.0.1", self.bridge_port))
        except OSError:
            viewer.close()
            return
        threading.Thread(target=self._pump, args=(viewer, bridge), daemon=True).start()
        chunks: queue.SimpleQueue[bytes | None] = queue.SimpleQueue()
        threading.Thread(target=self._write, args=(chunks, viewer), daemon=True).start()
        self._read_bridge(bridge, chunks)

    def _read_bridge(self, bridge: socket.socket, chunks: "queue.SimpleQueue[bytes | None]") -> None:
        """The bridge's stream as it comes (its sends never wait on the viewer), into ``chunks``, until frozen."""
        tail = b""
        try:
            while data := bridge.recv(1 << 16):
                if not self.marked.is_set() and self.marker in tail + data:
                    self.marked_s = time.monotonic()
                    self.marked.set()
                tail = data[-len(self.marker):]
                if not self.frozen.is_set():
                    chunks.put(data)
        except OSError:
            pass
        if not self.frozen.is_set():  # frozen: the viewer keeps its connection (and its view) when the run ends
            chunks.put(None)

    @staticmethod
    def _write(chunks: "queue.SimpleQueue[bytes | None]", viewer: socket.socket) -> None:
        try:
            while (data := chunks.get()) is not None:
                viewer.sendall(data)
        except OSError:
            pass
        Relay._close(viewer)

    @staticmethod
    def _pump(viewer: socket.socket, bridge: socket.socket) -> None:
        try:
            while data := viewer.recv(1 << 16):
                bridge.sendall(data)
        except OSError:
            pass
        Relay._close(bridge)

    @staticmethod
    def _close(*socks: socket.socket) -> None:
        for sock in socks:
            try:
                sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass


def niced(executable: str, niceness: int, work_dir: Path) -> str:
    """A wrapper that runs ``executable`` under ``nice -n niceness`` (Playwright takes one program to start)."""
    if niceness == 0:
        return executable
    wrapper = work_dir / "chromium-niced"
    wrapper.write_text(f'#!/bin/sh\nexec nice -n {niceness} {shlex.quote(executable)} "$@"\n')
    wrapper.chmod(0o755)
    return str(wrapper)


def viewer_url(http_port: int, **params: str) -> str:
    return f"http://127.0.0.1:{http_port}/?" + urllib.parse.urlencode(params)


def rfc3339(time_ns: int) -> str:
    seconds, nanoseconds = divmod(time_ns, 1_000_000_000)
    stamp = datetime.datetime.fromtimestamp(seconds, tz=datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%S")
    return f"{stamp}.{nanoseconds:09d}Z"


def first_scene_time_ns(mcap_path: Path) -> int:
    with mcap_path.open("rb") as fh:
        for _, _, message in make_reader(fh).iter_messages(topics=[SCENE_TOPIC]):
            return message.log_time
    raise SystemExit(f"{mcap_path}: no {SCENE_TOPIC} message")


def save_png(page, out_path: Path) -> None:  # noqa: ANN001 (a playwright Page)
    page.screenshot(path=str(out_path))
    if out_path.stat().st_size > PNG_LIMIT_BYTES:
        from PIL import Image  # matplotlib's dependency; a palette keeps a UI screenshot small

        Image.open(out_path).convert("RGB").quantize(colors=256).save(out_path, optimize=True)
    print(f"{out_path}  {out_path.stat().st_size // 1000} kB")


def settle(page, seconds: float) -> None:  # noqa: ANN001
    page.wait_for_timeout(seconds * 1000)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("viewer", type=Path, nargs="?",
                    help="the built web viewer (Lichtblick: web/.webpack); default $LICHTBLICK_DIR/web/.webpack")
    ap.add_argument("--out-dir", type=Path, default=Path("docs/figures"))
    ap.add_argument("--http-port", type=int, default=8080, help="port the viewer is served on (127.0.0.1)")
    ap.add_argument("--viz-port", type=int, default=8765,
                    help="the viewer's WebSocket address (the relay, see Relay; its title shows ws://127.0.0.1:PORT)")
    ap.add_argument("--bridge-port", type=int, default=8764, help="the bridge's own port (viz_port of the run)")
    ap.add_argument("--at-s", type=float, default=3.0,
                    help="seconds into the hand's script for both screenshots (it slides along the wall from 2 to 3.5 s)")
    ap.add_argument("--attempts", type=int, default=4, help="runs to try for a viewer connected before the slide")
    ap.add_argument("--catch-up-s", type=float, default=8.0,
                    help="live: seconds the viewer is given to draw what it was sent by --at-s (the relay passes nothing more on)")
    ap.add_argument("--only", choices=("live", "log"), help="take only the live view's or the recorded run's screenshot")
    ap.add_argument("--chromium-nice", type=int, default=15,
                    help="niceness of Chromium (the realtime run keeps its own: the viewer should not starve its loop)")
    ap.add_argument("--chromium", default="/usr/bin/chromium")
    ap.add_argument("--width", type=int, default=1600)
    ap.add_argument("--height", type=int, default=900)
    ap.add_argument("--keep", action="store_true", help="keep the run directory (printed)")
    args = ap.parse_args()
    if args.viewer is None:
        if not os.environ.get("LICHTBLICK_DIR"):
            ap.error("viewer: give the built viewer's directory, or set LICHTBLICK_DIR to Lichtblick's checkout")
        args.viewer = Path(os.environ["LICHTBLICK_DIR"]) / "web" / ".webpack"

    from playwright.sync_api import sync_playwright  # not a project dependency

    if not (args.viewer / "index.html").is_file():
        raise SystemExit(f"{args.viewer}: no index.html (give the built viewer's directory)")
    for port in (args.http_port, args.viz_port, args.bridge_port):
        if not port_is_free(port):
            raise SystemExit(f"port {port} on 127.0.0.1 is in use")
    bridge_port = args.bridge_port
    args.out_dir.mkdir(parents=True, exist_ok=True)
    work_dir = Path(tempfile.mkdtemp(prefix="viewer_screenshot_"))
    run_dir = work_dir / "run"
    export_path = work_dir / "foxglove.mcap"

    ViewerHandler.extra_files = {LAYOUT_PATH: Path(LAYOUT_FILE), EXPORT_PATH: export_path}
    server = http.server.ThreadingHTTPServer(
        ("127.0.0.1", args.http_port), functools.partial(ViewerHandler, directory=str(args.viewer)))
    threading.Thread(target=server.serve_forever, daemon=True).start()
    layout_url = f"http://127.0.0.1:{args.http_port}{LAYOUT_PATH}"
    run = None
    relay = Relay(args.viz_port, SLIDE_LINE.encode()) if args.only != "log" else None
    status = 0
    try:
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=niced(args.chromium, args.chromium_nice, work_dir),
                                         headless=True, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": args.width, "height": args.height})

            # The live view: the viewer, on the relay's address, connects the moment the bridge serves (shortly
            # before the graph runs); --at-s into the hand's script (timed from the slide's log line in the
            # bridge's stream) the relay stops passing on what the bridge sends, the viewer draws what it had by
            # then, and the screenshot is taken if that view shows the bridge's log lines up to the slide. Otherwise the run is repeated, on the page loaded anew (the last run's
            # view stays on the page: its name, its log lines).
            live_url = viewer_url(args.http_port, **{"ds": "foxglove-websocket",
                                                    "ds.url": f"ws://127.0.0.1:{args.viz_port}",
                                                    "layoutUrl": layout_url})
            for attempt in range(1, args.attempts + 1):
                shutil.rmtree(run_dir, ignore_errors=True)
                if args.only != "log":
                    page.goto(live_url)
                    page.wait_for_selector("canvas", timeout=120_000)
                run = subprocess.Popen(
                    [sys.executable, "-m", "passive_haptics.cli", "launch", "virtual_wall", "viz=foxglove",
                     f"viz_port={bridge_port}", "--run-dir", str(run_dir), "--no-console", "--quiet"],
                    stdout=subprocess.DEVNULL)
                if args.only == "log":
                    break
                up_s = wait_for_bridge(run_dir, run, timeout_s=120)
                relay.serve(bridge_port)
                # timed from the bridge's own stream: the hand's "phase slide" log line, as the relay passes it on
                slide_s = wait_for_mark(relay, run, timeout_s=120)
                if slide_s is not None:
                    time.sleep(max(0.0, slide_s + args.at_s - SLIDE_START_S - time.monotonic()))
                relay.freeze()  # what the viewer was sent by the moment, drawn at its own pace
                settle(page, args.catch_up_s)
                text = page_text(page)
                taken = slide_s is not None and all(needle in text for needle in VIEW_UP + (SLIDE_LINE,))
                print(f"attempt {attempt}: " + (f"the view {args.at_s} s into the hand's script" if taken else
                                                "no view of the slide (the viewer connected after it began)")
                      + f"; the bridge served {time.monotonic() - up_s:.1f} s ago")
                if taken:
                    save_png(page, args.out_dir / "foxglove_live.png")
                relay.down()
                if run.wait(timeout=300) != 0:
                    raise SystemExit(f"the run failed (exit {run.returncode}); see {run_dir}")
                if taken:
                    break
            else:  # the recorded run is still shown below, from the last run's log
                print(f"no live screenshot: the viewer was not connected before the hand's slide in "
                      f"{args.attempts} runs (the bridge's log: {run_dir / 'logs' / 'foxglove_bridge.stderr'})",
                      file=sys.stderr)
                status = 1
            if run.wait(timeout=300) != 0:
                raise SystemExit(f"the run failed (exit {run.returncode}); see {run_dir}")
            if args.only == "live":
                browser.close()
                return status

            subprocess.run([sys.executable, "-m", "passive_haptics.cli", "log", "export", str(run_dir / "log.mcap"),
                            "--format", "foxglove", "--out", str(export_path)], check=True, stdout=subprocess.DEVNULL)
            seek_ns = first_scene_time_ns(export_path) + round(args.at_s * 1e9)
            page.goto(viewer_url(args.http_port, **{"ds": "remote-file",
                                                   "ds.url": f"http://127.0.0.1:{args.http_port}{EXPORT_PATH}",
                                                   "layoutUrl": layout_url, "time": rfc3339(seek_ns)}))
            page.wait_for_selector("canvas", timeout=120_000)
            settle(page, 20.0)  # the plot loads the whole file in the background
            save_png(page, args.out_dir / "foxglove_log.png")
            browser.close()
    finally:
        if run is not None and run.poll() is None:
            run.terminate()
            run.wait(timeout=30)
        server.shutdown()
        if relay is not None:
            relay.close()
        if args.keep:
            print(f"run directory: {work_dir}")
        else:
            shutil.rmtree(work_dir, ignore_errors=True)
    return status


if __name__ == "__main__":
    raise SystemExit(main())
