"""The stand controller: the legs at their default pose plus torso-attitude feedback at the ankles (and,
lightly, the hips). It needs no model and no training, so it is the safe fallback of the locomotion
service: no policy loaded, stale state, no command, or a stand request.

Sign conventions (robots/humanoid: every pitch axis is +y, every roll axis +x): a positive base pitch is a
forward lean, a positive roll a lean to the right. Raising an ankle's target pushes the body back about
that axis, so leaning forward raises both ankle-pitch targets and leaning right raises both ankle-roll
targets. PD alone already resists the lean through the joint error; the feedback adds stiffness against
the *world* tilt (the joints cannot see the body rotating with the feet) and damping from the gyro.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from geometry.rotations import roll_pitch_yaw
from schemas.robot_spec import RobotSpec


@dataclass(frozen=True)
class StandGains:
    """Target offsets in rad per rad of tilt (kp) and per rad/s of tilt rate (kd)."""

    # Tuned on the free humanoid with 0.1 s pelvis pushes (tests/test_locomotion.py): ankle feedback is
    # capped by the foot (m·g·0.145 m ≈ 78 N·m before the heel lifts), so stiffer ankles tip the feet;
    # the hip term (uprighting the torso over the legs) is what adds push tolerance. Largest 0.1 s push
    # survived: ~230 N forward and backward, ~200 N sideways (PD alone: ~220 / ~190 / ~200 N).
    ankle_pitch_kp: float = 0.5
    ankle_pitch_kd: float = 0.1
    ankle_roll_kp: float = 0.5
    ankle_roll_kd: float = 0.1
    hip_pitch_kp: float = -1.0  # a forward lean swings the legs forward under the torso
    hip_roll_kp: float = 0.0  # no measurable gain sideways
    max_correction: float = 0.3  # rad: a bad IMU reading must not throw the legs about


class StandController:
    """Leg targets (spec leg order) from the IMU alone."""

    def __init__(self, spec: RobotSpec, gains: StandGains | None = None) -> None:
        self.gains = gains or StandGains()
        names = [spec.joint_names[i] for i in spec.leg_indices]
        self.default = spec.default_positions()[spec.leg_indices]
        lower, upper = spec.limits()
        self.lower, self.upper = lower[spec.leg_indices], upper[spec.leg_indices]

        def where(suffix: str) -> np.ndarray:
            found = np.array([i for i, n in enumerate(names) if n.endswith(suffix)])
            if len(found) != 2:
                raise ValueError(f"the stand controller needs one *{suffix} joint per leg; legs are {names}")
            return found

        self.ankle_pitch, self.ankle_roll = where("ankle_pitch"), where("ankle_roll")
        self.hip_pitch, self.hip_roll = where("hip_pitch"), where("hip_roll")

    def targets(self, imu_orientation: np.ndarray, imu_angular_velocity: np.ndarray) -> np.ndarray:
        g = self.gains
        roll, pitch, _ = roll_pitch_yaw(imu_orientation)
        roll_rate, pitch_rate = imu_angular_velocity[0], imu_angular_velocity[1]
        clip = lambda value: float(np.clip(value, -g.max_correction, g.max_correction))  # noqa: E731
        out = self.default.copy()
        out[self.ankle_pitch] += clip(g.ankle_pitch_kp * pitch + g.ankle_pitch_kd * pitch_rate)
        out[self.ankle_roll] += clip(g.ankle_roll_kp * roll + g.ankle_roll_kd * roll_rate)
        out[self.hip_pitch] += clip(g.hip_pitch_kp * pitch)
        out[self.hip_roll] += clip(g.hip_roll_kp * roll)
        return np.clip(out, self.lower, self.upper)
