"""Locomotion training: the batched observation equals the service's builder, environment shapes,
reward signs, a PPO iteration, bit-exact resume, and the exported actor (normaliser folded in)."""

import dataclasses

import numpy as np
import pytest
import torch

import sim_service  # noqa: F401  (MUJOCO_GL before MuJoCo)
from locomotion_service.observation import OBS_SIZE, ObservationBuilder
from locomotion_service.policy import load_policy
from locomotion_service.training.config import EnvConfig, RewardConfig, TrainConfig, read_overrides
from locomotion_service.training.env import BatchedEnv, BatchedObservation, training_model
from locomotion_service.training.rewards import compute_rewards, reference_offsets
from locomotion_service.training.train import Trainer, train
from robots import default_spec
from tests.conftest import ROOT

torch.set_num_threads(1)
SPEC = default_spec()
DEFAULT = SPEC.default_positions()[SPEC.leg_indices]


def tiny_config(seed=3) -> TrainConfig:
    cfg = TrainConfig(seed=seed, checkpoint_every=2)
    cfg.env.num_envs, cfg.env.threads = 4, 1
    cfg.env.episode_s = 0.15  # time-outs and resets inside the few test iterations
    cfg.env.push_interval_s = (0.03, 0.06)
    cfg.env.command_resample_s = 0.05
    cfg.ppo.hidden, cfg.ppo.critic_hidden = (32, 16), (32, 16)
    cfg.ppo.horizon, cfg.ppo.epochs, cfg.ppo.minibatches = 8, 2, 2
    return cfg


def random_quat(rng):
    q = rng.normal(size=4)
    return q / np.linalg.norm(q)


def test_batched_observation_equals_the_single_builder_exactly():
    rng = np.random.default_rng(0)
    n, steps = 5, 70
    singles = [ObservationBuilder(DEFAULT, 0.64, 0.01) for _ in range(n)]
    batched = BatchedObservation(n, DEFAULT, 0.64, 0.01)
    for t in range(steps):
        q = DEFAULT + rng.normal(0, 0.5, (n, 12))
        v = rng.normal(0, 100, (n, 12))  # big enough to hit the ±18 clip
        quat = np.stack([random_quat(rng) for _ in range(n)])
        gyro = rng.normal(0, 2, (n, 3))
        cmd = np.stack([rng.uniform(-1, 1, n), rng.uniform(-1, 1, n), rng.uniform(-1, 1, n),
                        (rng.random(n) > 0.3).astype(float)], axis=1)
        cmd[t % n, 0] = 0.0  # vx == 0 takes the forward scale
        action = rng.normal(0, 0.3, (n, 12))
        if t in (20, 45):
            mask = rng.random(n) > 0.5
            batched.reset(mask)
            for i in np.flatnonzero(mask):
                singles[i].reset()
        subset = np.sort(rng.choice(n, 3, replace=False)) if t % 7 == 3 else None
        if subset is None:
            got = batched.step(q, v, quat, gyro, cmd, action)
            ids = range(n)
        else:  # the per-environment path used after resets
            got = batched.step(q[subset], v[subset], quat[subset], gyro[subset], cmd[subset], action[subset],
                               ids=subset)
            ids = subset
        for row, i in enumerate(ids):
            want = singles[i].step(q[i], v[i], quat[i], gyro[i], tuple(cmd[i, :3]) + (bool(cmd[i, 3]),), action[i])
            assert got.dtype == np.float32 and got.shape[1] == OBS_SIZE
            np.testing.assert_array_equal(got[row], want)
            assert batched.phase_time[i] == singles[i].phase_time


def test_environment_reset_and_step_shapes():
    cfg = tiny_config()
    env = BatchedEnv(cfg.env, cfg.reward, seed=0)
    obs = env.reset()
    assert obs.shape == (4, OBS_SIZE) and obs.dtype == np.float32
    for _ in range(3):
        obs, reward, terminated, truncated, info = env.step(np.zeros((4, 12)))
    assert obs.shape == (4, OBS_SIZE) and reward.shape == (4,) and terminated.shape == truncated.shape == (4,)
    assert np.all(np.isfinite(obs)) and np.all(np.isfinite(reward))
    assert not terminated.any()  # the default pose stands
    assert set(info["terms"]) >= {"lin_vel", "ang_vel", "upright", "gait", "feet_phase", "termination"}
    env.close()


