"""``chorus view``: what it records in Rerun (entities, row counts, timelines) from a dataset, an MCAP
recording and a live stack, read back from the .rrd it saves; its forward kinematics against the
simulator's; and its refusals."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from collections import Counter
from pathlib import Path

import mujoco
import numpy as np
import pytest
from PIL import Image
from rerun.chunk import RrdReader

from geometry.rotations import quat_to_matrix
import sim_service  # noqa: F401  (MUJOCO_GL before MuJoCo)
from robots import DEFAULT_SPEC_PATH, default_spec, variant_path
from sim_service.simulation import Simulation
from schemas.messages import RobotState, UpperBodyTargets
from schemas.topics import Topics
from tests.conftest import ROOT, chorus, client, start_service, stop_service, wait_for, write_manifest
from view import entities
from view.screenshot import CHROMIUM
from robots.kinematics import RobotModel

SPEC = default_spec()
SHIPPED_POLICY = ROOT / "policy_service" / "policies" / "dishwasher_choice"
POLICY_CAMERAS = ("head_rgb", "left_wrist_rgb", "right_wrist_rgb")  # what the shipped policy looks through


class Recorded:
    """An .rrd file read back: rows logged on a timeline per entity, static rows apart, and the columns
    (archetype:component) each entity has."""

    def __init__(self, path: Path) -> None:
        self.rows: Counter[str] = Counter()
        self.static: Counter[str] = Counter()
        self.timelines: dict[str, set[str]] = {}
        self.columns: dict[str, set[str]] = {}
        for chunk in RrdReader(path).stream():
            entity = chunk.entity_path.lstrip("/")
            (self.static if chunk.is_static else self.rows)[entity] += chunk.num_rows
            self.timelines.setdefault(entity, set()).update(chunk.timeline_names)
            self.columns.setdefault(entity, set()).update(name for name in chunk.to_record_batch().schema.names
                                                          if ":" in name)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("view") / "data"
    made = chorus("collect", "--in-process", "--episodes", "1", "--max-episode-s", "1", "--cameras",
                  f"head_depth,{','.join(POLICY_CAMERAS)}", "--resolution", "32", "--keep-failures", "--out", str(out), timeout=240)
    assert made.returncode == 0, made.stderr
    return out


def test_an_episode_is_recorded_step_by_step_with_the_robot_cameras_scene_and_events(dataset, tmp_path):
    saved = tmp_path / "episode.rrd"
    shown = chorus("view", str(dataset), "--save", str(saved), timeout=240)
    assert shown.returncode == 0, shown.stderr
    meta = json.loads((dataset / "episode_000000" / "meta.json").read_text())
    steps = meta["num_steps"]
    assert f"episode 0: {steps} steps" in shown.stdout
    recorded = Recorded(saved)
    upper = json.loads((dataset / "dataset.json").read_text())["robot"]["upper_body_joints"]
    for name in upper:
        for entity in (entities.joint_position(name), entities.joint_target(name)):
            assert recorded.rows[entity] == steps, entity
            assert {entities.SIM_TIME, entities.STEP} <= recorded.timelines[entity]
    assert recorded.rows[entities.joint_position("left_knee_pitch")] == 0  # not in the dataset: not made up
    model = RobotModel(SPEC, variant_path(DEFAULT_SPEC_PATH, SPEC, "shelf"))
    for body in model.body_names:
        assert recorded.rows[entities.body(body)] == steps, body
    assert recorded.static[entities.body_geometry("torso", "boxes")] == 1
    assert recorded.rows[entities.camera_image("head_rgb")] == steps
    assert "Image:buffer" in recorded.columns[entities.camera_image("head_rgb")]
    depth = recorded.columns[entities.camera_image("head_depth")]
    assert {"DepthImage:buffer", "DepthImage:colormap", "DepthImage:meter"} <= depth
    assert recorded.rows[entities.camera("head_depth")] >= steps  # its pose every step, from the model
    assert recorded.rows[entities.camera_image("left_wrist_rgb")] == steps
    assert recorded.rows[entities.policy_score(0)] == 0  # no --policy, no proposals
    assert recorded.rows[entities.scene_object("plate")] == steps
    assert recorded.rows[entities.base_command("vx")] == steps
    assert recorded.rows[entities.EVENTS] == len(meta["events"]) == 2  # episode start and end


def test_a_choice_policy_run_over_the_episode_shows_its_proposals_scores_and_selected_head(dataset, tmp_path):
    saved = tmp_path / "proposals.rrd"
    shown = chorus("view", str(dataset), "--policy", str(SHIPPED_POLICY), "--policy-every", "4", "--save", str(saved),
                   timeout=240)
    assert shown.returncode == 0, shown.stderr
    steps = json.loads((dataset / "episode_000000" / "meta.json").read_text())["num_steps"]
    decisions = len(range(0, steps, 4))
    assert f"policy predictions {decisions}" in shown.stdout
    recorded = Recorded(saved)
    proposals = json.loads((SHIPPED_POLICY / "policy.json").read_text())["config"]["choice"]["num_proposals"]
    for k in range(proposals):
        assert recorded.rows[entities.policy_score(k)] == decisions
        assert recorded.rows[entities.joint_proposal("right_elbow_pitch", k)] == decisions
    assert recorded.rows[entities.policy_score(proposals)] == 0
    assert recorded.rows[entities.POLICY_SELECTED] == decisions
    assert recorded.rows[entities.POLICY_PATHS] == decisions
    assert "LineStrips3D:strips" in recorded.columns[entities.POLICY_PATHS]
    assert recorded.rows[entities.POLICY_PROPOSALS] == decisions
    assert {entities.SIM_TIME, entities.STEP} <= recorded.timelines[entities.POLICY_SELECTED]


def test_the_model_puts_bodies_and_cameras_where_the_simulator_has_them():
    sim = Simulation(SPEC, DEFAULT_SPEC_PATH, "free")
    try:
        sim.reset(0)
        lower, upper = SPEC.limits()
        arms = SPEC.upper_body_indices
        sim.set_targets(arms, lower[arms] + (upper[arms] - lower[arms]) * np.random.default_rng(1).random(len(arms)))
        for _ in range(200):
            sim.step()
        mujoco.mj_kinematics(sim.model, sim.data)  # the poses of the state after the last step
        mujoco.mj_camlight(sim.model, sim.data)
        position, orientation, *_ = sim.base_ground_truth()
        model = RobotModel(SPEC, variant_path(DEFAULT_SPEC_PATH, SPEC, "free"))
        poses = model.forward(sim.joint_state()[0], (position, orientation))
        for name, p, r in zip(poses.names, poses.positions, poses.rotations):
            body = sim.model.body(name).id
            assert np.allclose(p, sim.data.xpos[body], atol=1e-9) and np.allclose(r.ravel(), sim.data.xmat[body], atol=1e-9)
        rendered = sim.render("head_camera", 16, 16)
        cameras = model.camera_poses()
        head = cameras.names.index("head_rgb")
        assert np.allclose(cameras.positions[head], rendered.world_position, atol=1e-9)
        assert np.allclose(cameras.rotations[head], quat_to_matrix(rendered.world_orientation), atol=1e-9)
    finally:
        sim.close()


def test_a_live_stack_and_its_recording_are_recorded(tmp_path, router):
    manifest = write_manifest(tmp_path / "stack.yaml", router, [
        {"name": "sim", "kind": "sim", "params": {"task": "none", "cameras": ["head_depth"],
                                                   "camera_resolution": [32, 32]}},
        {"name": "exerciser", "kind": "joint_exerciser"},
    ])
    processes = [start_service(manifest, "sim"), start_service(manifest, "exerciser")]
    live, mcap, replayed = tmp_path / "live.rrd", tmp_path / "stack.mcap", tmp_path / "replayed.rrd"
    topics = Topics("sim0")
    try:
        with client(router) as bus:  # both services up before the view starts its 3 s
            states = bus.subscriber(topics.state, RobotState)
            targets = bus.subscriber(topics.cmd_upper, UpperBodyTargets)
            wait_for(lambda: states.latest() and targets.latest(), 60, what="the sim's state and the exerciser's targets")
        recorder = subprocess.Popen([sys.executable, "-m", "cli", "record", str(mcap), "--connect", router,
                                     "--duration", "3"], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                    text=True, env={**os.environ, "COLUMNS": "250"})
        shown = chorus("view", "--connect", router, "--duration", "3", "--save", str(live))
        recorder.communicate(timeout=60)
    finally:
        outputs = [stop_service(p) for p in processes]
    assert shown.returncode == 0, shown.stderr + "\n".join(outputs)
    recorded = Recorded(live)
    # Every message the view reports having shown is in the file (how many arrive in 3 s depends on the load).
    shown_counts = {kind: int(n) for n, kind in ((m.group(2), m.group(1)) for m in
                                                 re.finditer(r"(camera head_depth|joint positions|joint targets) (\d+)",
                                                             shown.stdout))}
    state_rows = recorded.rows[entities.joint_position("left_knee_pitch")]
    assert state_rows == shown_counts["joint positions"] > 0, shown.stdout
    assert recorded.rows[entities.joint_position("head_yaw")] == state_rows
    assert recorded.rows[entities.body("torso")] == state_rows
    assert recorded.rows[entities.joint_target("left_elbow_pitch")] == shown_counts["joint targets"] > 0
    assert recorded.rows[entities.camera_image("head_depth")] == shown_counts["camera head_depth"] > 0
    assert recorded.rows[entities.camera("head_depth")] >= shown_counts["camera head_depth"]  # each frame's pose
    # In real time the simulator stamps with the wall clock, as the exerciser does: one timeline for both.
    for entity in (entities.joint_position("head_yaw"), entities.joint_target("head_yaw")):
        assert {entities.CAPTURE_TIME, entities.LOG_TIME} <= recorded.timelines[entity]
        assert entities.SIM_TIME not in recorded.timelines[entity]
    assert recorded.rows[entities.EVENTS] == 0  # no task, no events

    again = chorus("view", str(mcap), "--save", str(replayed))
    assert again.returncode == 0, again.stderr
    from_file = Recorded(replayed)
    assert from_file.rows[entities.joint_position("left_knee_pitch")] > 0
    assert from_file.rows[entities.joint_target("left_elbow_pitch")] > 0
    assert from_file.rows[entities.camera_image("head_depth")] > 0
    assert entities.LOG_TIME in from_file.timelines[entities.joint_position("head_yaw")]  # the recorder's time


def test_bad_sources_and_options_are_refused_naming_what_is_wrong(dataset, tmp_path):
    not_a_recording = tmp_path / "notes.mcap"
    not_a_recording.write_text("notes")
    (tmp_path / "taken.rrd").write_bytes(b"")
    for args, message in (
        ([str(tmp_path / "missing")], "missing: no such file or directory"),
        ([str(tmp_path)], "not an episode dataset (no dataset.json)"),
        ([str(dataset), "--episode", "7"], "episode 7: no such episode; episodes are [0]"),
        ([str(not_a_recording)], "not an MCAP file"),
        ([str(dataset), "--save", str(tmp_path / "out.txt")], "must end in .rrd"),
        ([str(dataset), "--save", str(tmp_path / "taken.rrd")], "taken.rrd: already exists"),
        ([str(dataset), "--no-spawn"], "nothing to show"),
        ([str(dataset), "--duration", "3", "--save", str(tmp_path / "a.rrd")], "--duration is for the live stack"),
        ([str(dataset), "--policy", str(tmp_path)], "not a policy this build loads"),
        (["--policy", str(SHIPPED_POLICY)], "--policy is for an episode of a dataset; the live stack is not one"),
        ([str(dataset), "--screenshot", str(tmp_path / "shot.jpg")], "shot.jpg: the screenshot is a .png"),
        ([str(dataset), "--screenshot", str(tmp_path / "shot.png"), "--chromium", str(tmp_path / "none")],
         "not found (Debian: apt-get install chromium)"),
        ([str(tmp_path / "taken.rrd")], "a saved view; give --screenshot FILE.png"),
        ([str(tmp_path / "taken.rrd"), "--screenshot", str(tmp_path / "shot.png")], "a saved view is only screenshotted"),
    ):
        refused = chorus("view", *args, *([] if "--save" in args or "--no-spawn" in args else
                                          ["--save", str(tmp_path / "refused.rrd")]))
        assert refused.returncode == 2, (args, refused.stdout, refused.stderr)
        assert message in refused.stderr and len(refused.stderr.strip().splitlines()) == 1, (args, refused.stderr)
    assert not (tmp_path / "refused.rrd").exists() and not (tmp_path / "a.rrd").exists()
    headless = chorus("view", str(dataset), "--spawn", env={"DISPLAY": "", "WAYLAND_DISPLAY": ""})
    assert headless.returncode == 2 and "cannot open the Rerun viewer: no display" in headless.stderr


def test_a_screenshot_is_the_view_as_rerun_s_web_viewer_draws_it(dataset, tmp_path):
    if not CHROMIUM.is_file():
        pytest.skip(f"needs Debian's chromium at {CHROMIUM}: apt-get install chromium")
    pytest.importorskip("playwright.sync_api", reason="pip install playwright (a pinned dependency)")
    saved, shot = tmp_path / "view.rrd", tmp_path / "view.png"
    made = chorus("view", str(dataset), "--save", str(saved), "--screenshot", str(shot), timeout=400)
    assert made.returncode == 0, made.stderr
    assert f"{shot}: Rerun's web viewer, settled" in made.stdout, made.stdout
    image = np.asarray(Image.open(shot).convert("RGB"))
    assert image.shape == (900, 1600, 3)
    # The panels drawn (3D robot, camera images, plots), not a blank page: many distinct colours.
    assert len(np.unique(image.reshape(-1, 3), axis=0)) > 1000
    assert Recorded(saved).rows[entities.joint_position("left_elbow_pitch")] > 0  # what was drawn is saved too
