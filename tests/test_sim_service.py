"""The simulator: physics core without the bus, and the service as a process over Zenoh, in real time
and in lockstep."""


import mujoco
import numpy as np
import pytest
import zenoh

import sim_service  # noqa: F401  (MUJOCO_GL before MuJoCo)
from robots import DEFAULT_SPEC_PATH, default_spec
from schemas.codec import encode
from schemas.messages import BaseCommand, CameraFrame, ResetRequest, RobotState, TaskEvent, UpperBodyTargets
from schemas.service_info import ServiceStats
from schemas.topics import Topics
from services.watchdog import Watchdog
from sim_service.service import base_velocity
from sim_service.simulation import KINEMATIC_ACCELERATION, Simulation
from tests.conftest import client, start_service, stop_service, wait_for, write_manifest
from tests.test_codec import header

SPEC = default_spec()


@pytest.fixture(scope="module")
def shelf() -> Simulation:
    sim = Simulation(SPEC, DEFAULT_SPEC_PATH, "shelf")
    yield sim
    sim.close()


def test_pd_holds_the_default_pose_on_the_shelf_for_10_s(shelf):
    shelf.reset(0)
    errors = []
    for tick in range(1000):
        shelf.step()
        if tick % 100 == 99:
            errors.append(np.abs(shelf.joint_state()[0] - SPEC.default_positions()).max())
    assert max(errors) < 0.05
    assert abs(errors[-1] - errors[1]) < 1e-3  # settled: no drift between 2 s and 10 s


def test_targets_are_clamped_to_the_spec_limits(shelf):
    shelf.reset(0)
    lower, upper = SPEC.limits()
    indices = SPEC.upper_body_indices
    shelf.set_targets(indices, upper[indices] + 1.0)
    assert np.array_equal(shelf.targets[indices], upper[indices])
    assert np.array_equal(shelf.data.ctrl[shelf.actuator_ids[indices]], upper[indices])


def test_head_pitch_target_moves_the_head_and_its_camera_down(shelf):
    shelf.reset(0)
    before = shelf.render("head_camera", 32, 32).world_orientation
    pitch = SPEC.joint_names.index("head_pitch")
    shelf.set_targets(np.array([pitch]), np.array([0.8]))
    for _ in range(100):
        shelf.step()
    assert abs(shelf.joint_state()[0][pitch] - 0.8) < 0.05
    after = shelf.render("head_camera", 32, 32).world_orientation
    assert not np.allclose(before, after)


def test_cameras_render_rgb_and_depth_with_intrinsics(shelf):
    shelf.reset(0)
    rgb = shelf.render("head_camera", 64, 48)
    depth = shelf.render("head_camera", 64, 48, depth=True)
    assert rgb.image.shape == (48, 64, 3) and rgb.image.dtype == np.uint8 and rgb.image.std() > 0
    assert depth.image.shape == (48, 64) and depth.image.dtype == np.float32 and depth.image.min() > 0
    assert np.isclose(rgb.fy, 24 / np.tan(np.deg2rad(70) / 2))
    assert np.isclose(np.linalg.norm(rgb.world_orientation), 1.0)


def floor_load_n(model, data) -> float:
    """The vertical force the floor pushes up with, summed over its contacts."""
    floor, total = model.geom("floor").id, 0.0
    force = np.zeros(6)
    for i in range(data.ncon):
        contact = data.contact[i]
        if floor in (contact.geom1, contact.geom2):
            mujoco.mj_contactForce(model, data, i, force)
            total += (contact.frame.reshape(3, 3).T @ force[:3])[2]
    return total


def test_a_free_robot_stands_on_its_whole_weight():
    """The upper body's gravity compensation is internal to its joints: the feet carry all of the robot
    (body gravcomp alone would also hold half of it up through the free base)."""
    sim = Simulation(SPEC, DEFAULT_SPEC_PATH, "free")
    for _ in range(30):  # 0.3 s: the PD legs settle; the robot has not had time to tip
        sim.step()
    weight = sim.model.body_mass[1:].sum() * -sim.model.opt.gravity[2]
    assert floor_load_n(sim.model, sim.data) == pytest.approx(weight, rel=0.05)
    np.testing.assert_allclose(sim.data.qfrc_applied[:3], [0.0, 0.0, -sim.data.qfrc_gravcomp[2]])


