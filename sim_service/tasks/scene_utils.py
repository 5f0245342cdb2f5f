"""Helpers the tasks share: building props into an MjSpec, the robot's default pose by joint name,
which geoms belong to which hand, contact queries and camera-frustum checks.

Everything here reads physics state (qpos, xpos, data.contact); nothing moves the robot except
``apply_default_pose`` and ``set_free_pose``, which tasks call only from ``reset``.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from schemas.robot_spec import RobotSpec

OBJ = mujoco.mjtObj

# Collision bits. The robot's MJCF uses: links contype 2 / conaffinity 1, hands 4 / 5, feet 8 / 9, the
# floor 1 / 1 (see robots/humanoid/src/common.xml). Two geoms touch when (contype_a & conaffinity_b) or
# (contype_b & conaffinity_a) is non-zero.
#   Props that can be touched (tables, rack, board; world-static): 1 / 1, like the floor. They meet
#   every robot geom and every object, but never each other or the floor: MuJoCo skips pairs of
#   geoms that are both fixed to the world.
#   Free objects (plate, eraser): 1 / 1 as well: they rest on props and the floor and meet the hands.
#   Decoration (legs, cabinet panels, ink): 0 / 0, drawn and never collided, so they cost nothing.
SOLID = {"contype": 1, "conaffinity": 1}
VISUAL = {"contype": 0, "conaffinity": 0}
# Props get priority 1 so that *their* friction (not MuJoCo's default, the larger of the two geoms')
# applies to whatever touches them: a plate slides on a table at the table's 0.35, while hand-on-plate
# still combines to the hand's 1.0. Objects keep priority 0.
PROP_PRIORITY = 1

BOX = mujoco.mjtGeom.mjGEOM_BOX
CYLINDER = mujoco.mjtGeom.mjGEOM_CYLINDER


# ---------------------------------------------------------------------------------------------------
# building the scene (MjSpec, before compile)


def add_box(body: mujoco.MjsBody, name: str | None, pos, half_size, rgba, solid: bool = True,
            friction: float = 0.5, quat=None) -> mujoco.MjsGeom:
    """A box geom on ``body``: solid (collides like a prop) or decoration (never collides)."""
    kwargs = dict(type=BOX, pos=list(pos), size=list(half_size), rgba=list(rgba))
    if name:
        kwargs["name"] = name
    if quat is not None:
        kwargs["quat"] = list(quat)
    geom = body.add_geom(**kwargs)
    bits = SOLID if solid else VISUAL
    geom.contype, geom.conaffinity = bits["contype"], bits["conaffinity"]
    if solid:
        geom.friction = [friction, 0.005, 0.0001]
        geom.priority = PROP_PRIORITY
    else:
        geom.group = 1  # decoration: its own visual group, so a viewer can hide it
    return geom


def look_at_quat(pos, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """Orientation (w, x, y, z) of a MuJoCo camera at ``pos`` looking at ``target``: MuJoCo cameras
    look along their -z with +y up."""
    forward = np.asarray(target, float) - np.asarray(pos, float)
    forward /= np.linalg.norm(forward)
    x_axis = np.cross(forward, up)
    x_axis /= np.linalg.norm(x_axis)
    y_axis = np.cross(-forward, x_axis)
    return mujoco_quat(np.stack([x_axis, y_axis, -forward], axis=1))


def mujoco_quat(matrix: np.ndarray) -> np.ndarray:
    """(w, x, y, z) of a rotation matrix by MuJoCo's own conversion, the one the simulator publishes and
    builds scenes with. geometry.rotations.matrix_to_quat differs from it in the last bits (and in sign):
    switching would change every pose the simulator has ever recorded."""
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(matrix, dtype=np.float64).reshape(-1))
    return quat


def add_third_person_camera(scene: mujoco.MjSpec, pos, target, fovy: float = 55.0) -> None:
    scene.worldbody.add_camera(name="third_person", pos=list(pos), quat=list(look_at_quat(pos, target)), fovy=fovy)


# ---------------------------------------------------------------------------------------------------
# the robot's default pose


def robot_free_joint(model: mujoco.MjModel, spec: RobotSpec) -> int | None:
    """The free joint of the robot's root body (the free-standing variant), else None. Found from the
    spec's first joint up the body tree, so objects' free joints are never mistaken for it."""
    body = model.jnt_bodyid[model.joint(spec.joints[0].name).id]
    while model.body_parentid[body] != 0:
        body = model.body_parentid[body]
    for j in range(model.body_jntadr[body], model.body_jntadr[body] + model.body_jntnum[body]):
        if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
            return j
    return None


def apply_default_pose(model: mujoco.MjModel, data: mujoco.MjData, spec: RobotSpec, key: str = "home") -> None:
    """Reset ``data`` and put the robot at its default pose, by joint name.

    The task's objects go to where the scene placed them (their qpos0) at rest. Each spec joint's qpos
    and its actuator's target (ctrl) get the spec's default; a free-standing robot's base takes the
    pose the ``key`` keyframe gives it (the spec has no base pose), or stays at its MJCF pose when
    there is no such keyframe. Unlike ``mj_resetDataKeyframe`` this does not depend on the keyframe's
    qpos having the right length or on objects coming after the robot in the body tree.
    """
    mujoco.mj_resetData(model, data)
    base = robot_free_joint(model, spec)
    key_id = mujoco.mj_name2id(model, OBJ.mjOBJ_KEY, key)
    if base is not None and key_id >= 0:
        adr = model.jnt_qposadr[base]
        data.qpos[adr:adr + 7] = model.key_qpos[key_id][adr:adr + 7]
    for joint in spec.joints:
        data.qpos[model.jnt_qposadr[model.joint(joint.name).id]] = joint.default
        data.ctrl[model.actuator(joint.name).id] = joint.default
    mujoco.mj_forward(model, data)


def set_free_pose(model: mujoco.MjModel, data: mujoco.MjData, joint: int, pos, quat=(1.0, 0.0, 0.0, 0.0)) -> None:
    """Place a free joint's body at rest at ``pos`` / ``quat`` (w, x, y, z). For reset only."""
    qadr, vadr = model.jnt_qposadr[joint], model.jnt_dofadr[joint]
    data.qpos[qadr:qadr + 3] = pos
    data.qpos[qadr + 3:qadr + 7] = np.asarray(quat) / np.linalg.norm(quat)
    data.qvel[vadr:vadr + 6] = 0.0


