"""The committed figures, drawn from committed evaluation reports (``chorus figures FIGURES.yaml``).

A figures file lists pictures of ``chorus policy eval --report`` files: stage success bars with their
95 % intervals (one bar per labelled row, a row pooling one or more reports), or the proposal a Choice
Policy executed at each re-plan of one recorded episode (the paper's Fig. 5). Nothing is played again:
the reports keep every episode. Paths in the file are relative to the file's folder.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal, Union

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from episodes.grid_plots import plot_choices, plot_stages


class EvalReport(BaseModel):
    """What a figure reads of a ``chorus policy eval --report`` file."""

    model_config = ConfigDict(extra="ignore")

    task: str
    seed: int
    episodes: int = Field(ge=1)
    stages: dict[str, int]
    outcomes: list[dict] = Field(min_length=1)
    execute_steps: int | None = None
    ood: str = "none"
    selection: str = "score"

    @property
    def condition(self) -> str:
        if self.ood != "none":
            return f"ood_{self.ood}"
        return "in_distribution" if self.selection == "score" else f"select_{self.selection}"


def _png_name(out: str) -> str:
    if "/" in out or not out.endswith(".png"):
        raise ValueError(f"out must be a file name ending in .png (written into the images folder), got {out!r}")
    return out


class StagesFigure(BaseModel):
    model_config = ConfigDict(extra="forbid")

    kind: Literal["stages"]
    out: str = Field(description="PNG file name, in the images folder")
    title: str
    rows: dict[str, list[Path]] = Field(min_length=1, description="bar label -> reports pooled into it")

    _out = field_validator("out")(_png_name)

    @field_validator("rows", mode="before")
    @classmethod
    def _one_or_many(cls, rows: object) -> object:
        return {k: v if isinstance(v, list) else [v] for k, v in rows.items()} if isinstance(rows, dict) else rows


class ChoicesFigure(BaseModel):
    model_config = ConfigDict(extra="forbid")

    kind: Literal["choices"]
    out: str
    label: str
    report: Path
    seed: int | None = Field(default=None, description="the episode drawn (default: the report's first success)")

    _out = field_validator("out")(_png_name)


class FiguresFile(BaseModel):
    model_config = ConfigDict(extra="forbid")

    figures: list[Annotated[Union[StagesFigure, ChoicesFigure], Field(discriminator="kind")]] = Field(min_length=1)


def read_report(path: Path) -> EvalReport:
    try:
        return EvalReport.model_validate_json(path.read_text())
    except OSError as error:
        raise ValueError(f"report {path}: {error.strerror}") from None
    except ValidationError as error:
        first = error.errors()[0]
        where = ".".join(str(part) for part in first["loc"]) or "the file"
        raise ValueError(f"report {path}: not a `chorus policy eval --report` file ({where}: {first['msg']})") from None


def stage_rows(figure: StagesFigure, base: Path) -> list[dict]:
    """One summary row (grid.summarize's layout) per label, its reports' episodes pooled."""
    rows = []
    for label, paths in figure.rows.items():
        reports = [read_report(base / path) for path in paths]
        stages = list(reports[0].stages)
        for path, report in zip(paths, reports):
            if (report.task, list(report.stages)) != (reports[0].task, stages):
                raise ValueError(f"{figure.out}: {label}: {path} is a {report.task} report with stages "
                                 f"{list(report.stages)}; {paths[0]} has {reports[0].task}, {stages}")
        seeds = ", ".join(f"{r.seed}-{r.seed + r.episodes - 1}" for r in reports)
        rows.append({"policy": label, "condition": f"seeds {seeds}", "skipped": "", "head": None,
                     "episodes": sum(r.episodes for r in reports), "of": sum(r.episodes for r in reports),
                     "stages": {s: sum(r.stages[s] for r in reports) for s in stages}})
    return rows


def choices_row(figure: ChoicesFigure, base: Path) -> tuple[dict, int]:
    """The episode's results row (grid's layout) and the steps executed of each chunk."""
    report = read_report(base / figure.report)
    if report.execute_steps is None:
        raise ValueError(f"report {figure.report}: no execute_steps recorded, so re-plans cannot be timed")
    if figure.seed is None:
        outcome = next((o for o in report.outcomes if o.get("success")), None)
        if outcome is None:
            raise ValueError(f"report {figure.report}: no successful episode; name one with seed")
    else:
        outcome = next((o for o in report.outcomes if o.get("seed") == figure.seed), None)
        if outcome is None:
            raise ValueError(f"report {figure.report}: no episode of seed {figure.seed}")
    return {"policy": figure.label, "condition": report.condition, "seed": outcome["seed"], "outcome": outcome}, \
        report.execute_steps


def draw(figures: FiguresFile, base: Path, images: Path) -> list[Path]:
    """Every figure of the file into ``images``; report paths are relative to ``base``."""
    written = []
    for figure in figures.figures:
        if isinstance(figure, StagesFigure):
            written.append(plot_stages(stage_rows(figure, base), images / figure.out, figure.title))
        else:
            row, execute_steps = choices_row(figure, base)
            written.append(plot_choices(row, execute_steps, images / figure.out))
    return written
