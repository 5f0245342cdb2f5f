"""The whole-body controller on the bus: TeleopCommand, PolicyCommand and RobotState in; UpperBodyTargets
and BaseVelocity out at 100 Hz; the command source switched by a query or the teleop takeover button."""

from __future__ import annotations

import logging
from collections import deque
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

from robots import DEFAULT_SPEC_PATH, variant_path
from schemas.codec import DecodeError
from schemas.messages import (BaseVelocity, PolicyCommand, RobotState, SourceState, SwitchSource, TaskEvent,
                              TeleopCommand, UpperBodyTargets)
from schemas.topics import service_query
from schemas.tracing import derived_trace
from services.bus import RECENT, Received, visible
from services.logs import log_event
from services.rate_loop import Tick
from services.service import Service
from services.watchdog import Watchdog
from wbc_service.controller import ControllerConfig, WholeBodyController, switch_refusal
from wbc_service.device_frames import DEVICE_FRAMES, FRAMES, FrameName
from wbc_service.hands import WalkLimits
from wbc_service.ik import ArmIK
from wbc_service.mux import TELEOP, parse_source


class WbcParams(BaseModel):
    model_config = ConfigDict(extra="forbid")
    source: str = Field(default=TELEOP, description="teleop or policy:NAME@VERSION")
    variant: Literal["shelf", "free"] = "shelf"
    device_frame: FrameName = Field(default="robot", description=(
        "the frame of teleop commands from a device not known by name; the known ones ("
        + ", ".join(DEVICE_FRAMES) + ") each come in their own"))
    arm_motion_scale: float = Field(default=1.0, gt=0, le=5)
    head_max_speed: float = Field(default=2.0, gt=0, le=10, description="rad/s")
    blend_s: float = Field(default=0.5, ge=0, le=5)
    watchdog_s: float = Field(default=0.2, gt=0, le=5)
    state_watchdog_s: float = Field(default=0.2, gt=0, le=5, description="robot state older than this: publish "
                                    "nothing, and start over from the next state")
    walk_dead_zone: float = Field(default=0.15, ge=0, lt=1)
    max_vx: float = Field(default=0.6, gt=0, le=2)
    max_vy: float = Field(default=0.3, gt=0, le=2)
    max_yaw_rate: float = Field(default=0.6, gt=0, le=3)
    policy_limit_margin: float = Field(default=0.05, ge=0, description="rad a policy target may exceed a limit")

    @field_validator("source")
    @classmethod
    def _source(cls, source: str) -> str:
        parse_source(source)
        return source