def test_single_axis_commands_keep_one_axis_and_leave_other_runs_unchanged():
    cfg = tiny_config()
    cfg.env.num_envs = 64
    plain = BatchedEnv(cfg.env, cfg.reward, seed=0)
    plain.reset()
    cfg.env.single_axis_probability = 1.0
    single = BatchedEnv(cfg.env, cfg.reward, seed=0)
    single.reset()
    ids = np.arange(64)
    single.rng.bit_generator.state = plain.rng.bit_generator.state
    plain._sample_commands(ids)
    single._sample_commands(ids)
    moving = single.command[:, 3] == 1
    assert moving.sum() > 40 and np.all(np.count_nonzero(single.command[moving, :3], axis=1) == 1)
    # the kept axis is the value a full command would have had
    np.testing.assert_array_equal(single.command[:, 3], plain.command[:, 3])
    kept = single.command[:, :3] != 0
    np.testing.assert_array_equal(single.command[:, :3][kept], plain.command[:, :3][kept])
    assert set(np.argmax(kept[moving], axis=1)) == {0, 1, 2}
    plain.close()
    single.close()


def _terms(cfg: RewardConfig = RewardConfig(), **override):
    n = 1
    base = dict(command=np.array([[0.5, 0.0, 0.2, 1.0]]), base_lin_vel=np.array([[0.5, 0.0, 0.0]]),
                yaw_rate=np.array([0.2]), mean_yaw_rate=np.array([0.2]), roll_pitch=np.zeros((n, 2)), base_ang_vel=np.zeros((n, 3)),
                joint_offset=np.zeros((n, 12)), phase=np.array([0.0]), foot_height=np.zeros((n, 2)),
                action=np.zeros((n, 12)), previous_action=np.zeros((n, 12)), torque=np.zeros((n, 12)),
                joint_accel=np.zeros((n, 12)), terminated=np.zeros(n, dtype=bool))
    base.update(override)
    return compute_rewards(cfg, **base)


def test_reward_signs():
    total, _ = _terms()
    assert _terms(roll_pitch=np.array([[0.3, 0.2]]))[0] < total  # tilted is worse than upright
    assert _terms(base_lin_vel=np.array([[0.0, 0.0, 0.0]]))[0] < total  # not tracking vx
    assert _terms(base_lin_vel=np.array([[0.5, 0.3, 0.0]]))[0] < total  # drifting sideways
    assert _terms(yaw_rate=np.array([-0.2]))[0] < total
    assert _terms(action=np.full((1, 12), 0.2))[0] < total  # action rate
    assert _terms(torque=np.full((1, 12), 100.0))[0] < total
    assert _terms(terminated=np.array([True]))[0] < total
    # the gait prior: at phase pi/2 the left leg swings; following the reference beats the default pose
    phase = np.array([np.pi / 2])
    ref = reference_offsets(phase, np.array([1.0]), RewardConfig())
    assert ref[0, 3] > 0 and ref[0, 9] == 0  # left knee bends, right stays
    follow = _terms(phase=phase, joint_offset=ref, foot_height=np.array([[0.1, 0.0]]))[1]
    still = _terms(phase=phase)[1]
    assert follow["gait"] > still["gait"] and follow["feet_phase"] > still["feet_phase"]
    # standing: the reference is the default pose
    assert np.all(reference_offsets(phase, np.array([0.0]), RewardConfig()) == 0)


def test_the_turn_rate_term_scores_the_averaged_yaw_rate_not_the_rocking():
    cfg = RewardConfig(turn_rate=0.8)
    on_average = _terms(cfg)[1]["turn_rate"]
    # a step's yaw rocking: the instantaneous rate off, the average on the command
    assert _terms(cfg, yaw_rate=np.array([0.6]))[1]["turn_rate"] == on_average
    assert _terms(cfg, mean_yaw_rate=np.array([0.05]))[1]["turn_rate"] < on_average  # a turn that falls short
    assert _terms()[1]["turn_rate"] == 0.0  # off unless a stage weights it


