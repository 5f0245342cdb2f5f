"""Every message on the bus. Each has a Header; joint vectors follow the robot spec's order and carry its
hash; arrays are numpy in Python and (dtype, shape, bytes) on the wire."""

from __future__ import annotations

import math
from typing import ClassVar, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from schemas.arrays import array_field

# 2: headers carry a wall-clock time and a trace; RobotState reports the upper-body targets it applied.
SCHEMA_VERSION = 2
# What this build decodes: version 1 messages and recordings lack only the fields version 2 added, and
# those have defaults.
READABLE_SCHEMA_VERSIONS = frozenset({1, 2})
MAX_TRACE_HOPS = 32

Vector3 = array_field("float64", shape=(3,))
Quaternion = array_field("float64", shape=(4,))  # w, x, y, z
JointVector = array_field("float64", ndim=1)
Identifier = Field(pattern=r"^[A-Za-z0-9_.\-]{1,64}$")


class Model(BaseModel):
    """Base of every message and message part: immutable, no unknown fields, no NaN or infinity."""

    model_config = ConfigDict(extra="forbid", frozen=True, arbitrary_types_allowed=True, allow_inf_nan=False)


class TraceHop(Model):
    """One stage on the way from an observation to what was computed from it: the message at that stage
    (its key, sequence number and header stamp), or the service that acted there (no sequence number),
    and when, on the wall clock of the stage's host."""

    stage: str = Field(pattern=r"^[a-z][a-z0-9_]{0,31}$", description="capture, policy_input, policy_command, "
                                                                      "controller or applied")
    key: str = Field(min_length=1, max_length=256, description="the message's topic key, or the acting service")
    seq: int | None = Field(default=None, ge=0)
    stamp_ns: int | None = Field(default=None, ge=0, description="that message's header stamp")
    wall_ns: int = Field(ge=0, description="wall clock (time.time_ns) at that stage")


class Header(Model):
    seq: int = Field(ge=0, description="per-publisher sequence number; gaps mean loss")
    stamp_ns: int = Field(ge=0, description="capture time in ns (sim time in a lockstep simulation, else the wall clock)")
    producer: str = Field(min_length=1, max_length=128, description="producing service")
    schema_version: int = Field(description="SCHEMA_VERSION of the producer")
    wall_ns: int | None = Field(default=None, ge=0, description="wall clock (time.time_ns) when the content was "
                                "captured or computed: stamp_ns is sim time in lockstep; None before version 2")
    trace: tuple[TraceHop, ...] = Field(default=(), max_length=MAX_TRACE_HOPS, description=(
        "the observations this message was computed from (stage capture) and every stage since, oldest first; "
        "empty for an observation"))


class Message(Model):
    """Base of all bus messages."""

    header: Header
    # Set on message classes whose joint vectors follow the robot spec (checked against a receiver's spec).
    joint_vectors: ClassVar[dict[str, str]] = {}
    # The largest payload a receiver decodes; larger ones are rejected unread (too_large), so one huge
    # message cannot stall a service's callback thread. Hundreds of times the largest real message.
    max_payload_bytes: ClassVar[int] = 1024 * 1024

    @classmethod
    def type_name(cls) -> str:
        return cls.__name__


class Pose(Model):
    """A rigid transform: position in metres, orientation a unit quaternion (w, x, y, z)."""

    position: Vector3
    orientation: Quaternion

    @model_validator(mode="after")
    def _unit_quaternion(self) -> Pose:
        q = self.orientation
        norm = math.sqrt(q.dot(q))  # finite: checked as the field was validated
        if abs(norm - 1.0) > 1e-3:
            raise ValueError(f"orientation must be a unit quaternion (w, x, y, z); its norm is {norm:.6g}")
        return self

    @classmethod
    def identity(cls) -> Pose:
        return cls(position=np.zeros(3), orientation=np.array([1.0, 0.0, 0.0, 0.0]))


class RobotStateMixin(Model):
    robot_spec_hash: str = Field(pattern=r"^[0-9a-f]{16}$")


class BaseGroundTruth(Model):
    """World pose and velocity of the base. Exists only in simulation: never feed it to a policy that
    must run on the real robot."""

    simulation_only: Literal[True] = True
    world_T_base: Pose
    linear_velocity: Vector3 = Field(description="world frame, m/s")
    angular_velocity: Vector3 = Field(description="world frame, rad/s")


