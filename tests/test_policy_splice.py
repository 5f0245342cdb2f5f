"""Inference that overlaps execution, on a fake clock with fake predictors: chunks spliced on their
observation's time line (no step repeated or skipped, the step at the boundary bounded by the blend),
late and stale chunks dropped, and a reset that clears what executes and what is in flight."""

import threading

import numpy as np
import pytest

from policy_service.bench import _meta
from policy_service.checkpoint import build_network
from policy_service.executor import OverlappedExecutor, PolicyExecutor
from policy_service.inference import DeferredInference, InferenceWorker
from policy_service.policy import Policy
from policy_service.splice import ChunkSplicer, PlannedChunk
from robots import default_spec
from tests.policy_helpers import tiny_config

PERIOD = 50_000_000  # 20 Hz
HORIZON = 8


def ramp_chunk(capture_tick: int, offset: float = 0.0, horizon: int = HORIZON) -> np.ndarray:
    """The plan of an observation at ``capture_tick`` of a robot moving one unit a tick: step i is
    the position at tick capture_tick + i (plus the plan's own ``offset``)."""
    return (capture_tick + np.arange(horizon, dtype=float) + offset)[:, None]


def run_splicer(splicer: ChunkSplicer, arrivals: dict[int, PlannedChunk], ticks: int) -> list:
    """Tick the splicer ``ticks`` times; ``arrivals[k]`` is offered at tick k, before its step."""
    steps = []
    for tick in range(ticks):
        if tick in arrivals:
            splicer.offer(arrivals[tick], tick * PERIOD)
        steps.append(splicer.next())
    return steps


def test_chunks_spliced_on_their_time_line_repeat_and_skip_no_step():
    splicer = ChunkSplicer(HORIZON, PERIOD, execute_steps=6, lead_steps=2, blend_steps=2)
    # A chunk planned at tick 4 arrives at tick 6 (two ticks of inference), one planned at 7 at 10.
    arrivals = {0: PlannedChunk(ramp_chunk(0), 0), 6: PlannedChunk(ramp_chunk(4), 4 * PERIOD),
                10: PlannedChunk(ramp_chunk(7), 7 * PERIOD)}
    steps = run_splicer(splicer, arrivals, 15)
    # Plans that agree splice seamlessly: the target moves exactly one unit every tick, blends included.
    assert [float(s.action[0]) for s in steps] == [float(t) for t in range(15)]
    assert [s.due_ns for s in steps] == [t * PERIOD for t in range(15)]  # each step at its own time
    assert [(s.chunk, s.index) for s in steps if s.boundary] == [(1, 0), (2, 2), (3, 3)]  # due steps dropped
    assert splicer.counts["steps_dropped"] == 2 + 3 and splicer.counts["chunks"] == 3
    assert not any(s.held for s in steps)


def test_the_blend_bounds_the_step_at_the_boundary_of_plans_that_disagree():
    gap = 3.0
    worst = {}
    for blend in (0, 2, 5):
        splicer = ChunkSplicer(12, PERIOD, execute_steps=6, lead_steps=2, blend_steps=blend)
        arrivals = {0: PlannedChunk(ramp_chunk(0, horizon=12), 0),
                    6: PlannedChunk(ramp_chunk(5, offset=gap, horizon=12), 5 * PERIOD)}
        targets = [float(s.action[0]) for s in run_splicer(splicer, arrivals, 14)]
        worst[blend] = max(np.abs(np.diff(targets)))
        assert targets[-1] == 13 + gap  # the new plan alone once the blend is over
    # One unit a tick of motion, plus the gap between the plans spread over blend + 1 ticks.
    assert worst == {blend: pytest.approx(1 + gap / (blend + 1)) for blend in (0, 2, 5)}


