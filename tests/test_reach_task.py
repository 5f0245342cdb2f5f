"""The reach task (sim_service/tasks/reach.py) and its scripted operator (teleop_service/scripted/reach.py):
the scene compiles, reset is seeded, the target is in the head camera's image at the start of every
episode, the touch fires on a real contact and not on a near miss, a hand that ignores where the target
is seldom touches it, and the scripted operator touches it, through the controller, in seconds.

Cheap (2 shared cores): one scene build per test (~10 ms), 128x128 segmentation renders (~2 ms), and a
dozen scripted episodes of about 2 s simulated (0.2 s of wall time each).
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from episodes.inprocess import stack
from robots import default_spec
from sim_service.tasks import TASKS
from sim_service.tasks import reach as rc
from sim_service.tasks import scene_utils as su
from teleop_service.scripted.harness import default_episode_s, run_episode
from tests.test_sim_tasks import build, new_episode

SPEC = default_spec()
SEEDS = range(50)


def place_target(task, model, data, xy, z: float = rc.TARGET_Z) -> None:
    data.mocap_pos[task.target_mocap] = [*xy, z]
    mujoco.mj_forward(model, data)


def test_registered_with_a_short_episode():
    assert TASKS["reach"] is rc.ReachTask
    assert rc.ReachTask.variant == "shelf" and rc.ReachTask.stages == ("touch",)
    assert default_episode_s("reach") == 8.0
    # The other tasks keep their lengths.
    assert default_episode_s("dishwasher") == 60.0
    assert default_episode_s("wiping", kinematic_base=True) == 90.0 and default_episode_s("wiping") == 150.0


def test_scene_compiles_and_rests():
    """At the default pose, held for 0.5 s, the robot touches nothing on the table and the target stays
    where it was put; it meets the hands only."""
    task, model, data = build("reach")
    assert model.neq == 0 and model.camera("third_person").id >= 0
    assert model.body_mocapid[task.target_body] >= 0
    (geom,) = task.target_geoms
    assert (model.geom_contype[geom], model.geom_conaffinity[geom]) == (0, 4)
    new_episode(task, model, data, seed=3)
    start = data.xpos[task.target_body].copy()
    events = []
    for step in range(250):
        mujoco.mj_step(model, data)
        if step % 5 == 4:
            events += task.update(model, data)
    assert events == []
    np.testing.assert_array_equal(data.xpos[task.target_body], start)
    table = model.geom("table_top").id
    assert not any(table in pair or geom in pair for pair in data.contact.geom[:data.ncon].tolist())


def test_reset_is_seeded():
    task, model, data = build("reach")
    a = new_episode(task, model, data, seed=7)
    assert new_episode(task, model, data, seed=7) == a
    np.testing.assert_allclose(data.xpos[task.target_body], [a["target_x"], a["target_y"], rc.TARGET_Z])
    draws = [new_episode(task, model, data, s) for s in SEEDS]
    assert len({(d["target_x"], d["target_y"]) for d in draws}) == len(SEEDS)
    xs, ys = np.array([d["target_x"] for d in draws]), np.array([d["target_y"] for d in draws])
    assert (rc.TARGET_X[0] <= xs).all() and (xs <= rc.TARGET_X[1]).all()
    assert (rc.TARGET_Y[0] <= ys).all() and (ys <= rc.TARGET_Y[1]).all()
    assert np.ptp(xs) > 0.07 and np.ptp(ys) > 0.18  # spread over the range
    # Published as ground truth, where it is.
    sim = stack("reach").sim
    info = sim.reset(11)
    position, _ = sim.scene_poses()["target"]
    np.testing.assert_allclose(position, [info["target_x"], info["target_y"], rc.TARGET_Z])


def test_target_is_in_the_head_view_at_the_start():
    """Whole (centre and rim) and unhidden: as many of its pixels in the head image as with the right
    arm raised out of the way, for 50 seeds and the corners of the range."""
    task, model, data = build("reach")
    renderer = mujoco.Renderer(model, 128, 128)
    renderer.enable_segmentation_rendering()
    (geom,) = task.target_geoms
    shoulder = model.jnt_qposadr[model.joint("right_shoulder_pitch").id]

    def pixels(arm_raised: bool) -> int:
        if arm_raised:
            data.qpos[shoulder] = -2.5
            mujoco.mj_forward(model, data)
        renderer.update_scene(data, camera="head_camera")
        return int((renderer.render()[..., 0] == geom).sum())

    def check(where) -> None:
        assert task.target_in_head_view(model, data), where
        seen = pixels(arm_raised=False)
        assert seen >= 40 and seen == pixels(arm_raised=True), (where, seen)

    for seed in SEEDS:
        new_episode(task, model, data, seed)
        assert data.qpos[model.jnt_qposadr[model.joint("head_pitch").id]] == pytest.approx(0.7)  # the default
        check(seed)
    for corner in [(x, y) for x in rc.TARGET_X for y in rc.TARGET_Y]:
        su.apply_default_pose(model, data, SPEC)
        place_target(task, model, data, corner)
        check(corner)
    renderer.close()


def right_hand_lowest(model, data) -> tuple[int, np.ndarray]:
    """The right hand's lowest fingertip geom and its lowest surface point, at the current pose."""
    tips = [model.geom(f"right_{f}_tip").id for f in ("index", "middle", "ring", "pinky")]
    lowest = []
    for g in tips:
        half = data.geom_xmat[g].reshape(3, 3)[:, 2] * model.geom_size[g][1]
        end = min(data.geom_xpos[g] + half, data.geom_xpos[g] - half, key=lambda p: p[2])
        lowest.append((end[2] - model.geom_size[g][0], g, end))
    _, geom, end = min(lowest, key=lambda t: t[0])
    return geom, end - [0.0, 0.0, model.geom_size[geom][0]]


