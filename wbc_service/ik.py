"""Inverse kinematics of both arms for one control tick, with pink on pinocchio (no transport here).

The solver works on a *reduced* pinocchio model that keeps only the 14 arm joints: legs, waist, head
and hands are welded at their current values, so nothing else can move, and the reduced model's world
frame is the robot base (``spec.base_frame``, the pelvis). Targets ``base_T_hand`` are therefore the
same on the shelf and the free-standing robot. One tick runs a few pink steps (a frame task per hand,
a light posture task toward the default pose, joint position limits, and a velocity limit counted over
the whole tick), stopping early once the hands are within tolerance. Deterministic: no wall-clock
deadline inside, so lockstep runs replay bit for bit; the step count bounds the time.

Joint vectors in and out follow the spec: ``spec.indices(("left_arm", "right_arm"))``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
from pink import Configuration, solve_ik
from pink.exceptions import PinkError
from pink.limits import ConfigurationLimit, VelocityLimit
from pink.tasks import FrameTask, PostureTask

from schemas.robot_spec import RobotSpec

ARM_GROUPS = ("left_arm", "right_arm")

# A target: a 4x4 homogeneous matrix, or (position (3,), quaternion (w, x, y, z)).
Pose = np.ndarray | tuple[np.ndarray, np.ndarray]


@dataclass(frozen=True)
class IKResult:
    """One tick's answer. The dicts hold only the hands that had a target."""

    q_arms: np.ndarray  # (14,) spec order, within limits, finite
    position_error_m: dict[str, float]
    orientation_error_rad: dict[str, float]
    reached: dict[str, bool]  # within the solver's tolerances
    iterations: int  # pink steps taken this tick


def pose_to_se3(pose: Pose) -> pin.SE3:
    """A target pose as pinocchio SE3; ValueError if malformed or not finite."""
    if isinstance(pose, tuple):
        position, quat_wxyz = (np.asarray(a, dtype=float) for a in pose)
        if position.shape != (3,) or quat_wxyz.shape != (4,):
            raise ValueError(f"pose needs position (3,) and quaternion (4,), got {position.shape} {quat_wxyz.shape}")
        norm = np.linalg.norm(quat_wxyz)
        if not (np.isfinite(position).all() and np.isfinite(norm) and norm > 1e-9):
            raise ValueError("pose is not finite, or its quaternion is zero")
        w, x, y, z = quat_wxyz / norm
        return pin.SE3(pin.Quaternion(w, x, y, z).toRotationMatrix(), position)
    matrix = np.asarray(pose, dtype=float)
    if matrix.shape != (4, 4) or not np.isfinite(matrix).all():
        raise ValueError(f"pose must be a finite 4x4 matrix, got shape {matrix.shape}")
    # Through a unit quaternion, so that a slightly drifted rotation matrix is still a rotation.
    rotation = pin.Quaternion(matrix[:3, :3]).normalized().toRotationMatrix()
    return pin.SE3(rotation, matrix[:3, 3].copy())


class TickVelocityLimit(VelocityLimit):
    """pink's velocity limit, counted over a whole tick of several steps: each step keeps the joints
    within ``v_max * dt`` of where the tick began (pink's own would allow that much per step)."""

    q_tick_start: np.ndarray  # reduced-model configuration at the start of the tick

    def compute_qp_inequalities(self, configuration: Configuration, dt: float):
        budget = dt * self.velocity_limit[self.indices]
        moved = (configuration.q - self.q_tick_start)[self.indices]  # revolute joints: nq == nv
        G = np.vstack([self.projection_matrix, -self.projection_matrix])
        return G, np.hstack([budget - moved, budget + moved])


