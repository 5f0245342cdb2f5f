"""Deployment manifests and Zenoh configuration templates (data files; see README)."""

from pathlib import Path

DEPLOY_DIR = Path(__file__).resolve().parent
DEFAULT_MANIFEST = DEPLOY_DIR / "sim.yaml"
RESTART_BENCH_MANIFEST = DEPLOY_DIR / "restart_bench.yaml"  # chorus bench restart
WATCHDOG_BENCH_MANIFEST = DEPLOY_DIR / "watchdog_bench.yaml"  # chorus bench watchdog
POLICY_MANIFEST = DEPLOY_DIR / "sim_policy.yaml"  # the shipped policy driving the simulator; chorus bench trace
