"""Policy roll-outs without the bus: what a new version's service is, when it is refused before it starts,
when it has warmed up, and the history that ``chorus policy rollback`` undoes. ``policy_service.cli``
carries these over the bus (the host agents, the controller's source switch)."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel

from policy_service.checkpoint import PolicyMeta
from schemas.robot_spec import RobotSpec
from wbc_service.mux import parse_source


def parse_version(text: str) -> tuple[str, str]:
    """NAME@VERSION -> (name, version); ValueError saying what is wrong."""
    try:
        name, version = parse_source(f"policy:{text}")
    except ValueError:
        raise ValueError(f"{text!r} is not NAME@VERSION (e.g. choice@v2)") from None
    return name, version


def service_name(name: str, version: str) -> str:
    """The service that runs a version (a key chunk: policy names and versions allow only its characters)."""
    return f"policy_{name}_{version}"[:64]


def spec_refusal(meta: PolicyMeta, spec: RobotSpec, run: Path | str) -> str | None:
    """Why a checkpoint cannot drive this robot (trained for another robot spec), or None."""
    if meta.robot_spec_hash != spec.hash:
        return (f"{run}: trained for robot spec {meta.robot_name} {meta.robot_spec_hash}; this robot is "
                f"{spec.name} {spec.hash}")
    return None


def deploy_entry(run: Path, name: str, version: str, host: str, compare_with: str | None) -> dict[str, Any]:
    """The manifest entry of a new version: it publishes its commands (the controller follows them only
    once switched to) and compares its actions with the active policy's (its distance, in its stats)."""
    params: dict[str, Any] = {"checkpoint": str(run.resolve()), "name": name}
    if compare_with is not None:
        params["compare_with"] = compare_with
    return {"name": service_name(name, version), "kind": "policy", "host": host, "version": version, "params": params}


def manifest_with(manifest_path: Path, entry: dict[str, Any]) -> str:
    """The manifest's text with one more service: what the host's agent is asked to run."""
    data = yaml.safe_load(manifest_path.read_text())
    data["services"] = [*data.get("services", []), entry]
    return yaml.safe_dump(data, sort_keys=False)


def warmed_up(custom: dict[str, Any]) -> bool:
    """A policy service has made its first inference and its inputs are fresh."""
    return int(custom.get("predictions", 0)) >= 1 and bool(custom.get("inputs_fresh", False))


class Rollout(BaseModel):
    """One switch of the controller made by ``chorus policy deploy``: from ``previous`` to ``deployed``,
    which runs as ``service`` on ``host``."""

    previous: str
    deployed: str
    host: str
    service: str
    at: str
    rolled_back: bool = False


class RolloutHistory:
    """The roll-outs of one robot, kept in a JSON file on the machine that ran them."""

    def __init__(self, path: Path) -> None:
        self.path = path
        try:
            self.rollouts = [Rollout.model_validate(r) for r in json.loads(path.read_text())] if path.exists() else []
        except (json.JSONDecodeError, ValueError) as error:
            raise ValueError(f"{path}: not a roll-out history ({str(error).splitlines()[0]}); move it aside") from None

    def record(self, previous: str, deployed: str, host: str, service: str) -> None:
        self.rollouts.append(Rollout(previous=previous, deployed=deployed, host=host, service=service,
                                     at=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())))
        self._save()

    def last(self) -> Rollout | None:
        """The newest roll-out not yet rolled back."""
        return next((r for r in reversed(self.rollouts) if not r.rolled_back), None)

    def rolled_back(self, rollout: Rollout) -> None:
        rollout.rolled_back = True
        self._save()

    def _save(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.path.write_text(json.dumps([r.model_dump() for r in self.rollouts], indent=1))


def rollback_refusal(rollout: Rollout | None, active: str) -> str | None:
    """Why ``chorus policy rollback`` cannot undo the last roll-out, or None."""
    if rollout is None:
        return "no roll-out to undo (chorus policy deploy records them)"
    if active != rollout.deployed:
        return (f"the controller runs {active}, not {rollout.deployed} (the last roll-out's): switch with chorus swap "
                "instead")
    return None
