"""Render a rerun recording (.rrd) in rerun's own web viewer, headless, and save a PNG.

    python eval/viewer_screenshot.py eval/reach/rollouts.rrd --out docs/recording.png

It serves the file with the rerun CLI of this environment (``rerun FILE --serve-web``, on free local
ports), opens the viewer in headless Chromium with SwiftShader's software WebGL (no GPU or display
needed), waits for it to draw, and takes a screenshot of the whole viewer with its default blueprint.

This is an evaluation tool, not a dependency of the package or its tests. It needs the system
Chromium and Playwright, and uses the system browser (it never downloads Playwright's own)::

    apt-get install -y chromium          # Debian's package: /usr/bin/chromium
    .venv/bin/pip install playwright     # no `playwright install`: the system chromium is used
"""

from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import socket
import subprocess
import sys
import time
import urllib.parse
import urllib.request
from pathlib import Path

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    "--use-angle=swiftshader", "--use-gl=angle", "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist",
]
INSTALL = ("install them with:\n    apt-get install -y chromium\n    .venv/bin/pip install playwright\n"
           "(Playwright drives the system chromium; `playwright install` is not needed)")


def missing_requirements(chromium: str) -> list[str]:
    """What this script needs and cannot find: the chromium binary, the playwright package, rerun."""
    missing = []
    if not (Path(chromium).is_file() or shutil.which(chromium)):
        missing.append(f"chromium (no executable at {chromium}; Debian package `chromium`)")
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        missing.append("playwright (Python package, `pip install playwright`)")
    if rerun_cli() is None:
        missing.append("the rerun CLI (from the rerun-sdk package)")
    return missing


def rerun_cli() -> str | None:
    beside = Path(sys.executable).with_name("rerun")
    return str(beside) if beside.is_file() else shutil.which("rerun")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_http(url: str, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while True:
        try:
            with urllib.request.urlopen(url, timeout=2):
                return
        except OSError:
            if time.monotonic() > deadline:
                raise TimeoutError(f"the rerun web viewer did not answer at {url} within {timeout:.0f} s") from None
            time.sleep(0.3)


@contextlib.contextmanager
def serve(rrd: Path, timeout: float):
    """``rerun FILE --serve-web`` on free local ports; yields the viewer URL that opens the file."""
    web, grpc = free_port(), free_port()
    proc = subprocess.Popen([rerun_cli(), str(rrd), "--serve-web", "--bind", "127.0.0.1",
                             "--web-viewer-port", str(web), "--port", str(grpc)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            env={**os.environ, "RERUN_ANALYTICS": "0"})
    try:
        wait_http(f"http://127.0.0.1:{web}/", timeout)
        source = urllib.parse.quote(f"rerun+http://127.0.0.1:{grpc}/proxy", safe="")
        yield f"http://127.0.0.1:{web}/?url={source}&renderer=webgl"
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()


def screenshot(rrd: Path, out: Path, width: int, height: int, settle: float, chromium: str,
               timeout: float = 60.0) -> Path:
    from playwright.sync_api import sync_playwright

    out.parent.mkdir(parents=True, exist_ok=True)
    with serve(rrd, timeout) as url, sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=chromium, args=CHROMIUM_ARGS, headless=True)
        try:
            page = browser.new_page(viewport={"width": width, "height": height})
            page.goto(url, wait_until="load", timeout=timeout * 1000)
            page.wait_for_selector("canvas", timeout=timeout * 1000)
            time.sleep(settle)  # the wasm viewer loads the file and SwiftShader draws in software
            page.screenshot(path=str(out))
        finally:
            browser.close()
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("rrd", type=Path, help="the recording to render")
    p.add_argument("--out", type=Path, required=True, help="PNG to write")
    p.add_argument("--width", type=int, default=1600)
    p.add_argument("--height", type=int, default=900)
    p.add_argument("--settle", type=float, default=20.0,
                   help="seconds to let the viewer load and draw before the screenshot (default 20)")
    p.add_argument("--chromium", default=CHROMIUM, help=f"the browser binary (default {CHROMIUM})")
    args = p.parse_args(argv)
    if not args.rrd.is_file():
        print(f"error: no recording at {args.rrd}", file=sys.stderr)
        return 2
    missing = missing_requirements(args.chromium)
    if missing:
        print("error: missing " + "; ".join(missing) + "\n" + INSTALL, file=sys.stderr)
        return 2
    path = screenshot(args.rrd, args.out, args.width, args.height, args.settle, args.chromium)
    print(f"wrote {path} ({path.stat().st_size / 1024:.0f} KiB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
