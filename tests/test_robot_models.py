"""The robot descriptions: every variant's MJCF agrees with its spec, pinocchio sees the same robot as
MuJoCo, the humanoid is human-sized, holds and stands at its default pose, its joint signs are the ones
the spec's limits and the rest of the system assume, its hands can hold a plate and an eraser, and its
cameras render.

Kept cheap (2 shared cores): models are loaded once, simulations are 2 s of physics, rendering runs
in one subprocess (it needs MUJOCO_GL=egl set before MuJoCo is imported).
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
import textwrap
from functools import lru_cache
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from robots import ROBOTS_DIR, load_spec, variant_path

HUMANOID = ROBOTS_DIR / "humanoid" / "spec.yaml"
TINY_ARM = ROBOTS_DIR / "tiny_arm" / "spec.yaml"
ALL_VARIANTS = [(HUMANOID, "shelf"), (HUMANOID, "free"), (TINY_ARM, "fixed")]
IDS = ["humanoid-shelf", "humanoid-free", "tiny_arm-fixed"]

JOINT, SITE, GEOM, BODY, ACT, CAM, SENSOR = (
    mujoco.mjtObj.mjOBJ_JOINT,
    mujoco.mjtObj.mjOBJ_SITE,
    mujoco.mjtObj.mjOBJ_GEOM,
    mujoco.mjtObj.mjOBJ_BODY,
    mujoco.mjtObj.mjOBJ_ACTUATOR,
    mujoco.mjtObj.mjOBJ_CAMERA,
    mujoco.mjtObj.mjOBJ_SENSOR,
)


@lru_cache(maxsize=None)
def mj(spec_path: Path, variant: str) -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(variant_path(spec_path, load_spec(spec_path), variant)))


@lru_cache(maxsize=None)
def pin_model(spec_path: Path, variant: str) -> pin.Model:
    return pin.buildModelFromMJCF(str(variant_path(spec_path, load_spec(spec_path), variant)))


def has_free_root(m: mujoco.MjModel) -> bool:
    return m.njnt > 0 and m.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE


def qpos_adr(m: mujoco.MjModel, names) -> np.ndarray:
    return np.array([m.jnt_qposadr[mujoco.mj_name2id(m, JOINT, n)] for n in names])


def home(spec_path: Path, variant: str) -> tuple[mujoco.MjModel, mujoco.MjData]:
    m = mj(spec_path, variant)
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, "home"))
    mujoco.mj_forward(m, d)
    return m, d


def kinematics(m, d) -> None:
    """Body, site and camera poses for d.qpos (mj_kinematics alone leaves the cameras out)."""
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    mujoco.mj_camlight(m, d)


def set_joints(m, d, values: dict[str, float]) -> None:
    for name, value in values.items():
        d.qpos[m.jnt_qposadr[mujoco.mj_name2id(m, JOINT, name)]] = value
    kinematics(m, d)


def random_configuration(m: mujoco.MjModel, pm: pin.Model, rng) -> tuple[np.ndarray, np.ndarray]:
    """The same random configuration as a MuJoCo qpos and a pinocchio q (joints matched by name)."""
    q_mj, q_pin = m.qpos0.copy(), pin.neutral(pm)
    for j in range(m.njnt):
        if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
            pos, quat = rng.normal(size=3), rng.normal(size=4)
            quat /= np.linalg.norm(quat)
            a = m.jnt_qposadr[j]
            q_mj[a : a + 3], q_mj[a + 3 : a + 7] = pos, quat
            b = pm.joints[pm.getJointId(mujoco.mj_id2name(m, JOINT, j))].idx_q
            q_pin[b : b + 3], q_pin[b + 3 : b + 7] = pos, [quat[1], quat[2], quat[3], quat[0]]  # xyzw
        else:
            value = rng.uniform(*m.jnt_range[j])
            q_mj[m.jnt_qposadr[j]] = value
            q_pin[pm.joints[pm.getJointId(mujoco.mj_id2name(m, JOINT, j))].idx_q] = value
    return q_mj, q_pin


# ---------------------------------------------------------------------------------------------------
# spec and files


def test_humanoid_spec_layout():
    spec = load_spec(HUMANOID)
    sizes = {g: len(n) for g, n in spec.groups.items()}
    assert sizes == {"left_leg": 6, "right_leg": 6, "waist": 3, "head": 3, "left_arm": 7, "right_arm": 7,
                     "left_hand": 6, "right_hand": 6}
    assert spec.num_joints == 44 and spec.num_upper_body == 29 and spec.num_legs == 12
    assert set(spec.variants) == {"shelf", "free"}


def test_tiny_arm_spec_loads():
    spec = load_spec(TINY_ARM)
    assert spec.num_joints == 5 and spec.variants == {"fixed": "arm.xml"} and spec.leg_groups == ()
    assert spec.num_upper_body == 5


def _build_variants_module():
    path = ROBOTS_DIR / "humanoid" / "build_variants.py"
    module_spec = importlib.util.spec_from_file_location("humanoid_build_variants", path)
    module = importlib.util.module_from_spec(module_spec)
    module_spec.loader.exec_module(module)
    return module


def test_generated_variants_are_up_to_date():
    """shelf.xml / free.xml are src/ with the includes spliced in (pinocchio ignores <include>)."""
    build = _build_variants_module()
    for variant in build.VARIANTS:
        assert (build.HERE / variant).read_text() == build.render(variant), (
            f"robots/humanoid/{variant} is stale: run .venv/bin/python robots/humanoid/build_variants.py")
        # And splicing changed nothing MuJoCo sees: the sources (with real includes) compile the same.
        from_src = mujoco.MjSpec.from_file(str(build.SRC / variant)).to_xml()
        assert mujoco.MjSpec.from_file(str(build.HERE / variant)).to_xml() == from_src


# ---------------------------------------------------------------------------------------------------
# MJCF against the spec


@pytest.mark.parametrize("spec_path,variant", ALL_VARIANTS, ids=IDS)
def test_joints_match_spec(spec_path, variant):
    spec, m = load_spec(spec_path), mj(spec_path, variant)
    hinges = [j for j in range(m.njnt) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
    assert len(hinges) == m.njnt - has_free_root(m), "only hinges, plus the free root in the free variant"
    assert sorted(mujoco.mj_id2name(m, JOINT, j) for j in hinges) == sorted(spec.joint_names)
    for js in spec.joints:
        j = mujoco.mj_name2id(m, JOINT, js.name)
        assert m.jnt_limited[j], js.name
        np.testing.assert_allclose(m.jnt_range[j], [js.lower, js.upper], err_msg=js.name)
    if variant == "free":
        assert has_free_root(m) and m.jnt_bodyid[0] == mujoco.mj_name2id(m, BODY, "pelvis")
    else:
        assert not has_free_root(m)


@pytest.mark.parametrize("spec_path,variant", ALL_VARIANTS, ids=IDS)
def test_actuators_match_spec(spec_path, variant):
    spec, m = load_spec(spec_path), mj(spec_path, variant)
    assert m.nu == spec.num_joints
    assert tuple(mujoco.mj_id2name(m, ACT, a) for a in range(m.nu)) == spec.joint_names
    for a, js in enumerate(spec.joints):
        assert m.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT
        assert mujoco.mj_id2name(m, JOINT, m.actuator_trnid[a, 0]) == js.name
        # A <position> actuator: force = kp * (ctrl - q) - kv * qdot, clipped to the effort limit.
        assert m.actuator_gainprm[a, 0] == pytest.approx(js.kp)
        np.testing.assert_allclose(m.actuator_biasprm[a, :3], [0.0, -js.kp, -js.kd], err_msg=js.name)
        assert m.actuator_forcelimited[a] and m.actuator_ctrllimited[a]
        np.testing.assert_allclose(m.actuator_forcerange[a], [-js.effort_limit, js.effort_limit])
        np.testing.assert_allclose(m.actuator_ctrlrange[a], [js.lower, js.upper])


@pytest.mark.parametrize("spec_path,variant", ALL_VARIANTS, ids=IDS)
def test_home_keyframe_is_the_spec_default(spec_path, variant):
    spec = load_spec(spec_path)
    m, d = home(spec_path, variant)
    np.testing.assert_allclose(d.qpos[qpos_adr(m, spec.joint_names)], spec.default_positions())
    np.testing.assert_allclose(d.ctrl, spec.default_positions())


@pytest.mark.parametrize("spec_path,variant", ALL_VARIANTS, ids=IDS)
def test_frames_and_cameras_exist(spec_path, variant):
    spec, m = load_spec(spec_path), mj(spec_path, variant)
    sites = [e.site for e in spec.end_effectors] + [s for s in (spec.head_frame, spec.base_frame) if s]
    for site in sites:
        assert mujoco.mj_name2id(m, SITE, site) >= 0, site
    for cam in spec.cameras:
        c = mujoco.mj_name2id(m, CAM, cam.camera)
        assert c >= 0, cam.camera
        assert m.cam_fovy[c] == pytest.approx(cam.fovy_deg), cam.name


@pytest.mark.parametrize("variant", ["shelf", "free"])
def test_humanoid_imu(variant):
    m = mj(HUMANOID, variant)
    imu = mujoco.mj_name2id(m, SITE, "imu_site")
    expected = {"imu_gyro": mujoco.mjtSensor.mjSENS_GYRO, "imu_accel": mujoco.mjtSensor.mjSENS_ACCELEROMETER,
                "imu_quat": mujoco.mjtSensor.mjSENS_FRAMEQUAT}
    for name, kind in expected.items():
        s = mujoco.mj_name2id(m, SENSOR, name)
        assert s >= 0 and m.sensor_type[s] == kind and m.sensor_objid[s] == imu, name
    assert mujoco.mj_id2name(m, BODY, m.site_bodyid[imu]) == "pelvis"


def test_physics_options():
    for variant in ("shelf", "free"):
        m = mj(HUMANOID, variant)
        assert m.opt.timestep == pytest.approx(0.002)
        assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
        assert m.vis.quality.shadowsize == 0 and m.vis.quality.offsamples == 0
        assert not any(m.light_castshadow)


@pytest.mark.parametrize("variant", ["shelf", "free"])
def test_no_self_contacts_at_home(variant):
    """At the default pose the only contacts are the soles on the floor (free) or none (shelf)."""
    m, d = home(HUMANOID, variant)
    d.ctrl[:] = load_spec(HUMANOID).default_positions()
    for _ in range(50):  # 0.1 s: the free robot settles onto the floor
        mujoco.mj_step(m, d)
    floor = mujoco.mj_name2id(m, GEOM, "floor")
    feet = {mujoco.mj_name2id(m, GEOM, "left_foot"), mujoco.mj_name2id(m, GEOM, "right_foot")}
    pairs = [{d.contact[i].geom1, d.contact[i].geom2} for i in range(d.ncon)]
    if variant == "shelf":
        assert pairs == []
    else:
        assert pairs and all(floor in p and p & feet for p in pairs)


# ---------------------------------------------------------------------------------------------------
# pinocchio sees the same robot


@pytest.mark.parametrize("spec_path,variant", ALL_VARIANTS, ids=IDS)
def test_pinocchio_loads_the_same_mjcf(spec_path, variant):
    spec, m, pm = load_spec(spec_path), mj(spec_path, variant), pin_model(spec_path, variant)
    names = list(pm.names)[1:]  # [0] is "universe"
    if variant == "free":
        # pinocchio 4.1 turns the MJCF freejoint into its free-flyer root: nq = 7 + n (x y z, qx qy qz qw).
        assert names[0] == "floating_base" and pm.joints[1].shortname() == "JointModelFreeFlyer"
        assert (pm.nq, pm.nv) == (spec.num_joints + 7, spec.num_joints + 6)
        names = names[1:]
    else:
        assert (pm.nq, pm.nv) == (spec.num_joints, spec.num_joints)
    assert sorted(names) == sorted(spec.joint_names)
    for js in spec.joints:
        i = pm.joints[pm.getJointId(js.name)].idx_q
        assert (pm.lowerPositionLimit[i], pm.upperPositionLimit[i]) == pytest.approx((js.lower, js.upper))
    for site in [e.site for e in spec.end_effectors] + [s for s in (spec.head_frame, spec.base_frame) if s]:
        assert pm.existFrame(site), site
    assert sum(inertia.mass for inertia in pm.inertias) == pytest.approx(m.body_mass.sum())


@pytest.mark.parametrize("spec_path,variant", ALL_VARIANTS, ids=IDS)
def test_forward_kinematics_agree(spec_path, variant):
    """Every site frame, position and orientation, at random configurations (and base poses)."""
    m, pm = mj(spec_path, variant), pin_model(spec_path, variant)
    d, pd = mujoco.MjData(m), pm.createData()
    rng = np.random.default_rng(7)
    for _ in range(3):
        q_mj, q_pin = random_configuration(m, pm, rng)
        d.qpos[:] = q_mj
        mujoco.mj_kinematics(m, d)
        pin.framesForwardKinematics(pm, pd, q_pin)
        for s in range(m.nsite):
            name = mujoco.mj_id2name(m, SITE, s)
            frame = pd.oMf[pm.getFrameId(name)]
            np.testing.assert_allclose(frame.translation, d.site_xpos[s], atol=1e-6, err_msg=name)
            np.testing.assert_allclose(frame.rotation, d.site_xmat[s].reshape(3, 3), atol=1e-6, err_msg=name)


@pytest.mark.parametrize("spec_path,variant", ALL_VARIANTS, ids=IDS)
def test_joint_space_inertia_agrees(spec_path, variant):
    """Same masses, inertias and armature: the joints' block of M(q) is the same in both libraries
    (the free-flyer block is left out: MuJoCo and pinocchio express base velocities differently)."""
    m, pm = mj(spec_path, variant), pin_model(spec_path, variant)
    d, pd = mujoco.MjData(m), pm.createData()
    q_mj, q_pin = random_configuration(m, pm, np.random.default_rng(3))
    d.qpos[:] = q_mj
    mujoco.mj_forward(m, d)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    Mp = pin.crba(pm, pd, q_pin)
    Mp = np.triu(Mp) + np.triu(Mp, 1).T
    hinges = [j for j in range(m.njnt) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
    dof_mj = [m.jnt_dofadr[j] for j in hinges]
    dof_pin = [pm.joints[pm.getJointId(mujoco.mj_id2name(m, JOINT, j))].idx_v for j in hinges]
    np.testing.assert_allclose(M[np.ix_(dof_mj, dof_mj)], Mp[np.ix_(dof_pin, dof_pin)], atol=1e-9)


# ---------------------------------------------------------------------------------------------------
# size, mass, proportions


def test_humanoid_size_and_mass():
    m, d = home(HUMANOID, "free")
    mass = m.body_mass.sum()
    assert 50.0 <= mass <= 60.0, mass
    robot = [g for g in range(m.ngeom) if m.geom_bodyid[g] != 0]
    top = max(d.geom_xpos[g, 2] + m.geom_rbound[g] for g in robot)  # the head is a sphere: exact
    sole = min(d.site_xpos[mujoco.mj_name2id(m, SITE, s), 2] for s in ("left_foot_site", "right_foot_site"))
    assert abs(sole) < 1e-3, "home keyframe stands on the floor"
    assert 1.55 <= top - sole <= 1.75, top - sole

    def span(a: str, b: str) -> float:
        ja, jb = mujoco.mj_name2id(m, JOINT, a), mujoco.mj_name2id(m, JOINT, b)
        return float(np.linalg.norm(d.xanchor[ja] - d.xanchor[jb]))

    for side in ("left", "right"):
        assert span(f"{side}_hip_pitch", f"{side}_knee_pitch") == pytest.approx(0.40, abs=0.03)
        assert span(f"{side}_knee_pitch", f"{side}_ankle_pitch") == pytest.approx(0.40, abs=0.03)
        assert span(f"{side}_shoulder_roll", f"{side}_elbow_pitch") == pytest.approx(0.28, abs=0.02)
        assert span(f"{side}_elbow_pitch", f"{side}_wrist_roll") == pytest.approx(0.25, abs=0.02)
        hand = [b for b in range(m.nbody) if mujoco.mj_id2name(m, BODY, b).startswith(f"{side}_")
                and _is_in_subtree(m, b, mujoco.mj_name2id(m, BODY, f"{side}_hand"))]
        assert m.body_mass[hand].sum() == pytest.approx(0.5, abs=0.1)


def _is_in_subtree(m, body: int, root: int) -> bool:
    while body != 0:
        if body == root:
            return True
        body = m.body_parentid[body]
    return False


# ---------------------------------------------------------------------------------------------------
# PD at the default pose


def _hold_default(spec_path: Path, variant: str, seconds: float = 2.0):
    spec = load_spec(spec_path)
    m, d = home(spec_path, variant)
    d.ctrl[:] = spec.default_positions()
    pelvis = mujoco.mj_name2id(m, BODY, "pelvis")
    heights = []
    for _ in range(round(seconds / m.opt.timestep)):
        mujoco.mj_step(m, d)
        if pelvis >= 0:
            heights.append(d.xpos[pelvis, 2])
    error = d.qpos[qpos_adr(m, spec.joint_names)] - spec.default_positions()
    return m, d, error, np.array(heights)


@pytest.mark.parametrize("spec_path,variant", [(HUMANOID, "shelf"), (TINY_ARM, "fixed")], ids=["humanoid-shelf", "tiny_arm"])
def test_fixed_robot_holds_default_pose(spec_path, variant):
    spec = load_spec(spec_path)
    _, d, error, _ = _hold_default(spec_path, variant)
    worst = int(np.abs(error).argmax())
    assert np.abs(error).max() < 0.05, f"{spec.joint_names[worst]} off by {error[worst]:.3f} rad after 2 s"
    assert np.abs(d.qvel).max() < 0.01, "settled, not drifting"


def test_free_robot_stands_on_pd_alone():
    m, d, error, heights = _hold_default(HUMANOID, "free")
    assert np.abs(heights - heights[0]).max() < 0.05, (heights.min(), heights[0])
    pelvis = mujoco.mj_name2id(m, BODY, "pelvis")
    assert d.xmat[pelvis].reshape(3, 3)[2, 2] > 0.98, "upright"
    assert np.linalg.norm(d.xpos[pelvis, :2]) < 0.05, "did not walk away"
    assert np.abs(d.qvel).max() < 0.05, "at rest"


# ---------------------------------------------------------------------------------------------------
# sign conventions (kinematics only)


def _moves(m, d, joint: str, delta: float, point) -> np.ndarray:
    """World displacement of point(d) when `joint` goes from its home value by +delta."""
    mujoco.mj_resetDataKeyframe(m, d, 0)
    kinematics(m, d)
    before = np.array(point(d))
    d.qpos[m.jnt_qposadr[mujoco.mj_name2id(m, JOINT, joint)]] += delta
    kinematics(m, d)
    return np.array(point(d)) - before


def test_joint_sign_conventions():
    m = mj(HUMANOID, "shelf")
    d = mujoco.MjData(m)
    site = lambda name: (lambda dd: dd.site_xpos[mujoco.mj_name2id(m, SITE, name)].copy())  # noqa: E731
    geom = lambda name: (lambda dd: dd.geom_xpos[mujoco.mj_name2id(m, GEOM, name)].copy())  # noqa: E731
    cam = mujoco.mj_name2id(m, CAM, "head_camera")
    forward = lambda dd: -dd.cam_xmat[cam].reshape(3, 3)[:, 2]  # noqa: E731  (cameras look along -z)

    # The head camera looks along the head's +x, i.e. forward; +pitch looks down, +yaw turns left.
    mujoco.mj_resetDataKeyframe(m, d, 0)
    set_joints(m, d, {"head_pitch": 0.0})
    np.testing.assert_allclose(forward(d), [1, 0, 0], atol=1e-9)
    assert _moves(m, d, "head_pitch", 0.3, forward)[2] < -0.1
    assert _moves(m, d, "head_yaw", 0.3, forward)[1] > 0.2
    # Legs: +knee folds the shank back (the foot goes back and up); -hip pitch swings the leg forward.
    for side in ("left", "right"):
        foot = site(f"{side}_foot_site")
        move = _moves(m, d, f"{side}_knee_pitch", 0.3, foot)
        assert move[0] < -0.05 and move[2] > 0.0
        assert _moves(m, d, f"{side}_hip_pitch", -0.3, foot)[0] > 0.1
        hand = site(f"{side}_hand_ee")
        assert _moves(m, d, f"{side}_shoulder_pitch", -0.5, hand)[0] > 0.05  # arm forward
        assert _moves(m, d, f"{side}_elbow_pitch", -0.5, hand)[2] > 0.05  # forearm up
    assert _moves(m, d, "left_hip_roll", 0.3, site("left_foot_site"))[1] > 0.1  # abduction
    assert _moves(m, d, "right_hip_roll", -0.3, site("right_foot_site"))[1] < -0.1
    assert _moves(m, d, "left_shoulder_roll", 0.5, site("left_hand_ee"))[1] > 0.1
    assert _moves(m, d, "right_shoulder_roll", -0.5, site("right_hand_ee"))[1] < -0.1
    assert _moves(m, d, "waist_pitch", 0.3, site("head_camera_site"))[0] > 0.1  # leans forward
    assert _moves(m, d, "waist_yaw", 0.3, site("left_hand_ee"))[0] < 0.0  # turns left
    # Hands: a positive finger value moves the fingertip out in front of the palm (towards the
    # grasp); the thumb opposes with negative yaw and flexes towards the fingertips with +pitch.
    for side in ("left", "right"):
        mujoco.mj_resetDataKeyframe(m, d, 0)
        kinematics(m, d)
        ee = mujoco.mj_name2id(m, SITE, f"{side}_hand_ee")
        palm_normal = d.site_xmat[ee].reshape(3, 3)[:, 2]
        for finger in ("index", "middle", "ring", "pinky"):
            assert _moves(m, d, f"{side}_{finger}", 0.8, geom(f"{side}_{finger}_tip")) @ palm_normal > 0.02
        assert _moves(m, d, f"{side}_thumb_yaw", -1.5, geom(f"{side}_thumb_tip")) @ palm_normal > 0.02
        mujoco.mj_resetDataKeyframe(m, d, 0)
        set_joints(m, d, {f"{side}_thumb_yaw": -1.8, f"{side}_index": 0.9})
        gap = lambda dd: [np.linalg.norm(geom(f"{side}_thumb_tip")(dd) - geom(f"{side}_index_tip")(dd))]  # noqa: E731,B023
        before = gap(d)[0]
        d.qpos[m.jnt_qposadr[mujoco.mj_name2id(m, JOINT, f"{side}_thumb_pitch")]] = 0.6
        kinematics(m, d)
        assert gap(d)[0] < before - 0.01


def test_hands_are_mirror_images():
    """Same hand values on both sides at the (symmetric) default pose: every right-hand geom is the
    left one reflected in the sagittal plane, so a hand command means the same thing on either side."""
    m, d = home(HUMANOID, "shelf")
    values = {"index": 0.7, "middle": 1.1, "ring": 0.4, "pinky": 1.5, "thumb_yaw": -1.2, "thumb_pitch": 0.5}
    set_joints(m, d, {f"{s}_{k}": v for s in ("left", "right") for k, v in values.items()})
    for body in ("hand", "index_link", "middle_link", "ring_link", "pinky_link", "thumb_link"):
        left = d.xpos[mujoco.mj_name2id(m, BODY, f"left_{body}")]
        right = d.xpos[mujoco.mj_name2id(m, BODY, f"right_{body}")]
        np.testing.assert_allclose(right, left * [1, -1, 1], atol=1e-9, err_msg=body)
    for g in ("index_tip", "thumb_tip", "palm"):
        left = d.geom_xpos[mujoco.mj_name2id(m, GEOM, f"left_{g}")]
        right = d.geom_xpos[mujoco.mj_name2id(m, GEOM, f"right_{g}")]
        np.testing.assert_allclose(right, left * [1, -1, 1], atol=1e-9, err_msg=g)


# ---------------------------------------------------------------------------------------------------
# grasping: the left hand pinches a plate's rim and an eraser, and holds them against gravity


@pytest.mark.parametrize(
    "shape,size,mass,gap,depth",
    [
        ("cylinder", [0.12, 0.005, 0.0], 0.3, 0.0105, 0.11),  # plate: 24 cm across, 1 cm thick, by its rim
        ("box", [0.075, 0.03, 0.02], 0.1, 0.041, 0.04),  # eraser 15 x 6 x 4 cm, across its 4 cm
    ],
    ids=["plate", "eraser"],
)
def test_left_hand_holds_object(shape, size, mass, gap, depth):
    spec = load_spec(HUMANOID)
    path = variant_path(HUMANOID, spec, "shelf")
    m, d = home(HUMANOID, "shelf")
    # A pinch found by a grid search over (index = middle, thumb yaw, thumb pitch): thumb and the two
    # fingertips about `gap` apart. The object goes between them, its thickness along the pinch.
    pinch = {"left_index": 0.9 if gap < 0.02 else 0.4, "left_thumb_yaw": -1.818, "left_thumb_pitch": 0.4}
    pinch["left_middle"] = pinch["left_index"]
    set_joints(m, d, pinch)
    fromto = np.zeros(6)
    distance = mujoco.mj_geomDistance(m, d, mujoco.mj_name2id(m, GEOM, "left_index_tip"),
                                      mujoco.mj_name2id(m, GEOM, "left_thumb_tip"), 0.2, fromto)
    assert distance == pytest.approx(gap, abs=0.002)
    p_index, p_thumb = fromto[:3], fromto[3:]
    normal = (p_thumb - p_index) / np.linalg.norm(p_thumb - p_index)
    middle = (p_index + p_thumb) / 2
    out = middle - d.xpos[mujoco.mj_name2id(m, BODY, "left_hand")]
    out -= normal * (out @ normal)
    out /= np.linalg.norm(out)
    center = middle + out * depth  # the object reaches `depth` out of the hand from the pinch
    rot = np.stack([out, np.cross(normal, out), normal], axis=1)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, rot.flatten())

    scene = mujoco.MjSpec.from_file(str(path))
    body = scene.worldbody.add_body(name="object", pos=center, quat=quat)
    body.add_freejoint()
    geom_type = {"cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER, "box": mujoco.mjtGeom.mjGEOM_BOX}[shape]
    body.add_geom(type=geom_type, size=size, mass=mass, friction=[1.0, 0.02, 0.002], condim=4)
    m2 = scene.compile()
    d2 = mujoco.MjData(m2)
    mujoco.mj_resetDataKeyframe(m2, d2, 0)
    d2.qpos[: m.nq] = d.qpos
    obj = m2.jnt_qposadr[mujoco.mj_name2id(m2, JOINT, "object")]
    ctrl = spec.default_positions()
    names = list(spec.joint_names)
    for joint, value in pinch.items():  # squeeze: aim 0.4 rad past the contact
        ctrl[names.index(joint)] = value + (0.4 if joint != "left_thumb_yaw" else 0.0)
    d2.ctrl[:] = np.clip(ctrl, *spec.limits())
    gravity = m2.opt.gravity.copy()
    m2.opt.gravity[:] = 0  # close the hand first, then let go of the object
    for step in range(1000):
        if step == 150:
            m2.opt.gravity[:] = gravity
        mujoco.mj_step(m2, d2)
    # Held: it may swing about the pinch until it hangs, but it does not fall (~1 m to the floor).
    drop = center[2] - d2.qpos[obj + 2]
    assert drop < 0.12, f"{shape} dropped {drop:.2f} m"
    dof = m2.jnt_dofadr[mujoco.mj_name2id(m2, JOINT, "object")]
    assert np.abs(d2.qvel[dof : dof + 3]).max() < 0.05, "not sliding out (a hanging plate may still swing)"


# ---------------------------------------------------------------------------------------------------
# rendering (EGL, in a subprocess: MUJOCO_GL must be set before mujoco is imported)

_RENDER = textwrap.dedent(
    """
    import json, sys
    import mujoco, numpy as np
    out = {}
    for path, cameras in json.loads(sys.argv[1]):
        m = mujoco.MjModel.from_xml_path(path)
        d = mujoco.MjData(m)
        mujoco.mj_resetDataKeyframe(m, d, 0)
        mujoco.mj_forward(m, d)
        try:
            r = mujoco.Renderer(m, 64, 64)
        except Exception as e:  # no EGL display / driver
            print("NO_EGL", repr(e))
            sys.exit(3)
        for cam in cameras:
            r.update_scene(d, camera=cam)
            img = r.render()
            out[path + ":" + cam] = [list(img.shape), float(img.reshape(-1, 3).std(axis=0).max()),
                                     int(len(np.unique(img.reshape(-1, 3), axis=0)))]
        r.close()
    print("RESULT", json.dumps(out))
    """
)


def test_cameras_render():
    jobs = []
    for spec_path, variant in ALL_VARIANTS:
        spec = load_spec(spec_path)
        cameras = sorted({c.camera for c in spec.cameras})
        jobs.append([str(variant_path(spec_path, spec, variant)), cameras])
    env = dict(os.environ, MUJOCO_GL="egl", PYOPENGL_PLATFORM="egl")
    proc = subprocess.run([sys.executable, "-c", _RENDER, json.dumps(jobs)], env=env, capture_output=True,
                          text=True, timeout=120)
    if proc.returncode == 3 or (proc.returncode != 0 and "EGL" in proc.stderr):
        pytest.skip(f"EGL offscreen rendering unavailable here: {(proc.stdout + proc.stderr).strip()[-300:]}")
    assert proc.returncode == 0, proc.stderr[-2000:]
    results = json.loads(proc.stdout.split("RESULT", 1)[1])
    assert len(results) == sum(len(c) for _, c in jobs)
    for key, (shape, spread, colours) in results.items():
        assert shape == [64, 64, 3], key
        assert spread > 5.0 and colours > 8, f"{key}: a frame of one colour"
