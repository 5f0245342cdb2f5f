"""The shipped manifests and their Zenoh settings are valid: every override is a real Zenoh config key."""

import json
from pathlib import Path

import pytest

from deploy import DEPLOY_DIR
from robots import default_spec
from services.manifest import load_manifest
from tests.conftest import ROOT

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


@pytest.mark.parametrize("path", MANIFESTS, ids=lambda p: p.name)
def test_each_shipped_policy_gets_the_cameras_it_reads_at_the_size_it_was_trained_on(path: Path):
    """A policy whose camera is not rendered skips every tick as stale: the robot never moves."""
    manifest = load_manifest(path)
    [sim] = [s for s in manifest.services if s.kind == "sim"] or [None]
    for service in manifest.services:
        checkpoint = ROOT / str(service.params.get("checkpoint", ""))
        if service.kind != "policy" or not (checkpoint / "policy.json").is_file():
            continue  # a version to train first (enabled: false in the templates)
        encoder = json.loads((checkpoint / "policy.json").read_text())["config"]["encoder"]
        assert sim is not None, f"{path.name}: {service.name} has no simulator to read from"
        rendered = sim.params.get("cameras") or [camera.name for camera in default_spec().cameras]
        assert set(encoder["cameras"]) <= set(rendered), f"{path.name}: {service.name} reads {encoder['cameras']}"
        assert sim.params.get("camera_resolution") == [encoder["image_size"]] * 2, path.name
