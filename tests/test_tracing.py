"""Traces without the bus: a policy command carries the capture (key, sequence number, stamp, wall time) of
every input of the observation its chunk was planned from, the controller's targets carry the command they
followed, the applied targets end with their application, and the latency meter of ``chorus trace`` takes
each hop at its first effect."""

import msgpack
import numpy as np
import pytest

from policy_service.executor import PolicyExecutor
from policy_service.policy import Policy
from policy_service.synthetic import write_two_mode_dataset
from policy_service.train import train
from robots import default_spec
from schemas.codec import DecodeError, decode, encode
from schemas.messages import (MAX_TRACE_HOPS, SCHEMA_VERSION, CameraFrame, Header, Heartbeat, Intrinsics,
                              PolicyCommand, TraceHop, UpperBodyTargets)
from schemas.topics import Topics
from schemas.tracing import APPLIED, POLICY_INPUT, derived_trace, message_hop, service_hop
from services.inspect import LatencyMeter
from tests.policy_helpers import tiny_config
from tests.test_codec import pose, robot_state
from tests.test_wbc_logic import controller_input, ik, teleop  # noqa: F401  (ik: the fixture)
from wbc_service.controller import ControllerConfig, WholeBodyController

SPEC = default_spec()
TOPICS = Topics("sim0")
MS = 1_000_000


def header(seq: int, stamp_ns: int, wall_ns: int | None, producer: str = "sim",
           trace: tuple[TraceHop, ...] = ()) -> Header:
    return Header(seq=seq, stamp_ns=stamp_ns, producer=producer, schema_version=SCHEMA_VERSION, wall_ns=wall_ns,
                  trace=trace)


def frame(seq: int, wall_ns: int) -> CameraFrame:
    intrinsics = Intrinsics(width=4, height=3, fx=2.0, fy=2.0, cx=2.0, cy=1.5)
    # In simulation the stamp is sim time, unrelated to the wall clock: a trace must keep both.
    return CameraFrame(header=header(seq, seq * 50 * MS, wall_ns), camera="head_rgb", encoding="rgb8",
                       image=np.zeros((3, 4, 3), np.uint8), intrinsics=intrinsics, world_T_camera=pose())


def state(seq: int, wall_ns: int):
    return robot_state().model_copy(update={"header": header(seq, seq * 10 * MS, wall_ns)})


def observed(frame_seq: int, state_seq: int, wall_ns: int) -> tuple[TraceHop, ...]:
    """The trace of a policy's observation: its inputs captured 5 and 2 ms before it took them."""
    return derived_trace((TOPICS.camera("head_rgb"), frame(frame_seq, wall_ns - 5 * MS)),
                         (TOPICS.state, state(state_seq, wall_ns - 2 * MS)),
                         then=(service_hop(POLICY_INPUT, "policy_v1", stamp_ns=0, wall_ns=wall_ns),))


def policy_command(seq: int, trace: tuple[TraceHop, ...], wall_ns: int, goal: np.ndarray | None = None) -> PolicyCommand:
    goal = SPEC.default_positions()[SPEC.upper_body_indices] if goal is None else goal
    return PolicyCommand(header=header(seq, 0, wall_ns, producer="policy_v1", trace=trace), robot_spec_hash=SPEC.hash,
                         policy="choice", version="v1", upper_body=goal)


# -- the fields -------------------------------------------------------------------------------------------------

def test_a_derived_trace_names_each_input_by_key_sequence_stamp_and_capture_time():
    trace = observed(frame_seq=7, state_seq=30, wall_ns=1_000 * MS)
    camera, robot, taken = trace
    assert (camera.stage, camera.key, camera.seq, camera.stamp_ns, camera.wall_ns) == (
        "capture", "chorus/sim0/camera/head_rgb", 7, 350 * MS, 995 * MS)
    assert (robot.stage, robot.key, robot.seq, robot.stamp_ns, robot.wall_ns) == (
        "capture", "chorus/sim0/state", 30, 300 * MS, 998 * MS)
    assert (taken.stage, taken.key, taken.seq, taken.wall_ns) == (POLICY_INPUT, "policy_v1", None, 1_000 * MS)


