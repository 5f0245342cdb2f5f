"""Loading YAML configuration into pydantic models with errors that name the file, the field and what
is allowed. Used for manifests, robot specs and every other file a user writes by hand."""

from __future__ import annotations

from pathlib import Path
from typing import Any, TypeVar

import yaml
from pydantic import BaseModel, ValidationError

Model = TypeVar("Model", bound=BaseModel)


class ConfigError(ValueError):
    """A configuration file is unreadable or invalid. ``problems`` holds (field path, message) pairs."""

    def __init__(self, path: str | Path, problems: list[tuple[str, str]]) -> None:
        self.path = str(path)
        self.problems = problems
        lines = [f"{self.path}: {field}: {message}" if field else f"{self.path}: {message}"
                 for field, message in problems]
        super().__init__("\n".join(lines))


class _StrictLoader(yaml.SafeLoader):
    """SafeLoader that refuses duplicate mapping keys instead of silently keeping the last one."""


def _construct_mapping(loader: _StrictLoader, node: yaml.MappingNode, deep: bool = False) -> dict:
    mapping: dict[Any, Any] = {}
    for key_node, value_node in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in mapping:
            mark = key_node.start_mark
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {key!r} (line {mark.line + 1}, column {mark.column + 1})", mark
            )
        mapping[key] = loader.construct_object(value_node, deep=deep)
    return mapping


_StrictLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


def read_yaml(path: str | Path) -> Any:
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as error:
        raise ConfigError(path, [("", f"cannot read: {error.strerror or error}")]) from error
    try:
        return yaml.load(text, Loader=_StrictLoader)
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
        problem = getattr(error, "problem", None) or str(error)
        raise ConfigError(path, [("", f"malformed YAML: {where}{problem}")]) from error


def field_path(loc: tuple[Any, ...]) -> str:
    """('services', 1, 'rates', 'loop') -> 'services[1].rates.loop'"""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += f".{part}" if out else str(part)
    return out


def problems_of(error: ValidationError, prefix: tuple[Any, ...] = ()) -> list[tuple[str, str]]:
    problems = []
    for item in error.errors(include_url=False):
        # Drop pydantic's internal tags for function validators from the location.
        loc = tuple(p for p in item["loc"] if not (isinstance(p, str) and p.startswith("function-")))
        message = item["msg"]
        if item["type"] == "extra_forbidden":
            message = "unknown field"
        problems.append((field_path(prefix + loc), message))
    return problems


def validate_file_data(model: type[Model], data: Any, path: str | Path) -> Model:
    try:
        return model.model_validate(data)
    except ValidationError as error:
        raise ConfigError(path, problems_of(error)) from None


def load_yaml_model(model: type[Model], path: str | Path) -> Model:
    data = read_yaml(path)
    if data is None:
        raise ConfigError(path, [("", "file is empty")])
    return validate_file_data(model, data, path)