def test_one_ppo_iteration_is_finite():
    trainer = Trainer(tiny_config())
    row = trainer.run_iteration()
    assert np.isfinite(row["loss"]) and np.isfinite(row["policy_loss"]) and np.isfinite(row["value_loss"])
    assert row["samples"] == 4 * 8 and row["samples_per_s"] > 0
    trainer.env.close()


def _parameters(trainer):
    return {k: v.clone() for k, v in trainer.ppo.model.state_dict().items()}


def test_resume_continues_bit_for_bit(tmp_path):
    cfg = tiny_config()
    straight = train(tmp_path / "a", cfg, iterations=4, log=lambda *_: None)
    train(tmp_path / "b", tiny_config(), iterations=2, log=lambda *_: None)
    with pytest.raises(FileExistsError):
        train(tmp_path / "b", tiny_config(), iterations=3, log=lambda *_: None)
    resumed = train(tmp_path / "b", iterations=4, resume=True, log=lambda *_: None)
    assert resumed.iteration == straight.iteration == 4
    a, b = _parameters(straight), _parameters(resumed)
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k
    np.testing.assert_array_equal(straight.env.obs, resumed.env.obs)
    assert straight.ppo.learning_rate == resumed.ppo.learning_rate
    lines_a = (tmp_path / "a" / "progress.jsonl").read_text().splitlines()
    lines_b = (tmp_path / "b" / "progress.jsonl").read_text().splitlines()
    import json
    strip = lambda line: {k: v for k, v in json.loads(line).items() if "per_s" not in k and k != "time_s"}  # noqa: E731
    assert [strip(x) for x in lines_a] == [strip(x) for x in lines_b]


def test_a_resume_can_start_a_new_stage_with_overrides(tmp_path):
    train(tmp_path / "run", tiny_config(), iterations=2, log=lambda *_: None)
    resumed = train(tmp_path / "run", iterations=3, resume=True, overrides={"reward": {"gait": 2.0}},
                    log=lambda *_: None)
    assert resumed.iteration == 3 and resumed.cfg.reward.gait == 2.0
    import json
    assert json.loads((tmp_path / "run" / "config.json").read_text())["reward"]["gait"] == 2.0
    stage = json.loads((tmp_path / "run" / "stages.jsonl").read_text())
    assert stage == {"from_iteration": 2, "overrides": {"reward": {"gait": 2.0}},
                     "replaced": {"reward": {"gait": RewardConfig().gait}}}


def test_exported_actor_loads_and_matches_torch(tmp_path):
    trainer = Trainer(tiny_config())
    trainer.run_iteration()  # a non-trivial normaliser
    directory = trainer.export(tmp_path / "policy")
    policy = load_policy(directory)
    obs = trainer.env.obs
    with torch.no_grad():
        mean = trainer.ppo.model(torch.from_numpy(obs))
    for i in range(len(obs)):
        np.testing.assert_allclose(policy(obs[i]), mean[i].numpy(), atol=1e-5)
    assert policy.config["metadata"]["gait_period_s"] == 0.64
    trainer.env.close()


def test_a_short_training_run_improves_its_reward():
    """Smoke test of learning in the real environment: a few PPO iterations raise the reward. PPO moves
    the policy's mean by only ~0.01-0.04 rad an iteration (the KL trust region), so the problem is made
    one a few iterations can show: one-step episodes whose reward is the action-rate penalty alone, i.e.
    -|action|^2 (the previous action is zero after a reset), and an actor that starts 0.2 rad away from
    the optimum, zero."""
    cfg = TrainConfig(seed=0)
    cfg.env.num_envs, cfg.env.threads, cfg.env.push_force_n = 16, 1, 0.0
    cfg.env.episode_s = cfg.env.control_dt
    weights = {f.name: 0.0 for f in dataclasses.fields(RewardConfig) if not f.name.endswith(("_sigma", "_rad", "_m", "_s"))}
    cfg.reward = dataclasses.replace(RewardConfig(), **{**weights, "action_rate": -1.0})
    cfg.ppo.hidden, cfg.ppo.critic_hidden = (32, 32), (32, 32)
    cfg.ppo.horizon, cfg.ppo.epochs, cfg.ppo.minibatches = 25, 4, 2
    trainer = Trainer(cfg)
    with torch.no_grad():
        trainer.ppo.model.actor[-1].bias.fill_(0.2)
    rewards = [trainer.run_iteration()["mean_reward"] for _ in range(10)]
    trainer.env.close()
    assert np.mean(rewards[-3:]) > np.mean(rewards[:3]) + 0.1, rewards


