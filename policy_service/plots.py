"""Training curves of policy runs as one PNG: training loss and validation MSE per epoch for every run,
and for each Choice run the share of validation windows each proposal head wins (a head that never wins
is a wasted proposal; one that wins everything is a BC policy with extra steps)."""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only, never a window
import matplotlib.pyplot as plt  # noqa: E402

METRICS_FILE = "metrics.jsonl"


def read_metrics(run: Path) -> list[dict]:
    """The run's epochs in order, the latest line of each (a resumed run may repeat epochs)."""
    path = run / METRICS_FILE
    if not path.is_file():
        raise ValueError(f"{run}: no {METRICS_FILE} (is it a run directory of chorus train?)")
    by_epoch: dict[int, dict] = {}
    for number, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
            by_epoch[int(row["epoch"])] = row
        except (ValueError, KeyError, TypeError) as error:
            raise ValueError(f"{path}:{number}: not an epoch's metrics ({error})") from None
    if not by_epoch:
        raise ValueError(f"{path}: no epochs yet")
    return [by_epoch[e] for e in sorted(by_epoch)]


def _label(run: Path) -> str:
    return "/".join(run.parts[-2:])  # runs/<data>/<policy>: the policy's name alone repeats across datasets


def plot_runs(runs: list[Path], out: Path) -> Path:
    """Write the curves of ``runs`` to ``out`` (PNG) and return it."""
    metrics = {run: read_metrics(run) for run in runs}
    choice = [run for run, rows in metrics.items() if "val_win_rate" in rows[-1]]
    columns = 2 + len(choice)
    figure, axes = plt.subplots(1, columns, figsize=(5 * columns, 4), squeeze=False)
    loss, validation = axes[0][0], axes[0][1]
    for run, rows in metrics.items():
        epochs = [r["epoch"] for r in rows]
        loss.plot(epochs, [r["train_loss"] for r in rows], marker=".", label=_label(run))
        validation.plot(epochs, [r.get("val_mse", float("nan")) for r in rows], marker=".", label=_label(run))
    for axis, title in ((loss, "training loss"), (validation, "validation MSE (normalised actions)")):
        axis.set_yscale("log")
        axis.set_xlabel("epoch")
        axis.set_title(title)
        axis.grid(alpha=0.3)
        axis.legend(fontsize=8)
    for axis, run in zip(axes[0][2:], choice):
        rows = metrics[run]
        shares = list(zip(*(r["val_win_rate"] for r in rows)))
        axis.stackplot([r["epoch"] for r in rows], shares, labels=[f"head {k}" for k in range(len(shares))])
        axis.set_ylim(0, 1)
        axis.set_xlabel("epoch")
        axis.set_title(f"{_label(run)}: validation windows each head wins")
        axis.legend(fontsize=8, loc="upper left")
    figure.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(out, dpi=100)
    plt.close(figure)
    return out
