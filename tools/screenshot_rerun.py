"""A screenshot of .rrd recordings as the Rerun web viewer draws them, in headless Chromium.

    python tools/screenshot_rerun.py out/demo/result/session.rrd [analytics.rrd ...] --out docs/rerun_view.png

1. The .rrd files are served over HTTP from 127.0.0.1 (a free port, CORS open for the viewer's
   page), and the web viewer that ships in rerun-sdk (`rerun --web-viewer`) is hosted on another
   free port of 127.0.0.1, with nothing else started (no gRPC server: the page fetches the files).
2. Headless Chromium (driven by playwright, the system's /usr/bin/chromium, a fresh profile, no
   GPU: the viewer draws with SwiftShader's WebGL) opens the page with every file as a `url`;
   files with the same recording id open as one recording (session.rrd with analytics.rrd).
3. Once the viewer has started: `--wait` seconds, then a screenshot every `--settle` seconds until
   two in a row are the same (the recording has streamed in and drawn; the software renderer on
   a busy machine can take a minute for a few MB), at most `--timeout` seconds.
4. The last one is written as a PNG (a 256-colour palette by default: tens of kB), under a
   temporary name and renamed. Everything started is stopped on the way out.

Needs `pip install playwright` (no browser download: `--chromium` points at the installed one)
and Chromium (`apt-get install chromium` on Debian).
"""

from __future__ import annotations

import argparse
import base64
import functools
import http.server
import io
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import urllib.parse
from pathlib import Path

CHROMIUM_FLAGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
                  "--disable-sync", "--no-first-run"]
_STARTED = "Wasm loaded. Starting app"  # what the viewer's loader prints once the app runs


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class _CorsFiles(http.server.SimpleHTTPRequestHandler):
    """Static files for a page on another port of 127.0.0.1; quiet."""

    def end_headers(self):
        self.send_header("Access-Control-Allow-Origin", "*")
        super().end_headers()

    def log_message(self, *args):
        pass


def serve_files(rrds: list[Path], folder: Path) -> tuple[http.server.ThreadingHTTPServer, list[str]]:
    """An HTTP server on 127.0.0.1 for `rrds` (linked into `folder`) and their URLs."""
    names = []
    for i, path in enumerate(rrds):
        name = f"{i}_{path.name}"
        (folder / name).symlink_to(path.resolve())
        names.append(name)
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), functools.partial(_CorsFiles, directory=str(folder)))
    threading.Thread(target=server.serve_forever, daemon=True).start()
    port = server.server_address[1]
    return server, [f"http://127.0.0.1:{port}/{urllib.parse.quote(n)}" for n in names]


def start_viewer(urls: list[str], log_path: Path) -> tuple[subprocess.Popen, str]:
    """The web viewer's page server on 127.0.0.1, and the page's URL opening `urls`."""
    rerun = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
    web = _free_port()
    cmd = [rerun, "--web-viewer", "--bind", "127.0.0.1", "--web-viewer-port", str(web), "--hide-welcome-screen", *urls]
    # Its own process group: the `rerun` script runs the viewer binary as a child, and stop()
    # ends both. BROWSER=true: the viewer asks the system to open its page; nothing should open.
    with open(log_path, "wb") as log:
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env={**os.environ, "BROWSER": "true"},
                                start_new_session=True)
    end = time.monotonic() + 30
    while True:
        if proc.poll() is not None:
            raise RuntimeError(f"the rerun viewer exited with {proc.returncode} before serving")
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", web)) == 0:
                break
        if time.monotonic() > end:
            stop(proc)
            raise RuntimeError(f"the rerun viewer did not listen on 127.0.0.1:{web} within 30 s")
        time.sleep(0.2)
    query = "&".join(f"url={urllib.parse.quote(u, safe='')}" for u in urls)
    return proc, f"http://127.0.0.1:{web}/?{query}&persist=0"


def stop(proc: subprocess.Popen) -> None:
    """End the viewer's process group (the script and the binary it started)."""
    try:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(10)
    except ProcessLookupError:
        return
    except subprocess.TimeoutExpired:
        pass
    try:  # whatever of the group outlived SIGTERM
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.wait()


