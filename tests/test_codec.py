import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robots import default_spec
from schemas.codec import DecodeError, decode, encode, encoding_of, type_name_from_encoding
from schemas.messages import (MESSAGE_TYPES, SCHEMA_VERSION, BaseCommand, BaseGroundTruth, BaseVelocity, CameraFrame,
                              Clock, ControllerInput, Header, Heartbeat, Imu, Intrinsics, LegTargets, PolicyCommand,
                              Message, Pose, ResetRequest, RobotState, SceneState, SourceState, SwitchSource, TaskEvent, TeleopButtons, TeleopCommand,
                              TickDone,
                              UpperBodyTargets)

SPEC = default_spec()


def header(seq: int = 0) -> Header:
    return Header(seq=seq, stamp_ns=123_456_789, producer="test", schema_version=SCHEMA_VERSION)


def pose() -> Pose:
    return Pose(position=np.array([0.1, 0.2, 0.3]), orientation=np.array([0.0, 1.0, 0.0, 0.0]))


def controller(trigger: float = 0.5) -> ControllerInput:
    return ControllerInput(pose=pose(), trigger=trigger, grip=0.25, joystick=np.array([0.1, -0.9]),
                           joystick_pressed=True)


def robot_state() -> RobotState:
    n = SPEC.num_joints
    return RobotState(
        header=header(), robot_spec_hash=SPEC.hash, position=SPEC.default_positions(), velocity=np.linspace(-1, 1, n),
        effort=np.zeros(n),
        imu=Imu(angular_velocity=np.array([0.01, 0.0, -0.02]), orientation=np.array([1.0, 0.0, 0.0, 0.0]),
                linear_acceleration=np.array([0.0, 0.0, 9.81])),
        base_mode="floating",
        ground_truth=BaseGroundTruth(world_T_base=pose(), linear_velocity=np.zeros(3), angular_velocity=np.zeros(3)),
    )


def one_of_each() -> list:
    intrinsics = Intrinsics(width=4, height=3, fx=2.0, fy=2.0, cx=2.0, cy=1.5)
    return [
        robot_state(),
        CameraFrame(header=header(), camera="head_rgb", encoding="rgb8", image=np.arange(36, dtype=np.uint8).reshape(3, 4, 3),
                    intrinsics=intrinsics, world_T_camera=pose()),
        CameraFrame(header=header(), camera="head_depth", encoding="depth32f", image=np.full((3, 4), 1.5, np.float32),
                    intrinsics=intrinsics, world_T_camera=pose()),
        CameraFrame(header=header(), camera="head_depth", encoding="depth16mm", image=np.full((3, 4), 1500, np.uint16),
                    intrinsics=intrinsics, world_T_camera=pose()),
        TeleopCommand(header=header(), device="quest", left=controller(), right=controller(1.0),
                      buttons=TeleopButtons(head_track_left=True)),
        PolicyCommand(header=header(), robot_spec_hash=SPEC.hash, policy="choice", version="v1",
                      upper_body=np.zeros(SPEC.num_upper_body), base=BaseCommand(vx=0.3, vy=0.0, yaw_rate=0.1, move=True)),
        UpperBodyTargets(header=header(), robot_spec_hash=SPEC.hash, source="teleop", position=np.zeros(SPEC.num_upper_body)),
        BaseVelocity(header=header(), source="teleop", command=BaseCommand(vx=0.0, vy=0.0, yaw_rate=0.0, move=False)),
        LegTargets(header=header(), robot_spec_hash=SPEC.hash, position=np.zeros(SPEC.num_legs)),
        TaskEvent(header=header(), episode=3, task="dishwasher", kind="stage", stage="pickup", detail={"height_m": 0.07}),
        Clock(header=header(), tick=10, sim_time_ns=100_000_000),
        TickDone(header=header(), service="wbc", tick=10),
        ResetRequest(header=header(), seed=7),
        SwitchSource(header=header(), source="policy:choice@v2"),
        SceneState(header=header(), task="dishwasher", episode=2, objects={"plate": pose()}),
        SourceState(header=header(), active="teleop", previous="policy:bc@1", switched=True),
        Heartbeat(header=header(), value=0.5),
    ]


def assert_same(a, b) -> None:
    assert type(a) is type(b)
    for name in type(a).model_fields:
        assert_values_same(getattr(a, name), getattr(b, name))


def assert_values_same(x, y) -> None:
    if isinstance(x, np.ndarray):
        assert x.dtype == y.dtype and x.shape == y.shape and np.array_equal(x, y)
    elif hasattr(type(x), "model_fields"):
        assert_same(x, y)
    elif isinstance(x, dict):
        assert x.keys() == y.keys()
        for key in x:
            assert_values_same(x[key], y[key])
    else:
        assert x == y


