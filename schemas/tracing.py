"""Traces: a message computed from others carries where its data came from (each observation's key,
sequence number, stamp and capture time) and every stage it passed since, so that the latency from a
camera frame's capture to the joint targets applied at the robot can be measured on a live stack
(``chorus trace``).

Trace times are wall-clock times (``time.time_ns``) of the host of each stage: every process on one
machine shares that clock; hops between machines are only as right as their clocks are synchronised
(PTP, chrony). Header stamps cannot serve: in simulation they are sim time.
"""

from __future__ import annotations

import time

from schemas.messages import MAX_TRACE_HOPS, Message, TraceHop

CLOCK = ("wall clock (time.time_ns) of the host of each stage: shared by every process on one machine; across "
         "machines the hops are only as right as the clocks are synchronised (PTP, chrony)")

CAPTURE = "capture"
POLICY_INPUT = "policy_input"
APPLIED = "applied"
# The stage a message marks when it is the source of another: observations (the operator's input
# included) are captures; commands are the stages of the pipeline that computed them.
STAGE_OF_TYPE = {"CameraFrame": CAPTURE, "RobotState": CAPTURE, "SceneState": CAPTURE, "TeleopCommand": CAPTURE,
                 "PolicyCommand": "policy_command", "UpperBodyTargets": "controller"}


def message_hop(key: str, message: Message) -> TraceHop | None:
    """``message``, received on ``key``, as a stage of what is computed from it; None when its producer
    predates traces (schema version 1: no wall-clock time)."""
    stage = STAGE_OF_TYPE.get(message.type_name())
    if stage is None:
        raise ValueError(f"{message.type_name()} is no stage of a trace; traced types: {sorted(STAGE_OF_TYPE)}")
    header = message.header
    if header.wall_ns is None:
        return None
    return TraceHop(stage=stage, key=key, seq=header.seq, stamp_ns=header.stamp_ns, wall_ns=header.wall_ns)


def service_hop(stage: str, service: str, stamp_ns: int | None = None, wall_ns: int | None = None) -> TraceHop:
    """A stage inside a service (no message marks it), e.g. a policy taking its inputs; now by default."""
    return TraceHop(stage=stage, key=service, stamp_ns=stamp_ns, wall_ns=time.time_ns() if wall_ns is None else wall_ns)


def derived_trace(*sources: tuple[str, Message], then: tuple[TraceHop, ...] = ()) -> tuple[TraceHop, ...]:
    """The trace of a message computed from ``sources`` ((key, message) pairs): each source's own trace
    and the source itself, then the stages ``then``. Longer than a header holds, the oldest hops go."""
    hops: list[TraceHop] = []
    for key, message in sources:
        hops.extend(message.header.trace)
        hop = message_hop(key, message)
        if hop is not None:
            hops.append(hop)
    hops.extend(then)
    return tuple(hops[-MAX_TRACE_HOPS:])
