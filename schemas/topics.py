"""Every key expression of the system. No service spells a key by hand: they all come from here."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import zenoh

from schemas.messages import (BaseVelocity, CameraFrame, Clock, Heartbeat, LegTargets, Message, PolicyCommand,
                              RobotState, SceneState, TaskEvent, TeleopCommand, TickDone, UpperBodyTargets)

ROOT = "chorus"
SERVICES = f"{ROOT}/services"
# Every message type's JSON schema, one key per type (chorus/schemas/RobotState); see schemas/self_description.py.
SCHEMAS = f"{ROOT}/schemas"
# Host agents (chorus agent): their presence, their requests, and the tokens of the commands that own services.
AGENTS = f"{ROOT}/agents"
_NOT_ROBOT_IDS = ("services", "schemas", "agents")  # chunks under chorus/ that are not a robot's

# Topic pattern (relative to chorus/<robot>) -> message type.
_TOPIC_TYPES: tuple[tuple[str, type[Message]], ...] = (
    ("state", RobotState),
    ("camera/*", CameraFrame),
    ("teleop/command", TeleopCommand),
    ("policy/*/*/command", PolicyCommand),
    ("cmd/upper", UpperBodyTargets),
    ("cmd/base_velocity", BaseVelocity),
    ("cmd/legs", LegTargets),
    ("task/events", TaskEvent),
    ("clock", Clock),
    ("sim/scene", SceneState),
    ("clock/done/*", TickDone),
    ("heartbeat/*", Heartbeat),
)


def check_chunk(value: str, what: str) -> str:
    """A single key-expression chunk: non-empty, no wildcard or separator, not verbatim ('@')."""
    if not value or any(c in value for c in "/*$#?") or value.startswith("@"):
        raise ValueError(f"{what} {value!r} cannot be a key chunk: no '/', '*', '$', '#', '?', and no leading '@'")
    return value


@dataclass(frozen=True)
class Topics:
    robot: str = "sim0"

    def __post_init__(self) -> None:
        check_chunk(self.robot, "robot id")
        if self.robot in _NOT_ROBOT_IDS:
            raise ValueError(f"robot id {self.robot!r} is taken: chorus/{self.robot}/ holds no robot's topics")

    @property
    def prefix(self) -> str:
        return f"{ROOT}/{self.robot}"

    @property
    def all(self) -> str:
        return f"{self.prefix}/**"

    @property
    def state(self) -> str:
        return f"{self.prefix}/state"

    def camera(self, name: str) -> str:
        return f"{self.prefix}/camera/{check_chunk(name, 'camera')}"

    @property
    def teleop_command(self) -> str:
        return f"{self.prefix}/teleop/command"

    def policy_command(self, name: str, version: str) -> str:
        return f"{self.prefix}/policy/{check_chunk(name, 'policy')}/{check_chunk(version, 'version')}/command"

    @property
    def cmd_upper(self) -> str:
        return f"{self.prefix}/cmd/upper"

    @property
    def cmd_base_velocity(self) -> str:
        return f"{self.prefix}/cmd/base_velocity"

    @property
    def cmd_legs(self) -> str:
        return f"{self.prefix}/cmd/legs"

    @property
    def task_events(self) -> str:
        return f"{self.prefix}/task/events"

    @property
    def clock(self) -> str:
        return f"{self.prefix}/clock"

    def clock_done(self, service: str) -> str:
        return f"{self.prefix}/clock/done/{check_chunk(service, 'service')}"

    @property
    def sim_scene(self) -> str:
        """Simulation only: poses of the task's objects (SceneState)."""
        return f"{self.prefix}/sim/scene"

    @property
    def sim_reset(self) -> str:
        """Queryable of the simulator: a ResetRequest starts a new episode."""
        return f"{self.prefix}/sim/reset"

    @property
    def sim_episode(self) -> str:
        """Queryable of the simulator once an episode has started: that episode's start (TaskEvent), for
        a service that starts mid-episode (a restarted scripted operator)."""
        return f"{self.prefix}/sim/episode"

    def heartbeat(self, name: str) -> str:
        return f"{self.prefix}/heartbeat/{check_chunk(name, 'heartbeat')}"

    @property
    def frame_transforms(self) -> str:
        """In Foxglove exports only (chorus export foxglove), not on the bus: the robot's frames computed
        from its recorded joint states, as foxglove.FrameTransforms."""
        return f"{self.prefix}/transforms"

    @property
    def spec(self) -> str:
        """Queryable of the robot's driver: the robot spec as JSON (joint names, order, groups, limits)."""
        return f"{self.prefix}/spec"