@pytest.mark.parametrize("message", one_of_each(), ids=lambda m: type(m).__name__)
def test_every_message_round_trips(message):
    back = decode(encode(message), type(message), SPEC)
    assert_same(message, back)


def test_every_message_type_is_covered():
    assert {type(m).__name__ for m in one_of_each()} == set(MESSAGE_TYPES)


def test_encoding_names_the_type():
    assert type_name_from_encoding(encoding_of(RobotState)) == "RobotState"
    assert type_name_from_encoding("application/json") is None


def mutate(message, change) -> bytes:
    data = msgpack.unpackb(encode(message))
    change(data)
    return msgpack.packb(data)


@pytest.mark.parametrize("payload, reason, words", [
    (b"\xc1\xc1", "malformed", "not msgpack"),
    (msgpack.packb([1, 2, 3]), "malformed", "expected a map"),
    (mutate(robot_state(), lambda d: d["header"].update(schema_version=SCHEMA_VERSION + 1)), "schema_version", "this build speaks"),
    (mutate(robot_state(), lambda d: d.pop("imu")), "missing_field", "RobotState.imu"),
    (mutate(robot_state(), lambda d: d.update(extra=1)), "unknown_field", "RobotState.extra"),
    (mutate(robot_state(), lambda d: d["position"].update(data=np.full(44, np.nan).tobytes())), "not_finite", "RobotState.position"),
    (mutate(robot_state(), lambda d: d["imu"]["orientation"].update(shape=[5], data=b"\0" * 40)), "shape", "imu.orientation"),
    (mutate(robot_state(), lambda d: d["velocity"].update(dtype="float32", data=b"\0" * 176)), "dtype", "RobotState.velocity"),
    (mutate(robot_state(), lambda d: d.update(robot_spec_hash="0" * 16)), "robot_spec", "is for robot spec 0000000000000000"),
    (mutate(robot_state(), lambda d: [d[k].update(shape=[43], data=d[k]["data"][:344]) for k in ("position", "velocity", "effort")]),
     "shape", "has 43 values; spec chorus_humanoid has 44"),
    (mutate(robot_state(), lambda d: d["velocity"].update(shape=[43], data=d["velocity"]["data"][:344])), "invalid", "one length"),
    (mutate(robot_state(), lambda d: d["header"].update(seq=-1)), "invalid", "header.seq"),
])
def test_bad_messages_are_rejected_with_a_reason(payload, reason, words):
    with pytest.raises(DecodeError) as caught:
        decode(payload, RobotState, SPEC)
    assert caught.value.reason == reason
    assert words in str(caught.value)


def test_a_payload_over_its_types_bound_is_rejected_unread():
    padded = mutate(robot_state(), lambda d: d.update(padding=[None] * (2 * 1024 * 1024)))  # 2 MiB of nil
    with pytest.raises(DecodeError) as caught:
        decode(padded, RobotState, SPEC)
    assert caught.value.reason == "too_large" and "for RobotState" in str(caught.value)
    # A camera frame may be large: 1280x960 RGB (3.7 MB) decodes.
    frame = CameraFrame(header=header(), camera="head_rgb", encoding="rgb8", image=np.zeros((960, 1280, 3), np.uint8),
                        intrinsics=Intrinsics(width=1280, height=960, fx=900.0, fy=900.0, cx=640.0, cy=480.0),
                        world_T_camera=pose())
    assert decode(encode(frame), CameraFrame).image.shape == (960, 1280, 3)


def test_spec_check_is_optional_but_shapes_are_always_checked():
    other = mutate(robot_state(), lambda d: d.update(robot_spec_hash="f" * 16))
    assert decode(other, RobotState).robot_spec_hash == "f" * 16
    with pytest.raises(DecodeError, match="robot_spec"):
        decode(other, RobotState, SPEC)


