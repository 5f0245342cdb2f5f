"""The wiping operator: its fork grasp measured on the robot's hand fits the eraser's handle, its
standing spots cover the whole ink, and (in process, real physics, kinematic base) it slides its
fingers under the handle's bar, lifts the eraser, carries it to the board and wipes with it still held
by the handle, and takes a missed eraser again; on the shipped walking policy the legs turn the robot as the operator's stick asks. Its success rate over many seeds is measured by ``chorus teleop scripted-eval --task
wiping``, not asserted here."""

import mujoco
import numpy as np

from robots import DEFAULT_SPEC_PATH, default_spec, variant_path
from sim_service.tasks import wiping as wp
from teleop_service.scripted.harness import run_episode
from tests.conftest import chorus
from teleop_service.scripted.operator import DT
from teleop_service.scripted.wiping import (LEGGED_STICK, LEGGED_STICK_MIN, LEGGED_STICK_SLEW, LEGGED_TURN_STICK,
                                           OVERSHOOT, PICKUP_ATTEMPTS, PRESS_REACH, STROKE_BOTTOM, STROKE_TOP,
                                           TOUCH_UP_MIN_STROKE, _ease, _segments, _touch_up_strokes, fork_grasp,
                                           make_wiping_operator)

SPEC = default_spec()


def test_the_fork_fits_under_the_bar():
    fork = fork_grasp(SPEC, DEFAULT_SPEC_PATH)
    # The fork is thinner than the gap under the bar, and long enough to reach past it.
    assert 2 * fork.finger_radius < wp.HANDLE_GAP
    assert fork.reach > wp.HANDLE_HALF[1]
    # The eraser's frame in the hand is a rotation: bar along the finger row, top towards the wrist.
    R = fork.hand_R_pinch
    assert np.allclose(R @ R.T, np.eye(3)) and np.isclose(np.linalg.det(R), 1.0)
    assert np.allclose(R[:, 2], [-1.0, 0.0, 0.0])


def test_the_standing_spots_cover_the_ink_within_reach():
    for side in ("left", "right"):
        segments = _segments({"first_side": side})
        xs = sorted(r for _, r in segments)
        across = wp.ERASER_HALF[1]
        ink_half = wp.INK_COLS * wp.INK_CELL / 2
        assert np.isclose(xs[0][0] - across + OVERSHOOT, wp.INK_CENTER_XZ[0] - ink_half)
        assert np.isclose(xs[-1][1] + across - OVERSHOOT, wp.INK_CENTER_XZ[0] + ink_half)
        assert all(np.isclose(a[1], b[0]) for a, b in zip(xs, xs[1:]))  # no gap between stretches
        for standing, (lo, hi) in segments:
            assert lo - standing >= PRESS_REACH[0] - 1e-9 and hi - standing <= PRESS_REACH[1] + 1e-9
    assert _segments({"first_side": "right"})[0][0] > _segments({"first_side": "left"})[0][0]


def test_the_ink_left_is_gone_over_from_the_stretch_nearest_to_it():
    stretches = [xs for _, xs in _segments({"first_side": "left"})]
    cells = wp.ink_cell_centers()
    up = wp.ERASER_HALF[0]
    # Two cells at the bottom of the middle stretch, a column apart, and one high up in the right one.
    left_over = cells[[4, 5, 4 * wp.INK_COLS + 10]]
    middle = _touch_up_strokes(left_over, stretches[1], stretches)
    assert [x for x, _, _ in middle] == [cells[4, 0], cells[5, 0]]
    for x, low, high in middle:
        assert STROKE_BOTTOM <= low and high <= STROKE_TOP and high - low >= TOUCH_UP_MIN_STROKE - 1e-9
        assert low - up <= cells[4, 1] <= high + up  # the felt passes over the cell
    [(x, low, high)] = _touch_up_strokes(left_over, stretches[2], stretches)
    assert stretches[2][0] <= x <= stretches[2][1] and low - up <= cells[4 * wp.INK_COLS + 10, 1] <= high + up
    assert _touch_up_strokes(left_over, stretches[0], stretches) == []
    assert _touch_up_strokes(np.zeros((0, 2)), stretches[0], stretches) == []


def test_strategies_include_the_approach_and_are_flat_scalars():
    strategy = make_wiping_operator(SPEC, 0).strategy
    assert {"grip_offset", "slide_start", "route", "pattern", "first_side", "face_stand"} <= set(strategy)
    assert all(isinstance(v, (str, int, float, bool)) for v in strategy.values())


