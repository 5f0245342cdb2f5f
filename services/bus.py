"""The bus: one Zenoh session per process, typed publishers and subscribers, liveliness and queries.

Subscribers decode in Zenoh's callback thread and only ever append to a bounded buffer there, so a slow
or stuck consumer cannot stall the session or any other subscriber. Every rejected message is counted
by topic and reason and logged at most once a second per (topic, reason). A subscriber takes only
samples published on a key it declared (see ``admitted``).
"""

from __future__ import annotations

import errno
import json
import logging
import socket
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Callable, Generic, Literal, TypeVar

import zenoh

from schemas.codec import DecodeError, check_size, decode, encode, encoding_of, type_name_from_encoding
from schemas.messages import SCHEMA_VERSION, Header, Message, TraceHop
from schemas.robot_spec import RobotSpec
from schemas.self_description import BUS_TYPES
from services.logs import RateLimitedLog, get_logger, log_event

M = TypeVar("M", bound=Message)
T = TypeVar("T")
log = get_logger("bus")


@dataclass
class BusConfig:
    """How this process joins the network. Defaults: a peer on loopback, multicast scouting off."""

    mode: Literal["peer", "client", "router"] = "peer"
    connect: list[str] = field(default_factory=list)
    # A peer must listen somewhere for its host router to broker traffic between peers.
    listen: list[str] = field(default_factory=lambda: ["tcp/127.0.0.1:0"])
    multicast: bool = False
    # Gossip lets the router learn about (and broker between) the peers connected to it.
    gossip: bool = True
    overrides: dict[str, Any] = field(default_factory=dict)  # raw Zenoh config: "path/to/key" -> value
    # Publishers wait for room instead of dropping when the link is congested. Lockstep needs every
    # sample (the loop waits for each announced one); real time prefers the newest and drops.
    lossless: bool = False

    def to_zenoh(self) -> zenoh.Config:
        config = zenoh.Config()
        settings = {
            "mode": self.mode,
            "connect/endpoints": list(self.connect),
            "listen/endpoints": list(self.listen),
            "scouting/multicast/enabled": self.multicast,
            "scouting/gossip/enabled": self.gossip,
            **self.overrides,
        }
        for key, value in settings.items():
            config.insert_json5(key, json.dumps(value))
        return config


