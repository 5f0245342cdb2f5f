"""Locomotion: the observation builder pinned index by index, the stand controller on the free robot
(10 s stand, a push), exported-policy loading, and the service over Zenoh holding the robot up."""

import json
import time

import numpy as np
import pytest

import sim_service  # noqa: F401  (MUJOCO_GL before MuJoCo)
from geometry.rotations import roll_pitch_yaw
from locomotion_service.legs import LegController, LegInputs
from locomotion_service.observation import (CLIP, FRAME_LAYOUT, FRAME_SIZE, FRAMES, OBS_SIZE,
                                            ObservationBuilder, layout_hash)
from locomotion_service.policy import PolicyLoadError, build_mlp, export_policy, load_policy
from locomotion_service.stand import StandController
from robots import DEFAULT_SPEC_PATH, default_spec
from schemas.messages import BaseCommand, LegTargets, RobotState
from schemas.service_info import ServiceStats
from schemas.topics import Topics
from sim_service.simulation import Simulation
from tests.conftest import client, start_service, stop_service, wait_for, write_manifest

SPEC = default_spec()
DEFAULT = SPEC.default_positions()[SPEC.leg_indices]
PUSH_N = 150.0  # survived with margin; the largest found is ~230 N forward (see stand.py)


def quat_rpy(roll, pitch, yaw):
    """(w, x, y, z) of Z-Y-X Euler angles."""
    cr, sr, cp, sp, cy, sy = (np.cos(roll / 2), np.sin(roll / 2), np.cos(pitch / 2), np.sin(pitch / 2),
                              np.cos(yaw / 2), np.sin(yaw / 2))
    return np.array([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy])


def hand_built(offset=0.0):
    q = DEFAULT + 0.01 * np.arange(1, 13) + offset
    v = np.arange(1, 13) * 1.0 + offset
    action = -0.02 * np.arange(1, 13)
    gyro = np.array([0.1, -0.2, 0.3])
    return q, v, quat_rpy(0.05, -0.1, 0.7), gyro, action


# -- the observation -------------------------------------------------------------------------------------

def test_frame_layout_is_the_design_order_and_sizes():
    sizes = {k: s.stop - s.start for k, s in FRAME_LAYOUT.items()}
    assert list(sizes.items()) == [("phase", 2), ("command", 3), ("joint_position", 12), ("joint_velocity", 12),
                                   ("previous_action", 12), ("angular_velocity", 3), ("roll_pitch_yaw", 3),
                                   ("constant", 1), ("stand", 1)]
    assert [s.start for s in FRAME_LAYOUT.values()] == [0, 2, 5, 17, 29, 41, 44, 47, 48]
    assert FRAME_SIZE == 49 and FRAMES == 30 and OBS_SIZE == 1470
    assert layout_hash() == layout_hash() and len(layout_hash()) == 16


def test_every_index_and_scale_of_a_frame():
    builder = ObservationBuilder(DEFAULT)
    q, v, quat, gyro, action = hand_built()
    obs = builder.step(q, v, quat, gyro, BaseCommand(vx=0.5, vy=0.4, yaw_rate=-0.6, move=True), action)
    f = obs[-FRAME_SIZE:]
    assert obs.shape == (1470,) and obs.dtype == np.float32
    np.testing.assert_allclose(f[0:2], [0.0, 1.0], atol=1e-7)  # phase 0 at the first step
    np.testing.assert_allclose(f[2:5], [0.5 * 1.2, -0.4 * 0.3, 0.6 * 0.3], rtol=1e-6)
    np.testing.assert_allclose(f[5:17], 0.01 * np.arange(1, 13), atol=1e-6)
    np.testing.assert_allclose(f[17:29], 0.1 * np.arange(1, 13), rtol=1e-6)
    np.testing.assert_allclose(f[29:41], action, rtol=1e-6)
    np.testing.assert_allclose(f[41:44], gyro, rtol=1e-6)
    np.testing.assert_allclose(f[44:47], [0.05, -0.1, 0.7], atol=1e-6)
    assert f[47] == np.float32(0.8) and f[48] == 0.0