# ---------------------------------------------------------------------------------------------------
# which geoms are whose


def subtree_geoms(model: mujoco.MjModel, root_body: int) -> frozenset[int]:
    """Geoms of ``root_body`` and of every body below it (by the parent chain)."""
    out = []
    for geom in range(model.ngeom):
        body = model.geom_bodyid[geom]
        while body != 0 and body != root_body:
            body = model.body_parentid[body]
        if body == root_body:
            out.append(geom)
    return frozenset(out)


def hand_geoms(model: mujoco.MjModel, spec: RobotSpec) -> dict[str, frozenset[int]]:
    """Geoms of each hand, by end-effector name (e.g. "left_hand"): everything in the subtree of the
    body that carries the end-effector site (palm, fingers, thumb). Read from the spec's end-effector
    sites, so it does not depend on how the MJCF names its geoms."""
    return {ee.name: subtree_geoms(model, model.site_bodyid[model.site(ee.site).id]) for ee in spec.end_effectors}


def static_geoms(model: mujoco.MjModel) -> frozenset[int]:
    """Geoms fixed to the world (floor, props, the shelf): whatever touches one of these is supported."""
    return frozenset(int(g) for g in np.flatnonzero(model.body_weldid[model.geom_bodyid] == 0))


# ---------------------------------------------------------------------------------------------------
# contacts