@pytest.mark.parametrize("build, words", [
    (lambda: Pose(position=np.zeros(3), orientation=np.array([1.0, 1.0, 0.0, 0.0])), "unit quaternion"),
    (lambda: controller(trigger=1.5), "less than or equal to 1"),
    (lambda: ControllerInput(pose=pose(), trigger=0, grip=0, joystick=np.array([2.0, 0.0]), joystick_pressed=False),
     "joystick axes"),
    (lambda: CameraFrame(header=header(), camera="c", encoding="rgb8", image=np.zeros((3, 4), np.uint8),
                         intrinsics=Intrinsics(width=4, height=3, fx=1, fy=1, cx=1, cy=1), world_T_camera=pose()),
     r"rgb8 image must be uint8 of shape \(3, 4, 3\)"),
    (lambda: CameraFrame(header=header(), camera="bad/name", encoding="rgb8", image=np.zeros((3, 4, 3), np.uint8),
                         intrinsics=Intrinsics(width=4, height=3, fx=1, fy=1, cx=1, cy=1), world_T_camera=pose()),
     "should match pattern"),
    (lambda: BaseCommand(vx=float("nan"), vy=0, yaw_rate=0, move=True), "finite"),
])
def test_invalid_messages_cannot_be_built(build, words):
    with pytest.raises(ValueError, match=words):
        build()


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=512))
def test_random_bytes_only_ever_raise_decode_error(payload):
    with pytest.raises(DecodeError):
        decode(payload, RobotState, SPEC)


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 1499), st.integers(0, 255))
def test_flipped_bytes_decode_or_fail_cleanly(position, value):
    payload = bytearray(encode(robot_state()))
    payload[position % len(payload)] = value
    try:
        decode(bytes(payload), RobotState, SPEC)
    except DecodeError:
        pass


# -- the compiled wire form (schemas/wire_form.py): the same bytes and the same refusals ---------------

def large_frame() -> CameraFrame:
    image = np.random.default_rng(0).integers(0, 256, (224, 224, 3), dtype=np.uint8)
    return CameraFrame(header=header(), camera="head_rgb", encoding="rgb8", image=image,
                       intrinsics=Intrinsics(width=224, height=224, fx=160.0, fy=160.0, cx=112.0, cy=112.0),
                       world_T_camera=pose())


@pytest.mark.parametrize("message", one_of_each() + [large_frame()], ids=lambda m: type(m).__name__)
def test_encoding_is_msgpack_of_the_model_dump(message):
    assert encode(message) == msgpack.packb(message.model_dump(), use_bin_type=True)


def test_strided_and_large_arrays_encode_as_their_c_order_bytes():
    strided = np.arange(3.0 * SPEC.num_joints)[::3]
    state = robot_state().model_copy(update={"position": strided})
    assert msgpack.unpackb(encode(state))["position"]["data"] == strided.tobytes()
    frame = large_frame()
    mirrored = frame.model_copy(update={"image": frame.image[:, ::-1]})  # large and not contiguous
    for message in (frame, mirrored):
        back = decode(encode(message), CameraFrame)
        assert np.array_equal(back.image, message.image) and not back.image.flags.writeable


def scene() -> SceneState:
    return SceneState(header=header(), task="dishwasher", episode=2, objects={"plate": pose(), "cup": pose()})


def teleop() -> TeleopCommand:
    return TeleopCommand(header=header(), device="quest", left=controller(), right=controller(1.0))


def depth_frame() -> CameraFrame:
    return CameraFrame(header=header(), camera="head_depth", encoding="depth32f", image=np.full((3, 4), 1.5, np.float32),
                       intrinsics=Intrinsics(width=4, height=3, fx=2.0, fy=2.0, cx=2.0, cy=1.5), world_T_camera=pose())


