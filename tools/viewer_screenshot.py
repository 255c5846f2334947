"""Screenshots of the live view and of an exported log in a Foxglove-protocol viewer (Lichtblick's web app).

    python tools/viewer_screenshot.py /work/lichtblick-src/web/.webpack --out-dir docs/figures

What it does, as a person would: serves the built viewer on 127.0.0.1, starts
``phd launch virtual_wall viz=foxglove`` (realtime), opens the viewer in
headless Chromium on the bridge's WebSocket with the project's layout
(``passive_haptics/records/foxglove_layout.json``, imported by the viewer's
``layoutUrl``), screenshots it while the hand slides along the wall
(``foxglove_live.png``); then ``phd log export --format foxglove`` of that
run's log, the export opened as a remote file with the same layout and seeked
to the same moment (``foxglove_log.png``).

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

Exit status 1 when the live view did not come up in ``--attempts`` runs (the
recorded run's screenshot is still taken, from the last run's log).
"""

from __future__ import annotations

import argparse
import datetime
import functools
import http.server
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
    with socket.socket() as sock:
        return sock.connect_ex(("127.0.0.1", port)) != 0


def wait_for_port(port: int, run: subprocess.Popen, timeout_s: float) -> float:
    """Wall time (monotonic) at which the bridge's port accepts connections."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if run.poll() is not None:
            raise SystemExit(f"the run ended (exit {run.returncode}) before port {port} opened")
        if not port_is_free(port):
            return time.monotonic()
        time.sleep(0.05)
    raise SystemExit(f"port {port} did not open within {timeout_s} s")


def wait_for_view(page, run: subprocess.Popen, timeout_s: float) -> float | None:  # noqa: ANN001
    """Monotonic time at which the viewer shows the bridge's server name and a log line, or None."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and run.poll() is None:
        text = page.inner_text("body")
        if "passive-haptics foxglove_bridge" in text and "INFO]" in text:
            return time.monotonic()
        page.wait_for_timeout(200)
    return None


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
    ap.add_argument("viewer", type=Path, help="the built web viewer (Lichtblick: web/.webpack)")
    ap.add_argument("--out-dir", type=Path, default=Path("docs/figures"))
    ap.add_argument("--http-port", type=int, default=8080, help="port the viewer is served on (127.0.0.1)")
    ap.add_argument("--viz-port", type=int, default=8765, help="the bridge's WebSocket port (viz_port)")
    ap.add_argument("--at-s", type=float, default=3.0,
                    help="seconds into the run for both screenshots (the hand slides along the wall from 2 to 3.5 s)")
    ap.add_argument("--attempts", type=int, default=4, help="runs to try for a view that is up before --at-s")
    ap.add_argument("--chromium", default="/usr/bin/chromium")
    ap.add_argument("--width", type=int, default=1600)
    ap.add_argument("--height", type=int, default=900)
    ap.add_argument("--keep", action="store_true", help="keep the run directory (printed)")
    args = ap.parse_args()

    from playwright.sync_api import sync_playwright  # not a project dependency

    if not (args.viewer / "index.html").is_file():
        raise SystemExit(f"{args.viewer}: no index.html (give the built viewer's directory)")
    for port in (args.http_port, args.viz_port):
        if not port_is_free(port):
            raise SystemExit(f"port {port} on 127.0.0.1 is in use")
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
    status = 0
    try:
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=args.chromium, headless=True, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": args.width, "height": args.height})

            # The live view: the viewer waits on the bridge's address (it retries every 3 s), so it connects
            # early in the run, or late, or (handshakes that fail, see docs/visualization.md) not at all: a run
            # whose view came up too late for the slide is run again, the page staying open.
            page.goto(viewer_url(args.http_port, **{"ds": "foxglove-websocket",
                                                   "ds.url": f"ws://127.0.0.1:{args.viz_port}",
                                                   "layoutUrl": layout_url}))
            page.wait_for_selector("canvas", timeout=120_000)
            for attempt in range(1, args.attempts + 1):
                shutil.rmtree(run_dir, ignore_errors=True)
                run = subprocess.Popen(
                    [sys.executable, "-m", "passive_haptics.cli", "launch", "virtual_wall", "viz=foxglove",
                     f"viz_port={args.viz_port}", "--run-dir", str(run_dir), "--no-console", "--quiet"],
                    stdout=subprocess.DEVNULL)
                opened_s = wait_for_port(args.viz_port, run, timeout_s=120)
                connected_s = wait_for_view(page, run, timeout_s=args.at_s + 20)
                late = connected_s is None or connected_s - opened_s > args.at_s - 0.5
                print(f"attempt {attempt}: " + ("no view" if connected_s is None else
                                                f"the view came up {connected_s - opened_s:.1f} s into the run"))
                if connected_s is not None and (not late or attempt == args.attempts):
                    settle(page, max(1.5, opened_s + args.at_s - time.monotonic()))
                    save_png(page, args.out_dir / "foxglove_live.png")
                if run.wait(timeout=300) != 0:
                    raise SystemExit(f"the run failed (exit {run.returncode}); see {run_dir}")
                if connected_s is not None and (not late or attempt == args.attempts):
                    break
            else:  # the recorded run is still shown below, from the last run's log
                print(f"no live screenshot: the viewer never showed the live view in {args.attempts} runs "
                      f"(the bridge's log: {run_dir / 'logs' / 'foxglove_bridge.stderr'})", file=sys.stderr)
                status = 1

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
        if args.keep:
            print(f"run directory: {work_dir}")
        else:
            shutil.rmtree(work_dir, ignore_errors=True)
    return status


if __name__ == "__main__":
    raise SystemExit(main())
