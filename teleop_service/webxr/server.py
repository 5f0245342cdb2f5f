"""The headset's HTTPS + websocket server, in a background thread with its own asyncio loop.

``GET /`` serves the WebXR page (``static/``), ``wss://<host>:<port>/ws`` receives its state messages
(``protocol.py``). The server keeps only the newest valid state and its receive time; invalid messages
are counted and logged (rate limited) with the reason, and answered with an error, never raised.

Pairing: the server makes a one-time code when it starts and logs the page's address with it
(``https://<host>:<port>/?pair=<code>``, as Jupyter prints its token); the page passes the code on to
the websocket. A websocket without the code, from another origin or without an Origin header (not a
browser page), or while another headset is connected, is refused, counted and logged. One operator at
a time.

The robot's camera (``offer_frame``, from any thread) and the operator's status (``set_status``) go the
other way, to the connected page: each kept as the newest one only, so a page that reads slowly gets
fewer frames, never older ones. Frames are JPEG-encoded off the event loop, at most
``CameraLimits.max_fps`` a second and ``max_width`` wide (``camera.py`` has the message's layout).
"""

from __future__ import annotations

import asyncio
import hmac
import json
import logging
import secrets
import ssl
import threading
import time
from dataclasses import dataclass
from http import HTTPStatus
from pathlib import Path
from urllib.parse import parse_qs, urlsplit

from pydantic import ValidationError
from websockets.asyncio.server import ServerConnection, serve
from websockets.datastructures import Headers
from websockets.exceptions import ConnectionClosed
from websockets.http11 import Request, Response

from services.logs import RateLimitedLog, get_logger, log_event
from teleop_service.webxr.camera import CameraImage, CameraLimits, encode_jpeg, frame_packet
from teleop_service.webxr.protocol import StateMessage, parse_state

STATIC_DIR = Path(__file__).parent / "static"
WS_PATH = "/ws"
DEFAULT_PORT = 8443
# One state message is ~500 bytes; anything far larger is not from our page.
MAX_MESSAGE_BYTES = 64 * 1024
_CONTENT_TYPES = {".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8",
                  ".css": "text/css; charset=utf-8"}


@dataclass(frozen=True)
class Snapshot:
    message: StateMessage | None  # the newest valid state
    received_at: float  # time.monotonic() when it arrived (-inf if none yet)
    clients: int  # websocket connections open now
    received: int  # valid messages so far
    rejected: int  # invalid messages so far
    refused: int = 0  # websocket connections refused (no or a wrong pairing code, another origin, busy)
    frames_offered: int = 0  # camera frames handed to the server
    frames_sent: int = 0  # camera frames sent to a page
    frames_skipped: int = 0  # frames replaced by a newer one before a connected page could take them


