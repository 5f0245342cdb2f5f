"""The scripted operator drives the robot only through device states (clutch, grip, stick, head
buttons), draws a strategy per episode, is reproducible per seed, and (in process, real physics)
loads the plate into the rack. The success rate over many seeds is measured by
``chorus teleop scripted-eval``, not asserted here."""

import numpy as np

from robots import default_spec
from teleop_service.devices.base import ControllerState, DeviceState
from teleop_service.scripted.dishwasher import make_dishwasher_operator
from teleop_service.scripted.evaluate import Evaluation
from episodes.inprocess import EpisodeResult, observe, stack
from teleop_service.scripted.harness import run_episode

SPEC = default_spec()


def test_operator_only_produces_device_states():
    built = stack()
    built.sim.reset(3)
    operator = make_dishwasher_operator(SPEC, 3)
    for _ in range(40):
        state = operator(observe(built))
        assert isinstance(state, DeviceState)
        for c in (state.left, state.right):
            assert isinstance(c, ControllerState)
            assert 0.0 <= c.trigger <= 1.0 and 0.0 <= c.grip <= 1.0
            assert c.joystick.shape == (2,) and np.all(np.abs(c.joystick) <= 1.0)
            assert c.position.shape == (3,) and np.isfinite(c.position).all()
            assert np.isclose(np.linalg.norm(c.orientation), 1.0)
        assert all(isinstance(getattr(state, b), bool) for b in ("head_track_left", "head_track_right", "head_track_off"))


def test_strategies_differ_between_seeds_and_are_flat_scalars():
    strategies = [make_dishwasher_operator(SPEC, s).strategy for s in range(2)]
    assert strategies[0] != strategies[1]
    assert {"slide_hand", "handover_x", "handover_y", "handover_z", "rack_slot"} <= set(strategies[0])
    assert all(isinstance(v, (str, int, float, bool)) for v in strategies[0].values())


def test_fixed_seed_is_deterministic():
    a, b = run_episode("dishwasher", 5, max_seconds=4), run_episode("dishwasher", 5, max_seconds=4)
    assert a.stages == b.stages and a.steps == b.steps and a.strategy == b.strategy


def test_an_episode_loads_the_plate_into_the_rack():
    """Real physics in process, through the controller: the plate is dragged until its rim overhangs
    the table edge, pinched under the rim and lifted, handed from the left hand to the right, and stood
    in the drawn rack slot; the simulator's stage detectors report every stage and success."""
    trace = []
    result = run_episode("dishwasher", 1, max_seconds=60, trace=trace)
    plate_x = [obs.scene["plate"][0][0] for _, _, obs in trace]
    assert plate_x[0] - min(plate_x) >= 0.05
    assert list(result.stages) == ["pickup", "handover", "insertion", "success"]


def test_the_evaluation_table_counts_stages_failures_and_strategies():
    results = [
        EpisodeResult(True, {"pickup": 1.0, "handover": 2.0, "insertion": 3.0, "success": 3.0}, {"slide_hand": "left"}, 300,
                      outcome={"cleared": 0.9}),
        EpisodeResult(False, {"pickup": 1.0, "failure": 2.0}, {"slide_hand": "right"}, 200, last_phase="handover",
                      outcome={"cleared": 0.1}),
        EpisodeResult(False, {"pickup": 1.0}, {"slide_hand": "right"}, 200, last_phase="handover",
                      outcome={"cleared": 0.2}),
    ]
    table = Evaluation("dishwasher", results, 60.0).table()
    rows = {line.split()[0]: line.split()[1:3] for line in table.splitlines()
            if line.split() and line.split()[0] in ("pickup", "handover", "success", "failure")}
    assert rows == {"pickup": ["3", "100%"], "handover": ["1", "33%"], "success": ["1", "33%"], "failure": ["1", "33%"]}
    assert "3.0 episodes/min" in table and "handover 2" in table and "slide_hand         left: 1  right: 2" in table
    assert "  cleared            0.100 / 0.200 / 0.400 / 0.900" in table


def _pinch_capsules(side: str) -> tuple[dict[str, tuple[np.ndarray, np.ndarray, float]], float]:
    """Fingertip and thumb-tip capsules (both ends, radius) in the pinch frame, in the approach shape
    (fingers at the pinch grip, thumb opposed and not yet flexed), and the hand's level roll."""
    import mujoco

    from robots import DEFAULT_SPEC_PATH, variant_path
    from sim_service.tasks.scene_utils import apply_default_pose
    from teleop_service.scripted.hand_model import PINCH_GRIP, THUMB_OPPOSED_X, pinch_geometry
    from wbc_service.hands import hand_targets

    pinch = pinch_geometry(SPEC, DEFAULT_SPEC_PATH)[side]
    model = mujoco.MjModel.from_xml_path(str(variant_path(DEFAULT_SPEC_PATH, SPEC, "shelf")))
    data = mujoco.MjData(model)
    apply_default_pose(model, data, SPEC)
    # The device values the operator comes in with, through the controller's own hand mapping.
    joints = SPEC.indices((f"{side}_hand",))
    lower, upper = SPEC.limits()
    values = hand_targets(PINCH_GRIP, np.array([THUMB_OPPOSED_X, 0.0]), lower[joints], upper[joints],
                          SPEC.default_positions()[joints])
    for j, value in zip(joints, values):
        data.qpos[model.jnt_qposadr[model.joint(SPEC.joint_names[j]).id]] = value
    mujoco.mj_kinematics(model, data)
    site = model.site(f"{side}_hand_ee").id
    world_R_pinch = data.site_xmat[site].reshape(3, 3) @ pinch.hand_R_pinch
    world_p_pinch = data.site_xpos[site] + data.site_xmat[site].reshape(3, 3) @ pinch.offset
    capsules = {}
    for tip in ("index_tip", "middle_tip", "ring_tip", "pinky_tip", "thumb_tip"):
        geom = model.geom(f"{side}_{tip}").id
        half = data.geom_xmat[geom].reshape(3, 3)[:, 2] * model.geom_size[geom][1]
        ends = [world_R_pinch.T @ (data.geom_xpos[geom] + s * half - world_p_pinch) for s in (-1, 1)]
        capsules[tip] = (*ends, float(model.geom_size[geom][0]))
    return capsules, pinch.level_roll


def test_the_pinch_comes_in_with_the_fingers_under_the_plate_and_the_thumb_over_it():
    """The drawn approach height and roll (draw_strategy's ranges, at their ends) pass every curled
    fingertip under the plate's underside and the opposed thumb over its top, on either hand: measured
    on the robot's MJCF, not assumed."""
    from sim_service.tasks.dishwasher import PLATE_HALF_HEIGHT
    from teleop_service.scripted.dishwasher import FINGER_CLEARANCE, PINCH_ROLL_SHARE

    half = PLATE_HALF_HEIGHT
    for side in ("left", "right"):
        capsules, level_roll = _pinch_capsules(side)
        for clearance in FINGER_CLEARANCE:
            for share in PINCH_ROLL_SHARE:
                roll = share * level_roll
                pinch_height = -(half + clearance)  # the pinch point below the plate's mid-plane

                def height(point):  # in the plate's frame, the pinch frame rolled about its out axis
                    return pinch_height + np.sin(roll) * point[1] + np.cos(roll) * point[2]

                for tip, (a, b, radius) in capsules.items():
                    if tip == "thumb_tip":
                        assert min(height(a), height(b)) - radius > half, (side, clearance, share)
                    else:
                        assert max(height(a), height(b)) + radius < -half, (side, tip, clearance, share)
