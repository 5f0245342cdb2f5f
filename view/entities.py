"""Every Rerun entity path and timeline the view writes: the viewer's layout and the tests read them here."""

from __future__ import annotations

WORLD = "world"
ROBOT = f"{WORLD}/robot"
BASE = f"{WORLD}/base"
SCENE = f"{WORLD}/scene"
CAMERAS = f"{WORLD}/cameras"
JOINTS = "joints"
BASE_COMMAND = "base_command"
EVENTS = "events"
POLICY = "policy"
POLICY_SELECTED = f"{POLICY}/selected"  # the executed proposal's index
POLICY_PROPOSALS = f"{POLICY}/proposals"  # the K x T x A tensor
POLICY_PATHS = f"{WORLD}/policy/hand_paths"  # the end effectors along each proposed chunk

# Timelines. Stamps come from two clocks: the simulator's (sim time from 0) and the wall clock (a real
# robot, or a service that keeps no sim time); each has its own timeline, as their values cannot mix.
SIM_TIME = "sim_time"
CAPTURE_TIME = "capture_time"
LOG_TIME = "log_time"  # when the message reached the view (live) or the recorder (an MCAP recording)
STEP = "step"  # the step of an episode (a dataset)


def body(name: str) -> str:
    return f"{ROBOT}/{name}"


def body_geometry(name: str, shape: str) -> str:
    return f"{ROBOT}/{name}/{shape}"


def camera(name: str) -> str:
    return f"{CAMERAS}/{name}"


def camera_image(name: str) -> str:
    return f"{CAMERAS}/{name}/image"


def joint_position(name: str) -> str:
    return f"{JOINTS}/{name}/position"


def joint_target(name: str) -> str:
    return f"{JOINTS}/{name}/target"


def joint_policy_target(name: str) -> str:
    """What a policy asked of an upper-body joint, before the controller's mux, limits and blending."""
    return f"{JOINTS}/{name}/policy"


def joint_proposal(name: str, proposal: int) -> str:
    """The first target of a Choice Policy's proposal ``proposal`` for a joint."""
    return f"{JOINTS}/{name}/proposal_{proposal}"


def policy_score(proposal: int) -> str:
    """A proposal's score: the MSE to the demonstration the policy predicts for it (lower is better)."""
    return f"{POLICY}/score/{proposal}"


def scene_object(name: str) -> str:
    return f"{SCENE}/{name}"


def base_command(field: str) -> str:
    return f"{BASE_COMMAND}/{field}"