def test_backward_speed_scale_stand_flag_and_phase():
    builder = ObservationBuilder(DEFAULT, gait_period_s=0.64, dt=0.01)
    q, v, quat, gyro, action = hand_built()
    f = builder.step(q, v, quat, gyro, (-0.5, 0.0, 0.0, True), action)[-FRAME_SIZE:]
    assert np.isclose(f[2], -0.5 * 0.6) and f[48] == 0.0
    f = builder.step(q, v, quat, gyro, (-0.5, 0.0, 0.0, True), action)[-FRAME_SIZE:]
    np.testing.assert_allclose(f[0:2], [np.sin(2 * np.pi * 0.01 / 0.64), np.cos(2 * np.pi * 0.01 / 0.64)], atol=1e-6)
    # Standing: commands zeroed by move, stand flag 1, and the phase clock reset to 0.
    f = builder.step(q, v, quat, gyro, BaseCommand(vx=0.5, vy=0.4, yaw_rate=0.3, move=False), action)[-FRAME_SIZE:]
    assert np.array_equal(f[2:5], np.zeros(3)) and f[48] == 1.0
    np.testing.assert_allclose(f[0:2], [0.0, 1.0], atol=1e-7)
    f = builder.step(q, v, quat, gyro, (0.2, 0.0, 0.0, True), action)[-FRAME_SIZE:]
    np.testing.assert_allclose(f[0:2], [0.0, 1.0], atol=1e-7)  # a walk starts at phase 0


def test_every_element_is_clipped_to_18():
    builder = ObservationBuilder(DEFAULT)
    q, _, quat, _, action = hand_built()
    obs = builder.step(q + 100.0, np.full(12, -1000.0), quat, np.array([50.0, -50.0, 0.0]),
                       (5.0, 0.0, 0.0, True), np.full(12, 40.0))
    f = obs[-FRAME_SIZE:]
    assert np.abs(obs).max() == CLIP
    assert np.all(f[5:17] == 18.0) and np.all(f[17:29] == -18.0) and np.all(f[29:41] == 18.0)
    assert list(f[41:43]) == [18.0, -18.0] and np.isclose(f[2], 6.0)


def test_thirty_frames_stack_oldest_first_and_shift():
    builder = ObservationBuilder(DEFAULT)
    frames = []
    for k in range(FRAMES + 3):
        q, v, quat, gyro, action = hand_built(offset=0.001 * k)
        obs = builder.step(q, v, quat, gyro, None, action).reshape(FRAMES, FRAME_SIZE)
        frames.append(obs[-1].copy())
        if k == 0:  # the first step fills the whole history with its frame
            assert np.array_equal(obs, np.tile(frames[0], (FRAMES, 1)))
        if k == 1:
            assert np.array_equal(obs[-2], frames[0]) and np.array_equal(obs[-1], frames[1])
    np.testing.assert_array_equal(obs, np.stack(frames[-FRAMES:]))  # oldest first, newest last
    builder.reset()
    q, v, quat, gyro, action = hand_built()
    assert np.array_equal(builder.step(q, v, quat, gyro, None, action).reshape(FRAMES, FRAME_SIZE)[0],
                          builder.history[-1])


def test_roll_pitch_yaw_from_the_imu_quaternion():
    np.testing.assert_allclose(roll_pitch_yaw(quat_rpy(0.2, -0.3, 1.0)), [0.2, -0.3, 1.0], atol=1e-12)


# -- the stand controller on the free robot --------------------------------------------------------------

def run_stand(seconds: float, push_n: float = 0.0, push_at_s: float = 1.0, push_s: float = 0.1):
    sim = Simulation(SPEC, DEFAULT_SPEC_PATH, "free")
    stand = StandController(SPEC)
    height0 = sim.base_ground_truth()[0][2]
    heights, uprights = [], []
    for k in range(int(seconds * 100)):
        t = k / 100
        sim.data.xfrc_applied[sim.base_body, :3] = [push_n, 0, 0] if push_at_s <= t < push_at_s + push_s else 0.0
        gyro, quat, _ = sim.imu()
        sim.set_targets(SPEC.leg_indices, stand.targets(quat, gyro))
        sim.step()
        position, orientation, *_ = sim.base_ground_truth()
        heights.append(position[2])
        w, x, y, z = orientation
        uprights.append(1 - 2 * (x * x + y * y))  # z of the base's z axis
    sim.close()
    return height0, np.array(heights), np.array(uprights)


