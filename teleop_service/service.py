"""The teleop service: a device's state turned into TeleopCommand at 20 Hz. While the device is
disconnected nothing is published, and the whole-body controller's watchdog holds the robot.
With the headset, the service also shows the operator the robot's head camera (subscribed on the bus,
relayed to the page as it arrives) and the status of the clutches and the head mode (each tick); run
from ``chorus teleop run`` with the keyboard or the gamepad, the same status goes to a line on its terminal.

``ScriptedTeleopService`` is the same shell around the scripted operator: in lockstep it steps on the
simulator's clock (a person's device runs on the wall clock and is never waited for)."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from robots import DEFAULT_SPEC_PATH
from schemas.codec import DecodeError
from schemas.messages import CameraFrame, ControllerInput, Pose, TaskEvent, TeleopButtons, TeleopCommand
from services.bus import Received
from services.logs import log_event
from services.rate_loop import Tick
from services.service import Service, ServiceContext
from teleop_service.devices.base import ControllerState, Device, DeviceState
from teleop_service.operator_status import OperatorStatusTracker
from teleop_service.status_line import StatusLine
from teleop_service.webxr.camera import CameraImage, CameraLimits

JOIN_TIMEOUT_S = 1.0  # how long a starting scripted operator asks the simulator for a running episode


class TeleopParams(BaseModel):
    model_config = ConfigDict(extra="forbid")
    device: Literal["webxr", "gamepad", "keyboard"] = "webxr"
    webxr_host: str = Field(default="0.0.0.0", description="address the headset page is served on")
    webxr_port: int = Field(default=8443, ge=1, le=65535)
    certificate_dir: Path = Field(default=Path(".chorus/certs"), description="TLS certificate of the page")
    webxr_pairing_code: str | None = Field(
        default=None, min_length=12, pattern=r"^[A-Za-z0-9_-]+$",
        description="the code the headset page must carry (?pair=); default: a fresh random one each start, in the log")
    webxr_camera: str | None = Field(default="head_rgb", pattern=r"^[A-Za-z0-9_.\-]{1,64}$",
                                     description="the rgb camera shown in the headset; None: none")
    webxr_camera_fps: float = Field(default=30.0, gt=0, le=120, description="frames a second sent to the headset at most")
    webxr_camera_width: int = Field(default=640, ge=16, le=4096, description="wider frames are scaled down to this")


def open_device(params: TeleopParams) -> Device:
    if params.device == "keyboard":
        from teleop_service.devices.keyboard import Keyboard

        return Keyboard()
    if params.device == "gamepad":
        from teleop_service.devices.gamepad import Gamepad

        return Gamepad()
    from teleop_service.devices.webxr import WebXRDevice
    from teleop_service.webxr.certs import CERT_NAME, KEY_NAME, lan_addresses, make_certificate

    certfile, keyfile = params.certificate_dir / CERT_NAME, params.certificate_dir / KEY_NAME
    if not (certfile.exists() and keyfile.exists()):
        certfile, keyfile = make_certificate(params.certificate_dir, lan_addresses())
    return WebXRDevice(certfile, keyfile, host=params.webxr_host, port=params.webxr_port,
                       pairing_code=params.webxr_pairing_code,
                       camera_limits=CameraLimits(max_fps=params.webxr_camera_fps, max_width=params.webxr_camera_width))


def controller_input(state: ControllerState) -> ControllerInput:
    """Analog values clipped into range and the orientation normalised: a device's rounding must not
    turn into rejected commands downstream."""
    orientation = np.asarray(state.orientation, float)
    norm = np.linalg.norm(orientation)
    return ControllerInput(
        connected=state.connected,
        pose=Pose(position=np.asarray(state.position, float),
                  orientation=orientation / norm if norm > 1e-9 else np.array([1.0, 0.0, 0.0, 0.0])),
        trigger=float(np.clip(state.trigger, 0.0, 1.0)), grip=float(np.clip(state.grip, 0.0, 1.0)),
        joystick=np.clip(np.asarray(state.joystick, float), -1.0, 1.0), joystick_pressed=bool(state.joystick_pressed))


def command_fields(state: DeviceState, device: str) -> dict:
    return dict(device=device, left=controller_input(state.left), right=controller_input(state.right),
                buttons=TeleopButtons(head_track_left=state.head_track_left, head_track_right=state.head_track_right,
                                      head_track_off=state.head_track_off, takeover=state.takeover))


class TeleopService(Service):
    kind = "teleop"
    Params = TeleopParams
    default_rates = {"loop": 20.0}
    warm_imports = ("teleop_service.devices.webxr", "teleop_service.webxr.certs")  # the default device's

    def __init__(self, context: ServiceContext, status_line: StatusLine | None = None) -> None:
        super().__init__(context)
        self.status_line = status_line  # the operator's status on the terminal running it (chorus teleop run)

    def setup(self) -> None:
        self.device = open_device(self.params)
        self.publisher = self.bus.publisher(self.topics.teleop_command, TeleopCommand)
        self.connected = False
        self.disconnects = 0
        self.headset = self.device if self.params.device == "webxr" else None
        self.operator_status = OperatorStatusTracker()
        if self.headset is not None and self.params.webxr_camera is not None:
            self.bus.subscriber(self.topics.camera(self.params.webxr_camera), CameraFrame, check=_rgb_only,
                                callback=self._show_camera)

    def _show_camera(self, received: Received[CameraFrame]) -> None:
        """In Zenoh's thread: hands the frame over and returns (the server encodes it when it sends it)."""
        frame = received.message
        captured = frame.header.wall_ns if frame.header.wall_ns is not None else received.received_ns
        self.headset.show_camera(CameraImage(frame.camera, frame.header.seq, frame.header.stamp_ns, captured, frame.image))

    def step(self, tick: Tick) -> None:
        state = self.device.poll()
        if (state is not None) != self.connected:
            self.connected = state is not None
            if not self.connected:
                self.disconnects += 1
            log_event(self.log, logging.INFO if self.connected else logging.WARNING,
                      "device.connected" if self.connected else "device.disconnected", device=self.device.name)
        if state is not None:
            self.publisher.publish(**command_fields(state, self.device.name))
        if self.headset is not None or self.status_line is not None:
            status = self.operator_status.update(state)
            if self.headset is not None:
                self.headset.show_status(status)
            if self.status_line is not None:
                self.status_line.show(status, state.last_input if state is not None else None)

    def teardown(self) -> None:
        if hasattr(self, "device"):
            self.device.close()

    def custom_stats(self) -> dict[str, float | int | str | bool]:
        stats = {"device": self.params.device, "connected": self.connected, "disconnects": self.disconnects}
        if self.headset is not None:
            snap = self.headset.server.snapshot()
            stats |= {"camera_frames_offered": snap.frames_offered, "camera_frames_sent": snap.frames_sent,
                      "camera_frames_skipped": snap.frames_skipped}
        return stats