def schema_key(type_name: str) -> str:
    """Key whose queryable answers a message type's JSON schema (all of them: ``chorus/schemas/**``)."""
    return f"{SCHEMAS}/{check_chunk(type_name, 'message type')}"


def topic_patterns_of(cls: type[Message]) -> list[str]:
    """The key expressions, for any robot, that carry messages of ``cls`` (empty for request types)."""
    return [f"{ROOT}/*/{pattern}" for pattern, carried in _TOPIC_TYPES if carried is cls]


@lru_cache(maxsize=4096)  # asked for every received sample; bounded, as keys come from the network
def message_type_of(key: str) -> type[Message] | None:
    """The message type a concrete key carries, whatever the robot id; None for keys outside the table."""
    parts = key.split("/", 2)
    if len(parts) < 3 or parts[0] != ROOT or parts[1] in _NOT_ROBOT_IDS:
        return None
    relative = zenoh.KeyExpr(parts[2])
    for pattern, cls in _TOPIC_TYPES:
        if zenoh.KeyExpr(pattern).includes(relative):
            return cls
    return None


# -- services: liveliness tokens and introspection queryables -----------------------------------------------

def service_token(host: str, name: str, version: str, pid: int, schema: str) -> str:
    """Liveliness key of a running service; its chunks carry name, version, host, pid and schema hash."""
    for value, what in ((host, "host"), (name, "service name"), (version, "version"), (schema, "schema hash")):
        check_chunk(value, what)
    return f"{SERVICES}/{host}/{name}/{version}/{pid}/{schema}"


@dataclass(frozen=True)
class ServiceToken:
    host: str
    name: str
    version: str
    pid: int
    schema_hash: str


def parse_service_token(key: str) -> ServiceToken | None:
    parts = key.split("/")
    if len(parts) != 7 or "/".join(parts[:2]) != SERVICES or not parts[5].isdigit():
        return None
    return ServiceToken(host=parts[2], name=parts[3], version=parts[4], pid=int(parts[5]), schema_hash=parts[6])


def service_query(host: str, name: str, what: str) -> str:
    """Key of a service's introspection queryable: info, stats or config ('*' allowed for host)."""
    return f"{SERVICES}/{host}/{name}/{what}"


# -- host agents ----------------------------------------------------------------------------------------------

AGENT_VERBS = ("start", "stop", "status", "logs")


def agent_token(host: str) -> str:
    """Liveliness key of a host's agent (`chorus agent`): present while it runs."""
    return f"{AGENTS}/{check_chunk(host, 'host')}/alive"


def up_token(host: str) -> str:
    """Liveliness key of a `chorus up` running on ``host`` itself: it answers agent requests for its host,
    whose services are its own (no other host's `chorus up` starts them)."""
    return f"{AGENTS}/{check_chunk(host, 'host')}/up"


def agent_request(host: str, verb: str) -> str:
    """Key of a host agent's queryable for ``verb`` (start, stop, status, logs)."""
    if verb not in AGENT_VERBS:
        raise ValueError(f"agent verb {verb!r}: one of {', '.join(AGENT_VERBS)}")
    return f"{AGENTS}/{check_chunk(host, 'host')}/request/{verb}"


def owner_token(host: str, owner: str) -> str:
    """Liveliness key of a command (`chorus up`) that owns services on ``host``: when it goes, the host's
    agent stops them."""
    return f"{AGENTS}/{check_chunk(host, 'host')}/owners/{check_chunk(owner, 'owner')}"


def owner_tokens(host: str) -> str:
    """Every owner token of ``host`` (what its agent watches)."""
    return f"{AGENTS}/{check_chunk(host, 'host')}/owners/*"


def owner_of_token(key: str) -> str | None:
    """The owner named by a key of ``owner_token``'s form; None for other keys."""
    parts = key.split("/")
    return parts[4] if len(parts) == 5 and f"{parts[0]}/{parts[1]}" == AGENTS and parts[3] == "owners" else None