class ArmIK:
    """Both arms' IK in the base frame, and the forward kinematics the controller needs.

    Per control tick: :meth:`set_fixed_joints` with the measured joints (the waist carries the
    shoulders; one forward-kinematics pass), then :meth:`solve`. Not thread-safe.
    """

    def __init__(
        self,
        spec: RobotSpec,
        mjcf_path: str | Path,
        *,
        position_cost: float = 1.0,  # [cost]/m
        orientation_cost: float = 0.5,  # [cost]/rad: 1 rad weighs like 0.5 m
        posture_cost: float = 1e-3,  # [cost]/rad: only settles what the hands leave free (elbow swivel)
        lm_damping: float = 1.0,  # Levenberg-Marquardt: grows with the error, calms far/unreachable targets
        damping: float = 1e-6,  # Tikhonov on every step: bounded steps at singularities
        config_limit_gain: float = 0.5,  # pink: share of the way to a position limit one step may go
        max_iterations: int = 3,  # pink steps per tick at most
        position_tolerance: float = 1e-3,  # m: within both tolerances = reached, stop iterating
        orientation_tolerance: float = np.deg2rad(1.0),  # rad
        stall_step: float = 1e-5,  # rad: a smaller step ends the tick early
    ) -> None:
        self.spec = spec
        self.hands = tuple(ee.name for ee in spec.end_effectors)
        self.head_frame = spec.head_frame
        self.damping = damping
        self.max_iterations = max_iterations
        self.position_tolerance = position_tolerance
        self.orientation_tolerance = orientation_tolerance
        self.stall_step = stall_step
        self.arm_indices = spec.indices(ARM_GROUPS)  # into the full spec joint vector
        arm_names = [spec.joint_names[i] for i in self.arm_indices]
        lower, upper = spec.limits()
        self.lower, self.upper = lower[self.arm_indices], upper[self.arm_indices]
        self.velocity_limit = np.array([spec.joints[i].velocity_limit for i in self.arm_indices])

        # Full model, for forward kinematics and as the source of the reduced one. A free-flyer
        # root stays at identity: only frames relative to the base are ever read.
        self.full = pin.buildModelFromMJCF(str(mjcf_path))
        self._full_data = self.full.createData()
        self._q_full = pin.neutral(self.full)
        self._full_q_index = np.array([self.full.idx_qs[self.full.getJointId(n)] for n in spec.joint_names])
        self._base_frame = self.full.getFrameId(spec.base_frame)
        self._fk_frames = {ee.name: self.full.getFrameId(ee.site) for ee in spec.end_effectors}
        self._fk_frames[spec.head_frame] = self.full.getFrameId(spec.head_frame)

        # Reduced model: the arm joints only, in pinocchio's tree order (mapped to spec order by name).
        locked = [j for j in range(1, self.full.njoints) if self.full.names[j] not in arm_names]
        self.model = pin.buildReducedModel(self.full, locked, self._q_full)
        self._q_index = np.array([self.model.idx_qs[self.model.getJointId(n)] for n in arm_names])
        self.model.lowerPositionLimit[self._q_index] = self.lower
        self.model.upperPositionLimit[self._q_index] = self.upper
        # The shoulders hang from welded links: their placements are all the welded joints decide.
        self._roots = [j for j in range(1, self.model.njoints) if self.model.parents[j] == 0]
        self._roots_in_full = [self.full.getJointId(self.model.names[j]) for j in self._roots]
        self._ee_frames = {ee.name: self.model.getFrameId(ee.site) for ee in spec.end_effectors}
        # Each hand's arm: the positions (0..13) of the joints that carry its frame.
        self._arm_of: dict[str, np.ndarray] = {}
        for hand, frame in self._ee_frames.items():
            support = set(self.model.supports[self.model.frames[frame].parentJoint])
            self._arm_of[hand] = np.flatnonzero([self.model.getJointId(n) in support for n in arm_names])

        self.tasks = {
            ee.name: FrameTask(ee.site, position_cost=float(position_cost),
                               orientation_cost=float(orientation_cost), lm_damping=float(lm_damping))
            for ee in spec.end_effectors
        }
        self.posture = PostureTask(cost=float(posture_cost))
        self.posture.set_target(self._to_reduced(spec.default_positions()[self.arm_indices]))
        v_max = np.empty(self.model.nv)
        v_max[self._q_index] = self.velocity_limit
        self._tick_velocity_limit = TickVelocityLimit(self.model, v_max)
        self.limits = [ConfigurationLimit(self.model, config_limit_gain), self._tick_velocity_limit]
        self._configuration = Configuration(self.model, self.model.createData(), pin.neutral(self.model))
        self.set_fixed_joints(spec.default_positions())

    def _to_reduced(self, q_arms: np.ndarray) -> np.ndarray:
        q = np.empty(self.model.nq)
        q[self._q_index] = q_arms
        return q

    def _to_full(self, q_spec: np.ndarray) -> np.ndarray:
        q_spec = np.asarray(q_spec, dtype=float)
        if q_spec.shape != (self.spec.num_joints,) or not np.isfinite(q_spec).all():
            raise ValueError(f"a full joint vector must be finite with shape ({self.spec.num_joints},)")
        q = self._q_full.copy()
        q[self._full_q_index] = q_spec
        return q

    # -- kinematics -------------------------------------------------------------------------------------

    def forward(self, q_full: np.ndarray) -> dict[str, np.ndarray]:
        """``base_T_frame`` (4x4) at the full joint vector ``q_full`` (spec order), for each hand (keyed
        by end-effector name, e.g. ``left_hand``) and the head frame (keyed ``spec.head_frame``)."""
        pin.framesForwardKinematics(self.full, self._full_data, self._to_full(q_full))
        base_T_world = self._full_data.oMf[self._base_frame].inverse()
        return {name: (base_T_world * self._full_data.oMf[f]).homogeneous for name, f in self._fk_frames.items()}

    def set_fixed_joints(self, q_full: np.ndarray) -> None:
        """Weld the non-arm joints (the waist is the one that matters) at their values in ``q_full``."""
        pin.forwardKinematics(self.full, self._full_data, self._to_full(q_full))
        pin.updateFramePlacement(self.full, self._full_data, self._base_frame)
        base_T_world = self._full_data.oMf[self._base_frame].inverse()
        for root, full_root in zip(self._roots, self._roots_in_full):
            world_T_parent = self._full_data.oMi[self.full.parents[full_root]]
            self.model.jointPlacements[root] = base_T_world * world_T_parent * self.full.jointPlacements[full_root]

    def hand_poses(self, q_arms: np.ndarray) -> dict[str, np.ndarray]:
        """``base_T_hand`` (4x4) of each hand at the arm joints ``q_arms`` (14, spec order)."""
        self._configuration.update(self._to_reduced(np.asarray(q_arms, dtype=float)))
        return {hand: self._configuration.data.oMf[f].homogeneous for hand, f in self._ee_frames.items()}

    # -- one control tick -------------------------------------------------------------------------------

    def solve(self, q_arms: np.ndarray, targets: dict[str, Pose], dt: float,
              iterations: int | None = None) -> IKResult:
        """Arm joints for the next tick, ``dt`` s away, moving each hand toward its ``base_T_hand``.

        A hand without a target holds: its arm's joints come back unchanged. An unreachable target
        gets the best effort, ``reached`` False and the errors left; it never raises. Only malformed
        input (shapes, non-finite values, unknown hands, dt <= 0) raises ValueError.
        """
        q_arms = np.asarray(q_arms, dtype=float)
        if q_arms.shape != (len(self.arm_indices),) or not np.isfinite(q_arms).all():
            raise ValueError(f"q_arms must be finite with shape ({len(self.arm_indices)},)")
        if not dt > 0:
            raise ValueError(f"dt must be positive, got {dt}")
        if unknown := set(targets) - set(self.hands):
            raise ValueError(f"unknown hands {sorted(unknown)}; known: {list(self.hands)}")
        goals = {hand: pose_to_se3(pose) for hand, pose in targets.items()}
        for hand, goal in goals.items():
            self.tasks[hand].set_target(goal)
        tasks = [self.tasks[hand] for hand in goals] + [self.posture]
        moving = np.zeros(len(self.arm_indices), dtype=bool)  # the arms of the hands with a target
        for hand in goals:
            moving[self._arm_of[hand]] = True

        q_start = np.clip(q_arms, self.lower, self.upper)  # measured joints may overshoot a limit
        self._tick_velocity_limit.q_tick_start = self._to_reduced(q_start)
        # The same bounds, enforced exactly: the QP solver meets its constraints only to a tolerance.
        tick_lower = np.maximum(self.lower, q_start - self.velocity_limit * dt)
        tick_upper = np.minimum(self.upper, q_start + self.velocity_limit * dt)
        q, config = q_start.copy(), self._configuration
        max_steps = self.max_iterations if iterations is None else iterations
        steps, stalled = 0, False
        while True:
            config.update(self._to_reduced(q))
            errors = {hand: self._error(hand, goal) for hand, goal in goals.items()}
            reached = {hand: bool(pos <= self.position_tolerance and angle <= self.orientation_tolerance)
                       for hand, (pos, angle) in errors.items()}
            if steps >= max_steps or stalled or all(reached.values()):
                break
            try:
                velocity = solve_ik(config, tasks, dt, solver="daqp", damping=self.damping, limits=self.limits)
            except PinkError:  # no QP solution: keep the last good configuration
                break
            step = velocity[self._q_index] * dt
            if not np.isfinite(step).all():
                break
            step[~moving] = 0.0  # the arms are decoupled in the QP: exact, not a projection
            q = np.clip(q + step, tick_lower, tick_upper)
            steps += 1
            # A tiny step: a limit, the tick's velocity budget or a local minimum. More won't help.
            stalled = np.abs(step).max() < self.stall_step
        return IKResult(
            q_arms=q,
            position_error_m={hand: e[0] for hand, e in errors.items()},
            orientation_error_rad={hand: e[1] for hand, e in errors.items()},
            reached=reached,
            iterations=steps,
        )

    def _error(self, hand: str, base_T_goal: pin.SE3) -> tuple[float, float]:
        """(position error m, orientation error rad) of a hand, at the configuration's last update."""
        hand_T_goal = self._configuration.data.oMf[self._ee_frames[hand]].actInv(base_T_goal)
        angle = np.linalg.norm(pin.log3(hand_T_goal.rotation))
        return float(np.linalg.norm(hand_T_goal.translation)), float(angle)
