"""The scripted operator drives the robot only through device states (clutch, grip, stick, head
buttons), draws a strategy per episode, is reproducible per seed, and (measured, in-process) slides
and picks up the plate. Full-task success is printed, not asserted: the plan does not finish it yet."""

import numpy as np
import pytest

from robots import DEFAULT_SPEC_PATH, default_spec
from teleop_service.devices.base import ControllerState, DeviceState
from teleop_service.scripted.dishwasher import make_dishwasher_operator
from teleop_service.scripted.harness import _stack, observe, run_episode

SPEC = default_spec()


def test_operator_only_produces_device_states():
    stack = _stack()
    stack.sim.reset(3)
    operator = make_dishwasher_operator(SPEC, 3)
    for _ in range(40):
        state = operator(observe(stack))
        assert isinstance(state, DeviceState)
        for c in (state.left, state.right):
            assert isinstance(c, ControllerState)
            assert 0.0 <= c.trigger <= 1.0 and 0.0 <= c.grip <= 1.0
            assert c.joystick.shape == (2,) and np.all(np.abs(c.joystick) <= 1.0)
            assert c.position.shape == (3,) and np.isfinite(c.position).all()
            assert np.isclose(np.linalg.norm(c.orientation), 1.0)
        assert all(isinstance(getattr(state, b), bool) for b in ("head_track_left", "head_track_right", "head_track_off"))


def test_strategies_differ_between_seeds():
    strategies = [make_dishwasher_operator(SPEC, s).strategy for s in range(2)]
    assert strategies[0] != strategies[1]
    assert {"first_hand", "handover_point", "rack_slot"} <= set(strategies[0])


def test_fixed_seed_is_deterministic():
    a, b = run_episode(5, max_seconds=4), run_episode(5, max_seconds=4)
    assert a.stages == b.stages and a.steps == b.steps and a.strategy == b.strategy


def test_episodes_slide_the_plate_toward_the_edge():
    """What the plan achieves so far: the slide. Pickup and success are printed, not asserted."""
    slid, picked, success = 0, 0, 0
    for seed in range(4):
        trace = []
        result = run_episode(seed, max_seconds=14, trace=trace)
        start_x, end_x = trace[0][2][0], min(t[2][0] for t in trace)
        slid += start_x - end_x >= 0.05
        picked += "pickup" in result.stages
        success += result.success
    print(f"slid >= 5 cm {slid}/4, pickup {picked}/4, full success {success}/4")
    assert slid >= 2
