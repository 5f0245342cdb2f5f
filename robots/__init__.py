"""Robot descriptions: each robot is a folder holding MJCF files and a ``spec.yaml`` (a RobotSpec).

Adding a robot needs no code: write its MJCF (one file per variant, e.g. fixed and free-standing) and a
spec listing its actuated joints in bus order, then point the manifest's ``robot_spec`` at the spec.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from schemas.config_files import ConfigError, load_yaml_model
from schemas.robot_spec import RobotSpec

ROBOTS_DIR = Path(__file__).resolve().parent
DEFAULT_SPEC_PATH = ROBOTS_DIR / "humanoid" / "spec.yaml"


@lru_cache(maxsize=16)
def _load(path: Path) -> RobotSpec:
    return load_yaml_model(RobotSpec, path)


def load_spec(path: str | Path | None = None) -> RobotSpec:
    """The spec at ``path`` (default: the built-in humanoid). Raises ConfigError naming file and field."""
    return _load(Path(path).resolve() if path is not None else DEFAULT_SPEC_PATH)


def default_spec() -> RobotSpec:
    return load_spec(None)


def variant_path(spec_path: str | Path, spec: RobotSpec, variant: str) -> Path:
    """Absolute path of a variant's MJCF, which the spec names relative to its own file."""
    if variant not in spec.variants:
        raise ConfigError(spec_path, [("variants", f"no variant {variant!r}; available: {sorted(spec.variants)}")])
    return Path(spec_path).resolve().parent / spec.variants[variant]