def nan_data(wire: dict) -> None:
    wire["data"] = np.full(len(wire["data"]) // 8, np.nan).tobytes()


@pytest.mark.parametrize("message, change, reason, words", [
    (robot_state(), lambda d: nan_data(d["imu"]["orientation"]), "not_finite", "RobotState.imu.orientation: array holds NaN"),
    (robot_state(), lambda d: d["ground_truth"]["world_T_base"]["orientation"].update(dtype="int64"), "dtype",
     "RobotState.ground_truth.world_T_base.orientation: dtype 'int64' not allowed"),
    (robot_state(), lambda d: d["effort"].update(data=b"\0" * 8), "shape", "RobotState.effort: shape [44] of float64 needs 352 bytes"),
    (robot_state(), lambda d: d["position"].pop("shape"), "invalid", "RobotState.position: array map must have exactly the keys"),
    (robot_state(), lambda d: d.update(position=[0.0] * SPEC.num_joints), "invalid", "RobotState.position: expected an array map"),
    (robot_state(), lambda d: d.update(velocity=[{}]), "invalid", "RobotState.velocity: expected an array map"),
    (robot_state(), lambda d: d["imu"].update(orientation="text"), "invalid", "RobotState.imu.orientation: expected an array map"),
    (robot_state(), lambda d: d.update(imu=[1, 2]), "invalid", "RobotState.imu: Input should be a valid dictionary"),
    (robot_state(), lambda d: d["imu"].pop("orientation"), "missing_field", "RobotState.imu.orientation: Field required"),
    (robot_state(), lambda d: d["ground_truth"]["world_T_base"]["orientation"].update(data=np.array([1.0, 1, 0, 0]).tobytes()),
     "invalid", "unit quaternion"),
    (scene(), lambda d: nan_data(d["objects"]["cup"]["position"]), "not_finite", "SceneState.objects.cup.position"),
    (scene(), lambda d: d["objects"].update(cup=5), "invalid", "SceneState.objects.cup: Input should be a valid dictionary"),
    (teleop(), lambda d: d["right"]["pose"]["orientation"].update(shape=[2, 2]), "shape",
     "TeleopCommand.right.pose.orientation: expected a 1-d array"),
    (teleop(), lambda d: d["left"]["joystick"].update(data=np.array([0.0, 3.0]).tobytes()), "invalid", "joystick axes"),
    (depth_frame(), lambda d: d["image"].update(data=np.full((3, 4), np.inf, np.float32).tobytes()), "not_finite",
     "CameraFrame.image: array holds NaN or infinite"),
    (depth_frame(), lambda d: d["image"].update(dtype="uint16", data=b"\0" * 24), "invalid", "depth32f image must be float32"),
    (large_frame(), lambda d: d["image"].update(shape=[224, 223, 3], data=d["image"]["data"][: 224 * 223 * 3]), "invalid",
     "rgb8 image must be uint8 of shape (224, 224, 3)"),
    (large_frame(), lambda d: d["header"].update(schema_version=0), "schema_version", "schema_version 0"),
])
def test_bad_arrays_anywhere_in_a_message_are_rejected_with_where_and_what(message, change, reason, words):
    with pytest.raises(DecodeError) as caught:
        decode(mutate(message, change), type(message), SPEC)
    assert caught.value.reason == reason
    assert words in str(caught.value)


def test_a_wrong_spec_hash_is_refused_through_the_wire_form_of_every_joint_stream():
    for message in one_of_each():
        if type(message).joint_vectors:
            payload = mutate(message, lambda d: d.update(robot_spec_hash="1" * 16))
            with pytest.raises(DecodeError, match="is for robot spec 1111111111111111"):
                decode(payload, type(message), SPEC)


def test_a_version_1_message_still_decodes():
    payload = mutate(robot_state(), lambda d: (d["header"].update(schema_version=1), d["header"].pop("wall_ns"),
                                               d["header"].pop("trace"), d.pop("upper_applied")))
    back = decode(payload, RobotState, SPEC)
    assert back.header.schema_version == 1 and back.header.wall_ns is None and back.upper_applied == ()


def all_message_types() -> set[type]:
    import schemas.agent
    import schemas.service_info  # noqa: F401  (their message types subclass Message)

    found, todo = set(), [Message]
    while todo:
        for cls in todo.pop().__subclasses__():
            found.add(cls)
            todo.append(cls)
    return found


def test_building_messages_in_python_keeps_its_own_checks_after_the_wire_form_is_compiled():
    from schemas.wire_form import wire_form

    types = all_message_types()
    assert set(MESSAGE_TYPES.values()) <= types and len(types) > len(MESSAGE_TYPES)
    for cls in types:
        wire_form(cls)
    assert all(model.__pydantic_complete__ for model in (Imu, Pose, BaseGroundTruth, ControllerInput, RobotState))
    with pytest.raises(ValueError, match="NaN"):
        Imu(angular_velocity=np.array([np.nan, 0, 0]), orientation=np.array([1.0, 0, 0, 0]), linear_acceleration=np.zeros(3))
    with pytest.raises(ValueError, match="expected shape"):
        BaseGroundTruth(world_T_base=pose(), linear_velocity=np.zeros(4), angular_velocity=np.zeros(3))
    # ... and a model given as a dict of wire maps is still validated by the model's own schema.
    assert Imu.model_validate(msgpack.unpackb(encode(robot_state()))["imu"]).orientation.tolist() == [1.0, 0, 0, 0]


def test_array_places_the_wire_form_cannot_convert_are_refused_when_it_is_compiled():
    from pydantic import BaseModel, field_validator

    from schemas.arrays import array_field
    from schemas.wire_form import wire_form

    class ArraysInADict(BaseModel):
        model_config = {"arbitrary_types_allowed": True}
        vectors: dict[str, array_field("float64", ndim=1)]

    class ArraysInAUnion(BaseModel):
        model_config = {"arbitrary_types_allowed": True}
        either: Pose | int

    class ArraysBehindABeforeValidator(BaseModel):
        pose: Pose

        @field_validator("pose", mode="before")
        @classmethod
        def _as_is(cls, value):
            return value

    for cls, words in ((ArraysInADict, "containers of arrays"), (ArraysInAUnion, "inside a union"),
                       (ArraysBehindABeforeValidator, "inside a function-before")):
        with pytest.raises(TypeError, match=words):
            wire_form(cls)