class BusStats:
    """Thread-safe counters shared by all publishers and subscribers of a bus."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.published: dict[str, int] = {}
        self.received: dict[str, int] = {}
        self.gaps: dict[str, int] = {}
        self.rejected: dict[str, dict[str, int]] = {}

    def count_published(self, key: str) -> None:
        with self._lock:
            self.published[key] = self.published.get(key, 0) + 1

    def count_received(self, key: str, gap: int) -> None:
        with self._lock:
            self.received[key] = self.received.get(key, 0) + 1
            if gap:
                self.gaps[key] = self.gaps.get(key, 0) + gap

    def count_rejected(self, key: str, reason: str) -> None:
        with self._lock:
            by_reason = self.rejected.setdefault(key, {})
            by_reason[reason] = by_reason.get(reason, 0) + 1

    def rejected_total(self) -> int:
        with self._lock:
            return sum(sum(r.values()) for r in self.rejected.values())

    def snapshot(self) -> dict[str, Any]:
        with self._lock:
            return {
                "published": dict(self.published),
                "received": dict(self.received),
                "sequence_gaps": dict(self.gaps),
                "rejected": {k: dict(v) for k, v in self.rejected.items()},
            }


@dataclass(frozen=True)
class Received(Generic[M]):
    message: M
    key: str
    received_ns: int  # wall clock at decode time


def sequence_gap(last: int | None, seq: int) -> int:
    """Sequence numbers missing between a stream's last message (None before its first) and this one.
    A number at or below the last one means the producer restarted: not a gap."""
    return seq - last - 1 if last is not None and seq > last else 0


class Publisher(Generic[M]):
    """Publishes one message type on one key, stamping the header (sequence number, time, producer)."""

    def __init__(self, bus: Bus, key: str, cls: type[M], producer: str, clock_ns: Callable[[], int],
                 express: bool, priority: zenoh.Priority, block_when_congested: bool) -> None:
        self.key = key
        self.cls = cls
        self.producer = producer
        self._clock_ns = clock_ns
        self._stats = bus.stats
        self._seq = 0
        self._lock = threading.Lock()
        # DROP by default: a congested link loses samples instead of blocking a control loop (a blocked
        # publisher is disconnected after a few seconds, which is worse). Tools that must deliver every
        # message and have no loop to keep (replay) block instead.
        congestion = zenoh.CongestionControl.BLOCK if block_when_congested else zenoh.CongestionControl.DROP
        self._publisher = bus.session.declare_publisher(
            key, encoding=zenoh.Encoding(encoding_of(cls)), congestion_control=congestion,
            express=express, priority=priority,
        )

    @property
    def last_seq(self) -> int:
        """Sequence number of the last message built here; -1 before the first."""
        return self._seq - 1

    @property
    def has_subscribers(self) -> bool:
        """Whether Zenoh knows a subscriber whose key matches this publisher's, here or across the network
        (a route exists: what is published now can arrive)."""
        return bool(self._publisher.matching_status.matching)

    def header(self, stamp_ns: int | None = None, wall_ns: int | None = None,
               trace: tuple[TraceHop, ...] = ()) -> Header:
        """A fresh header: the next sequence number, the clock's stamp and the wall clock now, unless
        given (``wall_ns``: when the content was captured, if that was earlier)."""
        with self._lock:
            seq = self._seq
            self._seq += 1
        return Header(seq=seq, stamp_ns=self._clock_ns() if stamp_ns is None else stamp_ns,
                      producer=self.producer, schema_version=SCHEMA_VERSION,
                      wall_ns=time.time_ns() if wall_ns is None else wall_ns, trace=trace)

    def publish(self, stamp_ns: int | None = None, wall_ns: int | None = None, trace: tuple[TraceHop, ...] = (),
                **fields: Any) -> M:
        """Build a message from ``fields`` with a fresh header, send it, and return it."""
        message = self.cls(header=self.header(stamp_ns, wall_ns, trace), **fields)
        self.send(message)
        return message

    def send(self, message: M) -> None:
        """Send a message that already has its header (e.g. one being relayed)."""
        self.send_bytes(encode(message))

    def send_bytes(self, payload: bytes) -> None:
        self._publisher.put(payload)
        self._stats.count_published(self.key)

    def undeclare(self) -> None:
        self._publisher.undeclare()


RECENT = 16  # messages each subscriber remembers for lockstep visibility


def visible(received: Received, horizon: dict[tuple[str, str], int]) -> bool:
    """Whether a message is within what the lockstep clock has announced (key, producer) -> last sequence
    number. A stream the clock never announces (a producer outside the loop) is always visible."""
    header = received.message.header
    return header.seq <= horizon.get((received.key, header.producer), header.seq)


def admitted(declared: zenoh.KeyExpr, key: str) -> bool:
    """Whether a sample published on ``key`` may reach a subscriber declared on ``declared``.

    Zenoh delivers every sample whose key *intersects* the declaration, so a put on ``chorus/**`` or
    ``**`` reaches the subscriber of ``chorus/sim0/cmd/upper`` too, past an access-control rule written
    for ``chorus/*/cmd/**`` (which does not include those keys). Only a concrete key (no ``*``, ``**`` or
    ``$*``: every wildcard has a ``*``) that the declaration includes is admitted: the declared key
    itself, or one of the keys a wildcard declaration names. Nothing in Chorus publishes on a wildcard."""
    return "*" not in key and declared.includes(key)


WRONG_KEY = "wrong_key"  # the rejection reason of a sample whose key is not one the subscriber declared


class Subscriber(Generic[M]):
    """Receives one message type on a key expression (wildcards allowed).

    ``depth == 1`` keeps the latest message only; larger depths keep a FIFO of that many, dropping the
    oldest when full (counted). ``callback`` runs in Zenoh's thread: it must be quick and never block.
    """

    def __init__(self, bus: Bus, key: str, cls: type[M], spec: RobotSpec | None, depth: int,
                 callback: Callable[[Received[M]], None] | None, check: Callable[[M], None] | None) -> None:
        if depth < 1:
            raise ValueError(f"subscriber depth must be >= 1, got {depth}")
        self.key = key
        self._declared = zenoh.KeyExpr(key)
        self.cls = cls
        self._spec = spec
        self._stats = bus.stats
        self._rejections = bus.rejection_log
        self._callback = callback
        self._check = check
        self._buffer: deque[Received[M]] = deque(maxlen=depth)
        # The last few messages whatever the depth: in lockstep ``latest`` may have to skip newer ones.
        self._recent: deque[Received[M]] = deque(maxlen=RECENT)
        self._bus = bus
        self._cond = threading.Condition()
        self._last_seq: dict[tuple[str, str], int] = {}
        self._handled_seq: dict[tuple[str, str], int] = {}
        self.dropped = 0
        self._subscriber = bus.session.declare_subscriber(key, self._on_sample)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        if not admitted(self._declared, key):
            # Counted under the declared key, not the sender's: the sender picks that one, so counters
            # and log lines keyed by it could grow without bound; undecoded, as nothing of it is used.
            self._stats.count_rejected(self.key, WRONG_KEY)
            self._rejections.log((self.key, WRONG_KEY), logging.WARNING, "message.rejected", topic=self.key,
                                 reason=WRONG_KEY, detail=f"published on {key}"[:200])
            return
        message = None
        try:
            message = decode_payload(sample.payload, self.cls, self._spec)
            if self._check is not None:
                self._check(message)
        except DecodeError as error:
            self._stats.count_rejected(key, error.reason)
            self._rejections.log((key, error.reason), logging.WARNING, "message.rejected",
                                 topic=key, reason=error.reason, detail=error.detail)
            if message is not None:  # refused by the check: held all the same, so lockstep waits no longer
                with self._cond:
                    self._handled_seq[(key, message.header.producer)] = message.header.seq
                    self._cond.notify_all()
            return
        received = Received(message, key, time.time_ns())
        header = message.header
        with self._cond:
            stream = (key, header.producer)
            gap = sequence_gap(self._last_seq.get(stream), header.seq)
            self._last_seq[stream] = header.seq
            self._stats.count_received(key, gap)
            if len(self._buffer) == self._buffer.maxlen and self._buffer.maxlen > 1:
                self.dropped += 1
            self._buffer.append(received)
            self._recent.append(received)
            self._cond.notify_all()
        if self._callback is not None:
            try:
                self._callback(received)
            except Exception as error:  # a handler bug must not take down the session thread
                self._stats.count_rejected(key, "handler_error")
                self._rejections.log((key, "handler_error"), logging.ERROR, "handler.error",
                                     topic=key, error=repr(error))
        with self._cond:
            # Held only once its handler has run: in lockstep a service that waits for this message
            # then steps on what the handler made of it, not on the state before it.
            self._handled_seq[stream] = header.seq
            self._cond.notify_all()

    def covers(self, key: str) -> bool:
        """Whether samples published on ``key`` come to this subscriber (its key may have wildcards)."""
        return admitted(self._declared, key)

    def wait_for_seq(self, key: str, producer: str, seq: int, timeout: float) -> bool:
        """Block until a message with sequence number >= ``seq`` from ``producer`` on ``key`` has been
        received and its callback, if any, has run (lockstep: "I hold the outputs of that tick"). False on
        timeout."""
        with self._cond:
            return self._cond.wait_for(lambda: self._handled_seq.get((key, producer), -1) >= seq, timeout)

    def latest(self) -> Received[M] | None:
        """The newest message received (it stays available), or None. In lockstep, the newest one the
        clock has announced: an output another service published during the current tick is not yet
        an input (DESIGN §5a), however early it arrived."""
        with self._cond:
            horizon = self._bus.horizon
            if horizon is None:
                return self._buffer[-1] if self._buffer else None
            for received in reversed(self._recent):
                if visible(received, horizon):
                    return received
            return None

    def get(self, timeout: float | None = None) -> Received[M] | None:
        """Pop the oldest buffered message, waiting up to ``timeout`` seconds; None on timeout."""
        with self._cond:
            if not self._buffer and not self._cond.wait_for(lambda: bool(self._buffer), timeout):
                return None
            return self._buffer.popleft()

    def drain(self) -> list[Received[M]]:
        with self._cond:
            items = list(self._buffer)
            self._buffer.clear()
            return items

    def undeclare(self) -> None:
        self._subscriber.undeclare()


class Bus:
    """One Zenoh session with typed endpoints. Use as a context manager, or call ``close()``."""

    def __init__(self, config: BusConfig | None = None, producer: str = "chorus",
                 clock_ns: Callable[[], int] = time.time_ns) -> None:
        self.config = config or BusConfig()
        self.producer = producer
        self.clock_ns = clock_ns
        self.stats = BusStats()
        self.rejection_log = RateLimitedLog(get_logger(f"bus.{producer}"))
        self._declared: list[Any] = []
        self.publishers: list[Publisher] = []
        self.subscribers: list[Subscriber] = []
        # Lockstep followers set this before each step: what the clock announced, (key, producer) -> seq.
        self.horizon: dict[tuple[str, str], int] | None = None
        self._lock = threading.Lock()
        self._closed = False
        self.session = zenoh.open(self.config.to_zenoh())

    def _keep(self, entity: Any) -> Any:
        with self._lock:
            self._declared.append(entity)
        return entity

    def publisher(self, key: str, cls: type[M], express: bool = True, priority: zenoh.Priority = zenoh.Priority.DATA,
                  block_when_congested: bool | None = None) -> Publisher[M]:
        """``block_when_congested``: None takes the bus's ``lossless`` setting."""
        block = self.config.lossless if block_when_congested is None else block_when_congested
        publisher = self._keep(Publisher(self, key, cls, self.producer, self.clock_ns, express, priority, block))
        self.publishers.append(publisher)
        return publisher

    def subscriber(self, key: str, cls: type[M], spec: RobotSpec | None = None, depth: int = 1,
                   callback: Callable[[Received[M]], None] | None = None,
                   check: Callable[[M], None] | None = None) -> Subscriber[M]:
        """``check`` may refuse a decoded message by raising DecodeError (counted like a decoding failure)."""
        subscriber = self._keep(Subscriber(self, key, cls, spec, depth, callback, check))
        self.subscribers.append(subscriber)
        return subscriber

    def raw_subscriber(self, key: str, callback: Callable[[zenoh.Sample], None]) -> Any:
        """Undecoded samples, for tools that read any topic (echo, hz, recorders); a sample published on a
        key the declaration does not include (see ``admitted``) is counted as rejected and not passed on."""
        declared = zenoh.KeyExpr(key)

        def on_sample(sample: zenoh.Sample) -> None:
            published = str(sample.key_expr)
            if admitted(declared, published):
                callback(sample)
                return
            self.stats.count_rejected(key, WRONG_KEY)
            self.rejection_log.log((key, WRONG_KEY), logging.WARNING, "message.rejected", topic=key, reason=WRONG_KEY,
                                   detail=f"published on {published}"[:200])

        return self._keep(self.session.declare_subscriber(key, on_sample))

    def queryable(self, key: str, answer: Callable[[], Message]) -> Any:
        """Answer every query that matches the concrete ``key`` with ``answer()``, replied under ``key``
        itself (replying under the query's wildcard key would let Zenoh merge replies of services)."""

        def on_query(query: zenoh.Query) -> None:
            try:
                reply = answer()
            except Exception as error:
                log_event(log, logging.ERROR, "query.error", key=key, error=repr(error))
                query.reply_err(f"{type(error).__name__}: {error}".encode())
                return
            self.reply_to(query, reply, key)

        return self._keep(self.session.declare_queryable(key, on_query))

    def documents_queryable(self, key: str, documents: dict[str, bytes]) -> Any:
        """Answer every query whose key expression intersects a document's key with that document (JSON),
        replied under the document's own key; ``key`` (wildcards allowed) covers every document."""
        declared = [(zenoh.KeyExpr(document_key), payload) for document_key, payload in documents.items()]

        def on_query(query: zenoh.Query) -> None:
            for document_key, payload in declared:
                if query.key_expr.intersects(document_key):
                    query.reply(document_key, payload, encoding=zenoh.Encoding.APPLICATION_JSON)

        return self._keep(self.session.declare_queryable(key, on_query))

    def requests(self, key: str, capacity: int = 16) -> Any:
        """A queryable whose queries wait in a ring buffer for the owner's loop to take them with
        ``try_recv()`` and answer with ``reply_to``: for requests that must be served between two ticks
        (a reset), not in Zenoh's thread."""
        return self._keep(self.session.declare_queryable(key, zenoh.handlers.RingChannel(capacity)))

    @staticmethod
    def request_payload(query: zenoh.Query, cls: type[M]) -> M:
        """The typed request a query carries; DecodeError when it is missing or invalid."""
        if query.payload is None:
            raise DecodeError("missing_payload", f"the request needs a {cls.type_name()} payload")
        return decode_payload(query.payload, cls)

    @staticmethod
    def reply_to(query: zenoh.Query, message: Message, key: str | None = None) -> None:
        """Reply with a typed message, under ``key`` (default: the query's own key)."""
        query.reply(key if key is not None else query.key_expr, encode(message),
                    encoding=zenoh.Encoding(encoding_of(type(message))))

    def request(self, key: str, message: Message, timeout: float = 5.0) -> list[tuple[str, Message]]:
        """Send a typed request to a queryable; its decoded replies."""
        out = []
        for reply in self.session.get(key, payload=encode(message), timeout=timeout):
            if reply.ok is None:
                raise RuntimeError(f"{key}: {reply.err.payload.to_bytes().decode(errors='replace')}")
            cls = message_class(str(reply.ok.encoding))
            if cls is not None:
                out.append((str(reply.ok.key_expr), decode_payload(reply.ok.payload, cls)))
        return out

    def query(self, key: str, timeout: float = 1.0) -> list[tuple[str, Message]]:
        """All replies to a query, decoded by their encoding; undecodable replies are skipped and logged."""
        out = []
        for reply in self.session.get(key, timeout=timeout):
            if reply.ok is None:
                log_event(log, logging.WARNING, "query.error_reply", key=key,
                          error=reply.err.payload.to_bytes().decode(errors="replace"))
                continue
            sample = reply.ok
            cls = message_class(str(sample.encoding))
            if cls is None:
                continue
            try:
                out.append((str(sample.key_expr), decode_payload(sample.payload, cls)))
            except DecodeError as error:
                log_event(log, logging.WARNING, "query.bad_reply", key=str(sample.key_expr), error=str(error))
        return out

    def declare_token(self, key: str) -> Any:
        return self._keep(self.session.liveliness().declare_token(key))

    def liveliness_subscriber(self, key: str, callback: Callable[[zenoh.Sample], None], history: bool = True) -> Any:
        """Liveliness tokens under ``key`` as they appear (PUT) and go (DELETE), in Zenoh's thread;
        ``history``: those declared already too."""
        return self._keep(self.session.liveliness().declare_subscriber(key, callback, history=history))

    def alive(self, key: str, timeout: float = 1.0) -> list[str]:
        """Keys of the liveliness tokens currently declared under ``key``."""
        return sorted({str(r.ok.key_expr) for r in self.session.liveliness().get(key, timeout=timeout) if r.ok})

    def close(self) -> None:
        """Undeclare everything, then close the session (a session left open with callbacks can hang
        the interpreter at exit). Safe to call more than once."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            declared, self._declared = self._declared, []
        for entity in reversed(declared):
            try:
                entity.undeclare()
            except Exception:  # already gone with a broken link: nothing left to release
                pass
        self.session.close()

    def __enter__(self) -> Bus:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def zenoh_reason(error: Exception) -> str:
    """A Zenoh error's message without the Rust source location it ends with (`` at /root/.cargo/...``)."""
    return str(error).split(" at /")[0].rstrip(" .")


class EndpointInUse(RuntimeError):
    """A router cannot start: another process already listens on one of its endpoints."""


def tcp_address(endpoint: str) -> tuple[str, int] | None:
    """(host, port) of a TCP-based endpoint (``tcp/`` or ``tls/``), without Zenoh's ``?config`` or
    ``#metadata``; None for other protocols or an endpoint without a port."""
    protocol, _, address = endpoint.partition("/")
    host, colon, port = address.split("#", 1)[0].split("?", 1)[0].rpartition(":")
    if protocol not in ("tcp", "tls") or not colon or not port.isdigit():
        return None
    return host.strip("[]"), int(port)


def endpoint_in_use(endpoint: str) -> bool:
    """Whether another socket already listens on a TCP endpoint's port, found by binding it as a
    listener would (SO_REUSEADDR: a port that closed connections left in TIME_WAIT is free)."""
    address = tcp_address(endpoint)
    if address is None or address[1] == 0:
        return False
    try:
        family, kind, _, _, sockaddr = socket.getaddrinfo(*address, type=socket.SOCK_STREAM)[0]
    except socket.gaierror:  # a name that does not resolve: Zenoh's own error says so
        return False
    with socket.socket(family, kind) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind(sockaddr)
        except OSError as error:
            return error.errno == errno.EADDRINUSE
    return False


def decode_payload(payload: zenoh.ZBytes, cls: type[M], spec: RobotSpec | None = None) -> M:
    """``decode`` of a received Zenoh payload; one larger than ``cls`` ever is refused before it is copied
    out of Zenoh."""
    check_size(len(payload), cls)
    return decode(payload.to_bytes(), cls, spec)


def free_tcp_port(host: str = "127.0.0.1") -> int:
    """A port no socket listens on now, chosen by the kernel. Another process may take it before the
    router binds it; open_router then names it (EndpointInUse), and a caller may draw again."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind((host, 0))
        return probe.getsockname()[1]


def on_a_free_port(start: Callable[[int], T], attempts: int = 3) -> T:
    """``start(port)`` on a free port, drawn again while another process takes the drawn one first."""
    for attempt in range(attempts):
        try:
            return start(free_tcp_port())
        except EndpointInUse:
            if attempt == attempts - 1:
                raise
    raise ValueError(f"attempts must be at least 1, not {attempts}")


def loopback_endpoint(endpoint: str | None = None) -> str:
    """``endpoint``, or a loopback TCP endpoint on a free port: for a command's own router, so that two
    commands run at once never both take a fixed default."""
    return endpoint or f"tcp/127.0.0.1:{free_tcp_port()}"


def open_router(config: BusConfig, producer: str, option: str) -> Bus:
    """The router of a command that starts its own. A port already taken (two commands with the same
    default port, say) is an EndpointInUse naming the port and ``option``, the way to choose another,
    instead of Zenoh's error, which names its own Rust source files. The port is probed only after Zenoh
    failed, so a probe can never refuse a port that Zenoh would have taken."""
    try:
        return Bus(config, producer)
    except zenoh.ZError:
        taken = next((endpoint for endpoint in config.listen if endpoint_in_use(endpoint)), None)
        if taken is None:
            raise
        raise EndpointInUse(f"port {tcp_address(taken)[1]} is already in use ({taken}), by another chorus "
                            f"command's router perhaps: choose another with {option}") from None


def message_class(encoding: str) -> type[Message] | None:
    """The message class named by a Zenoh encoding string (including introspection replies)."""
    name = type_name_from_encoding(encoding)
    return BUS_TYPES.get(name) if name is not None else None