def test_stand_controller_holds_the_free_robot_for_10_s():
    height0, heights, uprights = run_stand(10.0)
    assert np.abs(heights - height0).max() < 0.05 and uprights.min() > 0.98


def test_stand_controller_survives_a_push():
    height0, heights, uprights = run_stand(4.0, push_n=PUSH_N)
    assert np.abs(heights[-100:] - height0).max() < 0.05 and uprights[-1] > 0.98


def test_stand_feedback_signs_lean_against_the_tilt():
    stand = StandController(SPEC)
    forward = stand.targets(quat_rpy(0.0, 0.1, 0.0), np.zeros(3)) - DEFAULT
    assert np.all(forward[stand.ankle_pitch] > 0) and np.all(forward[stand.hip_pitch] < 0)
    right = stand.targets(quat_rpy(0.1, 0.0, 0.0), np.zeros(3)) - DEFAULT
    assert np.all(right[stand.ankle_roll] > 0)


# -- exported policies -------------------------------------------------------------------------------------

def test_a_random_exported_policy_matches_torch(tmp_path):
    import torch

    torch.manual_seed(0)
    model = build_mlp((64, 32))
    export_policy(model, tmp_path / "p", metadata={"note": "random"})
    policy = load_policy(tmp_path / "p")
    obs = np.random.default_rng(0).uniform(-3, 3, OBS_SIZE).astype(np.float32)
    with torch.no_grad():
        expected = model(torch.from_numpy(obs)).numpy()
    np.testing.assert_allclose(policy(obs), expected, atol=1e-5)
    assert load_policy(tmp_path / "p" / "policy.json").config["metadata"] == {"note": "random"}


def test_load_policy_errors_are_clear(tmp_path):
    import torch
    from safetensors.numpy import save_file

    with pytest.raises(PolicyLoadError, match="policy.json is missing"):
        load_policy(tmp_path / "nothing")
    export_policy(build_mlp((16,)), tmp_path / "p")
    config_path = tmp_path / "p" / "policy.json"
    config = json.loads(config_path.read_text())
    config_path.write_text(json.dumps({**config, "layout_hash": "0" * 16}))
    with pytest.raises(PolicyLoadError, match="layout hash"):
        load_policy(tmp_path / "p")
    config_path.write_text(json.dumps(config))
    save_file({"layers.0.weight": np.zeros((16, 100), np.float32), "layers.0.bias": np.zeros(16, np.float32),
               "layers.1.weight": np.zeros((12, 16), np.float32), "layers.1.bias": np.zeros(12, np.float32)},
              str(tmp_path / "p" / "policy.safetensors"))
    with pytest.raises(PolicyLoadError, match=r"layer 0 has weight \(16, 100\)"):
        load_policy(tmp_path / "p")
    export_policy(torch.nn.Sequential(torch.nn.Linear(OBS_SIZE, 5)), tmp_path / "q")
    with pytest.raises(PolicyLoadError, match="5 outputs; a locomotion policy has 12"):
        load_policy(tmp_path / "q")
    (tmp_path / "q" / "policy.safetensors").unlink()
    with pytest.raises(PolicyLoadError, match="policy.safetensors is missing"):
        load_policy(tmp_path / "q")


# -- the service over Zenoh --------------------------------------------------------------------------------