def test_late_and_stale_chunks_are_dropped_and_the_last_target_held_meanwhile():
    splicer = ChunkSplicer(4, PERIOD, execute_steps=2, lead_steps=1, blend_steps=1)
    assert splicer.offer(PlannedChunk(ramp_chunk(0, horizon=4), 0), 0)
    steps = [splicer.next() for _ in range(4)]
    assert splicer.wants_prediction
    steps.append(splicer.next())
    # Planned just after tick 0 but arriving at tick 5: every step is due already.
    assert not splicer.offer(PlannedChunk(ramp_chunk(0, horizon=4), 1), 5 * PERIOD)
    assert splicer.counts["dropped_late"] == 1
    steps.append(splicer.next())
    assert [float(s.action[0]) for s in steps] == [0, 1, 2, 3, 3, 3] and [s.held for s in steps[4:]] == [True, True]
    assert splicer.counts["held_ticks"] == 2
    # From an observation newer than the executing chunk's: spliced at its step due now (6 - 3 = 3),
    # unblended: the old plan has no step left to blend from.
    assert splicer.offer(PlannedChunk(ramp_chunk(3, horizon=4), 3 * PERIOD), 6 * PERIOD)
    step = splicer.next()
    assert (step.chunk, step.index, step.blend, float(step.action[0])) == (2, 3, 1.0, 6.0)
    # Older than the executing chunk: stale whatever its arrival.
    assert not splicer.offer(PlannedChunk(ramp_chunk(2, horizon=4), 2 * PERIOD), 7 * PERIOD)
    assert splicer.counts["dropped_stale"] == 1
    with pytest.raises(ValueError, match=r"a chunk must be \[4, A\]"):
        splicer.offer(PlannedChunk(np.zeros((3, 1)), 8 * PERIOD), 8 * PERIOD)


def test_splicer_settings_out_of_range_are_refused():
    with pytest.raises(ValueError, match="lead_steps must be in"):
        ChunkSplicer(8, PERIOD, execute_steps=4, lead_steps=0, blend_steps=1)
    with pytest.raises(ValueError, match="blend_steps must be in"):
        ChunkSplicer(8, PERIOD, execute_steps=4, lead_steps=1, blend_steps=8)


SPEC = default_spec()


def executor_parts(execute_steps: int = 6) -> tuple[PolicyExecutor, np.ndarray]:
    """A synchronous executor of a tiny (untrained, never run) policy, and a mid-range upper-body pose."""
    config = tiny_config("choice", horizon=HORIZON, execute_steps=execute_steps)
    policy = Policy(build_network(_meta(config, SPEC)), _meta(config, SPEC))
    lower, upper = SPEC.limits()
    middle = ((lower + upper) / 2)[SPEC.upper_body_indices]
    return PolicyExecutor(policy, SPEC, 20.0), middle


class RampPredictor:
    """Plans the ramp from the tick of the observation it is given (its first state value)."""

    def __init__(self, middle: np.ndarray) -> None:
        self.middle, self.calls = middle, []

    def __call__(self, inputs: dict[str, np.ndarray]) -> np.ndarray:
        tick = int(round(inputs["observation.state"][0]))
        self.calls.append(tick)
        return self.middle + 1e-3 * ramp_chunk(tick)


def observation_at(tick: int) -> dict[str, np.ndarray]:
    return {"observation.state": np.full(SPEC.num_upper_body, float(tick), np.float32)}