def test_every_stage_file_is_a_valid_override():
    stages = sorted((ROOT / "locomotion_service" / "training" / "stages").glob("*.yaml"))
    assert len(stages) >= 3
    for stage in stages:
        overrides = read_overrides(stage)
        assert overrides, stage
        TrainConfig().with_overrides(overrides)  # an unknown key raises, naming it


def test_the_upper_body_weighs_on_the_legs_unless_a_replay_asks_otherwise():
    welded = training_model(EnvConfig(freeze_waist=True))
    assert not welded.body_gravcomp.any()  # rigid on the pelvis: nothing to compensate through
    weightless = training_model(EnvConfig(freeze_waist=True, upper_body_weightless=True))  # runs before the fix
    lifted = (weightless.body_mass * weightless.body_gravcomp).sum() / weightless.body_mass.sum()
    assert 0.4 < lifted < 0.6
    env = BatchedEnv(EnvConfig(num_envs=2), RewardConfig())  # the live waist carries it, the wrench unlifts it
    env.reset()
    upper = (env.base_model.body_mass * env.base_model.body_gravcomp).sum() * 9.81
    np.testing.assert_allclose(env.upper_body_weight.weight, upper * env.mass_scale, rtol=1e-9)
    assert env.base_model.nv == 6 + 12 + 3
    env.close()


def test_a_stage_that_unfreezes_the_waist_resumes_with_a_fresh_batch(tmp_path):
    cfg = tiny_config()
    cfg.env.freeze_waist = True
    train(tmp_path / "run", cfg, iterations=2, log=lambda *_: None)
    resumed = train(tmp_path / "run", iterations=3, resume=True, overrides={"env": {"freeze_waist": False}},
                    log=lambda *_: None)
    assert resumed.iteration == 3 and resumed.env.base_model.nv == 21
    assert np.isfinite(resumed.env.obs).all()


def test_frozen_arms_are_posed_per_episode_where_the_full_robot_would_hold_them(tmp_path):
    import mujoco

    env = BatchedEnv(EnvConfig(num_envs=2, arm_pose_fraction=0.4), RewardConfig(), seed=0)
    env.reset()
    poses = env.arm_poses
    assert not np.allclose(env.arm_angles[0], env.arm_angles[1])
    assert ((env.arm_angles >= np.minimum(poses.low, poses.high) - 1e-12)
            & (env.arm_angles <= np.maximum(poses.low, poses.high) + 1e-12)).all()
    model = env.models[0]
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    mujoco.mj_kinematics(model, data)
    poses.data.qpos[:7] = data.qpos[:7]
    poses.data.qpos[poses.qpos] = env.arm_angles[0]
    mujoco.mj_kinematics(poses.full, poses.data)
    for name in ("right_thumb_link", "left_thumb_link"):
        np.testing.assert_allclose(data.xpos[model.body(name).id], poses.data.xpos[poses.full.body(name).id], atol=1e-9)
    env.close()
    cfg = tiny_config()
    cfg.env.arm_pose_fraction = 0.4  # part of the batch state: a resume continues bit for bit
    straight = train(tmp_path / "a", cfg, iterations=4, log=lambda *_: None)
    train(tmp_path / "b", cfg, iterations=2, log=lambda *_: None)
    resumed = train(tmp_path / "b", iterations=4, resume=True, log=lambda *_: None)
    np.testing.assert_array_equal(straight.env.obs, resumed.env.obs)
    np.testing.assert_array_equal(straight.env.arm_angles, resumed.env.arm_angles)
