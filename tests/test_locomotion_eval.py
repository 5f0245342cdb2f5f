"""Locomotion evaluation: the explicit-PD sim-to-sim robot, the evaluation measures on a zero policy (the
default pose, which PD alone holds up), the export check against a training checkpoint, the report
table and the learning-curve picture."""

import json

import mujoco
import numpy as np
import pytest
import torch
from PIL import Image

import sim_service  # noqa: F401  (MUJOCO_GL before MuJoCo)
from locomotion_service.policy import build_mlp, export_policy, load_policy
from locomotion_service.training import evaluate as ev
from locomotion_service.training.config import TrainConfig
from locomotion_service.training.report import format_evaluation, plot_learning_curve, reward_weights
from locomotion_service.training.sim_to_sim import SimToSimEnv, explicit_pd_model, simulator_model
from locomotion_service.training.upper_body_weight import UpperBodyWeight
from sim_service.tasks.scene_utils import apply_default_pose
from locomotion_service.training.train import train
from robots import default_spec
from tests.test_locomotion_training import tiny_config

torch.set_num_threads(1)
SPEC = default_spec()


def zero_policy(tmp_path):
    net = build_mlp((8,))
    with torch.no_grad():
        net[-1].weight.zero_()
        net[-1].bias.zero_()
    return load_policy(export_policy(net, tmp_path / "zero"))


def test_the_sim_to_sim_robot_has_torque_motors_on_the_legs_only():
    model = explicit_pd_model(0.001)
    assert model.opt.timestep == 0.001
    for i, joint in enumerate(SPEC.joints):
        actuator = model.actuator(joint.name)
        if i in SPEC.leg_indices:
            assert actuator.biastype[0] == mujoco.mjtBias.mjBIAS_NONE and actuator.gainprm[0] == 1.0
            np.testing.assert_allclose(actuator.ctrlrange, [-joint.effort_limit, joint.effort_limit])
        else:  # the upper body stays a position servo
            assert actuator.biastype[0] == mujoco.mjtBias.mjBIAS_AFFINE and actuator.gainprm[0] == joint.kp
    assert model.nu == len(SPEC.joints) and model.nv == 6 + len(SPEC.joints)  # the full robot


def test_explicit_pd_holds_the_default_pose_at_plus_minus_10_percent(tmp_path):
    act = ev.batched(zero_policy(tmp_path))
    sim = SimToSimEnv(np.array([0.9, 1.1]), np.array([1.1, 0.9]))
    stand = np.zeros((2, 4))
    obs = sim.reset(stand)
    height0 = sim.measure()["height"]
    for _ in range(100):  # 1 s, 1000 explicit PD steps
        obs = sim.step(act(obs), stand, np.zeros((2, 2)))
    assert not sim.fallen.any()
    assert np.abs(sim.measure()["height"] - height0).max() < 0.03
    sim.close()


def test_the_weight_wrench_cancels_the_base_share_of_gravcomp_at_any_tilt():
    model = simulator_model()
    data = mujoco.MjData(model)
    apply_default_pose(model, data, SPEC)
    quat = np.array([0.95, 0.1, -0.2, 0.2])
    data.qpos[3:7] = quat / np.linalg.norm(quat)
    mujoco.mj_forward(model, data)
    pelvis = model.body("pelvis").id
    weight = UpperBodyWeight(1, pelvis)
    weight.measure(0, model, data)
    wrench = weight.wrench(data.qpos[None, 3:7])[0]
    generalized = np.zeros(model.nv)
    mujoco.mj_applyFT(model, data, wrench[:3], wrench[3:], data.xipos[pelvis].copy(), pelvis, generalized)
    np.testing.assert_allclose(generalized[:6], -data.qfrc_gravcomp[:6], atol=1e-9)
    assert data.qfrc_gravcomp[2] > 0.4 * model.body_mass[1:].sum() * 9.81  # what is cancelled is large


