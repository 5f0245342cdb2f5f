"""Arm IK (wbc_service/ik.py): reaching, honesty about unreachable targets, limits, only the arms
moving, calm behaviour at a singularity, independent arms, and forward kinematics against MuJoCo.

No timing assertions (shared, noisy machines): wbc_service/bench_ik.py measures time per tick.
Kept to a few seconds on 2 shared cores: one solver per variant, a few dozen sampled poses.
"""

from __future__ import annotations

from functools import lru_cache

import mujoco
import numpy as np
import pytest

from robots import DEFAULT_SPEC_PATH, default_spec, variant_path
from wbc_service.ik import ArmIK

DT = 0.01  # the 100 Hz control tick
POSITION_TOL = 5e-3  # m
ORIENTATION_TOL = np.deg2rad(3.0)
SPEC = default_spec()


@lru_cache(maxsize=None)
def solver(variant: str = "shelf") -> ArmIK:
    return ArmIK(SPEC, variant_path(DEFAULT_SPEC_PATH, SPEC, variant))


@pytest.fixture
def ik() -> ArmIK:
    ik = solver()
    ik.set_fixed_joints(SPEC.default_positions())
    return ik


def default_arms(ik: ArmIK) -> np.ndarray:
    return SPEC.default_positions()[ik.arm_indices]


def random_arms(ik: ArmIK, rng: np.random.Generator, margin: float = 0.1) -> np.ndarray:
    """Arm joints drawn within limits, ``margin`` of each range away from them."""
    pad = margin * (ik.upper - ik.lower)
    return rng.uniform(ik.lower + pad, ik.upper - pad)


def run_ticks(ik: ArmIK, q: np.ndarray, targets: dict, ticks: int):
    """Solve tick after tick, as the controller would, until both hands are within the solver's
    tolerance; checks every tick's output on the way. Returns the last result."""
    budget = ik.velocity_limit * DT + 1e-9
    for _ in range(ticks):
        result = ik.solve(q, targets, DT)
        assert np.isfinite(result.q_arms).all()
        assert (result.q_arms >= ik.lower).all() and (result.q_arms <= ik.upper).all()
        assert (np.abs(result.q_arms - q) <= budget).all(), "a joint moved faster than its limit"
        q = result.q_arms
        if all(result.reached.values()):
            break
    return result


def within_tolerance(result, hand: str) -> bool:
    return result.position_error_m[hand] <= POSITION_TOL and result.orientation_error_rad[hand] <= ORIENTATION_TOL


def success_rates(ik: ArmIK, starts_and_goals, ticks: int) -> tuple[float, float]:
    """(share of hands, share of samples with both hands) ending within 5 mm and 3 degrees."""
    hands_ok = samples_ok = 0
    for q_start, q_goal in starts_and_goals:
        result = run_ticks(ik, q_start, ik.hand_poses(q_goal), ticks)
        ok = [within_tolerance(result, hand) for hand in ik.hands]
        hands_ok += sum(ok)
        samples_ok += all(ok)
    n = len(starts_and_goals)
    return hands_ok / (2 * n), samples_ok / n


def test_random_poses_from_the_default_pose(ik: ArmIK) -> None:
    """Both hands at once, each to the pose of a random arm configuration, starting from the
    default pose, for up to 3 s of ticks. A local solver (which a 100 Hz controller is) cannot
    always get there: 7-15 % of hands end in a local minimum, mostly against the narrow wrist
    pitch/roll limits, often on the far side of the stretched-elbow singularity (the elbow bends
    both ways). Measured here: 85 % of hands (77.5 % of samples); over 400 hands, 90-93 %.
    The floor guards against regressions; the rates are printed."""
    rng = np.random.default_rng(0)
    samples = [(default_arms(ik), random_arms(ik, rng)) for _ in range(40)]
    per_hand, per_sample = success_rates(ik, samples, ticks=300)
    print(f"from default: {per_hand:.1%} of hands, {per_sample:.1%} of samples within 5 mm / 3 deg")
    assert per_hand >= 0.80


