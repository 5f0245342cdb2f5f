"""The simulator on the bus: joint targets in (cmd/upper, cmd/legs, and cmd/base_velocity for a kinematic
base), RobotState, camera frames and task events out, in real time or as the lockstep clock."""

from __future__ import annotations

import logging
import time
from collections import deque
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

import sim_service  # noqa: F401  (sets MUJOCO_GL before MuJoCo is imported)
from robots import DEFAULT_SPEC_PATH
from schemas.codec import DecodeError
from schemas.messages import (BaseCommand, BaseGroundTruth, BaseVelocity, CameraFrame, Imu, Intrinsics, LegTargets,
                              Pose, ResetRequest, RobotState, SceneState, TaskEvent, TraceHop, UpperBodyTargets)
from schemas.robot_spec import CameraSpec
from schemas.tracing import APPLIED, derived_trace, service_hop
from services.lockstep import ClockLeader
from services.logs import log_event
from services.rate_loop import Tick
from services.service import Service
from services.watchdog import Watchdog, WatchdogEvent
from sim_service.simulation import Simulation
from sim_service.tasks import TASKS


STARTUP_TIMEOUT_S = 120.0  # services in the loop load models and networks before they answer


class SimParams(BaseModel):
    model_config = ConfigDict(extra="forbid")
    task: Literal["dishwasher", "wiping", "reach", "none"] = "dishwasher"
    variant: Literal["shelf", "free"] | None = Field(default=None, description="default: the task's")
    seed: int = Field(default=0, ge=0, lt=2**32)
    out_of_distribution: bool = False
    kinematic_base: bool = Field(default=False, description="the base follows cmd/base_velocity (within acceleration limits)")
    cameras: list[str] | None = Field(default=None, description="spec camera names; default all")
    camera_resolution: tuple[int, int] | None = Field(default=None, description="(width, height) for every camera")
    views: list[str] = Field(default=[], description="scene cameras beyond the robot's (e.g. third_person), "
                                                     "published as RGB at the camera rate, for people to watch")
    view_resolution: tuple[int, int] = Field(default=(320, 240), description="(width, height) of the views")
    autostart: bool = Field(default=True, description="start episode 0 at startup; False: the first reset request "
                                                       "starts the first episode")
    ground_truth: bool = Field(default=True, description="publish the base's and the task objects' world poses "
                                                          "(simulation only: RobotState.ground_truth, sim/scene)")
    base_watchdog_s: float = Field(default=0.2, gt=0, le=5, description="a kinematic base stops when no base "
                                                                        "velocity command has come for this long")

    @model_validator(mode="after")
    def _variant_fits_task(self) -> SimParams:
        if self.task != "none" and self.variant is not None and self.variant != TASKS[self.task].variant:
            raise ValueError(f"task {self.task} needs variant {TASKS[self.task].variant!r}, not {self.variant!r}")
        return self


def base_velocity(watchdog: Watchdog, command: BaseCommand | None, age_s: float
                  ) -> tuple[np.ndarray, WatchdogEvent | None]:
    """(vx, vy, yaw rate) for the kinematic base from the newest base command and its age, and the
    watchdog's event if this tick changed its verdict. A stale command gives zero: a controller that died
    mid-walk must not leave the base walking on the last command it sent (the same 200 ms rule as the
    controller's own watchdog)."""
    event = watchdog.update(age_s if command is not None else float("inf"))
    if watchdog.stale or not command.move:
        return np.zeros(3), event
    return np.array([command.vx, command.vy, command.yaw_rate]), event


