"""Service kinds a manifest may name, imported only when used (a simulator pulls in MuJoCo, a policy
torch). A new kind is one line here, and one in KIND_PRIORITY."""

from __future__ import annotations

import importlib

SERVICE_KINDS: dict[str, str] = {
    "sim": "sim_service.service:SimService",
    "wbc": "wbc_service.service:WbcService",
    "teleop": "teleop_service.service:TeleopService",
    "scripted_teleop": "teleop_service.service:ScriptedTeleopService",
    "signal_generator": "services.builtin.signal_generator:SignalGenerator",
    "joint_exerciser": "services.builtin.joint_exerciser:JointExerciser",
    "locomotion": "locomotion_service.service:LocomotionService",
    "stream_monitor": "services.builtin.stream_monitor:StreamMonitor",
    "recorder": "services.recording.service:RecorderService",
    "episode_recorder": "services.recording.service:EpisodeRecorderService",
    "policy": "policy_service.service:PolicyService",
}

# How each kind is scheduled (services.priority) unless its manifest entry says otherwise: the simulator
# or robot driver and the controllers first, then what commands them, tools last.
KIND_PRIORITY: dict[str, str] = {
    "sim": "control",
    "wbc": "control",
    "locomotion": "control",
    "teleop": "command",
    "scripted_teleop": "command",
    "policy": "command",
    "signal_generator": "control",  # stands in for a robot's driver
    "joint_exerciser": "control",  # stands in for the controller
    "stream_monitor": "tool",
    "recorder": "tool",
    "episode_recorder": "tool",
}


def service_class(kind: str) -> type:
    if kind not in SERVICE_KINDS:
        raise KeyError(f"unknown service kind {kind!r}; known kinds: {sorted(SERVICE_KINDS)}")
    module_name, class_name = SERVICE_KINDS[kind].split(":")
    return getattr(importlib.import_module(module_name), class_name)