def contacts_of(data: mujoco.MjData, geoms: frozenset[int] | set[int]) -> list[tuple[int, int, int]]:
    """(contact index, own geom, other geom) for every active contact that involves one of ``geoms``."""
    out = []
    if data.ncon == 0:
        return out
    pairs = data.contact.geom
    exclude = data.contact.exclude
    for i in range(data.ncon):
        if exclude[i] != 0:  # in the margin or excluded: not touching
            continue
        g1, g2 = int(pairs[i, 0]), int(pairs[i, 1])
        if g1 in geoms:
            out.append((i, g1, g2))
        elif g2 in geoms:
            out.append((i, g2, g1))
    return out


def touching(data: mujoco.MjData, geoms_a, geoms_b) -> bool:
    """Whether any geom of ``geoms_a`` is in contact with any geom of ``geoms_b``."""
    return any(other in geoms_b for _, _, other in contacts_of(data, geoms_a))


def touched_by(data: mujoco.MjData, geoms) -> set[int]:
    """Every geom in contact with one of ``geoms``."""
    return {other for _, _, other in contacts_of(data, geoms)}


def normal_force(model: mujoco.MjModel, data: mujoco.MjData, contact: int) -> float:
    wrench = np.zeros(6)
    mujoco.mj_contactForce(model, data, contact, wrench)
    return float(wrench[0])  # the contact frame's x is the normal


@dataclass(frozen=True)
class Holding:
    """Which hands touch an object and whether anything fixed to the world supports it."""

    hands: frozenset[str]
    supported: bool  # touching a static geom (table, rack, floor, ...)
    touching: frozenset[int]

    def held_by_only(self, hand: str) -> bool:
        """Held in the air by ``hand`` alone: it touches that hand, no other hand, nothing static."""
        return self.hands == {hand} and not self.supported


def holding(data: mujoco.MjData, object_geoms, hands: dict[str, frozenset[int]], static: frozenset[int]) -> Holding:
    other = touched_by(data, object_geoms)
    return Holding(hands=frozenset(h for h, g in hands.items() if other & g), supported=bool(other & static),
                   touching=frozenset(other))


# ---------------------------------------------------------------------------------------------------
# geometry


def cylinder_lowest_z(xpos: np.ndarray, xmat: np.ndarray, radius: float, half_height: float) -> float:
    """World height of a cylinder's lowest point: its rim dips by radius·sin(tilt), its face by h·cos."""
    axis_z = abs(float(xmat.reshape(3, 3)[2, 2]))
    return float(xpos[2] - radius * np.sqrt(max(0.0, 1.0 - axis_z**2)) - half_height * axis_z)


def box_lowest_z(xpos: np.ndarray, xmat: np.ndarray, half_size) -> float:
    """World height of a box's lowest corner."""
    return float(xpos[2] - np.abs(xmat.reshape(3, 3)[2, :]) @ np.asarray(half_size))


def project_to_camera(model: mujoco.MjModel, data: mujoco.MjData, camera: int, point) -> tuple[float, float, float]:
    """Where ``point`` lands in ``camera``'s image, as (u, v, depth): u right and v up, each in units of
    tan(fovy/2), so the image spans |v| <= 1 and |u| <= aspect; depth along the optical axis (> 0 in
    front). Uses data.cam_xpos / cam_xmat: call after mj_forward (or mj_kinematics + mj_camlight)."""
    local = data.cam_xmat[camera].reshape(3, 3).T @ (np.asarray(point, float) - data.cam_xpos[camera])
    depth = -local[2]  # MuJoCo cameras look along -z
    if depth <= 1e-9:
        return float("nan"), float("nan"), float(depth)
    half = np.tan(np.deg2rad(model.cam_fovy[camera]) / 2)
    return float(local[0] / depth / half), float(local[1] / depth / half), float(depth)