def test_the_stack_simulator_is_the_simulators_model_and_holds_the_default_pose(tmp_path):
    sim = ev.make_sim("stack", 2)
    assert sim.models[0].opt.timestep == 0.002 and sim.substeps == 5
    leg = sim.models[0].actuator(SPEC.joints[SPEC.leg_indices[0]].name)
    assert leg.biastype[0] == mujoco.mjtBias.mjBIAS_AFFINE  # the legs stay position servos
    act = ev.batched(zero_policy(tmp_path))
    stand = np.zeros((2, 4))
    obs = sim.reset(stand)
    height0 = sim.measure()["height"]
    for _ in range(50):
        obs = sim.step(act(obs), stand, np.zeros((2, 2)))
    assert not sim.fallen.any()
    assert np.abs(sim.measure()["height"] - height0).max() < 0.03
    sim.close()
    with pytest.raises(ValueError, match="unknown simulator 'mujoco'"):
        ev.make_sim("mujoco", 1)
    with pytest.raises(ValueError, match="not upper-body spec joints"):
        SimToSimEnv(np.ones(1), np.ones(1), upper_body_pose={"left_knee_pitch": 0.3})


def test_tracking_and_drift_of_a_zero_policy_in_the_training_simulator(tmp_path):
    act = ev.batched(zero_policy(tmp_path))
    grid = [(0.0, 0.0, 0.0, 0.0), (0.5, 0.0, 0.0, 1.0), (0.0, 0.0, 0.4, 1.0)]
    sim = ev.TrainingSim(3)
    rows = ev.tracking(sim, act, grid, seconds=1.0, settle_s=0.5)
    sim.close()
    # the zero policy stands still: its error is the command itself, and it does not turn
    assert rows[0]["rmse_lin"] < 0.05 and abs(rows[1]["rmse_vx"] - 0.5) < 0.05 and rows[1]["falls"] == 0
    assert abs(rows[2]["rmse_yaw"] - 0.4) < 0.05 and abs(rows[2]["mean_yaw"]) < 0.05
    assert ev.summary(rows)["rmse_lin"] == (rows[1]["rmse_lin"] + rows[2]["rmse_lin"]) / 2
    sim = ev.TrainingSim(1)
    drift = ev.stand_drift(sim, act, seconds=1.0, settle_s=0.2)
    sim.close()
    assert drift["falls"] == 0 and drift["drift_m"] < 0.02


def test_stopping_counts_the_falls_after_a_walking_command_turns_into_a_stand_command(tmp_path):
    from locomotion_service.observation import FRAME_LAYOUT, FRAME_SIZE

    grid = [(0.0, 0.0, 0.0, 0.0), (0.5, 0.0, 0.0, 1.0)]
    stand_flag = FRAME_LAYOUT["stand"].start - FRAME_SIZE  # in the newest frame, the observation's last

    def collapses_when_told_to_stand(obs):  # the zero policy until the stand command, then knees at a limit
        return np.where(obs[:, [stand_flag]] > 0.5, 1.5, 0.0) * np.ones((len(obs), 12))

    sim = ev.TrainingSim(len(ev.STOP_AFTER_S))
    result = ev.stopping(sim, collapses_when_told_to_stand, grid, stand_s=2.0)
    sim.close()
    assert result == {"runs": 4, "falls_walking": 0, "falls_after_stop": 4, "stand_s": 2.0, "settle_s": 0.0}
    sim = ev.TrainingSim(len(ev.STOP_AFTER_S))  # stepping in place is still walking: no stand flag yet
    settled = ev.stopping(sim, collapses_when_told_to_stand, grid, stand_s=0.5, settle_s=1.0)
    sim.close()
    assert settled["falls_walking"] == 0 and settled["falls_after_stop"] == 4
    with pytest.raises(ValueError, match="stopping needs 4 environments, not 3"):
        ev.stopping(ev.TrainingSim(3), collapses_when_told_to_stand, grid)