def test_traces_survive_the_codec_and_bad_hops_are_refused_with_a_reason():
    command = policy_command(3, observed(7, 30, 1_000 * MS), 1_040 * MS)
    assert decode(encode(command), PolicyCommand).header == command.header
    data = msgpack.unpackb(encode(command))
    data["header"]["trace"][0]["stage"] = "Not A Stage"
    with pytest.raises(DecodeError, match=r"invalid: PolicyCommand.header.trace\[0\].stage"):
        decode(msgpack.packb(data), PolicyCommand)
    data = msgpack.unpackb(encode(command))
    data["header"]["trace"] = data["header"]["trace"] * MAX_TRACE_HOPS
    with pytest.raises(DecodeError, match=r"header.trace"):
        decode(msgpack.packb(data), PolicyCommand)


def test_a_schema_version_1_message_still_decodes_and_starts_no_trace():
    """Recordings and producers of version 1 have neither a wall-clock time nor a trace."""
    data = msgpack.unpackb(encode(Heartbeat(header=header(4, 5, None), value=0.5)))
    data["header"] = {k: v for k, v in data["header"].items() if k not in ("wall_ns", "trace")} | {"schema_version": 1}
    old = decode(msgpack.packb(data), Heartbeat)
    assert old.header.schema_version == 1 and old.header.wall_ns is None and old.header.trace == ()
    old_frame = frame(1, 0).model_copy(update={"header": header(1, 0, None)})
    assert message_hop(TOPICS.camera("head_rgb"), old_frame) is None
    assert derived_trace((TOPICS.camera("head_rgb"), old_frame)) == ()


def test_an_untraced_message_type_is_refused_and_a_long_trace_keeps_its_newest_hops():
    with pytest.raises(ValueError, match="Heartbeat is no stage of a trace; traced types: .*PolicyCommand"):
        message_hop("chorus/sim0/heartbeat/x", Heartbeat(header=header(0, 0, 1), value=0.0))
    hops = tuple(service_hop("controller", f"s{i}", wall_ns=i) for i in range(MAX_TRACE_HOPS))
    command = policy_command(0, hops, wall_ns=10 ** 9)
    trace = derived_trace(("chorus/sim0/policy/choice/v1/command", command))
    assert len(trace) == MAX_TRACE_HOPS and trace[0].key == "s1" and trace[-1].stage == "policy_command"


# -- through the policy's executor ---------------------------------------------------------------------------

@pytest.fixture(scope="module")
def policy(tmp_path_factory) -> Policy:
    root = tmp_path_factory.mktemp("policy")
    data = write_two_mode_dataset(root / "data", SPEC, episodes=2, steps=5)
    train(data, root / "run", tiny_config("choice", train={"epochs": 1}), log=lambda _: None, progress=False)
    return Policy.load(root / "run")


def test_every_step_of_a_chunk_carries_the_observation_it_was_planned_from(policy):
    executor = PolicyExecutor(policy, SPEC, rate_hz=20.0)  # horizon 4, two steps executed per chunk
    width = sum(s.stop - s.start for s in policy.action_slices().values())
    predictions = []

    def predict(inputs):
        predictions.append(inputs)
        return np.zeros((policy.config.horizon, width), np.float32)

    observation = {"observation.state": np.zeros(SPEC.num_upper_body, np.float32)}
    first, second, third = (observed(7 + i, 30 + 5 * i, (1_000 + 50 * i) * MS) for i in range(3))
    executor.step(observation, predict, first)
    assert executor.planned_from == first and len(predictions) == 1
    executor.step(observation, predict, second)  # the chunk's second step: planned from the first observation
    assert executor.planned_from == first and len(predictions) == 1
    executor.step(observation, predict, third)
    assert executor.planned_from == third and len(predictions) == 2
    executor.reset()
    assert executor.planned_from == ()


# -- through the whole-body controller ------------------------------------------------------------------------

def test_the_controllers_targets_carry_the_policy_command_they_follow_and_its_origin(ik):  # noqa: F811
    controller = WholeBodyController(SPEC, ik, ControllerConfig(robot_R_device=np.eye(3)), SPEC.default_positions(),
                                     source="policy:choice@v1")
    origin = observed(7, 30, 1_000 * MS)
    command = policy_command(12, origin, wall_ns=1_040 * MS)
    out = controller.step(0.01, None, float("inf"), command, 0.0)
    assert out.followed is command
    key = TOPICS.policy_command("choice", "v1")
    trace = derived_trace((key, out.followed))
    assert trace[:3] == origin
    assert (trace[3].stage, trace[3].key, trace[3].seq, trace[3].wall_ns) == ("policy_command", key, 12, 1_040 * MS)
    stale = controller.step(0.01, None, float("inf"), command, 1.0)  # past the watchdog: holding, from nothing
    assert controller.stale and stale.followed is None