def test_a_kinematic_base_follows_the_velocity_command_within_its_acceleration():
    sim = Simulation(SPEC, DEFAULT_SPEC_PATH, "free", kinematic_base=True)
    start = sim.base_ground_truth()[0]
    speed, accel = 0.5, KINEMATIC_ACCELERATION[0]
    sim.base_command = np.array([speed, 0.0, 0.0])
    for _ in range(100):  # 1 s
        sim.step()
    moved = sim.base_ground_truth()[0] - start
    assert sim.base_mode == "kinematic"
    # Up to speed in speed / accel seconds, then at speed: no jump to the commanded velocity.
    assert abs(moved[0] - (speed * 1.0 - speed**2 / (2 * accel))) < 0.01 and abs(moved[1]) < 0.01
    sim.close()


def test_the_kinematic_base_stops_when_its_commands_go_stale():
    """A controller that dies mid-walk leaves its last command as the newest: past the controller's own
    200 ms rule it counts as none, and the base is told to stop; one trip per stale period."""
    watchdog = Watchdog(0.2)
    walk = BaseCommand(vx=0.4, vy=-0.1, yaw_rate=0.2, move=True)
    velocity, event = base_velocity(watchdog, None, float("inf"))
    assert not velocity.any() and event is None and watchdog.trips == 0  # nothing sent yet: not a trip
    velocity, event = base_velocity(watchdog, walk, 0.01)
    assert velocity.tolist() == [0.4, -0.1, 0.2] and event == "watchdog.recovered"
    assert base_velocity(watchdog, walk, 0.2)[0].tolist() == [0.4, -0.1, 0.2]  # 200 ms old is still fresh
    outage = [base_velocity(watchdog, walk, age) for age in (0.21, 0.5, 30.0)]
    assert all(not velocity.any() for velocity, _ in outage)
    assert [event for _, event in outage] == ["watchdog.tripped", None, None] and watchdog.trips == 1
    velocity, event = base_velocity(watchdog, walk, 0.0)
    assert velocity.tolist() == [0.4, -0.1, 0.2] and event == "watchdog.recovered"
    assert not base_velocity(watchdog, walk.model_copy(update={"move": False}), 0.0)[0].any()  # stand
    assert base_velocity(watchdog, walk, 0.3)[1] == "watchdog.tripped" and watchdog.trips == 2


def test_a_fixed_robot_cannot_have_a_kinematic_base():
    with pytest.raises(ValueError, match="needs a free-standing variant"):
        Simulation(SPEC, DEFAULT_SPEC_PATH, "shelf", kinematic_base=True)


# -- the service over Zenoh --------------------------------------------------------------------------------

@pytest.mark.integration
def test_sim_publishes_state_cameras_and_rejects_bad_targets(tmp_path, router):
    manifest = write_manifest(tmp_path / "sim.yaml", router, [{
        "name": "sim", "kind": "sim", "params": {"task": "none", "camera_resolution": [64, 64]}}])
    topics = Topics("sim0")
    with client(router, "test") as bus:
        states = bus.subscriber(topics.state, RobotState, spec=SPEC)
        frames = bus.subscriber(topics.camera("head_rgb"), CameraFrame)
        depth = bus.subscriber(topics.camera("head_depth"), CameraFrame)
        events = bus.subscriber(topics.task_events, TaskEvent, depth=100)
        sim = start_service(manifest, "sim")
        try:
            wait_for(lambda: states.latest() and frames.latest() and depth.latest(), 60, what="state and images")
            state = states.latest().message
            assert state.base_mode == "fixed" and state.ground_truth is None and len(state.position) == 44
            assert frames.latest().message.image.shape == (64, 64, 3)
            assert depth.latest().message.encoding == "depth32f"

            # Every bad message must arrive to be counted: block rather than drop on a congested link.
            targets = bus.publisher(topics.cmd_upper, UpperBodyTargets, block_when_congested=True)
            good = np.array(SPEC.default_positions()[SPEC.upper_body_indices])
            pitch = list(SPEC.joint_names[i] for i in SPEC.upper_body_indices).index("head_pitch")
            good[pitch] = 0.7
            bad = [
                dict(robot_spec_hash=SPEC.hash, source="t", position=np.zeros(28)),
                dict(robot_spec_hash="0" * 16, source="t", position=np.zeros(29)),
            ]
            for fields in bad:
                targets.publish(**fields)
            nan = encode(UpperBodyTargets(header=header(), robot_spec_hash=SPEC.hash, source="t", position=np.zeros(29)))
            nan = nan.replace(np.zeros(29).tobytes(), np.full(29, np.nan).tobytes())
            for raw in (nan, b"\x93garbage"):
                bus.session.put(topics.cmd_upper, raw, congestion_control=zenoh.CongestionControl.BLOCK)
            targets.publish(robot_spec_hash=SPEC.hash, source="t", position=good)
            head_pitch = SPEC.joint_names.index("head_pitch")
            wait_for(lambda: abs(states.latest().message.position[head_pitch] - 0.7) < 0.05, 20,
                     what="the head to pitch to the commanded target")

            stats = bus.query("chorus/services/local/sim/stats")[0][1]
            assert isinstance(stats, ServiceStats)
            assert stats.rejected[topics.cmd_upper] == {"shape": 1, "robot_spec": 1, "not_finite": 1, "malformed": 1}
            assert stats.custom["real_time_factor"] > 0

            [(_, started)] = bus.request(topics.sim_reset, ResetRequest(header=header(), seed=3))
            assert started.kind == "episode_start" and started.episode == 1 and started.detail["seed"] == 3
            # ... and on the events topic. (Not the autostarted episode 0's: it is published as the
            # service's session opens, before it may have heard of this subscriber, so it can be missed.)
            wait_for(lambda: any(e.message.kind == "episode_start" and e.message.episode == 1 for e in events.drain()),
                     10, what="episode 1's start on the events topic")
        finally:
            out = stop_service(sim)
    assert "service.stopped" in out


