"""`chorus bench watchdog`: the manifests it runs, and the refusal of one it cannot measure (its figures
belong in BENCHMARKS.md, not here)."""

from pathlib import Path

import pytest
import yaml

from schemas.config_files import ConfigError
from services.bench_watchdog import bench_manifest, run_watchdog_bench
from services.manifest import Manifest

ONE_HOST = {"robot": "sim0", "hosts": {"local": {"zenoh": {"listen": ["tcp/127.0.0.1:7447"]}}},
            "services": [{"name": "sim", "kind": "sim", "host": "local", "standby": True},
                         {"name": "wbc", "kind": "wbc", "host": "local", "priority": "command"},
                         {"name": "operator", "kind": "scripted_teleop", "host": "local"}]}


@pytest.mark.parametrize("prioritized, expected", [(False, ["normal"] * 3), (True, ["control", "command", "command"])])
def test_the_bench_manifest_takes_its_port_drops_standbys_and_sets_the_priorities(prioritized, expected):
    manifest = Manifest.model_validate(bench_manifest(ONE_HOST, 40123, prioritized, Path("m.yaml")))
    assert manifest.hosts["local"].zenoh.listen == ["tcp/127.0.0.1:40123"]
    assert [s.scheduling for s in manifest.services] == expected  # by kind, or the manifest's own
    assert not any(manifest.wants_standby(s) for s in manifest.services)


def test_a_manifest_without_one_teleop_source_is_refused_naming_the_file(tmp_path):
    path = tmp_path / "no_operator.yaml"
    path.write_text(yaml.safe_dump({**ONE_HOST, "services": ONE_HOST["services"][:2]}))
    with pytest.raises(ConfigError) as refused:
        run_watchdog_bench(path, 1.0, 0, 1.0, tmp_path)
    assert "no_operator.yaml" in str(refused.value) and "teleop or scripted_teleop; found 0" in str(refused.value)
