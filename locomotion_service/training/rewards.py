"""Reward terms and the gait prior, vectorised over environments (plain numpy in, (N,) arrays out).

Gait prior (chosen: a reference in the REWARD, not a residual policy). The exported policy must output
leg targets minus the default pose from the observation alone (the service adds nothing), so a residual
around a reference would change the policy's interface. Instead the reward pulls the legs towards a
phase-based reference: with phi the observation's gait phase, the left foot swings while sin(phi) > 0
and the right while sin(phi) < 0; a swinging leg's reference bends the knee by swing_knee_rad * s and
the hip and ankle pitch each by -swing_knee_rad/2 * s (the sole stays level), s = |sin(phi)| on its half
of the cycle. Standing (move False) the reference is the default pose with both feet down. A second
term rewards the swing foot being above swing_foot_height_m and the stance foot on the floor.
"""

from __future__ import annotations

import numpy as np

from locomotion_service.training.config import RewardConfig

# leg joint order (spec): hip_roll, hip_yaw, hip_pitch, knee_pitch, ankle_pitch, ankle_roll, left then right
HIP_PITCH, KNEE, ANKLE_PITCH = 2, 3, 4
LEFT, RIGHT = 0, 6
STANCE_HEIGHT_M = 0.02


def swing_amounts(phase: np.ndarray, move: np.ndarray) -> np.ndarray:
    """(N, 2): how far into its swing each foot (left, right) is, 0..1; zero while standing."""
    s = np.sin(phase)
    lift = np.stack([np.maximum(s, 0.0), np.maximum(-s, 0.0)], axis=1)
    return lift * move[:, None]


def reference_offsets(phase: np.ndarray, move: np.ndarray, cfg: RewardConfig) -> np.ndarray:
    """(N, 12) leg joint reference minus the default pose."""
    lift = swing_amounts(phase, move)
    out = np.zeros((len(phase), 12))
    for side, base in ((0, LEFT), (1, RIGHT)):
        out[:, base + KNEE] = cfg.swing_knee_rad * lift[:, side]
        out[:, base + HIP_PITCH] = -0.5 * cfg.swing_knee_rad * lift[:, side]
        out[:, base + ANKLE_PITCH] = -0.5 * cfg.swing_knee_rad * lift[:, side]
    return out


def compute_rewards(cfg: RewardConfig, *, command: np.ndarray, base_lin_vel: np.ndarray, yaw_rate: np.ndarray,
                    mean_yaw_rate: np.ndarray, roll_pitch: np.ndarray, base_ang_vel: np.ndarray,
                    joint_offset: np.ndarray, phase: np.ndarray, foot_height: np.ndarray, action: np.ndarray,
                    previous_action: np.ndarray, torque: np.ndarray, joint_accel: np.ndarray, terminated: np.ndarray) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """command (N, 4): vx, vy, yaw rate, move. base_lin_vel (N, 3) in the heading frame; yaw_rate (N,)
    world z, ``mean_yaw_rate`` (N,) its running average (RewardConfig.turn_rate_tau_s); roll_pitch (N, 2);
    base_ang_vel (N, 3) body frame; joint_offset (N, 12) leg positions minus default; phase (N,) rad;
    foot_height (N, 2) sole heights; torque, joint_accel (N, 12)."""
    move = command[:, 3]
    target = command[:, :3] * move[:, None]
    sigma = cfg.tracking_sigma
    lin_err = np.sum((base_lin_vel[:, :2] - target[:, :2]) ** 2, axis=1)
    terms = {
        "lin_vel": cfg.lin_vel * np.exp(-lin_err / sigma),
        "ang_vel": cfg.ang_vel * np.exp(-((yaw_rate - target[:, 2]) ** 2) / sigma),
        "turn_rate": cfg.turn_rate * np.exp(-((mean_yaw_rate - target[:, 2]) ** 2) / sigma),
        "upright": cfg.upright * np.exp(-np.sum(roll_pitch ** 2, axis=1) / cfg.upright_sigma),
        "gait": cfg.gait * np.exp(-np.sum((joint_offset - reference_offsets(phase, move, cfg)) ** 2, axis=1)
                                  / cfg.gait_sigma),
        "alive": np.full(len(move), cfg.alive),
        "vertical_velocity": cfg.vertical_velocity * base_lin_vel[:, 2] ** 2,
        "roll_pitch_rate": cfg.roll_pitch_rate * np.sum(base_ang_vel[:, :2] ** 2, axis=1),
        "action_rate": cfg.action_rate * np.sum((action - previous_action) ** 2, axis=1),
        "torque": cfg.torque * np.sum(torque ** 2, axis=1),
        "joint_accel": cfg.joint_accel * np.sum(joint_accel ** 2, axis=1),
        "termination": cfg.termination * terminated.astype(np.float64),
    }
    swing = swing_amounts(phase, move) > 0.2
    stance = swing_amounts(phase, move) < 0.05
    up = foot_height > cfg.swing_foot_height_m
    down = foot_height < STANCE_HEIGHT_M
    match = (swing & up) | (stance & down)
    terms["feet_phase"] = cfg.feet_phase * match.mean(axis=1)
    total = sum(terms.values())
    return total, terms
