"""``chorus view --screenshot``: a saved view (.rrd) as Rerun's web viewer draws it, in headless Chromium.

The ``rerun`` of this environment's rerun-sdk serves the recording and its web viewer (``--serve-web``);
Chromium opens the page with WebGL on its software rasteriser (SwiftShader), so no display or GPU is
needed, and the screenshot is taken once the page has stopped changing: the recording is loaded and
drawn at its last time, with the blueprint it was saved with.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any
from urllib.parse import quote

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync", "--no-first-run"]
SERVER_START_S = 30.0
POLL_S = 1.0
SCREENSHOT_TIMEOUT_MS = 60_000


class ScreenshotError(RuntimeError):
    pass


@dataclass(frozen=True)
class ViewShot:
    seconds: float  # from opening the page until it settled (or the timeout)
    settled: bool  # False: the page still changed when the timeout came (the last frame is written)


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def _rerun_executable() -> str:
    # The script beside this interpreter: found even when the environment's bin/ is not on PATH.
    beside = Path(sys.executable).parent / "rerun"
    return str(beside) if beside.is_file() else "rerun"


def _wait_until_served(url: str, server: subprocess.Popen, log: IO[bytes]) -> None:
    deadline = time.monotonic() + SERVER_START_S
    while time.monotonic() < deadline:
        if server.poll() is not None:
            log.seek(0)
            raise ScreenshotError(f"the Rerun web viewer exited with code {server.returncode}: "
                                  f"{log.read().decode(errors='replace').strip()[-500:]}")
        try:
            with urllib.request.urlopen(url, timeout=2.0):
                return
        except (urllib.error.URLError, ConnectionError, TimeoutError):
            time.sleep(0.2)
    raise ScreenshotError(f"the Rerun web viewer did not answer at {url} within {SERVER_START_S:.0f} s")


def view_screenshot(rrd: Path, out: Path, size: tuple[int, int] = (1600, 900), chromium: Path = CHROMIUM,
                    settle_s: float = 8.0, timeout_s: float = 300.0) -> ViewShot:
    """Write ``out`` (PNG): the web viewer at ``size`` (width, height) once it has drawn the same frame
    for ``settle_s``, or its last frame at ``timeout_s``."""
    from playwright.sync_api import Error as BrowserError
    from playwright.sync_api import sync_playwright

    web_port, grpc_port = _free_port(), _free_port()
    log = tempfile.TemporaryFile()  # the server's output, read only if it fails (a pipe left unread could fill)
    # A session of its own: the ``rerun`` script runs the viewer binary as its child, and both must go.
    server = subprocess.Popen([_rerun_executable(), "--serve-web", str(rrd), "--web-viewer-port", str(web_port),
                               "--port", str(grpc_port)], stdout=log, stderr=subprocess.STDOUT,
                              start_new_session=True)
    try:
        page_url = f"http://127.0.0.1:{web_port}/"
        _wait_until_served(page_url, server, log)
        relay = quote(f"rerun+http://127.0.0.1:{grpc_port}/relay", safe="")
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=str(chromium), args=CHROMIUM_ARGS, headless=True)
            try:
                page = browser.new_page(viewport={"width": size[0], "height": size[1]})
                page.goto(f"{page_url}?url={relay}")
                frame, shot = _settled_frame(page, settle_s, timeout_s)
            finally:
                browser.close()
    except BrowserError as error:
        raise ScreenshotError(f"{chromium}: {str(error).strip().splitlines()[0]}") from None
    finally:
        _stop_group(server)
        log.close()
    out.write_bytes(frame)
    return shot


def _settled_frame(page: Any, settle_s: float, timeout_s: float) -> tuple[bytes, ViewShot]:
    """The page's screenshot once it has not changed for ``settle_s``, or the last at ``timeout_s``."""
    from playwright.sync_api import TimeoutError as PageBusy

    opened = time.monotonic()
    previous, unchanged_since, changes = b"", 0.0, 0
    while True:
        try:
            frame = page.screenshot(timeout=SCREENSHOT_TIMEOUT_MS)
        except PageBusy:  # loading a large recording on a software rasteriser keeps it busy
            frame = None
        now = time.monotonic()
        if frame is not None and frame != previous:
            previous, unchanged_since, changes = frame, now, changes + 1
        # The first frames are the page loading: settled only once it has drawn something else.
        elif frame is not None and changes >= 2 and now - unchanged_since >= settle_s:
            return previous, ViewShot(seconds=now - opened, settled=True)
        if now - opened >= timeout_s:
            if not previous:
                raise ScreenshotError(f"the page was still busy after {timeout_s:.0f} s: no screenshot")
            return previous, ViewShot(seconds=now - opened, settled=False)
        time.sleep(POLL_S)


def _stop_group(process: subprocess.Popen) -> None:
    """SIGTERM to the server's whole process group, then SIGKILL to whatever is left of it."""
    try:
        os.killpg(process.pid, signal.SIGTERM)
        process.wait(10.0)
    except subprocess.TimeoutExpired:
        pass
    except ProcessLookupError:
        return
    try:
        os.killpg(process.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    process.wait()
