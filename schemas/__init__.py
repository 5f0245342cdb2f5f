"""Messages, codec, topic names and the robot-spec model shared by every service."""

from schemas.codec import DecodeError, decode, encode
from schemas.messages import SCHEMA_VERSION, Header, Message
from schemas.robot_spec import RobotSpec
from schemas.topics import Topics

__all__ = ["SCHEMA_VERSION", "DecodeError", "Header", "Message", "RobotSpec", "Topics", "decode", "encode"]