def test_a_push_topples_the_training_robot_and_the_fall_is_kept(tmp_path):
    act = ev.batched(zero_policy(tmp_path))
    sim = ev.TrainingSim(2)
    stand = np.zeros((2, 4))
    obs = sim.reset(stand)
    push = np.array([[0.0, 0.0], [3000.0, 0.0]])
    for t in range(150):
        obs = sim.step(act(obs), stand, push if t < 10 else np.zeros((2, 2)))
    assert sim.fallen.tolist() == [False, True]
    sim.close()


def test_the_export_check_compares_against_the_checkpoint(tmp_path):
    run = tmp_path / "run"
    train(run, tiny_config(), iterations=2, log=lambda *_: None)
    policy = load_policy(run / "policy")
    obs = np.random.default_rng(0).uniform(-2, 2, (6, policy.weights[0][0].shape[1])).astype(np.float32)
    assert ev.export_difference(run, policy, obs) < 1e-5
    np.testing.assert_allclose(policy.batch(obs), np.stack([policy(o) for o in obs]), atol=1e-5)


def test_report_table_and_learning_curve(tmp_path):
    row = {"command": [0.5, 0.0, 0.0, 1.0], "rmse_vx": 0.1, "rmse_vy": 0.02, "rmse_lin": 0.102, "rmse_yaw": 0.05,
           "falls": 0, "runs": 1}
    section = {"tracking": [row], "push_n": {"forward": 150.0}, "stand": {"seconds": 10.0, "drift_m": 0.01,
                                                                          "yaw_drift_rad": 0.0, "falls": 0}}
    stack = dict(section, tracking=[dict(row, mean_yaw=-0.012)], stand_reaching={"seconds": 10.0, "drift_m": 0.2, "yaw_drift_rad": 0.1, "falls": 0},
                 stopping={"runs": 36, "falls_walking": 1, "falls_after_stop": 3, "stand_s": 4.0},
                 stopping_settled={"runs": 36, "falls_walking": 0, "falls_after_stop": 1, "stand_s": 4.0,
                                   "settle_s": 1.28})
    text = format_evaluation({"training": section, "stack": stack,
                              "random_commands": {"falls": 0, "minutes": 10.0, "falls_per_minute": 0.0},
                              "export_max_abs_difference": 1e-7})
    assert "| +0.5 | +0.0 | +0.0 | 1 | 0.100 | 0.020 | 0.050 | - | 0/1 |" in text  # an older eval.json
    assert "| 0.050 | -0.012 | 0/1 |" in text
    assert "**the stack's simulator" in text and "right arm held out forward: 20.0 cm, 5.7 deg" in text
    assert "3 of 36 fell after the stop (1 before it)" in text
    assert "1.28 s of steps in place, then a stand command for 4 s): 1 of 36 fell after the stop" in text
    assert "forward 150 N" in text and "0 falls in 10.0 robot-minutes" in text
    progress = tmp_path / "progress.jsonl"
    rows = [{"iteration": i, "samples": 1000 * i, "time_s": 2.0 * i, "episode_length_s": None if i < 2 else 0.1 * i,
             "r.lin_vel": 0.5, "r.ang_vel": 0.3} for i in range(1, 30)]
    progress.write_text("".join(json.dumps(r) + "\n" for r in rows))
    (tmp_path / "config.json").write_text(json.dumps(TrainConfig().with_overrides({"reward": {"lin_vel": 2.0}}).to_dict()))
    (tmp_path / "stages.jsonl").write_text(json.dumps({"from_iteration": 10, "overrides": {"reward": {"lin_vel": 2.0}},
                                                       "replaced": {"reward": {"lin_vel": 1.5}}}) + "\n")
    assert reward_weights(tmp_path, 10)["lin_vel"] == 1.5 and reward_weights(tmp_path, 11)["lin_vel"] == 2.0
    assert len(plot_learning_curve(progress, tmp_path / "curve.png")) == len(rows)
    with Image.open(tmp_path / "curve.png") as image:
        assert image.size == (960, 640)
        assert len(image.getcolors(maxcolors=1 << 16)) > 2  # something was drawn
