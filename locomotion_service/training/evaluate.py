"""Evaluation of an exported locomotion policy (the numpy one the service runs), in three simulators:

- ``training``: the training environment (5 ms step, upper body frozen, feet-only contacts, implicit PD)
  at nominal mass and friction, with no random pushes;
- ``sim_to_sim``: the simulator's full robot at a 1 ms step with explicit PD torques and ±10 % mass and
  floor friction (training/sim_to_sim.py);
- ``stack``: the simulator's full robot as sim_service steps it (2 ms, implicit position actuators),
  with the same mass and friction scales: where the operator's episodes run.

Measures: velocity-tracking RMSE over a command grid (after a settling time; a fall counts, and its
environment's error stops there), the largest 0.1 s pelvis push survived while standing (per direction),
stand drift over 10 s (on the stack's simulator also with the right arm held out, REACHING_POSE),
falls when a walking command turns into a stand command (after 1 to 2.5 s of walking; straight away,
and after the leg controller's steps in place), falls per minute over random commands (training
environment, its mass and friction randomisation, commands resampled every 4 s with 10 % stand, no
pushes), and, for a run directory, the largest difference between the exported policy and the
training actor.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from typing import Callable, Protocol

import numpy as np

from geometry.rotations import roll_pitch_yaw_batch
from locomotion_service.policy import Policy, load_policy
from locomotion_service.training.config import EnvConfig, RewardConfig
from locomotion_service.training.env import BatchedEnv
from locomotion_service.training.sim_to_sim import SimToSimEnv, heading_measurements

# vx, vy, yaw rate, move
COMMAND_GRID: list[tuple[float, float, float, float]] = [
    (0.0, 0.0, 0.0, 0.0), (0.3, 0.0, 0.0, 1.0), (0.6, 0.0, 0.0, 1.0), (0.9, 0.0, 0.0, 1.0),
    (-0.3, 0.0, 0.0, 1.0), (0.0, 0.2, 0.0, 1.0), (0.0, -0.2, 0.0, 1.0), (0.0, 0.0, 0.4, 1.0),
    (0.0, 0.0, -0.4, 1.0), (0.5, 0.0, 0.3, 1.0)]
PUSH_DURATION_S = 0.1
PUSH_MAGNITUDES_N = np.arange(50.0, 501.0, 50.0)
PUSH_DIRECTIONS = {"forward": 0.0, "left": np.pi / 2, "backward": np.pi, "right": -np.pi / 2}
SIM_TO_SIM_SCALES = [(0.9, 0.9), (0.9, 1.1), (1.1, 0.9), (1.1, 1.1)]  # (mass, friction)
# The right arm held out forward near shoulder height, as an operator holds it at a task (the stack's
# simulator also measures stand drift so)
REACHING_POSE = {"right_shoulder_pitch": -1.3, "right_elbow_pitch": -0.4}

Act = Callable[[np.ndarray], np.ndarray]


class EvalSim(Protocol):
    num: int
    fallen: np.ndarray

    def reset(self, command: np.ndarray) -> np.ndarray: ...

    def step(self, action: np.ndarray, command: np.ndarray, push_force: np.ndarray) -> np.ndarray: ...

    def measure(self) -> dict[str, np.ndarray]: ...


class TrainingSim:
    """BatchedEnv driven from outside: commands held, pushes given, nothing random after reset."""

    def __init__(self, num: int, seed: int = 0) -> None:
        cfg = EnvConfig(num_envs=num, push_force_n=0.0, push_interval_s=(1e9, 1e9), command_resample_s=1e9,
                        episode_s=1e9, mass_scale_range=(1.0, 1.0), friction_range=(1.0, 1.0), init_joint_noise=0.0)
        self.env = BatchedEnv(cfg, RewardConfig(), seed=seed)
        self.num, self.control_dt = num, cfg.control_dt
        self.fallen = np.zeros(num, dtype=bool)

    def reset(self, command: np.ndarray) -> np.ndarray:
        self.env.reset()
        self.env.command[:] = command
        self.env.obs_builder.reset()
        self.fallen[:] = False
        return self.env._observe()

    def step(self, action: np.ndarray, command: np.ndarray, push_force: np.ndarray) -> np.ndarray:
        env = self.env
        env.command[:] = command
        env.push_force[:] = push_force
        env.push_left[:] = np.any(push_force != 0, axis=1)
        obs, _, terminated, _, _ = env.step(action)
        self.fallen |= terminated  # a fallen environment was reset: its numbers are ignored from here
        return obs

    def measure(self) -> dict[str, np.ndarray]:
        qpos, qvel = self.env.qpos(), self.env.qvel()
        return heading_measurements(qpos, qvel, roll_pitch_yaw_batch(qpos[:, 3:7]))

    def close(self) -> None:
        self.env.close()


def batched(policy: Policy) -> Act:
    return policy.batch


def tracking(sim: EvalSim, act: Act, grid: list, seconds: float = 6.0, settle_s: float = 2.0,
             control_dt: float = 0.01, final_observations: list | None = None) -> list[dict]:
    """sim.num must be a multiple of len(grid): environment i runs grid[i % len(grid)]. The last
    observations are appended to ``final_observations`` when given (walking ones, for the export check)."""
    command = np.array([grid[i % len(grid)] for i in range(sim.num)], dtype=np.float64)
    target = command[:, :3] * command[:, 3:4]
    obs = sim.reset(command)
    no_push = np.zeros((sim.num, 2))
    squared, count = np.zeros((sim.num, 3)), np.zeros(sim.num)
    yaw_sum = np.zeros(sim.num)  # the RMSE mixes a short mean turn rate with rocking: the mean tells them apart
    for t in range(int(round(seconds / control_dt))):
        obs = sim.step(act(obs), command, no_push)
        if (t + 1) * control_dt > settle_s:
            m = sim.measure()
            err = np.stack([m["lin_vel"][:, 0], m["lin_vel"][:, 1], m["yaw_rate"]], axis=1) - target
            alive = ~sim.fallen
            squared[alive] += err[alive] ** 2
            yaw_sum[alive] += m["yaw_rate"][alive]
            count[alive] += 1
    if final_observations is not None:
        final_observations.append(obs)
    rows = []
    for k, cmd in enumerate(grid):
        ids = np.arange(k, sim.num, len(grid))
        total = squared[ids].sum(axis=0) / max(count[ids].sum(), 1)
        rows.append({"command": list(cmd), "rmse_vx": float(np.sqrt(total[0])), "rmse_vy": float(np.sqrt(total[1])),
                     "rmse_lin": float(np.sqrt(total[0] + total[1])), "rmse_yaw": float(np.sqrt(total[2])),
                     "mean_yaw": float(yaw_sum[ids].sum() / max(count[ids].sum(), 1)),
                     "falls": int(sim.fallen[ids].sum()), "runs": len(ids)})
    return rows


STOP_AFTER_S = (1.0, 1.5, 2.0, 2.5)  # how long each moving command is walked before the stand command
STOP_SETTLE_S = 1.28  # steps in place before the stand command, as LegController.settle_s takes them


def stopping(sim: EvalSim, act: Act, grid: list, stand_s: float = 4.0, settle_s: float = 0.0,
             control_dt: float = 0.01) -> dict[str, int]:
    """Every moving command of ``grid`` walked for each of STOP_AFTER_S, then (with ``settle_s``) steps in
    place at zero velocity as the leg controller takes them (LegController.settle_s), then a stand
    command for ``stand_s``: how many environments fell while walking and how many after the stop.
    sim.num must be len(moving commands) * len(STOP_AFTER_S)."""
    moving = [c for c in grid if c[3] > 0]
    if sim.num != len(moving) * len(STOP_AFTER_S):
        raise ValueError(f"stopping needs {len(moving) * len(STOP_AFTER_S)} environments, not {sim.num}")
    walk = np.array([moving[i % len(moving)] for i in range(sim.num)], dtype=np.float64)
    stop_at = np.repeat(STOP_AFTER_S, len(moving))
    stand = np.zeros_like(walk)
    in_place = np.tile([0.0, 0.0, 0.0, 1.0], (sim.num, 1))
    obs = sim.reset(walk)
    no_push = np.zeros((sim.num, 2))
    fallen_walking = np.zeros(sim.num, dtype=bool)
    for t in range(int(round((max(STOP_AFTER_S) + settle_s + stand_s) / control_dt))):
        walking = t * control_dt < stop_at
        command = np.where((t * control_dt < stop_at + settle_s)[:, None], in_place, stand)
        obs = sim.step(act(obs), np.where(walking[:, None], walk, command), no_push)
        fallen_walking |= sim.fallen & walking
    return {"runs": sim.num, "falls_walking": int(fallen_walking.sum()),
            "falls_after_stop": int((sim.fallen & ~fallen_walking).sum()), "stand_s": stand_s,
            "settle_s": settle_s}


def largest_push(make_sim: Callable[[int], EvalSim], act: Act, push_at_s: float = 1.0, after_s: float = 3.0,
                 control_dt: float = 0.01) -> dict[str, float]:
    """Standing, one 0.1 s pelvis push per environment (direction x magnitude); per direction the largest
    magnitude up to which every push was survived (0: not even the smallest)."""
    cases = [(name, angle, f) for name, angle in PUSH_DIRECTIONS.items() for f in PUSH_MAGNITUDES_N]
    sim = make_sim(len(cases))
    force = np.array([[np.cos(a) * f, np.sin(a) * f] for _, a, f in cases])
    stand = np.zeros((sim.num, 4))
    obs = sim.reset(stand)
    start, stop = int(round(push_at_s / control_dt)), int(round((push_at_s + PUSH_DURATION_S) / control_dt))
    for t in range(int(round((push_at_s + after_s) / control_dt))):
        push = force if start <= t < stop else np.zeros_like(force)
        obs = sim.step(act(obs), stand, push)
    result = {}
    for name in PUSH_DIRECTIONS:
        best = 0.0
        for (direction, _, f), fell in zip(cases, sim.fallen):
            if direction != name:
                continue
            if fell:
                break
            best = float(f)
        result[name] = best
    _close(sim)
    return result


def stand_drift(sim: EvalSim, act: Act, seconds: float = 10.0, settle_s: float = 1.0,
                control_dt: float = 0.01) -> dict[str, float]:
    """Base motion over ``seconds`` of a stand command, after ``settle_s``: the worst environment."""
    stand = np.zeros((sim.num, 4))
    obs = sim.reset(stand)
    no_push = np.zeros((sim.num, 2))
    start = None
    for t in range(int(round((settle_s + seconds) / control_dt))):
        obs = sim.step(act(obs), stand, no_push)
        if start is None and (t + 1) * control_dt >= settle_s:
            start = sim.measure()
    end = sim.measure()
    shift = np.linalg.norm(end["xy"] - start["xy"], axis=1)
    turn = np.abs(np.angle(np.exp(1j * (end["yaw"] - start["yaw"]))))
    return {"drift_m": float(shift.max()), "yaw_drift_rad": float(turn.max()), "seconds": seconds,
            "falls": int(sim.fallen.sum())}


def falls_per_minute(act: Act, minutes: float = 10.0, envs: int = 16, seed: int = 1) -> dict[str, float]:
    cfg = replace(EnvConfig(), num_envs=envs, push_force_n=0.0, push_interval_s=(1e9, 1e9), episode_s=1e9)
    env = BatchedEnv(cfg, RewardConfig(), seed=seed)
    obs = env.reset()
    steps = int(np.ceil(minutes * 60 / cfg.control_dt / envs))
    falls = 0
    for _ in range(steps):
        obs, _, terminated, _, _ = env.step(act(obs))
        falls += int(terminated.sum())
    env.close()
    robot_minutes = steps * envs * cfg.control_dt / 60
    return {"falls": falls, "minutes": robot_minutes, "falls_per_minute": falls / robot_minutes}


def export_difference(run: Path, policy: Policy, observations: np.ndarray) -> float:
    """Largest |exported policy - training actor mean| over ``observations``, from the run's checkpoint."""
    import torch
    from safetensors.torch import load_file

    from locomotion_service.training.config import TrainConfig
    from locomotion_service.training.ppo import ActorCritic

    checkpoints = run / "checkpoints"
    stem = checkpoints / json.loads((checkpoints / "last.json").read_text())["checkpoint"]
    cfg = TrainConfig.from_dict(json.loads(Path(str(stem) + ".json").read_text())["config"])
    tensors = load_file(str(stem) + ".ppo.safetensors")
    critic_size = tensors["model.critic_mean"].shape[0]
    model = ActorCritic(cfg.ppo, critic_size)
    model.load_state_dict({k[len("model."):]: v for k, v in tensors.items() if k.startswith("model.")})
    with torch.no_grad():
        torch_actions = model(torch.from_numpy(observations.astype(np.float32))).numpy()
    exported = np.stack([policy(o) for o in observations])
    return float(np.abs(exported - torch_actions).max())