class SimService(Service):
    kind = "sim"
    Params = SimParams
    default_rates = {"loop": 100.0, "physics": 500.0, "state": 100.0, "camera": 20.0}
    lockstep_role = "clock"
    describes_robot = True

    def setup(self) -> None:
        params = self.params
        control_hz = self.rates["loop"]
        self.state_every = _ticks_per(control_hz, self.rates["state"], "state")
        self.camera_every = _ticks_per(control_hz, self.rates["camera"], "camera")
        task = TASKS[params.task](self.spec, params.out_of_distribution) if params.task != "none" else None
        variant = params.variant or (task.variant if task else "shelf")
        self.sim = Simulation(self.spec, self.context.spec_path or DEFAULT_SPEC_PATH,
                              variant, task, physics_hz=self.rates["physics"], control_hz=control_hz,
                              kinematic_base=params.kinematic_base)
        known = {c.name: c for c in self.spec.cameras}
        unknown = sorted(set(params.cameras or []) - set(known))
        if unknown:
            raise ValueError(f"cameras {unknown} are not in robot spec {self.spec.name}; it has {sorted(known)}")
        self.cameras = [known[n] for n in (params.cameras if params.cameras is not None else known)]
        if params.camera_resolution:
            width, height = params.camera_resolution
            self.cameras = [c.model_copy(update={"width": width, "height": height}) for c in self.cameras]
        # Each MJCF camera renders on its own tick of the camera period, so that no control tick pays for
        # every render at once; the RGB and depth images of one camera stay on the same tick.
        scene_cameras = {self.sim.model.camera(i).name for i in range(self.sim.model.ncam)}
        unknown_views = sorted(set(params.views) - scene_cameras)
        if unknown_views:
            raise ValueError(f"views {unknown_views} are not cameras of the scene; it has {sorted(scene_cameras)}")
        width, height = params.view_resolution
        # A view is drawn like a robot camera; its pose and intrinsics are sent along all the same.
        self.cameras += [CameraSpec(name=view, kind="rgb", camera=view, width=width, height=height,
                                    fovy_deg=float(self.sim.model.cam_fovy[self.sim.model.camera(view).id]),
                                    rate_hz=self.rates["camera"]) for view in params.views]
        mjcf_cameras = list(dict.fromkeys(c.camera for c in self.cameras))
        self.camera_phase = {c.name: mjcf_cameras.index(c.camera) % self.camera_every for c in self.cameras}
        bus, topics = self.bus, self.topics
        self.state_pub = bus.publisher(topics.state, RobotState)
        self.camera_pubs = {c.name: bus.publisher(topics.camera(c.name), CameraFrame) for c in self.cameras}
        # Episode boundaries split recordings: a few a minute, never worth dropping on a congested link.
        self.event_pub = bus.publisher(topics.task_events, TaskEvent, block_when_congested=True)
        self.scene_pub = bus.publisher(topics.sim_scene, SceneState) if params.ground_truth and task else None
        self.upper_sub = bus.subscriber(topics.cmd_upper, UpperBodyTargets, spec=self.spec)
        self.legs_sub = bus.subscriber(topics.cmd_legs, LegTargets, spec=self.spec)
        self.base_sub = bus.subscriber(topics.cmd_base_velocity, BaseVelocity)
        self.base_watchdog = Watchdog(params.base_watchdog_s)
        self.reset_requests = bus.requests(topics.sim_reset)
        self.leader = ClockLeader(bus, topics, self.context.lockstep_followers, control_hz,
                                  self.context.lockstep_timeout_s) if self.context.timing == "lockstep" else None
        self.task_name = params.task
        self.tick_index = 0
        self.episode = -1  # none started yet
        self.episode_started: TaskEvent | None = None  # the running episode's start event
        self.episode_success: bool | None = None
        self.out_of_distribution = params.out_of_distribution
        self._applied: dict[str, int] = {}
        self._upper_applied: tuple[TraceHop, ...] = ()  # the trace of the upper-body targets in force
        self._pending_events = []
        self._episode_first_tick = False
        self._progress: deque[tuple[float, int]] = deque(maxlen=400)
        if self.leader is None and params.autostart:
            self._start_episode(params.seed)  # in lockstep ``drive`` starts it, once every follower listens

    def sim_time_ns(self) -> int:
        # From the tick count: monotonic across episode resets, unlike MuJoCo's data.time.
        return int(round(self.tick_index * 1e9 / self.rates["loop"]))

    def now_ns(self) -> int:
        """Stamps: sim time in lockstep, where the simulator is everyone's clock; in real time the wall
        clock, as a robot's driver stamps, so that the state and cameras share a timeline with the
        commands of the services around them (a recorder aligns them all by these stamps)."""
        return self.sim_time_ns() if self.context.timing == "lockstep" else time.time_ns()

    # -- episodes -----------------------------------------------------------------------------------------

    def _start_episode(self, seed: int, strategy: dict | None = None) -> TaskEvent:
        """Reset for a new episode and publish its start event (with what the reset drew); return it."""
        if self.sim.task is not None:
            self.sim.task.out_of_distribution = self.out_of_distribution
        info = self.sim.reset(seed)
        self.episode += 1
        # Every camera renders on an episode's first tick, so that no service's first look at the new
        # episode is an image of the last one (whose end depends on when the reset came).
        self._episode_first_tick = True
        self.episode_success: bool | None = None  # unknown until the task succeeds or fails
        event = self.event_pub.publish(episode=self.episode, task=self.task_name, kind="episode_start",
                                       detail={k: v for k, v in info.items() if isinstance(v, (bool, int, float, str))},
                                       strategy=strategy)
        if self.episode_started is None:  # answered from the first episode on: before, there is nothing to join
            self.bus.queryable(self.topics.sim_episode, lambda: self.episode_started)
        self.episode_started = event
        log_event(self.log, logging.INFO, "episode.start", episode=self.episode, seed=seed)
        return event

    def _serve_resets(self) -> None:
        while (query := self.reset_requests.try_recv()) is not None:
            try:
                request = self.bus.request_payload(query, ResetRequest)
            except DecodeError as error:
                self.bus.stats.count_rejected(self.topics.sim_reset, error.reason)
                query.reply_err(f"bad reset request: {error}".encode())
                continue
            if request.out_of_distribution is not None:
                self.out_of_distribution = request.out_of_distribution
            if self.episode < 0 and request.end_only:
                query.reply_err(b"no episode has started: nothing to end")
                continue
            ended = self.event_pub.publish(episode=self.episode, task=self.task_name, kind="episode_end",
                                           success=self.episode_success) if self.episode >= 0 else None
            self.bus.reply_to(query, ended if request.end_only else self._start_episode(request.seed, request.strategy))

    # -- one control tick ---------------------------------------------------------------------------------

    def publish_outputs(self) -> None:
        """State, the cameras due at this tick, and the task events of the last step."""
        tick = self.tick_index
        if tick % self.state_every == 0:
            self._publish_state()
            # Built only for a listener: the wiping scene's 72 ink cells cost more than the state itself.
            if self.scene_pub is not None and self.episode >= 0 and self.scene_pub.has_subscribers:
                self.scene_pub.publish(task=self.task_name, episode=self.episode, objects={
                    name: Pose(position=p, orientation=q) for name, (p, q) in self.sim.scene_poses().items()})
        for camera in self.cameras:
            if tick % self.camera_every == self.camera_phase[camera.name] or self._episode_first_tick:
                self._publish_camera(camera)
        self._episode_first_tick = False
        for event in self._pending_events if self.episode >= 0 else ():
            self.event_pub.publish(episode=self.episode, task=self.task_name, kind=event.kind, stage=event.stage,
                                   success=True if event.kind == "success" else None, detail=event.detail)
        self._pending_events = []

    def _publish_state(self) -> None:
        position, velocity, effort = self.sim.joint_state()
        gyro, orientation, accel = self.sim.imu()
        ground_truth = None
        if self.params.ground_truth and self.sim.base_mode != "fixed":
            world_position, world_orientation, linear, angular = self.sim.base_ground_truth()
            ground_truth = BaseGroundTruth(world_T_base=Pose(position=world_position, orientation=world_orientation),
                                           linear_velocity=linear, angular_velocity=angular)
        self.state_pub.publish(robot_spec_hash=self.spec.hash, position=position, velocity=velocity, effort=effort,
                               imu=Imu(angular_velocity=gyro, orientation=orientation, linear_acceleration=accel),
                               base_mode=self.sim.base_mode, ground_truth=ground_truth,
                               upper_applied=self._upper_applied)

    def _publish_camera(self, camera) -> None:
        captured_ns = time.time_ns()  # the scene as it is now: rendering it is part of the frame's latency
        rendered = self.sim.render_spec_camera(camera)
        intrinsics = Intrinsics(width=camera.width, height=camera.height, fx=rendered.fx, fy=rendered.fy,
                                cx=camera.width / 2, cy=camera.height / 2)
        self.camera_pubs[camera.name].publish(
            wall_ns=captured_ns, camera=camera.name, encoding="depth32f" if camera.kind == "depth" else "rgb8",
            image=rendered.image, intrinsics=intrinsics,
            world_T_camera=Pose(position=rendered.world_position, orientation=rendered.world_orientation))

    def _apply_inputs(self) -> None:
        """The newest target of each stream; a joint-target stream that stops leaves its last target in
        force (the joints hold)."""
        for name, subscriber, indices in (("upper", self.upper_sub, self.spec.upper_body_indices),
                                          ("legs", self.legs_sub, self.spec.leg_indices)):
            latest = subscriber.latest()
            if latest is not None and self._applied.get(name) is not latest:
                self.sim.set_targets(indices, latest.message.position)
                self._applied[name] = latest
                if name == "upper":
                    self._upper_applied = derived_trace((latest.key, latest.message),
                                                        then=(service_hop(APPLIED, self.name, self.now_ns()),))
        if self.sim.kinematic_base:  # only a kinematic base follows cmd/base_velocity: no other has one to stop
            self._apply_base_command()

    def _apply_base_command(self) -> None:
        """The newest base velocity while it is fresh; once it is stale, zero (the base stops)."""
        base = self.base_sub.latest()
        self.sim.base_command, event = base_velocity(self.base_watchdog, base.message.command if base else None,
                                                     self.age_s(base))
        if event is not None:
            log_event(self.log, logging.WARNING if event == "watchdog.tripped" else logging.INFO, event,
                      topic=self.topics.cmd_base_velocity)

    def advance(self) -> None:
        """Apply the newest targets and run one control tick of physics."""
        self._apply_inputs()
        self._pending_events = self.sim.step()
        for event in self._pending_events:
            if event.kind in ("success", "failure"):
                self.episode_success = event.kind == "success"
            log_event(self.log, logging.INFO, f"task.{event.kind}", episode=self.episode, stage=event.stage)
        self.tick_index += 1
        self._progress.append((time.monotonic(), self.tick_index))

    def step(self, tick: Tick) -> None:
        """Real time: one control tick per wall-clock period."""
        self._serve_resets()
        self.publish_outputs()
        self.advance()

    def drive(self, max_ticks: int | None) -> None:
        if self.leader is None:
            return super().drive(max_ticks)
        # Lockstep: as fast as the slowest service in the loop allows.
        self.leader.wait_for_followers(STARTUP_TIMEOUT_S, self.stop_event)
        if self.params.autostart:
            self._start_episode(self.params.seed)
        while not self.stop_event.is_set() and (max_ticks is None or self.tick_index < max_ticks):
            if self.tick_index % self.leader.cycle_ticks == 0:
                self._serve_resets()
            self.publish_outputs()
            self.leader.tick(self.tick_index, self.sim_time_ns(), self.stop_event)
            self.advance()

    def custom_stats(self) -> dict[str, float | int | str | bool]:
        if len(self._progress) > 1:
            (t0, k0), (t1, k1) = self._progress[0], self._progress[-1]
            rtf = (k1 - k0) / self.rates["loop"] / (t1 - t0) if t1 > t0 else 0.0
        else:
            rtf = 0.0
        stats: dict[str, float | int | str | bool] = {
            "real_time_factor": rtf, "sim_time_s": self.sim_time_ns() / 1e9, "episode": self.episode,
            "task": self.task_name, "base_mode": self.sim.base_mode, "timing": self.context.timing}
        if self.sim.kinematic_base:
            stats.update(base_stale=self.base_watchdog.stale, base_watchdog_trips=self.base_watchdog.trips)
        return stats

    def teardown(self) -> None:
        if hasattr(self, "sim"):
            self.sim.close()


def _ticks_per(control_hz: float, rate_hz: float, what: str) -> int:
    ticks = control_hz / rate_hz
    if rate_hz > control_hz or abs(ticks - round(ticks)) > 1e-9:
        raise ValueError(f"{what} rate {rate_hz:g} Hz must divide the control rate {control_hz:g} Hz")
    return int(round(ticks))