def test_the_controllers_targets_from_teleop_start_at_the_operators_input(ik):  # noqa: F811
    controller = WholeBodyController(SPEC, ik, ControllerConfig(robot_R_device=np.eye(3)), SPEC.default_positions())
    command = teleop(controller_input((0, 0, 0)))
    command = command.model_copy(update={"header": header(5, 77 * MS, 900 * MS, producer="teleop")})
    out = controller.step(0.01, command, 0.0, None, float("inf"))
    [hop] = derived_trace((TOPICS.teleop_command, out.followed))
    assert (hop.stage, hop.key, hop.seq, hop.stamp_ns, hop.wall_ns) == ("capture", TOPICS.teleop_command, 5, 77 * MS,
                                                                        900 * MS)


# -- at the simulator, and the latency meter -------------------------------------------------------------------

def applied_chain(frame_seq: int, input_ms: int, command_seq: int, command_ms: int, targets_seq: int,
                  targets_ms: int, applied_ms: int) -> tuple[TraceHop, ...]:
    """The trace a robot state reports: targets (from a policy command, from an observation) applied."""
    command = policy_command(command_seq, observed(frame_seq, 30 + frame_seq, input_ms * MS), command_ms * MS)
    controller_trace = derived_trace((TOPICS.policy_command("choice", "v1"), command))
    targets = UpperBodyTargets(header=header(targets_seq, 0, targets_ms * MS, "wbc", controller_trace),
                               robot_spec_hash=SPEC.hash, source="policy:choice@v1",
                               position=np.zeros(SPEC.num_upper_body))
    return derived_trace((TOPICS.cmd_upper, targets), then=(service_hop(APPLIED, "sim", 0, applied_ms * MS),))


def test_applied_targets_report_the_whole_way_from_capture_to_application():
    trace = applied_chain(7, 1_000, 12, 1_040, 90, 1_043, 1_050)
    assert [hop.stage for hop in trace] == ["capture", "capture", POLICY_INPUT, "policy_command", "controller", APPLIED]
    assert [hop.wall_ns // MS for hop in trace] == [995, 998, 1_000, 1_040, 1_043, 1_050]
    assert (trace[4].key, trace[4].seq) == (TOPICS.cmd_upper, 90)


def test_the_latency_meter_takes_each_hop_at_its_first_effect():
    meter = LatencyMeter()
    # One inference at 1000 ms; its chunk's first command at 1040, followed by targets at 1043 and
    # 1053, applied at 1050 and 1060; its second command at 1090, followed at 1093, applied at 1100.
    for state_report in (applied_chain(7, 1_000, 12, 1_040, 90, 1_043, 1_050),
                         applied_chain(7, 1_000, 12, 1_040, 90, 1_043, 1_050),  # the same targets, reported again
                         applied_chain(7, 1_000, 12, 1_040, 91, 1_053, 1_060),
                         applied_chain(7, 1_000, 13, 1_090, 95, 1_093, 1_100),
                         (service_hop("controller", "wbc", wall_ns=0),)):  # not applied: ignored
        meter.add(state_report)
    rows = {(r["kind"], r["hop"]): r for r in meter.report()}
    expected = {
        ("hop", "capture camera/head_rgb → policy_input"): [5.0],
        ("hop", "capture state → policy_input"): [2.0],
        ("hop", "policy_input → policy_command"): [40.0],
        ("hop", "policy_command → controller"): [3.0, 3.0],
        ("hop", "controller → applied"): [7.0, 7.0, 7.0],
        ("end_to_end", "capture camera/head_rgb+state → applied"): [55.0],
        ("age", "capture camera/head_rgb+state → applied"): [55.0, 65.0, 105.0],
    }
    assert list(rows) == list(expected) and meter.traces == 4
    for name, latencies in expected.items():
        row = rows[name]
        assert row["count"] == len(latencies) and row["max_ms"] == pytest.approx(max(latencies))
        assert row["p50_ms"] == pytest.approx(np.percentile(latencies, 50))
        assert row["p99_ms"] == pytest.approx(np.percentile(latencies, 99))
