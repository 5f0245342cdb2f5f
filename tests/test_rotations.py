"""geometry.rotations: the one module of quaternion (w, x, y, z) and matrix helpers every domain uses."""

import numpy as np
import pytest

from geometry.rotations import (matrix_to_quat, pose_matrix, quat_to_matrix, quat_to_matrix_batch, roll_pitch_yaw,
                                roll_pitch_yaw_batch, rotation_about, rotation_between, slerp,
                                world_z_in_body_batch, yaw_quat)

RNG = np.random.default_rng(7)
QUATS = RNG.normal(size=(200, 4))
QUATS /= np.linalg.norm(QUATS, axis=1, keepdims=True)


def quat_rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """(w, x, y, z) of R = Rz(yaw) Ry(pitch) Rx(roll), by the half-angle formulas."""
    cr, sr, cp, sp, cy, sy = (f(a / 2) for a in (roll, pitch, yaw) for f in (np.cos, np.sin))
    return np.array([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy])


def test_known_values_are_wxyz():
    np.testing.assert_array_equal(quat_to_matrix([1.0, 0, 0, 0]), np.eye(3))
    half = np.sqrt(0.5)
    np.testing.assert_allclose(quat_to_matrix([half, 0, 0, half]), rotation_about("z", np.pi / 2), atol=1e-15)
    np.testing.assert_allclose(quat_to_matrix([half, half, 0, 0]) @ [0, 1, 0], [0, 0, 1], atol=1e-15)
    np.testing.assert_allclose(yaw_quat(np.pi / 2), [half, 0, 0, half], atol=1e-15)
    np.testing.assert_allclose(matrix_to_quat(rotation_about("y", np.pi / 2)), [half, 0, half, 0], atol=1e-15)


def test_quaternion_matrix_round_trip_keeps_w_non_negative():
    for q in QUATS:
        back = matrix_to_quat(quat_to_matrix(q))
        assert back[0] >= 0
        np.testing.assert_allclose(back, q if q[0] >= 0 else -q, atol=1e-12)
    for axis in "xyz":  # half turns: the trace is -1, the other branch
        q = matrix_to_quat(rotation_about(axis, np.pi))
        np.testing.assert_allclose(quat_to_matrix(q), rotation_about(axis, np.pi), atol=1e-12)


def test_quat_to_matrix_normalises_and_gives_rotations():
    m = quat_to_matrix(3.0 * QUATS[0])
    np.testing.assert_allclose(m, quat_to_matrix(QUATS[0]), atol=1e-15)
    np.testing.assert_allclose(m @ m.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(m) == pytest.approx(1.0)


def test_batched_forms_agree_with_the_single_ones():
    matrices = quat_to_matrix_batch(QUATS)
    np.testing.assert_allclose(matrices, [quat_to_matrix(q) for q in QUATS], atol=1e-15)
    # Bit for bit: the locomotion policy is trained on the batched angles and deployed on the single ones.
    angles = roll_pitch_yaw_batch(QUATS)
    assert all(np.array_equal(angles[i], roll_pitch_yaw(q)) for i, q in enumerate(QUATS))
    np.testing.assert_allclose(world_z_in_body_batch(QUATS), matrices[:, 2, :], atol=1e-15)


def test_roll_pitch_yaw_inverts_z_y_x_euler_angles():
    np.testing.assert_allclose(roll_pitch_yaw(quat_rpy(0.2, -0.3, 1.0)), [0.2, -0.3, 1.0], atol=1e-12)
    np.testing.assert_allclose(roll_pitch_yaw(yaw_quat(-2.5)), [0.0, 0.0, -2.5], atol=1e-12)
    r = rotation_about("z", 1.0) @ rotation_about("y", -0.3) @ rotation_about("x", 0.2)
    np.testing.assert_allclose(roll_pitch_yaw(matrix_to_quat(r)), [0.2, -0.3, 1.0], atol=1e-12)


def test_pose_matrix_places_and_turns():
    pose = pose_matrix(np.array([1.0, 2.0, 3.0]), yaw_quat(np.pi / 2))
    np.testing.assert_allclose(pose @ [1.0, 0, 0, 1], [1.0, 3.0, 3.0, 1.0], atol=1e-12)
    np.testing.assert_array_equal(pose[3], [0, 0, 0, 1])


def test_rotation_between_and_slerp():
    a, b = np.array([1.0, 0, 0]), np.array([0, 0.6, 0.8])
    np.testing.assert_allclose(rotation_between(a, b) @ a, b, atol=1e-12)
    np.testing.assert_array_equal(rotation_between(a, a), np.eye(3))
    q0, q1 = np.array([1.0, 0, 0, 0]), yaw_quat(1.0)
    np.testing.assert_allclose(slerp(q0, q1, 0.5), yaw_quat(0.5), atol=1e-12)
    np.testing.assert_allclose(slerp(q0, -q1, 1.0), q1, atol=1e-12)  # the shorter arc
