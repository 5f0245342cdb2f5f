"""The upper body's weight back on the legs in a batched full-robot rollout.

The simulator models the upper body's joint controllers as PD plus gravity feedforward through MuJoCo's
body gravcomp (Simulation.compensate_gravity). Gravcomp pushes on every dof above a body, the free
base's too, so without a correction the upper body (half the robot's weight) would be held up from
outside. Simulation cancels the base's share at every physics step from ``qfrc_gravcomp``; a batched
rollout cannot run Python between its physics steps, so here the same force is applied as a pelvis
``xfrc_applied`` computed once per control step, from where the upper body's centre of mass sat in the
pelvis frame at reset. The joints hold the upper body at its targets, so that point moves by millimetres
(the error is the weight times that shift, a fraction of a newton metre).
"""

from __future__ import annotations

import mujoco
import numpy as np

from geometry.rotations import quat_to_matrix_batch


class UpperBodyWeight:
    """Per environment: the compensated bodies' weight and its point of action in the pelvis frame."""

    def __init__(self, num: int, pelvis: int) -> None:
        self.pelvis = pelvis
        self.weight = np.zeros(num)  # N
        self.pelvis_com_T_upper_com = np.zeros((num, 3))  # pelvis frame, from the pelvis's own CoM

    def measure(self, i: int, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Environment ``i`` at its reset pose (``data`` after mj_forward on ``model``)."""
        share = model.body_mass * model.body_gravcomp
        total = float(share.sum())
        self.weight[i] = total * -model.opt.gravity[2]
        if total == 0.0:
            self.pelvis_com_T_upper_com[i] = 0.0
            return
        world_upper_com = share @ data.xipos / total
        world_R_pelvis = data.xmat[self.pelvis].reshape(3, 3)
        self.pelvis_com_T_upper_com[i] = world_R_pelvis.T @ (world_upper_com - data.xipos[self.pelvis])

    def wrench(self, pelvis_quat: np.ndarray) -> np.ndarray:
        """(N, 6) world force and torque at the pelvis's CoM: the upper body's weight, where it hangs.
        ``pelvis_quat`` (N, 4) is the free joint's orientation (the pelvis frame)."""
        force = np.zeros((len(self.weight), 3))
        force[:, 2] = -self.weight
        lever = np.einsum("nij,nj->ni", quat_to_matrix_batch(pelvis_quat), self.pelvis_com_T_upper_com)
        return np.concatenate([force, np.cross(lever, force)], axis=1)