class Imu(Model):
    angular_velocity: Vector3 = Field(description="base frame, rad/s")
    orientation: Quaternion = Field(description="world_R_base as (w, x, y, z)")
    linear_acceleration: Vector3 = Field(description="base frame, m/s², gravity included")


class RobotState(RobotStateMixin, Message):
    joint_vectors: ClassVar[dict[str, str]] = {"position": "all", "velocity": "all", "effort": "all"}
    position: JointVector
    velocity: JointVector
    effort: JointVector
    imu: Imu
    base_mode: Literal["fixed", "floating", "kinematic"] = Field(
        description="fixed: mounted; floating: physics moves the base; kinematic: the base follows the "
                    "velocity command exactly (simulation without a locomotion policy)")
    ground_truth: BaseGroundTruth | None = None
    upper_applied: tuple[TraceHop, ...] = Field(default=(), max_length=MAX_TRACE_HOPS, description=(
        "the trace of the upper-body targets in force, ending with their stage 'applied' (when the simulator "
        "or driver handed them to the joints); empty before the first"))

    @model_validator(mode="after")
    def _same_lengths(self) -> RobotState:
        n = len(self.position)
        if len(self.velocity) != n or len(self.effort) != n:
            raise ValueError(
                f"position, velocity and effort must have one length; got {n}, {len(self.velocity)}, {len(self.effort)}"
            )
        return self


class Intrinsics(Model):
    width: int = Field(gt=0, le=8192)
    height: int = Field(gt=0, le=8192)
    fx: float = Field(gt=0)
    fy: float = Field(gt=0)
    cx: float
    cy: float


IMAGE_LAYOUT = {  # encoding -> (dtype, channels or None for single-channel 2-d)
    "rgb8": ("uint8", 3),
    "depth32f": ("float32", None),  # metres
    "depth16mm": ("uint16", None),  # millimetres
}


class CameraFrame(Message):
    """One raw image with its intrinsics and pose. ``encoding`` fixes the image's dtype and shape, with
    height and width from the intrinsics: rgb8 uint8 (height, width, 3); depth32f float32 metres and
    depth16mm uint16 millimetres, both (height, width)."""

    max_payload_bytes: ClassVar[int] = 64 * 1024 * 1024  # a 4K RGB-D frame is about 33 MB

    camera: str = Identifier
    encoding: Literal["rgb8", "depth32f", "depth16mm"]
    image: array_field("uint8", "float32", "uint16")
    intrinsics: Intrinsics
    world_T_camera: Pose = Field(description="camera pose; optical axis +z, x right, y down")

    @model_validator(mode="after")
    def _image_matches(self) -> CameraFrame:
        dtype, channels = IMAGE_LAYOUT[self.encoding]
        want = (self.intrinsics.height, self.intrinsics.width) + ((channels,) if channels else ())
        if str(self.image.dtype) != dtype or self.image.shape != want:
            raise ValueError(
                f"{self.encoding} image must be {dtype} of shape {want} (from intrinsics); "
                f"got {self.image.dtype} {tuple(self.image.shape)}"
            )
        return self


class ControllerInput(Model):
    """One hand-held controller as the teleop device reports it, in the device's own frame."""

    connected: bool = True
    pose: Pose = Field(description="device_T_controller")
    trigger: float = Field(ge=0.0, le=1.0, description="arm activation while held")
    grip: float = Field(ge=0.0, le=1.0, description="closes the four fingers")
    joystick: array_field("float64", shape=(2,)) = Field(description="x right, y forward, each in [-1, 1]")
    joystick_pressed: bool = Field(description="toggles thumb / walking")

    @model_validator(mode="after")
    def _joystick_range(self) -> ControllerInput:
        if np.abs(self.joystick).max() > 1.0:
            raise ValueError(f"joystick axes must be in [-1, 1]; got {self.joystick.tolist()}")
        return self


class TeleopButtons(Model):
    """Held state of the interface's buttons; the device mapping decides which physical button is which."""

    head_track_left: bool = False
    head_track_right: bool = False
    head_track_off: bool = False
    takeover: bool = False


class TeleopCommand(Message):
    device: str = Identifier
    left: ControllerInput
    right: ControllerInput
    buttons: TeleopButtons = TeleopButtons()