def test_touch_fires_on_contact_and_not_on_a_near_miss():
    task, model, data = build("reach")
    new_episode(task, model, data, seed=0)
    assert task.update(model, data) == []
    # The target raised under the resting right hand's lowest fingertip: 3 mm below it, nothing; 1 mm
    # into it, a touch.
    geom, point = right_hand_lowest(model, data)
    place_target(task, model, data, point[:2], point[2] - rc.TARGET_HALF_HEIGHT - 0.003)
    assert task.update(model, data) == []
    place_target(task, model, data, point[:2], point[2] - rc.TARGET_HALF_HEIGHT + 0.001)
    events = task.update(model, data)
    assert [e.kind for e in events] == ["stage", "success"] and events[0].stage == "touch"
    assert events[0].detail["geom"] == model.geom(geom).name
    assert task.update(model, data) == []  # once
    # The left hand in contact is not the task's touch.
    new_episode(task, model, data, seed=0)
    left_tip = model.geom("left_pinky_tip").id
    p = data.geom_xpos[left_tip]
    place_target(task, model, data, p[:2], p[2] - rc.TARGET_HALF_HEIGHT)
    assert left_tip in su.touched_by(data, task.target_geoms)
    assert task.update(model, data) == []


def test_a_blind_reach_to_the_middle_seldom_touches():
    """The scripted hand sent to the middle of the range whatever the target (what a policy that
    ignores the camera learns) ends where it touches a target placed anywhere in the range in under a
    quarter of the cases (15-22 % over strategies)."""
    sim = stack("reach").sim
    middle = np.array([np.mean(rc.TARGET_X), np.mean(rc.TARGET_Y)])

    def away(seed: int) -> np.ndarray:
        info = sim.reset(seed)
        return middle - [info["target_x"], info["target_y"]]

    seed = next(s for s in range(20) if np.linalg.norm(away(s)) > 0.08)  # the episode's own target out of the way
    aim = away(seed)
    result = run_episode("reach", seed, strategy={"aim_dx": aim[0], "aim_dy": aim[1]}, max_seconds=4.0)
    assert not result.success and result.last_phase == "done"
    model, data, task = sim.model, sim.data, sim.task
    qpos = data.qpos.copy()
    rng = np.random.default_rng(0)
    touched = 0
    n = 400
    for _ in range(n):
        data.qpos[:] = qpos
        place_target(task, model, data, [rng.uniform(*rc.TARGET_X), rng.uniform(*rc.TARGET_Y)])
        touched += su.touching(data, task.right_hand, task.target_geoms)
    assert 0.1 < touched / n < 0.25, touched / n


def test_the_scripted_operator_touches_the_target():
    limit = default_episode_s("reach")
    head = SPEC.joint_names.index("head_pitch")
    results, starts = [], set()
    for seed in range(10):
        trace: list = []
        result = run_episode("reach", seed, max_seconds=limit, trace=trace)
        results.append(result)
        starts.add((result.episode["target_x"], result.episode["target_y"]))
        # The head stays where it started: the target stays in the image the policy will see.
        assert all(abs(obs.joint_positions[head] - 0.7) < 0.02 for _, _, obs in trace)
    assert len(starts) == 10
    succeeded = [r for r in results if r.success]
    assert len(succeeded) >= 9, [(r.episode, r.last_phase) for r in results if not r.success]
    for r in succeeded:
        assert r.stages["touch"] < 5.0 and r.stages["success"] == r.stages["touch"]
    assert len({r.strategy["speed"] for r in results}) == 10  # drawn per episode
    assert run_episode("reach", 3).strategy == results[3].strategy  # seeded