def test_random_poses_from_nearby(ik: ArmIK) -> None:
    """The controller's regime: a target a jump away from where the arm is (up to 0.3 rad per joint
    from a configuration that reaches it). Here the solver must get there."""
    rng = np.random.default_rng(1)
    samples = []
    for _ in range(40):
        q_goal = random_arms(ik, rng)
        samples.append((np.clip(q_goal + rng.uniform(-0.3, 0.3, 14), ik.lower, ik.upper), q_goal))
    per_hand, per_sample = success_rates(ik, samples, ticks=200)
    print(f"from nearby: {per_hand:.1%} of hands, {per_sample:.1%} of samples within 5 mm / 3 deg")
    assert per_hand >= 0.95 and per_sample >= 0.95


def test_quaternion_and_matrix_targets_agree(ik: ArmIK) -> None:
    q = default_arms(ik)
    goal = ik.hand_poses(q + 0.2)["left_hand"]
    rotation = goal[:3, :3]
    w = np.sqrt(max(1.0 + np.trace(rotation), 1e-12)) / 2.0
    quat = np.array([w, (rotation[2, 1] - rotation[1, 2]) / (4 * w), (rotation[0, 2] - rotation[2, 0]) / (4 * w),
                     (rotation[1, 0] - rotation[0, 1]) / (4 * w)])
    a = ik.solve(q, {"left_hand": goal}, DT)
    b = ik.solve(q, {"left_hand": (goal[:3, 3], quat)}, DT)
    np.testing.assert_allclose(a.q_arms, b.q_arms, atol=1e-9)


def test_unreachable_target_is_reported_honestly(ik: ArmIK) -> None:
    far = np.eye(4)
    far[:3, 3] = (2.0, 0.2, 0.3)  # 2 m in front of the pelvis
    result = run_ticks(ik, default_arms(ik), {"left_hand": far, "right_hand": far}, ticks=150)
    for hand in ik.hands:
        assert result.reached[hand] is False
        assert result.position_error_m[hand] > 1.0
        assert np.isfinite(result.orientation_error_rad[hand])


def test_out_of_limit_measurement_is_clamped_not_refused(ik: ArmIK) -> None:
    q = default_arms(ik)
    q[0] = ik.upper[0] + 0.05  # a measured joint a little past its limit
    result = ik.solve(q, {"left_hand": ik.hand_poses(default_arms(ik))["left_hand"]}, DT)
    assert (result.q_arms <= ik.upper).all() and (result.q_arms >= ik.lower).all()


def test_malformed_input_raises_value_error(ik: ArmIK) -> None:
    q = default_arms(ik)
    bad_pose = np.eye(4)
    bad_pose[0, 3] = np.nan
    for call in (
        lambda: ik.solve(q[:7], {}, DT),
        lambda: ik.solve(q, {"left_hand": bad_pose}, DT),
        lambda: ik.solve(q, {"left_foot": np.eye(4)}, DT),
        lambda: ik.solve(q, {"left_hand": (np.zeros(3), np.zeros(4))}, DT),
        lambda: ik.solve(q, {}, 0.0),
    ):
        with pytest.raises(ValueError):
            call()


def test_only_arm_joints_move_and_the_solution_holds_on_the_full_robot(ik: ArmIK) -> None:
    """With the waist and head away from default, the arm solution put back into the full joint
    vector (everything else unchanged) puts the hands where the IK said, per full-model FK."""
    rng = np.random.default_rng(2)
    lower, upper = SPEC.limits()
    q_full = SPEC.default_positions()
    body = SPEC.indices(("waist", "head"))
    q_full[body] = rng.uniform(lower[body], upper[body]) * 0.5
    ik.set_fixed_joints(q_full)
    q_arms = q_full[ik.arm_indices]
    goals = ik.hand_poses(random_arms(ik, rng, margin=0.3) * 0.3 + q_arms * 0.7)
    result = run_ticks(ik, q_arms, goals, ticks=200)
    assert all(result.reached.values())
    assert result.q_arms.shape == (14,)
    q_after = q_full.copy()
    q_after[ik.arm_indices] = result.q_arms
    poses = ik.forward(q_after)
    for hand in ik.hands:
        assert np.linalg.norm(poses[hand][:3, 3] - goals[hand][:3, 3]) <= 1.5e-3