def _rgb_only(frame: CameraFrame) -> None:
    """The headset shows colour: a depth stream named as its camera is refused (counted), not drawn."""
    if frame.encoding != "rgb8":
        raise DecodeError("wrong_encoding", f"camera {frame.camera}: the headset shows rgb8 frames, got {frame.encoding}")


class ScriptedTeleopParams(BaseModel):
    model_config = ConfigDict(extra="forbid")
    task: Literal["dishwasher", "wiping", "reach"] = "dishwasher"
    hand_eye: bool = Field(default=True, description="False: head buttons are ignored, the head stays fixed")


class ScriptedTeleopService(TeleopService):
    kind = "scripted_teleop"
    Params = ScriptedTeleopParams
    lockstep_role = "follow"
    warm_imports = ("sim_service.tasks", "teleop_service.devices.scripted", "teleop_service.scripted.harness")

    def setup(self) -> None:
        from sim_service.tasks import TASKS
        from teleop_service.devices.scripted import ScriptedDevice
        from teleop_service.scripted.harness import OPERATORS

        task = self.params.task
        self.device = ScriptedDevice(self.bus, self.topics, self.spec, self.context.spec_path or DEFAULT_SPEC_PATH,
                                     task, TASKS[task].variant, OPERATORS[task], self.params.hand_eye)
        self.publisher = self.bus.publisher(self.topics.teleop_command, TeleopCommand)
        self.connected = False
        self.disconnects = 0
        self.headset = None
        if not self.lockstep:  # in lockstep the clock starts every episode after this service listens
            self._join_running_episode()

    def _join_running_episode(self) -> None:
        """A restarted operator picks up the episode the simulator is running (its start went by before
        this process subscribed); without one it waits for the next episode_start, as at a first start."""
        starts = [m for _, m in self.bus.query(self.topics.sim_episode, timeout=JOIN_TIMEOUT_S)
                  if isinstance(m, TaskEvent) and m.kind == "episode_start" and m.task == self.params.task]
        if starts:
            self.device.join(starts[0])
            log_event(self.log, logging.INFO, "operator.joined_episode", episode=starts[0].episode,
                      seed=starts[0].detail.get("seed"))

    def custom_stats(self) -> dict[str, float | int | str | bool]:
        if not hasattr(self, "device"):
            return {}
        device = self.device
        return {"task": self.params.task, "connected": self.connected, "episode": -1 if device.episode is None else device.episode,
                "episodes_played": device.episodes_played, "phase": device.phase, "plan_done": device.done,
                "joined_episode": -1 if device.joined_episode is None else device.joined_episode}