class WbcService(Service):
    kind = "wbc"
    Params = WbcParams
    default_rates = {"loop": 100.0}
    lockstep_role = "follow"

    def setup(self) -> None:
        params, spec, topics = self.params, self.spec, self.topics
        spec_path = self.context.spec_path or DEFAULT_SPEC_PATH
        self.ik = ArmIK(spec, variant_path(spec_path, spec, params.variant))
        config = ControllerConfig(
            robot_R_device=FRAMES[params.device_frame], arm_motion_scale=params.arm_motion_scale,
            head_max_speed=params.head_max_speed, blend_s=params.blend_s, watchdog_s=params.watchdog_s,
            command_period_s=1.0 / 20.0,
            walk=WalkLimits(params.walk_dead_zone, params.max_vx, params.max_vy, params.max_yaw_rate))
        self.config_ = config
        self.controller: WholeBodyController | None = None
        self.initial_source = params.source
        self.teleop = self.bus.subscriber(topics.teleop_command, TeleopCommand)
        self.state = self.bus.subscriber(topics.state, RobotState, spec=spec)
        self._policy_recent: dict[tuple[str, str], deque[Received]] = {}
        self.bus.subscriber(f"{topics.prefix}/policy/*/*/command", PolicyCommand, spec=spec,
                            check=self._check_policy, callback=self._keep_policy)
        self.upper_pub = self.bus.publisher(topics.cmd_upper, UpperBodyTargets)
        self.base_pub = self.bus.publisher(topics.cmd_base_velocity, BaseVelocity)
        self.switch_requests = self.bus.requests(service_query(self.context.host, self.name, "source"))
        # A simulator reset puts the robot back in its start pose: the controller starts again from there
        # (with the same source) rather than driving the arms back to the last episode's targets.
        self._restart_after_ns: int | None = None
        self.episodes_started = 0
        self.driver_restarts = 0
        self.past_watchdog_trips = 0  # of the controllers dropped so far
        self._state_seq: int | None = None
        self._started_from_ns = 0  # the stamp of the state the controller started from
        self.state_watchdog = Watchdog(params.state_watchdog_s)
        self.bus.subscriber(topics.task_events, TaskEvent, callback=self._on_task_event)
        self.lower, self.upper = spec.limits()

    def _check_policy(self, command: PolicyCommand) -> None:
        """Refuse policy targets beyond the joint limits (by more than a margin): a broken policy, not noise."""
        indices, margin = self.spec.upper_body_indices, self.params.policy_limit_margin
        outside = (command.upper_body < self.lower[indices] - margin) | (command.upper_body > self.upper[indices] + margin)
        if outside.any():
            names = [self.spec.joint_names[i] for i in indices[outside]]
            raise DecodeError("out_of_range", f"{command.policy}@{command.version}: targets outside the limits of {names}")

    def _keep_policy(self, received: Received) -> None:
        """The last commands of each policy version (two versions may run side by side during a swap)."""
        command = received.message
        self._policy_recent.setdefault((command.policy, command.version), deque(maxlen=RECENT)).append(received)

    def _policy_latest(self, key: tuple[str, str]) -> Received | None:
        """The newest command of a version; in lockstep the newest the clock has announced."""
        horizon = self.bus.horizon
        for received in reversed(self._policy_recent.get(key, ())):
            if horizon is None or visible(received, horizon):
                return received
        return None

    def _on_task_event(self, received: Received) -> None:
        if received.message.kind == "episode_start":
            self._restart_after_ns = received.message.header.stamp_ns

    def _restart_on_new_episode(self) -> None:
        """Start over from the robot's state once a state from a new episode is held, or as soon as the
        robot's driver has restarted (its state's sequence numbers begin again; its episode_start may
        have been published before any route to us existed): the robot is no longer where the last
        targets put it, and driving it back there would be a motion toward stale commands."""
        state = self.state.latest()
        if state is None:
            return
        header = state.message.header
        driver_restarted = self._state_seq is not None and header.seq < self._state_seq
        self._state_seq = header.seq
        new_episode = self._restart_after_ns is not None and header.stamp_ns >= self._restart_after_ns
        if new_episode:
            # A controller that started from a state of this episode already is where it should be (a
            # restarted driver's clock begins again, so its episode_start may come after that state).
            new_episode = self._started_from_ns < self._restart_after_ns
            self._restart_after_ns = None
        if self.controller is None or not (new_episode or driver_restarted):
            return
        self._drop_controller()
        if driver_restarted:
            self.driver_restarts += 1
        else:
            self.episodes_started += 1
        log_event(self.log, logging.INFO, "controller.restarted",
                  reason="state_restarted" if driver_restarted else "episode_start", source=self.initial_source)

    def _drop_controller(self) -> None:
        """Let the controller go (the next starts from the robot's state) and keep its source and its count of
        watchdog trips, which the stats report over the whole run."""
        self.initial_source = self.controller.mux.active
        self.past_watchdog_trips += self.controller.watchdog_trips
        self.controller = None

    def _serve_switches(self) -> None:
        while (query := self.switch_requests.try_recv()) is not None:
            try:
                request = self.bus.request_payload(query, SwitchSource)
            except DecodeError as error:
                query.reply_err(f"bad source switch: {error}".encode())
                continue
            previous = self.controller.mux.active if self.controller else self.initial_source
            refusal = switch_refusal(request.source, previous, self._newest_command_age_s(request.source),
                                     self.params.watchdog_s)
            # Either reply's header is the service's own: a cmd/upper sequence number spent here would look
            # like a lost message on that topic.
            if refusal is not None:
                log_event(self.log, logging.WARNING, "source.switch_refused", active=previous,
                          requested=request.source, reason=refusal)
                self.bus.reply_to(query, SourceState(header=self._header(), active=previous, previous=previous,
                                                     switched=False, refused=refusal))
                continue
            switched = self.controller.switch_source(request.source) if self.controller else False
            if self.controller is None:
                self.initial_source = request.source
            log_event(self.log, logging.INFO, "source.switch", previous=previous, active=request.source)
            self.bus.reply_to(query, SourceState(header=self._header(), active=request.source,
                                                 previous=previous, switched=switched))

    def _newest_command_age_s(self, source: str) -> float:
        """How old the newest command of ``source`` held here is (infinite when it never sent one)."""
        policy_key = parse_source(source)
        return self.age_s(self.teleop.latest() if policy_key is None else self._policy_latest(policy_key))

    def _robot_state_fresh(self) -> bool:
        """Whether the robot's state is fresh. Once it is stale (its driver died, or the link to it) the
        controller is dropped and nothing is published: no target computed for the robot as it was may
        reach it when it comes back (a restarted simulator in its start pose), and the controller starts
        over from its next state."""
        event = self.state_watchdog.update(self.age_s(self.state.latest()))
        if event == "watchdog.tripped" and self.controller is not None:
            self._drop_controller()
        if event is not None:
            log_event(self.log, logging.WARNING if event == "watchdog.tripped" else logging.INFO, event,
                      topic=self.topics.state)
        return not self.state_watchdog.stale

    def step(self, tick: Tick) -> None:
        self._restart_on_new_episode()
        if not self._robot_state_fresh():
            return  # nothing to hold, or nothing to say: the robot holds its own last targets
        if self.controller is None:
            state = self.state.latest()
            # Start from where the robot is, so that starting the controller moves nothing.
            self._started_from_ns = state.message.header.stamp_ns
            self.controller = WholeBodyController(self.spec, self.ik, self.config_, state.message.position,
                                                  self.initial_source)
        self._serve_switches()
        dt = 1.0 / self.rates["loop"]
        teleop = self.teleop.latest()
        policy_key = self.controller.active_policy
        policy = self._policy_latest(policy_key) if policy_key else None
        if policy is not None and self.lockstep and policy.message.header.stamp_ns < self._started_from_ns:
            # Planned before this controller started from the robot's state (the last episode's): not
            # followed. Only in lockstep, where every stamp is sim time; across hosts' wall clocks a skew
            # could hide every command.
            policy = None
        out = self.controller.step(dt, teleop.message if teleop else None, self.age_s(teleop),
                                   policy.message if policy else None, self.age_s(policy))
        for event in out.events:
            level = logging.WARNING if event.startswith("watchdog.tripped") else logging.INFO
            log_event(self.log, level, event, source=self.controller.mux.active)
        source = self.controller.mux.active
        followed = next((r for r in (teleop, policy) if r is not None and r.message is out.followed), None)
        trace = derived_trace((followed.key, followed.message)) if followed is not None else ()
        self.upper_pub.publish(robot_spec_hash=self.spec.hash, source=source, position=out.upper_body, trace=trace)
        self.base_pub.publish(command=out.base, source=source)

    def custom_stats(self) -> dict[str, float | int | str | bool]:
        restarts = {"episode_restarts": self.episodes_started, "driver_restarts": self.driver_restarts,
                    "state_stale": self.state_watchdog.stale, "state_watchdog_trips": self.state_watchdog.trips}
        if self.controller is None:
            return {"active_source": self.initial_source, "started": False,
                    "watchdog_trips": self.past_watchdog_trips, **restarts}
        c = self.controller
        return {"active_source": c.mux.active, "started": True, "stale": c.stale,
                "watchdog_trips": self.past_watchdog_trips + c.watchdog_trips,
                "teleop_device": c.teleop_device or "", "walking": c.joystick.walking, "head_mode": c.head.mode,
                "clamped_ticks": c.limiter.clamped, "rate_limited_ticks": c.limiter.rate_limited,
                "source_switches": c.mux.switches, **restarts}