class WebXRServer:
    def __init__(self, certfile: Path, keyfile: Path, host: str = "0.0.0.0", port: int = DEFAULT_PORT,
                 static_dir: Path = STATIC_DIR, pairing_code: str | None = None,
                 camera_limits: CameraLimits = CameraLimits()) -> None:
        self.host, self.port = host, port  # port 0 picks a free one; ``port`` is the bound one after start
        self.pairing_code = pairing_code or secrets.token_urlsafe(12)
        self.static_dir = Path(static_dir).resolve()
        self._ssl = ssl.create_default_context(ssl.Purpose.CLIENT_AUTH)
        self._ssl.load_cert_chain(certfile, keyfile)
        self._log = get_logger("teleop.webxr")
        self._bad_log = RateLimitedLog(self._log, interval_s=1.0)
        self._lock = threading.Lock()
        self._message: StateMessage | None = None
        self._received_at = float("-inf")
        self._clients = self._received = self._rejected = self._refused = 0
        self._reserved: set[int] = set()  # id() of connections holding the one operator slot
        self.camera_limits = camera_limits
        # What goes to the page: the newest of each, with a count that tells a sender what is new.
        self._frame: CameraImage | None = None
        self._frames_offered = self._frames_sent = self._frames_skipped = 0
        self._status: dict | None = None
        self._status_version = 0
        self._wakeups: set[asyncio.Event] = set()  # one per connection's sender, set when something is new
        self._thread: threading.Thread | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Future[None] | None = None

    # --- state, thread-safe -------------------------------------------------------------------------

    def snapshot(self) -> Snapshot:
        with self._lock:
            return Snapshot(self._message, self._received_at, self._clients, self._received, self._rejected,
                            self._refused, self._frames_offered, self._frames_sent, self._frames_skipped)

    def offer_frame(self, frame: CameraImage) -> None:
        """Hand over the newest camera frame (any thread; quick: the encoding happens when it is sent)."""
        with self._lock:
            self._frame = frame
            self._frames_offered += 1
        self._wake_senders()

    def set_status(self, status: dict) -> None:
        """The operator's status for the page (any thread); sent when it changes."""
        with self._lock:
            if status == self._status:
                return
            self._status = status
            self._status_version += 1
        self._wake_senders()

    def _wake_senders(self) -> None:
        loop = self._loop
        if loop is None or loop.is_closed():
            return
        with self._lock:
            wakeups = list(self._wakeups)
        for wakeup in wakeups:
            try:
                loop.call_soon_threadsafe(wakeup.set)
            except RuntimeError:  # the loop closed meanwhile: the server is stopping
                return

    def ingest(self, text: str | bytes) -> dict:
        """Validate and keep one message; return the reply for the page. Never raises on bad input."""
        try:
            msg = parse_state(text)
        except (ValidationError, ValueError) as err:
            reason = _reason(err)
            with self._lock:
                self._rejected += 1
                rejected = self._rejected
            self._bad_log.log("bad", logging.WARNING, "webxr.bad_message", reason=reason, rejected=rejected)
            return {"type": "error", "reason": reason}
        now = time.monotonic()
        with self._lock:
            # Frames may overtake each other only across connections; keep the newest arrival regardless.
            self._message, self._received_at = msg, now
            self._received += 1
        return {"type": "ack", "seq": msg.seq, "t": msg.t}

    # --- lifecycle ----------------------------------------------------------------------------------

    def start(self) -> None:
        """Start listening; returns once the socket is bound (raises if it cannot be)."""
        if self._thread is not None:
            raise RuntimeError("server already started")
        started = threading.Event()
        failure: list[BaseException] = []

        def run() -> None:
            loop = asyncio.new_event_loop()
            self._loop = loop
            try:
                loop.run_until_complete(self._serve(started))
            except BaseException as err:  # surface bind errors to start()'s caller
                failure.append(err)
            finally:
                started.set()
                loop.close()

        self._thread = threading.Thread(target=run, name="webxr-server", daemon=True)
        self._thread.start()
        started.wait()
        if failure:
            self._thread.join()
            self._thread = None
            raise failure[0]

    def stop(self) -> None:
        """Close every connection (code 1001, so pages reconnect) and the listening socket."""
        if self._thread is None:
            return
        loop, stop = self._loop, self._stop
        if loop is not None and stop is not None and not loop.is_closed():
            loop.call_soon_threadsafe(lambda: stop.done() or stop.set_result(None))
        self._thread.join(timeout=5.0)
        self._thread = None
        with self._lock:
            self._clients = 0
            self._reserved.clear()

    def __enter__(self) -> WebXRServer:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def url(self) -> str:
        """The page's address with the pairing code: what the operator opens in the headset."""
        host = "localhost" if self.host in ("0.0.0.0", "::", "") else self.host
        return f"https://{host}:{self.port}/?pair={self.pairing_code}"

    async def _serve(self, started: threading.Event) -> None:
        self._stop = asyncio.get_running_loop().create_future()
        async with serve(self._handle, self.host, self.port, ssl=self._ssl, process_request=self._http,
                         process_response=self._after_handshake,
                         max_size=MAX_MESSAGE_BYTES, ping_interval=5, ping_timeout=5) as server:
            self.port = server.sockets[0].getsockname()[1]
            log_event(self._log, logging.INFO, "webxr.listening", url=self.url)
            started.set()
            await self._stop
            server.close(close_connections=True)
            await server.wait_closed()

    # --- connections --------------------------------------------------------------------------------

    async def _handle(self, ws: ServerConnection) -> None:
        # The handshake's check reserved this connection's slot (``_refusal``), so no second headset
        # can pass the check while this one is between its handshake and this handler.
        log_event(self._log, logging.INFO, "webxr.connected", peer=ws.remote_address)
        wakeup = asyncio.Event()
        with self._lock:
            self._wakeups.add(wakeup)
        sender = asyncio.create_task(self._send_to_page(ws, wakeup))
        try:
            async for text in ws:
                await ws.send(json.dumps(self.ingest(text)))
        except ConnectionClosed:
            pass
        finally:
            with self._lock:
                self._wakeups.discard(wakeup)
            sender.cancel()
            self._release(ws)
            log_event(self._log, logging.INFO, "webxr.disconnected", peer=ws.remote_address)

    async def _send_to_page(self, ws: ServerConnection, wakeup: asyncio.Event) -> None:
        """Push the newest status and camera frame to one page whenever they change; a frame comes at
        most every 1/max_fps s, and while one is being sent newer ones replace each other unsent."""
        sent_status, sent_frame, last_sent_at, offered_at_send = 0, None, float("-inf"), 0
        period = 1.0 / self.camera_limits.max_fps
        wakeup.set()  # what is there already goes out at once
        try:
            while True:
                await wakeup.wait()
                wakeup.clear()
                with self._lock:
                    status, status_version = self._status, self._status_version
                if status is not None and status_version != sent_status:
                    sent_status = status_version
                    await ws.send(json.dumps(status))
                with self._lock:
                    frame = self._frame
                if frame is None or frame is sent_frame:
                    continue
                wait = last_sent_at + period - time.monotonic()
                if wait > 0:
                    await asyncio.sleep(wait)
                    wakeup.set()  # look again: a newer frame may have come meanwhile
                    continue
                with self._lock:
                    frame, offered = self._frame, self._frames_offered
                    if sent_frame is not None:  # every frame since the last one sent, but this one, was skipped
                        self._frames_skipped += max(0, offered - offered_at_send - 1)
                offered_at_send = offered
                sent_frame, last_sent_at = frame, time.monotonic()
                try:
                    jpeg, width, height = await asyncio.to_thread(encode_jpeg, frame.image, self.camera_limits)
                except ValueError as err:
                    self._bad_log.log("frame", logging.WARNING, "webxr.bad_frame", camera=frame.camera, reason=str(err))
                    continue
                age_ms = (time.time_ns() - frame.capture_wall_ns) / 1e6
                await ws.send(frame_packet(frame, jpeg, width, height, age_ms))
                with self._lock:
                    self._frames_sent += 1
        except ConnectionClosed:
            pass

    def _release(self, connection: ServerConnection) -> None:
        with self._lock:
            if id(connection) in self._reserved:
                self._reserved.discard(id(connection))
                self._clients = max(0, self._clients - 1)

    def _after_handshake(self, connection: ServerConnection, request: Request, response: Response) -> None:
        """A reserved handshake that did not end in 101 never reaches the handler: free its slot here."""
        if response.status_code != HTTPStatus.SWITCHING_PROTOCOLS:
            self._release(connection)

    def _http(self, connection: ServerConnection, request: Request) -> Response | None:
        """Plain HTTPS requests get the static page; the websocket path goes on to the handshake."""
        path = urlsplit(request.path).path
        if path == WS_PATH:
            refusal = self._refusal(connection, request)
            if refusal is None:
                return None
            status, reason = refusal
            with self._lock:
                self._refused += 1
                refused = self._refused
            log_event(self._log, logging.WARNING, "webxr.refused", peer=connection.remote_address, reason=reason,
                      refused=refused)
            return connection.respond(status, f"{reason}\n")
        name = "index.html" if path in ("/", "") else path.lstrip("/")
        file = (self.static_dir / name).resolve()
        if (file.parent != self.static_dir or not file.is_file()
                or file.suffix not in _CONTENT_TYPES or request.headers.get("Upgrade")):
            return connection.respond(HTTPStatus.NOT_FOUND, "not found\n")
        body = file.read_bytes()
        headers = Headers([("Content-Type", _CONTENT_TYPES[file.suffix]), ("Content-Length", str(len(body))),
                           ("Cache-Control", "no-store"), ("Connection", "close")])
        return Response(HTTPStatus.OK.value, HTTPStatus.OK.phrase, headers, body)

    def _refusal(self, connection: ServerConnection, request: Request) -> tuple[HTTPStatus, str] | None:
        """Why a websocket request may not drive the robot, or None."""
        origin = request.headers.get("Origin")
        # Only our own page: not a cross-origin page in the same browser, nor a script without a browser.
        if origin is None or urlsplit(origin).netloc != request.headers.get("Host"):
            return HTTPStatus.FORBIDDEN, "websocket refused: not from the headset page's origin"
        code = parse_qs(urlsplit(request.path).query).get("pair", [""])[0]
        if not hmac.compare_digest(code.encode(), self.pairing_code.encode()):
            return HTTPStatus.FORBIDDEN, "websocket refused: pairing code missing or wrong (open the address the terminal printed)"
        with self._lock:  # check and reserve in one step: two handshakes at once cannot both pass
            if self._clients > 0:
                return HTTPStatus.CONFLICT, "websocket refused: another headset is driving"
            self._clients += 1
            self._reserved.add(id(connection))
        return None


def _reason(err: Exception) -> str:
    if isinstance(err, ValidationError):
        first = err.errors()[0]
        where = ".".join(str(p) for p in first["loc"]) or "message"
        more = f" (+{err.error_count() - 1} more)" if err.error_count() > 1 else ""
        return f"{where}: {first['msg']}{more}"
    return str(err)