@pytest.mark.integration
def test_leg_controller_chooses_counts_switches_and_blends(tmp_path):
    import torch

    model = build_mlp((8,))
    offset = 0.01 * np.arange(12)
    with torch.no_grad():  # a policy that always asks for the same offsets from the default pose
        for layer in model:
            if isinstance(layer, torch.nn.Linear):
                layer.weight.zero_()
                layer.bias.zero_()
        model[-1].bias.copy_(torch.from_numpy(offset))
    export_policy(model, tmp_path / "p")
    legs = LegController(SPEC, load_policy(tmp_path / "p"), blend_s=0.03)
    q, v, quat, gyro, _ = hand_built()
    walk = BaseCommand(vx=0.3, vy=0.0, yaw_rate=0.0, move=True)

    def step(command, state_age=0.0, command_age=0.0):
        return legs.step(LegInputs(q, v, quat, gyro, command, state_age, command_age))

    stand_targets, switch = step(None)
    assert (legs.controller, legs.reason, switch.previous) == ("stand", "no_command", "none")
    np.testing.assert_allclose(stand_targets, legs.stand.targets(quat, gyro))
    # Three ticks blended from the stand's last targets, then the policy's own.
    for alpha in (0.25, 0.5, 0.75, 1.0):
        targets, _ = step(walk)
        np.testing.assert_allclose(targets, (1 - alpha) * stand_targets + alpha * (DEFAULT + offset), atol=1e-6)
    assert (legs.controller, legs.reason) == ("policy", "ok")
    assert step(walk)[1] is None  # no switch: none counted
    assert step(walk, command_age=0.5)[1].reason == "no_command"
    assert step(walk, state_age=0.2)[1].reason == "stale_state"
    legs.blend_left = 0
    np.testing.assert_allclose(step(walk, state_age=0.2)[0], DEFAULT)  # stale: the plain default pose
    assert legs.switches == {"none->stand:no_command": 1, "stand->policy:ok": 1, "policy->stand:no_command": 1,
                             "stand->hold:stale_state": 1}


def test_after_walking_the_policy_steps_in_place_before_it_is_told_to_stand(tmp_path):
    export_policy(build_mlp((8,)), tmp_path / "p")
    legs = LegController(SPEC, load_policy(tmp_path / "p"), rate_hz=100.0, settle_s=0.05)
    q, v, quat, gyro, _ = hand_built()
    stand_flag = FRAME_LAYOUT["stand"].start

    def told(command):
        legs.step(LegInputs(q, v, quat, gyro, command))
        frame = legs.observation.history[-1]
        return frame[stand_flag], frame[FRAME_LAYOUT["command"]]

    stand = BaseCommand(vx=0.0, vy=0.0, yaw_rate=0.0, move=False)
    assert told(stand)[0] == 1.0  # standing from the start: no steps in place
    told(BaseCommand(vx=0.3, vy=0.0, yaw_rate=0.0, move=True))
    for _ in range(5):  # 0.05 s of stepping in place: moving, at zero velocity
        flag, command = told(stand)
        assert flag == 0.0 and not command.any()
    assert told(stand)[0] == 1.0


def test_service_keeps_the_free_robot_standing_over_zenoh(tmp_path, router):
    manifest = write_manifest(tmp_path / "loco.yaml", router, [
        {"name": "sim", "kind": "sim", "params": {"task": "none", "variant": "free", "cameras": []}},
        {"name": "locomotion", "kind": "locomotion"},
    ])
    topics = Topics("sim0")
    with client(router, "test") as bus:
        states = bus.subscriber(topics.state, RobotState, spec=SPEC)
        legs = bus.subscriber(topics.cmd_legs, LegTargets, spec=SPEC)
        processes = [start_service(manifest, "locomotion"), start_service(manifest, "sim")]
        try:
            wait_for(lambda: states.latest() and legs.latest(), 60, what="state and leg targets")
            height0 = states.latest().message.ground_truth.world_T_base.position[2]
            first = bus.stats.received.get(topics.cmd_legs, 0)
            heights = []
            for _ in range(100):  # 10 s
                time.sleep(0.1)
                heights.append(states.latest().message.ground_truth.world_T_base.position[2])
            assert bus.stats.received.get(topics.cmd_legs, 0) - first > 300  # ~100 Hz targets
            assert legs.latest().message.position.shape == (12,)
            assert np.abs(np.array(heights) - height0).max() < 0.05
            w, x, y, z = states.latest().message.ground_truth.world_T_base.orientation
            assert 1 - 2 * (x * x + y * y) > 0.98
            stats = bus.query("chorus/services/local/locomotion/stats")[0][1]
            assert isinstance(stats, ServiceStats)
            assert stats.custom["controller"] == "stand" and stats.custom["reason"] == "no_policy"
            assert stats.custom["switches"] >= 1
        finally:
            outputs = [stop_service(p) for p in processes]
    assert "locomotion.switch" in outputs[0]
