"""Pictures of an evaluation grid's results: each stage's success per cell as bars with their 95 %
intervals (the paper's tables), and for a Choice Policy which proposal the score selected at each re-plan
through one rollout, with the task's stages marked (the paper's Fig. 5)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only, never a window
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from episodes.grid import Cell  # noqa: E402
from policy_service.checkpoint import PolicyMeta  # noqa: E402
from policy_service.cli import wilson_interval  # noqa: E402

DRIVER_HZ = 20.0


def plot_stages(summary: list[dict], out: Path, title: str) -> Path:
    """Grouped bars: one group per stage, one bar per played cell, with the Wilson 95 % interval."""
    played = [row for row in summary if row["episodes"] and not row["skipped"]]
    if not played:
        raise ValueError("no cell has played episodes yet")
    stages = list(played[0]["stages"])
    width = 0.8 / len(played)
    figure, axis = plt.subplots(figsize=(max(6.0, 1.6 * len(stages) * len(played) ** 0.5), 4))
    for k, row in enumerate(played):
        n = row["episodes"]
        rates = np.array([row["stages"][s] / n for s in stages])
        bounds = np.array([wilson_interval(row["stages"][s], n) for s in stages])
        x = np.arange(len(stages)) - 0.4 + (k + 0.5) * width
        axis.bar(x, rates, width, yerr=[rates - bounds[:, 0], bounds[:, 1] - rates], capsize=3,
                 label=f"{row['policy']} / {row['condition']} (N={n})")
        for xi, top, stage in zip(x, bounds[:, 1], stages):  # the count above its interval
            axis.text(xi, top + 0.01, f"{row['stages'][stage]}/{n}", ha="center", va="bottom", fontsize=7)
    axis.set_xticks(np.arange(len(stages)), stages)
    axis.set_ylim(0, 1.1)
    axis.set_ylabel("episodes reaching the stage")
    axis.set_title(title)
    # Below the axes: a legend inside would cover the bars of the first stages, where rates are highest.
    axis.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.09), ncol=min(len(played), 2), frameon=False)
    axis.grid(axis="y", alpha=0.3)
    return _save(figure, out)


def plot_choices(row: dict, execute_steps: int, out: Path) -> Path:
    """The proposal executed at each prediction of one rollout (a results-file row) against time, with a
    line where each stage was reached."""
    outcome = row["outcome"]
    chosen = outcome["chosen"]
    if not chosen:
        raise ValueError(f"{row['policy']} / {row['condition']} seed {row['seed']}: no proposals recorded "
                         "(not a Choice Policy?)")
    times = np.arange(len(chosen)) * execute_steps / DRIVER_HZ
    figure, axis = plt.subplots(figsize=(8, 3))
    axis.step(times, chosen, where="post", color="tab:blue")
    axis.scatter(times, chosen, s=8, color="tab:blue")
    moments: dict[float, list[str]] = {}  # the last stage and success come at the same instant
    for stage, at in outcome["stages"].items():
        moments.setdefault(round(at, 2), []).append(stage)
    for at, names in moments.items():
        axis.axvline(at, color="tab:red" if "failure" in names else "tab:green", alpha=0.6)
        axis.text(at, max(chosen) + 0.3, ", ".join(names), rotation=90, va="bottom", fontsize=7)
    axis.set_yticks(range(max(chosen) + 1))
    axis.set_ylim(-0.5, max(chosen) + 1.8)
    axis.set_xlabel("simulated time (s)")
    axis.set_ylabel("executed proposal")
    axis.set_title(f"{row['policy']} / {row['condition']}, seed {row['seed']}: "
                   f"{'success' if outcome['success'] else 'no success'}")
    return _save(figure, out)


def plot_grid(grid_cells: list[Cell], summary: list[dict], done: list[dict], directory: Path, title: str) -> list[Path]:
    """stages.png, and choices_<policy>_<condition>.png of the first played episode of each Choice cell
    that selects by score (the ablations' choices are not the score's)."""
    written = [plot_stages(summary, directory / "stages.png", title)]
    for cell in grid_cells:
        rows = sorted((r for r in done if (r["policy"], r["condition"]) == (cell.policy, cell.condition)),
                      key=lambda r: r["seed"])
        if cell.config is not None and cell.config.selection == "score" and rows and rows[0]["outcome"]["chosen"]:
            written.append(plot_choices(rows[0], _execute_steps(cell), directory / f"choices_{cell.policy}_{cell.condition}.png"))
    return written


def _execute_steps(cell: Cell) -> int:
    if cell.config.execute_steps is not None:
        return cell.config.execute_steps
    return PolicyMeta.model_validate_json((cell.config.policy / "policy.json").read_text()).config.execute_steps


def _save(figure: plt.Figure, out: Path) -> Path:
    figure.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(out, dpi=100)
    plt.close(figure)
    return out