def test_lockstep_overlap_is_deterministic_and_a_reset_clears_what_is_in_flight():
    shaping, middle = executor_parts()

    def episode() -> tuple[list[float], list[int]]:
        predictor = RampPredictor(middle)
        executor = OverlappedExecutor(shaping, DeferredInference(predictor, 2 * PERIOD), predictor, 20.0,
                                      lead_steps=2, blend_steps=2)
        targets = []
        for tick in range(20):
            if tick == 14:  # episode_start: nothing planned before survives
                executor.reset()
            upper_body, base = executor.step(observation_at(tick), tick * PERIOD, tick * PERIOD)
            assert base is None
            targets.append(float(upper_body[0] - middle[0]) * 1e3)
        assert executor.predictions == len(predictor.calls)
        return targets, predictor.calls

    targets, calls = episode()
    assert (targets, calls) == episode()  # the same inputs give the same targets, bit for bit
    # Each chunk is requested at the tick that executes its predecessor's step N - lead = 4 and arrives
    # two ticks later; after the reset at 14 the chunk requested at 12 is never used, and tick 14
    # plans in the tick (nothing executes to overlap with).
    assert calls == [0, 4, 8, 12, 14, 18]
    assert targets == pytest.approx(list(range(20)))


def test_worker_thread_predicts_while_the_tick_goes_on_and_a_reset_discards_its_result():
    release = threading.Event()
    started = threading.Event()

    def slow(inputs: dict[str, np.ndarray]) -> np.ndarray:
        started.set()
        release.wait()
        return ramp_chunk(int(inputs["tick"]))

    worker = InferenceWorker(slow)
    try:
        worker.submit({"tick": np.array(3)}, 3 * PERIOD)
        assert started.wait(10)
        assert worker.busy and worker.take() is None  # the tick does not wait for the prediction
        worker.reset()  # an episode started meanwhile
        release.set()
        for _ in range(1000):  # until the worker has let the discarded result go
            if not worker.busy:
                break
            threading.Event().wait(0.01)
        assert not worker.busy and worker.take() is None
        started.clear()
        worker.submit({"tick": np.array(5)}, 5 * PERIOD)
        planned = None
        for _ in range(1000):
            if (planned := worker.take()) is not None:
                break
            threading.Event().wait(0.01)
        assert planned.capture_ns == 5 * PERIOD and planned.chunk[0, 0] == 5
    finally:
        release.set()
        worker.close()


def test_a_failed_prediction_is_raised_in_the_ticking_thread():
    def broken(inputs: dict[str, np.ndarray]) -> np.ndarray:
        raise ValueError("observation has no observation.state")

    worker = InferenceWorker(broken)
    try:
        worker.submit({}, 0)
        with pytest.raises(ValueError, match="observation has no"):
            for _ in range(1000):
                worker.take()
                threading.Event().wait(0.01)
        assert not worker.busy
    finally:
        worker.close()


def test_temporal_ensembling_has_nothing_to_overlap():
    config = tiny_config("choice", horizon=HORIZON, execute_steps=1, temporal_ensemble=0.5)
    policy = Policy(build_network(_meta(config, SPEC)), _meta(config, SPEC))
    shaping = PolicyExecutor(policy, SPEC, 20.0)
    with pytest.raises(ValueError, match="temporal ensembling"):
        OverlappedExecutor(shaping, DeferredInference(lambda _: np.zeros(1), 0), lambda _: np.zeros(1), 20.0, 2, 2)


def test_bench_replays_the_same_observations_with_inference_in_the_tick_and_overlapped():
    from policy_service.bench import overlap

    config = tiny_config("choice", horizon=HORIZON, execute_steps=4)
    policy = Policy(build_network(_meta(config, SPEC)), _meta(config, SPEC))
    observations = [observation_at(tick) for tick in range(16)]  # 0.8 s at 20 Hz
    rows = overlap(policy, SPEC, observations, lead_steps=1, blend_steps=2, rounds=1)
    sync, overlapped = rows
    assert (sync["mode"], overlapped["mode"]) == ("sync", "async")
    assert 0 < sync["ticks"] <= 16 and 0 < overlapped["ticks"] <= 16
    # In the tick: a chunk every N = 4 executed ticks, each boundary but the first measured.
    assert sync["chunks"] == -(-sync["ticks"] // 4) and sync["boundary_ticks"] == sync["chunks"] - 1
    assert overlapped["chunks"] >= 2 and sync["boundary_max_vs_sync"] == 1.0
