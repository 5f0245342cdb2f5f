"""Pick seeds by the scene they draw: `chorus collect --where plate_y<-0.09` records demonstrations
where a policy is weak without playing the episodes it would throw away. A seed's scene is the task's
reset draw, so it is known after a reset, before a single physics step."""
from __future__ import annotations

import operator
import re
from dataclasses import dataclass
from typing import Callable

OPERATORS: dict[str, Callable[[float, float], bool]] = {
    "<=": operator.le, ">=": operator.ge, "==": operator.eq, "!=": operator.ne, "<": operator.lt, ">": operator.gt}
_CONDITION = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_]*)\s*(<=|>=|==|!=|<|>)\s*(\S+)\s*$")


@dataclass(frozen=True)
class SceneCondition:
    key: str
    op: str
    value: float | str

    def holds(self, scene: dict) -> bool:
        drawn = scene[self.key]
        if isinstance(self.value, str):
            if self.op not in ("==", "!="):
                raise ValueError(f"--where {self}: a text value compares only with == or !=")
            return OPERATORS[self.op](str(drawn), self.value)
        return OPERATORS[self.op](float(drawn), self.value)

    def __str__(self) -> str:
        return f"{self.key}{self.op}{self.value}"


def parse_condition(text: str) -> SceneCondition:
    """'plate_y<-0.09' or 'plate_colour==red'."""
    match = _CONDITION.match(text)
    if match is None:
        raise ValueError(f"--where {text!r}: expected KEY OP VALUE with OP one of {', '.join(OPERATORS)}, "
                         "e.g. plate_y<-0.09")
    key, op, raw = match.groups()
    try:
        value: float | str = float(raw)
    except ValueError:
        value = raw
    return SceneCondition(key, op, value)


def matching_seeds(task: str, first_seed: int, count: int, conditions: list[SceneCondition],
                   scans_per_seed: int = 1000) -> list[int]:
    """The first ``count`` seeds from ``first_seed`` on whose scene draw meets every condition. A
    condition met by fewer than one seed in ``scans_per_seed`` is taken for a mistake (a reset costs
    about half a millisecond)."""
    from robots import DEFAULT_SPEC_PATH, default_spec
    from sim_service.simulation import Simulation
    from sim_service.tasks import TASKS

    spec = default_spec()
    sim = Simulation(spec, DEFAULT_SPEC_PATH, TASKS[task].variant, TASKS[task](spec))
    seeds: list[int] = []
    max_scanned = scans_per_seed * count
    for seed in range(first_seed, first_seed + max_scanned):
        scene = sim.reset(seed)
        unknown = [c.key for c in conditions if c.key not in scene]
        if unknown:
            raise ValueError(f"--where: the {task} scene draws no {', '.join(unknown)}; it draws "
                             + ", ".join(sorted(k for k in scene if k != "seed")))
        if all(c.holds(scene) for c in conditions):
            seeds.append(seed)
            if len(seeds) == count:
                return seeds
    raise ValueError(f"--where {' '.join(map(str, conditions))}: only {len(seeds)} of seeds {first_seed}-"
                     f"{first_seed + max_scanned - 1} match, {count} asked for")