def capture(url: str, size: tuple[int, int], wait_s: float, settle_s: float, timeout_s: float,
            chromium: str) -> tuple[bytes, float]:
    """Open `url` in headless Chromium; (the settled screenshot as PNG bytes, seconds it took)."""
    from playwright.sync_api import sync_playwright

    started = threading.Event()
    t0 = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="rerun-shot-") as profile, sync_playwright() as p:
        browser = p.chromium.launch_persistent_context(
            profile, executable_path=chromium, headless=True, args=CHROMIUM_FLAGS,
            viewport={"width": size[0], "height": size[1]})
        try:
            page = browser.pages[0] if browser.pages else browser.new_page()
            page.on("console", lambda m: started.set() if _STARTED in m.text else None)
            page.goto(url, wait_until="load", timeout=60_000)
            while not started.is_set():
                if time.monotonic() - t0 > timeout_s:
                    raise RuntimeError(f"the viewer at {url} did not start within {timeout_s:.0f} s")
                page.wait_for_timeout(500)
            page.wait_for_timeout(wait_s * 1000)
            # The CDP call, not page.screenshot: the software renderer keeps the page busy and
            # playwright's wait for a quiet frame would time out.
            cdp = browser.new_cdp_session(page)
            shot = lambda: base64.b64decode(cdp.send("Page.captureScreenshot", {"format": "png"})["data"])
            last = shot()
            while time.monotonic() - t0 < timeout_s:
                page.wait_for_timeout(settle_s * 1000)
                png = shot()
                if png == last:
                    break
                last = png
            else:
                print(f"screenshot_rerun: the view still changed after {timeout_s:.0f} s; writing the last picture",
                      file=sys.stderr)
        finally:
            browser.close()
    return last, time.monotonic() - t0


def write_png(png: bytes, out: Path, colors: int) -> None:
    from PIL import Image

    from sportcap.atomic import atomic_path

    image = Image.open(io.BytesIO(png)).convert("RGB")
    if colors:
        image = image.quantize(colors=colors, method=Image.Quantize.MEDIANCUT)
    with atomic_path(out) as tmp:
        image.save(tmp, optimize=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("rrd", nargs="+", type=Path, help=".rrd files, opened together")
    ap.add_argument("--out", required=True, type=Path, help="PNG to write")
    ap.add_argument("--size", default="1600x900", help="browser window, WIDTHxHEIGHT (default 1600x900)")
    ap.add_argument("--wait", type=float, default=10.0,
                    help="seconds after the viewer started before the first look (default 10)")
    ap.add_argument("--settle", type=float, default=8.0,
                    help="seconds between looks; two equal looks end it (default 8)")
    ap.add_argument("--timeout", type=float, default=300.0, help="most seconds in all (default 300)")
    ap.add_argument("--chromium", default="/usr/bin/chromium", help="Chromium executable (default /usr/bin/chromium)")
    ap.add_argument("--colors", type=int, default=256, help="palette size of the PNG (0: full colour; default 256)")
    args = ap.parse_args(argv)
    for path in args.rrd:
        if not path.is_file():
            print(f"screenshot_rerun: {path}: no such file", file=sys.stderr)
            return 1
    if not Path(args.chromium).is_file():
        print(f"screenshot_rerun: {args.chromium}: no Chromium there (apt-get install chromium, or --chromium PATH)",
              file=sys.stderr)
        return 1
    try:
        width, height = (int(v) for v in args.size.lower().split("x"))
    except ValueError:
        print(f"screenshot_rerun: --size {args.size!r}: expected WIDTHxHEIGHT, e.g. 1600x900", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="rerun-viewer-") as scratch:
        scratch = Path(scratch)
        (scratch / "files").mkdir()
        server, urls = serve_files(args.rrd, scratch / "files")
        try:
            proc, url = start_viewer(urls, scratch / "viewer.log")
            try:
                png, seconds = capture(url, (width, height), args.wait, args.settle, args.timeout, args.chromium)
            except BaseException:
                sys.stderr.write((scratch / "viewer.log").read_text(errors="replace")[-2000:])
                raise
            finally:
                stop(proc)
        finally:
            server.shutdown()
    write_png(png, args.out, args.colors)
    print(f"wrote {args.out} ({args.out.stat().st_size / 1024:.0f} kB, {width}x{height}, "
          f"settled after {seconds:.0f} s) "
          f"of {', '.join(map(str, args.rrd))}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