def in_camera_view(model: mujoco.MjModel, data: mujoco.MjData, camera: int, point, aspect: float = 1.0,
                   margin: float = 0.0) -> bool:
    """Whether ``point`` is in front of ``camera`` and inside its image (width / height = ``aspect``),
    ``margin`` (a fraction of the half-height) inside the border. Occlusion is not checked."""
    u, v, depth = project_to_camera(model, data, camera, point)
    return depth > model.vis.map.znear * model.stat.extent and abs(v) <= 1 - margin and abs(u) <= aspect - margin


def camera_aspect(spec: RobotSpec, camera_name: str) -> float:
    """Width / height of the spec's images from an MJCF camera (1 when the spec does not list it)."""
    for cam in spec.cameras:
        if cam.camera == camera_name:
            return cam.width / cam.height
    return 1.0


# ---------------------------------------------------------------------------------------------------
# 2-D patch tests (ink clearing)


def convex_hull_2d(points: np.ndarray) -> np.ndarray:
    """Convex hull of 2-D points, counter-clockwise (Andrew's monotone chain); fewer than 3 distinct
    points come back as they are (a point or a segment)."""
    pts = np.unique(np.round(np.asarray(points, float), 9), axis=0)
    if len(pts) < 3:
        return pts

    def cross(o, a, b) -> float:
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    upper: list = []
    for p in pts[::-1]:
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1])


def distance_to_polygon(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Distance of each 2-D point to a convex polygon (ccw; 0 inside), a segment or a single point."""
    points = np.atleast_2d(points)
    n = len(polygon)
    if n == 1:
        return np.linalg.norm(points - polygon[0], axis=1)
    edges = [(polygon[i], polygon[(i + 1) % n]) for i in range(n if n > 2 else 1)]
    best = np.full(len(points), np.inf)
    for a, b in edges:
        ab = b - a
        t = np.clip(((points - a) @ ab) / max(ab @ ab, 1e-18), 0.0, 1.0)
        best = np.minimum(best, np.linalg.norm(points - (a + t[:, None] * ab), axis=1))
    if n >= 3:
        inside = np.ones(len(points), bool)
        for a, b in edges:
            inside &= (b[0] - a[0]) * (points[:, 1] - a[1]) - (b[1] - a[1]) * (points[:, 0] - a[0]) >= 0
        best[inside] = 0.0
    return best


def pinch_frame(model: mujoco.MjModel, data: mujoco.MjData, side: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The pinch between ``side``'s index tip and thumb tip at the current qpos, in the world: its
    midpoint, the normal from index to thumb, and the direction out of the hand in the pinch plane
    (where a held object extends)."""
    mujoco.mj_kinematics(model, data)
    fromto = np.zeros(6)
    mujoco.mj_geomDistance(model, data, model.geom(f"{side}_index_tip").id, model.geom(f"{side}_thumb_tip").id, 0.2,
                           fromto)
    normal = fromto[3:] - fromto[:3]
    normal /= np.linalg.norm(normal)
    middle = (fromto[:3] + fromto[3:]) / 2
    out = middle - data.xpos[model.body(f"{side}_hand").id]
    out -= normal * (out @ normal)
    return middle, normal, out / np.linalg.norm(out)


def pinch_in_hand_frame(model: mujoco.MjModel, data: mujoco.MjData, side: str) -> tuple[np.ndarray, np.ndarray]:
    """The pinch point and the pinch frame (out of the hand, normal × out, index-to-thumb normal) in
    ``side``'s end-effector site frame, at the current finger positions."""
    middle, normal, out = pinch_frame(model, data, side)
    site = model.site(f"{side}_hand_ee").id
    world_R_site = data.site_xmat[site].reshape(3, 3)
    return (world_R_site.T @ (middle - data.site_xpos[site]),
            world_R_site.T @ np.stack([out, np.cross(normal, out), normal], axis=1))
