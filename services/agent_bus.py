"""A host agent on the bus, and the calls that reach one. ``AgentServer`` answers the agent keys of
``schemas.topics`` (start, stop, status, logs) for a ``HostAgent``, announces the agent with a liveliness
token, and watches the owners' tokens: an owner whose token goes (its `chorus up` stopped, was killed, or
its host vanished) has its services stopped. Every request is served in the owner's loop (``serve``), not
in Zenoh's thread: the supervisor is not thread-safe, and a start may take a moment.

Who may send requests is the router's access control (deploy/secure_two_hosts.yaml): a request from a
certificate no rule names never reaches the agent."""

from __future__ import annotations

import queue
from typing import Any

import zenoh

from schemas.agent import AgentReply, AgentStatus, LogChunk, LogRequest, StartServices, StopServices
from schemas.codec import DecodeError
from schemas.topics import agent_request, agent_token, owner_of_token, owner_token, owner_tokens, up_token
from services.agent import HostAgent
from services.bus import Bus


class AgentServer:
    """``own_owner``: the `chorus up` this agent runs inside, an owner always alive; it announces itself
    with ``up_token`` instead of ``agent_token``."""

    def __init__(self, bus: Bus, agent: HostAgent, own_owner: str | None = None) -> None:
        self.bus = bus
        self.agent = agent
        self.own_owner = own_owner
        host = agent.host
        self._owner_events: queue.SimpleQueue[tuple[bool, str]] = queue.SimpleQueue()
        self._alive: set[str] = set()
        self._requests = {verb: bus.requests(agent_request(host, verb)) for verb in ("start", "stop", "status", "logs")}
        self._watch = bus.session.liveliness().declare_subscriber(owner_tokens(host), self._on_owner, history=True)
        bus.declare_token(agent_token(host) if own_owner is None else up_token(host))

    def _on_owner(self, sample: zenoh.Sample) -> None:  # Zenoh's thread: hand over, never block
        owner = owner_of_token(str(sample.key_expr))
        if owner is not None:
            self._owner_events.put((sample.kind == zenoh.SampleKind.PUT, owner))

    def _owner_alive(self, owner: str) -> bool:
        if owner == self.own_owner or owner in self._alive:
            return True
        # The token may be on its way still: ask for it.
        return bool(self.bus.alive(owner_token(self.agent.host, owner), timeout=1.0))

    def serve(self) -> list[str]:
        """Owners' comings and goings, pending requests, and the supervisors' reaping: what happened."""
        happened = []
        while True:
            try:
                present, owner = self._owner_events.get_nowait()
            except queue.Empty:
                break
            if present:
                self._alive.add(owner)
                continue
            self._alive.discard(owner)
            stopped = self.agent.owner_gone(owner)
            if stopped:
                happened.append(f"owner {owner} is gone: stopped {', '.join(stopped)}")
        for verb, queryable in self._requests.items():
            while (query := queryable.try_recv()) is not None:
                line = self._answer(verb, query)
                if line:
                    happened.append(line)
        return happened + self.agent.poll()

    def _answer(self, verb: str, query: zenoh.Query) -> str | None:
        try:
            if verb == "status":
                self.bus.reply_to(query, self.agent.status())
                return None
            if verb == "logs":
                try:
                    chunk = self.agent.log(Bus.request_payload(query, LogRequest))
                except KeyError as error:
                    query.reply_err(error.args[0].encode())
                    return None
                self.bus.reply_to(query, chunk)
                return None
            if verb == "start":
                request = Bus.request_payload(query, StartServices)
                reply = self.agent.start(request, self._owner_alive)
            else:
                request = Bus.request_payload(query, StopServices)
                reply = self.agent.stop(request)
        except DecodeError as error:
            query.reply_err(f"bad {verb} request: {error}".encode())
            return f"refused a bad {verb} request: {error}"
        except Exception as error:  # a request must never take the agent, and every service it runs, down
            query.reply_err(f"{verb} failed on {self.agent.host}: {error!r}".encode())
            return f"{verb} failed: {error!r}"
        self.bus.reply_to(query, reply)
        names = ", ".join(s.name for s in reply.services) or "nothing"
        if reply.refused is not None:
            return f"refused to {verb} for {request.owner or 'the stack'}: {reply.refused}"
        return f"{'started' if verb == 'start' else 'stopped'} {names} for {request.owner or 'the stack'}"

    def close(self) -> None:
        """Stop every service this agent runs (the bus is the caller's to close)."""
        self.agent.stop_all()
        try:
            self._watch.undeclare()
        except Exception:  # a session already closing: nothing left to release
            pass


# -- calls to an agent ------------------------------------------------------------------------------------

class AgentError(RuntimeError):
    """No agent answered on a host, or it refused or answered with an error; the message says which and why."""


def ask_agent(bus: Bus, host: str, verb: str, request: Any = None, timeout: float = 10.0) -> Any:
    """Send ``request`` (None for status) to ``host``'s agent; its reply. AgentError when none came."""
    key = agent_request(host, verb)
    try:
        if request is None:
            replies = bus.query(key, timeout)
        else:
            replies = bus.request(key, request, timeout)
    except RuntimeError as error:  # the agent's error reply
        raise AgentError(f"agent of {host}: {str(error).split(': ', 1)[-1]}") from None
    expected = {"start": AgentReply, "stop": AgentReply, "status": AgentStatus, "logs": LogChunk}[verb]
    answers = [message for _, message in replies if isinstance(message, expected)]
    if not answers:
        raise AgentError(f"no agent of host {host} answered on {key} within {timeout:g}s: is `chorus agent` "
                               f"running there (systemctl status chorus-agent@{host}), and may this machine ask it?")
    return answers[0]


def agent_present(bus: Bus, host: str, timeout: float = 1.0) -> bool:
    """Whether ``host``'s agent (`chorus agent`) runs."""
    return bool(bus.alive(agent_token(host), timeout))


def own_up_present(bus: Bus, host: str, timeout: float = 1.0) -> bool:
    """Whether ``host`` runs a `chorus up` of its own (whose services no other host's starts)."""
    return bool(bus.alive(up_token(host), timeout))
