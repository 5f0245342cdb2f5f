"""Benchmark of the arm IK: wall time of one control tick (set_fixed_joints + solve, both arms).

Cases: ``track`` (both hands follow targets moving on 8 cm circles at 0.5 Hz, teleop-like),
``reach`` (a new random reachable pose for both hands every second, from wherever the arms are:
the worst case, every tick uses its full step budget while far away), ``unreachable`` (both targets
2 m in front). Timing only: the numbers depend on the machine and its load.
"""

from __future__ import annotations

import time

import numpy as np

from robots import DEFAULT_SPEC_PATH, default_spec, variant_path
from wbc_service.ik import ArmIK

DT = 0.01  # the 100 Hz control tick


def _row(case: str, times_s: list[float], iterations: list[int], errors_m: list[float]) -> dict:
    ms = np.asarray(times_s) * 1e3
    return {
        "case": case,
        "ticks": len(ms),
        "p50_ms": float(np.percentile(ms, 50)),
        "p99_ms": float(np.percentile(ms, 99)),
        "max_ms": float(ms.max()),
        "mean_iterations": float(np.mean(iterations)),
        "p99_position_error_mm": float(np.percentile(errors_m, 99) * 1e3),
    }


def run_benchmark(samples: int = 500, seed: int = 0) -> list[dict]:
    """One row per case: ``samples`` timed ticks each, p50/p99/max ms per tick for both arms."""
    spec = default_spec()
    ik = ArmIK(spec, variant_path(DEFAULT_SPEC_PATH, spec, "shelf"))
    rng = np.random.default_rng(seed)
    q_full = spec.default_positions()
    q_default = q_full[ik.arm_indices]
    home = ik.hand_poses(q_default)
    margin = 0.1 * (ik.upper - ik.lower)

    def circle(t: float) -> dict[str, np.ndarray]:
        targets = {}
        for sign, (hand, pose) in zip((1.0, -1.0), home.items()):
            target = pose.copy()
            # A circle through the home pose: the hands start on target.
            target[:3, 3] += 0.08 * np.array([0.0, sign * np.sin(np.pi * t), 1.0 - np.cos(np.pi * t)])
            targets[hand] = target
        return targets

    far = np.eye(4)
    far[:3, 3] = (2.0, 0.0, 0.3)
    cases = {
        "track": lambda k: circle(k * DT),
        "reach": None,  # filled per second below
        "unreachable": lambda k: {hand: far for hand in ik.hands},
    }
    rows = []
    for case, targets_at in cases.items():
        q = q_default.copy()
        reach_targets: dict[str, np.ndarray] = {}
        times, iterations, errors = [], [], []
        for k in range(samples + 10):  # the first 10 ticks warm up caches and are not kept
            if case == "reach" and k % 100 == 0:
                reach_targets = ik.hand_poses(rng.uniform(ik.lower + margin, ik.upper - margin))
            targets = reach_targets if case == "reach" else targets_at(k)
            start = time.perf_counter()
            ik.set_fixed_joints(q_full)
            result = ik.solve(q, targets, DT)
            elapsed = time.perf_counter() - start
            q = result.q_arms
            if k >= 10:
                times.append(elapsed)
                iterations.append(result.iterations)
                errors.append(max(result.position_error_m.values()))
        rows.append(_row(case, times, iterations, errors))
    return rows


if __name__ == "__main__":  # a quick look; the CLI wiring lives elsewhere
    for row in run_benchmark():
        print(row)
