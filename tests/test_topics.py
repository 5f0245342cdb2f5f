import pytest

from schemas.messages import CameraFrame, PolicyCommand, RobotState
from schemas.topics import (Topics, message_type_of, parse_service_token, schema_key, service_query, service_token,
                            topic_patterns_of)


def test_keys_live_under_the_robot_id():
    topics = Topics("robot7")
    assert topics.state == "chorus/robot7/state"
    assert topics.camera("head_rgb") == "chorus/robot7/camera/head_rgb"
    assert topics.policy_command("choice", "v2") == "chorus/robot7/policy/choice/v2/command"
    assert {topics.cmd_upper, topics.cmd_base_velocity, topics.cmd_legs} == {
        "chorus/robot7/cmd/upper", "chorus/robot7/cmd/base_velocity", "chorus/robot7/cmd/legs"}


def test_every_key_maps_back_to_its_message_type():
    topics = Topics()
    assert message_type_of(topics.state) is RobotState
    assert message_type_of(topics.camera("left_wrist_rgb")) is CameraFrame
    assert message_type_of(topics.policy_command("bc", "1.0")) is PolicyCommand
    assert message_type_of("chorus/sim0/nothing/here") is None
    assert message_type_of("elsewhere/sim0/state") is None


@pytest.mark.parametrize("bad", ["", "a/b", "*", "x$", "@hidden", "a#"])
def test_chunks_with_wildcards_or_verbatim_markers_are_refused(bad):
    with pytest.raises(ValueError, match="cannot be a key chunk"):
        Topics(bad)


def test_service_tokens_carry_name_version_host_pid_and_schema():
    key = service_token("robot-pc", "wbc", "1.2.0", 4242, "abc123")
    token = parse_service_token(key)
    assert (token.host, token.name, token.version, token.pid, token.schema_hash) == ("robot-pc", "wbc", "1.2.0", 4242, "abc123")
    assert key.startswith("chorus/services/robot-pc/wbc/")
    assert parse_service_token("chorus/services/robot-pc/wbc") is None
    assert service_query("*", "wbc", "stats") == "chorus/services/*/wbc/stats"


@pytest.mark.parametrize("taken", ["services", "schemas", "agents"])
def test_robot_ids_that_would_collide_with_the_buss_own_keys_are_refused(taken):
    with pytest.raises(ValueError, match="is taken"):
        Topics(taken)


def test_the_self_description_keys():
    assert Topics("robot7").spec == "chorus/robot7/spec"
    assert schema_key("RobotState") == "chorus/schemas/RobotState"
    assert message_type_of("chorus/schemas/RobotState") is None
    assert topic_patterns_of(PolicyCommand) == ["chorus/*/policy/*/*/command"]
    with pytest.raises(ValueError, match="cannot be a key chunk"):
        schema_key("Robot/State")