def _close(sim: EvalSim) -> None:
    close = getattr(sim, "close", None)
    if close is not None:
        close()


SIMULATORS = ("training", "sim_to_sim", "stack")


def make_sim(name: str, count: int, upper_body_pose: dict[str, float] | None = None) -> EvalSim:
    """``count`` environments of the named simulator; sim_to_sim and stack cycle through SIM_TO_SIM_SCALES
    (and may hold the upper body at ``upper_body_pose``)."""
    if name not in SIMULATORS:
        raise ValueError(f"unknown simulator {name!r}; known: {', '.join(SIMULATORS)}")
    if name == "training":
        if upper_body_pose:
            raise ValueError("the training simulator's upper body is frozen at its default pose")
        return TrainingSim(count)
    scales = np.array([SIM_TO_SIM_SCALES[i % len(SIM_TO_SIM_SCALES)] for i in range(count)])
    return SimToSimEnv(scales[:, 0], scales[:, 1], explicit_pd=name == "sim_to_sim", upper_body_pose=upper_body_pose)


def evaluate(policy_dir: Path, run: Path | None = None, minutes: float = 10.0, simulators=SIMULATORS,
             log=print) -> dict:
    """Every measure, per simulator (the CLI prints and saves the result)."""
    policy = load_policy(policy_dir)
    act = batched(policy)
    result: dict = {"policy": str(policy_dir), "metadata": policy.config.get("metadata", {})}
    observations = []
    for name in simulators:
        repeats = 1 if name == "training" else len(SIM_TO_SIM_SCALES)
        sim = make_sim(name, len(COMMAND_GRID) * repeats)
        section = {"tracking": tracking(sim, act, COMMAND_GRID, final_observations=observations)}
        _close(sim)
        log(f"{name}: tracking done")
        moving = sum(1 for c in COMMAND_GRID if c[3] > 0)
        for key, settle_s in (("stopping", 0.0), ("stopping_settled", STOP_SETTLE_S)):
            sim = make_sim(name, moving * len(STOP_AFTER_S))
            section[key] = stopping(sim, act, COMMAND_GRID, settle_s=settle_s)
            _close(sim)
        section["push_n"] = largest_push(lambda n, name=name: make_sim(name, n), act)
        log(f"{name}: pushes done")
        sim = make_sim(name, repeats)
        section["stand"] = stand_drift(sim, act)
        _close(sim)
        if name == "stack":
            sim = make_sim(name, repeats, upper_body_pose=REACHING_POSE)
            section["stand_reaching"] = stand_drift(sim, act)
            _close(sim)
        result[name] = section
    result["random_commands"] = falls_per_minute(act, minutes)
    log("random commands done")
    if run is not None and (run / "checkpoints" / "last.json").is_file():
        result["export_max_abs_difference"] = export_difference(run, policy, np.concatenate(observations))
    return result


def summary(rows: list[dict]) -> dict[str, float]:
    """Mean RMSE over the moving commands (m/s and rad/s) and the falls of a tracking table."""
    moving = [r for r in rows if r["command"][3] > 0]
    return {"rmse_lin": float(np.mean([r["rmse_lin"] for r in moving])),
            "rmse_yaw": float(np.mean([r["rmse_yaw"] for r in moving])),
            "falls": int(sum(r["falls"] for r in rows))}
