"""The shipped manifests and their Zenoh settings are valid: every override is a real Zenoh config key."""

from pathlib import Path

import pytest

from deploy import DEPLOY_DIR
from services.manifest import load_manifest

MANIFESTS = sorted(DEPLOY_DIR.glob("*.yaml"))


def test_the_default_and_the_templates_ship():
    assert {p.name for p in MANIFESTS} >= {"sim.yaml", "two_hosts.yaml", "secure_two_hosts.yaml"}


@pytest.mark.parametrize("path", MANIFESTS, ids=lambda p: p.name)
def test_manifest_validates_and_zenoh_accepts_every_session_config(path: Path):
    manifest = load_manifest(path)
    for host in manifest.hosts:
        manifest.router_config(host).to_zenoh()  # zenoh rejects unknown keys and ill-typed values
        manifest.service_bus_config(host).to_zenoh()


def test_two_host_routers_link_up_both_ways():
    manifest = load_manifest(DEPLOY_DIR / "two_hosts.yaml")
    assert manifest.router_config("workstation").connect == manifest.hosts["robot"].zenoh.listen
    assert manifest.router_config("robot").connect == manifest.hosts["workstation"].zenoh.listen
    assert {s.host for s in manifest.services} == {"robot", "workstation"}


def test_secure_template_denies_remote_actuation_on_the_robot():
    manifest = load_manifest(DEPLOY_DIR / "secure_two_hosts.yaml")
    acl = manifest.hosts["robot"].zenoh.overrides["access_control"]
    assert acl["enabled"] and acl["default_permission"] == "deny"  # enforced: tests/test_secure_deploy.py
    assert all(e.startswith("tls/") for e in manifest.router_config("workstation").connect)