def test_a_hand_without_target_holds_its_arm(ik: ArmIK) -> None:
    rng = np.random.default_rng(3)
    q = random_arms(ik, rng)
    goal = ik.hand_poses(q + 0.3)["left_hand"]
    right = ik._arm_of["right_hand"]
    for _ in range(50):
        result = ik.solve(q, {"left_hand": goal}, DT)
        np.testing.assert_array_equal(result.q_arms[right], q[right])
        q = result.q_arms
    assert set(result.reached) == {"left_hand"}
    assert result.reached["left_hand"]
    idle = ik.solve(q, {}, DT)
    np.testing.assert_array_equal(idle.q_arms, q)
    assert idle.iterations == 0


def test_stretched_arm_stays_finite_and_smooth(ik: ArmIK) -> None:
    """Arms straight out in front (elbow at 0: singular), targets just beyond reach and then back
    inside it: every tick finite, within limits and within the velocity limit (run_ticks checks)."""
    q = np.zeros(14)
    q[0] = q[7] = -np.pi / 2  # shoulder pitch: arms forward, horizontal
    stretched = ik.hand_poses(q)
    for dx in (0.05, -0.10):  # beyond reach, then 10 cm closer (the elbow must leave 0)
        targets = {}
        for hand, pose in stretched.items():
            targets[hand] = pose.copy()
            targets[hand][0, 3] += dx
        result = run_ticks(ik, q, targets, ticks=150)
        reachable = dx < 0
        assert all(result.reached.values()) == reachable
        q = result.q_arms


def test_forward_kinematics_matches_mujoco_sites() -> None:
    ik = solver("shelf")
    model = mujoco.MjModel.from_xml_path(str(variant_path(DEFAULT_SPEC_PATH, SPEC, "shelf")))
    data = mujoco.MjData(model)
    rng = np.random.default_rng(4)
    lower, upper = SPEC.limits()
    q_full = rng.uniform(lower, upper)
    for name, value in zip(SPEC.joint_names, q_full):
        data.qpos[model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)]] = value
    mujoco.mj_kinematics(model, data)

    def world_T_site(site: str) -> np.ndarray:
        i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site)
        pose = np.eye(4)
        pose[:3, :3] = data.site_xmat[i].reshape(3, 3)
        pose[:3, 3] = data.site_xpos[i]
        return pose

    base_T_world = np.linalg.inv(world_T_site(SPEC.base_frame))
    sites = {ee.name: ee.site for ee in SPEC.end_effectors} | {SPEC.head_frame: SPEC.head_frame}
    poses = ik.forward(q_full)
    assert set(poses) == set(sites)
    for name, site in sites.items():
        np.testing.assert_allclose(poses[name], base_T_world @ world_T_site(site), atol=1e-9, err_msg=name)


def test_shelf_and_free_robots_agree_in_the_base_frame() -> None:
    shelf, free = solver("shelf"), solver("free")
    rng = np.random.default_rng(5)
    lower, upper = SPEC.limits()
    q_full = rng.uniform(lower, upper)
    a, b = shelf.forward(q_full), free.forward(q_full)
    for name in a:
        np.testing.assert_allclose(a[name], b[name], atol=1e-9)
    free.set_fixed_joints(q_full)
    shelf.set_fixed_joints(q_full)
    q_arms = q_full[shelf.arm_indices]
    for hand, pose in free.hand_poses(q_arms).items():
        np.testing.assert_allclose(pose, a[hand], atol=1e-9)
        np.testing.assert_allclose(shelf.hand_poses(q_arms)[hand], a[hand], atol=1e-9)
    goals = shelf.hand_poses(q_arms + 0.1)
    np.testing.assert_allclose(shelf.solve(q_arms, goals, DT).q_arms, free.solve(q_arms, goals, DT).q_arms, atol=1e-9)