def test_an_episode_lifts_the_eraser_walks_to_the_board_and_wipes_holding_it_by_the_handle():
    """Seed 2: the eraser rises off the stand on the fingers alone (no weld: contacts and friction), the
    robot walks to the board holding it, and through the turn to wiping and the first strokes it hangs by
    its handle's upper post on the index finger: the finger row stays between the posts (with soft
    contacts the fingers sank into the handle and it slid through them, see ``wp.ERASER_SOLREF_STEPS``)."""
    trace = []
    result = run_episode("wiping", 2, max_seconds=30, trace=trace)
    assert list(result.stages)[:3] == ["move_head", "pickup", "walk"], result.stages
    assert "failure" not in result.stages
    eraser_z = [obs.scene["eraser"][0][2] for _, _, obs in trace]
    assert max(eraser_z) - eraser_z[0] > 0.08
    assert result.outcome["cleared"] > 0.1

    model = mujoco.MjModel.from_xml_path(str(variant_path(DEFAULT_SPEC_PATH, SPEC, "free")))
    index = model.body("right_index_link")
    row_half = abs(index.pos[0]) + model.geom_size[index.geomadr[0]][0]  # the index is the row's end
    post_inner = wp.HANDLE_HALF[0] - 2 * wp.POST_HALF[0]  # the posts' inner faces from the bar's centre
    phases = [phase for _, phase, _ in trace]
    for _, _, obs in trace[phases.index("turn_eraser"):]:
        hand = obs.hands["right"]  # its y axis runs along the finger row
        along_row = float((obs.scene["eraser"][0] - hand[:3, 3]) @ hand[:3, 1])
        assert abs(along_row) + row_half < post_inner + 0.005, (obs.time, along_row)


def test_a_missed_eraser_is_looked_at_and_taken_again_a_bounded_number_of_times():
    """With the fork sent in 12 cm along the bar from its centre (past the handle's end) every try misses:
    the operator sees the eraser still on the stand, turns to it and tries again, PICKUP_ATTEMPTS times in
    all, and leaves it where it was."""
    trace = []
    result = run_episode("wiping", 2, strategy={"grip_offset": 0.12}, max_seconds=35, trace=trace)
    phases = [phase for _, phase, _ in trace]
    tries = sum(1 for before, now in zip(phases, phases[1:]) if now == "pickup" and before != "pickup")
    assert tries == PICKUP_ATTEMPTS, phases
    assert "pickup" not in result.stages and "failure" not in result.stages
    world_z = [(obs.world_T_base @ np.r_[obs.scene["eraser"][0], 1.0])[2] for _, _, obs in trace]
    assert max(world_z) - min(world_z) < 0.01


def test_on_a_locomotion_policy_the_legs_turn_the_robot_to_the_stand():
    """The harness's other base: the shipped walking policy drives the legs (the base is free, not
    kinematic), and the operator's stick turns the robot right, towards the stand, on its feet. The
    pelvis rocks a few hundredths of a radian in yaw with each step, so headings are averaged over a
    gait period (0.64 s: 13 operator ticks)."""
    trace = []
    result = run_episode("wiping", 0, max_seconds=6.0, trace=trace, base="walk")
    assert result.episode["base_mode"] == "floating" and result.episode["locomotion_policy"] == "walk"
    yaws = np.unwrap([np.arctan2(obs.world_T_base[1, 0], obs.world_T_base[0, 0]) for _, _, obs in trace])
    assert yaws[-13:].mean() < yaws[:13].mean() - 0.15, (yaws[:13].mean(), yaws[-13:].mean())
    assert min(obs.world_T_base[2, 3] for _, _, obs in trace) > 0.85
    assert "failure" not in result.stages
    assert trace[-1][2].base_mode == "floating"  # what makes the operator walk it as a legged robot


def test_a_legged_robot_is_walked_at_half_stick_eased_in_and_never_at_a_creep():
    stick = np.zeros(2)
    ticks = []
    for _ in range(40):
        stick = _ease(stick, np.array([1.0, 0.21]), LEGGED_STICK)  # full right, a creep forward
        ticks.append(stick.copy())
    steps = np.abs(np.diff(np.array([np.zeros(2)] + ticks), axis=0))
    assert steps.max() <= LEGGED_STICK_SLEW * DT + 1e-12
    np.testing.assert_allclose(ticks[-1], [LEGGED_STICK, LEGGED_STICK_MIN])
    for _ in range(40):
        stick = _ease(stick, np.zeros(2), LEGGED_STICK)  # released: eased back to the centre
    np.testing.assert_allclose(stick, 0.0, atol=1e-12)
    for _ in range(40):  # the turn to the stand, nothing in hand: the whole stick
        stick = _ease(stick, np.array([1.0, 0.0]), LEGGED_TURN_STICK)
    np.testing.assert_allclose(stick, [1.0, 0.0])


def test_scripted_eval_rejects_a_base_it_cannot_use(tmp_path):
    fixed = chorus("teleop", "scripted-eval", "--task", "dishwasher", "--episodes", "1", "--base", "walk")
    assert fixed.returncode != 0 and "stands fixed" in fixed.stderr + fixed.stdout
    missing = chorus("teleop", "scripted-eval", "--task", "wiping", "--episodes", "1", "--base", str(tmp_path / "nope"))
    assert missing.returncode != 0 and "not a locomotion policy" in missing.stderr + missing.stdout
    assert "policy.json" in missing.stderr + missing.stdout  # which file is missing