class BaseCommand(Model):
    """Base velocity request in the base frame; move False means stand."""

    vx: float = Field(ge=-5.0, le=5.0, description="m/s forward")
    vy: float = Field(ge=-5.0, le=5.0, description="m/s to the left")
    yaw_rate: float = Field(ge=-5.0, le=5.0, description="rad/s counter-clockwise")
    move: bool


class PolicyCommand(RobotStateMixin, Message):
    joint_vectors: ClassVar[dict[str, str]] = {"upper_body": "upper_body"}
    policy: str = Identifier
    version: str = Identifier
    upper_body: JointVector = Field(description="target positions in the spec's upper-body order")
    base: BaseCommand | None = None


class UpperBodyTargets(RobotStateMixin, Message):
    joint_vectors: ClassVar[dict[str, str]] = {"position": "upper_body"}
    source: str = Field(min_length=1, max_length=128, description="command source that drove these targets")
    position: JointVector


class BaseVelocity(Message):
    command: BaseCommand
    source: str = Field(min_length=1, max_length=128)


class LegTargets(RobotStateMixin, Message):
    joint_vectors: ClassVar[dict[str, str]] = {"position": "legs"}
    position: JointVector


class TaskEvent(Message):
    episode: int = Field(ge=0)
    task: str = Identifier
    kind: Literal["episode_start", "episode_end", "stage", "success", "failure"]
    stage: str | None = None
    success: bool | None = None
    detail: dict[str, float | int | str | bool] = {}
    # episode_start only: how the operator (scripted or human) means to do it, as the reset asked.
    strategy: dict[str, float | int | str | bool] | None = None


class Clock(Message):
    """Lockstep: control tick ``tick`` at ``sim_time_ns`` starts. ``expect`` lists what the services in
    the loop published at the previous tick (producer -> key -> last sequence number): a service waits
    until it holds those of its inputs before it steps, whatever order the network delivered them in."""

    tick: int = Field(ge=0)
    sim_time_ns: int = Field(ge=0)
    expect: dict[str, dict[str, int]] = {}


class TickDone(Message):
    """Lockstep: ``service`` has published its outputs for control tick ``tick``: key -> the last sequence
    number it published there during that tick."""

    service: str = Field(min_length=1, max_length=64)
    tick: int = Field(ge=0)
    outputs: dict[str, int] = {}


class ResetRequest(Message):
    """Ask the simulator to end the current episode and start a new one (the reply is the new episode's
    start event), or only to end it (``end_only``: the reply is its end event)."""

    seed: int = Field(ge=0, lt=2**32)
    out_of_distribution: bool | None = Field(default=None, description="None keeps the configured setting")
    strategy: dict[str, float | int | str | bool] | None = Field(
        default=None, description="the operator's plan for the episode, echoed in its episode_start event")
    end_only: bool = False


class SceneState(Message):
    """Simulation only: the world poses of the task's objects (and fixed landmarks such as rack slots),
    for scripted operators and evaluation. Never an input of a policy meant for the real robot."""

    simulation_only: Literal[True] = True
    task: str = Identifier
    episode: int = Field(ge=0)
    objects: dict[str, Pose]


class SwitchSource(Message):
    """Ask the whole-body controller to take its commands from ``source``: 'teleop' or
    'policy:NAME@VERSION'. The reply is a SourceState."""

    source: str = Field(pattern=r"^(teleop|policy:[A-Za-z0-9_.\-]+@[A-Za-z0-9_.\-]+)$")


class SourceState(Message):
    """The controller's answer to a SwitchSource: the source driving now and the one before the request.
    ``refused`` says why the switch did not happen (the requested source sends no fresh commands); the
    active source is then unchanged."""

    active: str
    previous: str
    switched: bool
    refused: str | None = None


class Heartbeat(Message):
    """A small periodic message for bring-up and tests; carries the phase of a reference signal."""

    value: float


MESSAGE_TYPES: dict[str, type[Message]] = {
    cls.type_name(): cls
    for cls in (RobotState, CameraFrame, TeleopCommand, PolicyCommand, UpperBodyTargets, BaseVelocity,
                LegTargets, TaskEvent, Clock, TickDone, ResetRequest, SceneState, SwitchSource, SourceState, Heartbeat)
}
