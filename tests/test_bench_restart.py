"""`chorus bench restart`: the manifest it runs and the figures it prints (units), and one quick run end
to end over real processes (its figures belong in BENCHMARKS.md, not here)."""

import json
from pathlib import Path

import pytest
import yaml

from schemas.config_files import ConfigError
from services.bench_restart import Restart, bench_manifest, key_summary, restart_rows
from services.manifest import Manifest
from tests.conftest import chorus

ONE_HOST = {"robot": "sim0", "hosts": {"local": {"zenoh": {"listen": ["tcp/127.0.0.1:7447"], "service_mode": "client"}}},
            "services": [{"name": "sim", "kind": "sim", "host": "local", "restart": "never"},
                         {"name": "wbc", "kind": "wbc", "host": "local", "standby": False}]}


@pytest.mark.parametrize("standby", [False, True])
def test_the_bench_manifest_takes_its_port_and_restarts_every_service(standby):
    data = bench_manifest(ONE_HOST, 40123, standby, Path("m.yaml"))
    manifest = Manifest.model_validate(data)
    assert manifest.hosts["local"].zenoh.listen == ["tcp/127.0.0.1:40123"]
    assert manifest.hosts["local"].zenoh.service_mode == "client"  # the rest of the host's settings stay
    assert [(s.restart, manifest.wants_standby(s)) for s in manifest.services] == [("on-failure", standby)] * 2
    assert ONE_HOST["hosts"]["local"]["zenoh"]["listen"] == ["tcp/127.0.0.1:7447"]  # the original is untouched


def test_a_manifest_of_two_hosts_is_refused_naming_the_file():
    two = {**ONE_HOST, "hosts": {"a": {}, "b": {}}}
    with pytest.raises(ConfigError) as refused:
        bench_manifest(two, 40123, True, Path("two.yaml"))
    assert "two.yaml" in str(refused.value) and "exactly one host" in str(refused.value)


def test_rows_give_median_worst_and_the_ratio_of_medians_per_service():
    def restart(service: str, mode: str, seconds: float, rss: float | None = None) -> Restart:
        return Restart(service=service, kind=service, mode=mode, live_s=seconds, token_s=seconds / 2, live_on="state",
                       standby_rss_mib=rss, standby_uss_mib=None if rss is None else rss / 3)

    rows = restart_rows([restart("sim", "cold", 12.0), restart("sim", "cold", 20.0), restart("sim", "cold", 14.0),
                         restart("wbc", "cold", 9.0), restart("sim", "warm", 0.8, 180.0),
                         restart("sim", "warm", 1.2, 190.0), restart("sim", "warm", 1.0, 185.0)])
    sim, wbc = rows
    assert (sim["cold_median_s"], sim["cold_max_s"], sim["warm_median_s"], sim["warm_max_s"]) == (14.0, 20.0, 1.0, 1.2)
    assert sim["ratio"] == 14.0 and sim["cold_n"] == sim["warm_n"] == 3
    assert (sim["standby_rss_mib"], sim["standby_uss_mib"]) == (190.0, 190.0 / 3)
    assert (wbc["warm_n"], wbc["warm_median_s"], wbc["ratio"], wbc["standby_rss_mib"]) == (0, None, None, None)


def test_the_keys_a_service_came_back_on_are_summarised_for_the_table():
    assert key_summary(["camera/head_rgb", "camera/left_wrist_rgb", "sim/scene", "state"]) == "camera/*, sim/scene, state"
    assert key_summary([]) == "token"


@pytest.mark.integration
def test_bench_restart_kills_a_service_and_times_it_cold_and_warm(tmp_path):
    manifest = tmp_path / "stack.yaml"
    manifest.write_text(yaml.safe_dump({"robot": "sim0", "hosts": {"local": {}}, "services": [
        {"name": "signal", "kind": "signal_generator", "host": "local", "rates": {"loop": 50}}]}))
    result = chorus("bench", "restart", str(manifest), "--repeats", "1", "--stable-after", "0.5",
                    "--work-dir", str(tmp_path / "work"), "--json", timeout=240)
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert [(r["service"], r["mode"], r["live_on"]) for r in report["restarts"]] == [
        ("signal", "cold", "state"), ("signal", "warm", "state")]
    assert all(r["live_s"] >= r["token_s"] > 0 for r in report["restarts"])
    [row] = report["rows"]
    assert row["ratio"] > 0 and row["standby_rss_mib"] >= row["standby_uss_mib"] > 0
    listened = {yaml.safe_load((tmp_path / "work" / f"{m}.yaml").read_text())["hosts"]["local"]["zenoh"]["listen"][0]
                for m in ("cold", "warm")}
    assert "tcp/127.0.0.1:7447" not in listened  # a free port of its own, never the manifest's


def test_bench_restart_refuses_what_it_cannot_run_saying_why(tmp_path):
    two_hosts = chorus("bench", "restart", str(Path("deploy") / "two_hosts.yaml"), "--work-dir", str(tmp_path))
    assert two_hosts.returncode == 2 and "exactly one host" in two_hosts.stderr
    ghost = chorus("bench", "restart", "--only", "ghost", "--work-dir", str(tmp_path))
    assert ghost.returncode == 2 and "--only names ['ghost']" in ghost.stderr and "sim, wbc, operator" in ghost.stderr