def lockstep_run(tmp_path, router, amplitude: float, ticks: int) -> np.ndarray:
    manifest = write_manifest(tmp_path / f"lockstep{amplitude}.yaml", router, [
        {"name": "sim", "kind": "sim", "params": {"task": "none", "cameras": []}},
        {"name": "exerciser", "kind": "joint_exerciser", "params": {"amplitude": amplitude}},
    ])
    manifest.write_text(manifest.read_text() + "timing: {mode: lockstep, control_hz: 100}\n")
    topics = Topics("sim0")
    with client(router, "collector") as bus:
        states = bus.subscriber(topics.state, RobotState, depth=ticks * 2)
        processes = [start_service(manifest, "exerciser"), start_service(manifest, "sim")]
        try:
            wait_for(lambda: bus.stats.received.get(topics.state, 0) >= ticks, 120, what=f"{ticks} lockstep states")
        finally:
            for process in processes:
                stop_service(process)
        received = states.drain()[:ticks]
    assert [r.message.header.seq for r in received] == list(range(ticks))
    assert [r.message.header.stamp_ns for r in received] == [k * 10_000_000 for k in range(ticks)]
    return np.stack([np.concatenate([r.message.position, r.message.velocity]) for r in received])


@pytest.mark.integration
def test_lockstep_is_deterministic_bit_for_bit(tmp_path, router):
    first = lockstep_run(tmp_path, router, amplitude=0.2, ticks=150)
    second = lockstep_run(tmp_path, router, amplitude=0.2, ticks=150)
    assert np.array_equal(first, second)
    other = lockstep_run(tmp_path, router, amplitude=0.3, ticks=150)
    assert not np.array_equal(first, other)  # the follower's targets really drive the trajectory


def test_scene_ground_truth_names_the_task_objects_and_landmarks():
    from sim_service.tasks import TASKS

    sim = Simulation(SPEC, DEFAULT_SPEC_PATH, "shelf", TASKS["dishwasher"](SPEC))
    poses = sim.scene_poses()
    assert set(poses) == {"plate", "table_edge", "rack_center", "rack_slot_0", "rack_slot_1", "rack_slot_2", "rack_slot_3"}
    plate_position, plate_orientation = poses["plate"]
    assert plate_position[0] > poses["table_edge"][0][0] and np.isclose(np.linalg.norm(plate_orientation), 1.0)
    sim.close()


def test_the_scene_is_built_and_published_only_for_a_listener():
    """The wiping scene's ink cells made the simulator's tick three times dearer (issue 26): nothing is
    built while no one subscribes to sim/scene, and every state tick publishes it once someone does."""
    from schemas.messages import SceneState
    from sim_service.bench import _service

    service = _service("wiping", [], (32, 32))
    scene_key = service.topics.sim_scene
    try:
        for _ in range(10):
            service.publish_outputs()
            service.advance()
        assert service.bus.stats.snapshot()["published"].get(scene_key, 0) == 0
        listener = service.bus.subscriber(scene_key, SceneState, depth=100)
        wait_for(lambda: service.scene_pub.has_subscribers, 5, what="the listener's route")
        for _ in range(10):
            service.publish_outputs()
            service.advance()
        wait_for(lambda: len(listener.drain()) > 0, 5, what="scenes at the listener")
        assert service.bus.stats.snapshot()["published"][scene_key] == 10 // service.state_every
    finally:
        service.teardown()
        service.bus.close()
