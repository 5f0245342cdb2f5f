"""What a run leaves for people: the evaluation as a Markdown table and the learning curve as a PNG
(drawn with Pillow, which the project already depends on, so no plotting library is needed)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from locomotion_service.training.evaluate import summary


def format_evaluation(result: dict) -> str:
    lines = []
    for name, title in (("training", "training simulator (5 ms, implicit PD, nominal mass and friction)"),
                        ("sim_to_sim", "sim-to-sim (full robot, 1 ms, explicit PD, mass and friction x0.9/x1.1)"),
                        ("stack", "the stack's simulator (full robot, 2 ms, implicit PD, mass and friction x0.9/x1.1)")):
        if name not in result:
            continue
        section = result[name]
        lines += [f"**{title}**", "", "| vx | vy | yaw | move | RMSE vx (m/s) | RMSE vy (m/s) | RMSE yaw (rad/s) | mean yaw rate (rad/s) | falls |",
                  "|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for row in section["tracking"]:
            vx, vy, yaw, move = row["command"]
            mean_yaw = f"{row['mean_yaw']:+.3f}" if "mean_yaw" in row else "-"  # evaluations before it had none
            lines.append(f"| {vx:+.1f} | {vy:+.1f} | {yaw:+.1f} | {int(move)} | {row['rmse_vx']:.3f} | "
                         f"{row['rmse_vy']:.3f} | {row['rmse_yaw']:.3f} | {mean_yaw} | {row['falls']}/{row['runs']} |")
        s = summary(section["tracking"])
        push = section["push_n"]
        stand = section["stand"]
        lines += ["", f"mean over the moving commands: {s['rmse_lin']:.3f} m/s (vx, vy together), "
                      f"{s['rmse_yaw']:.3f} rad/s; falls {s['falls']}",
                  "largest 0.1 s push survived standing: " + ", ".join(f"{k} {v:.0f} N" for k, v in push.items()),
                  f"stand drift over {stand['seconds']:.0f} s: {stand['drift_m'] * 100:.1f} cm, "
                  f"{np.degrees(stand['yaw_drift_rad']):.1f} deg yaw (falls {stand['falls']})"]
        for key in ("stopping", "stopping_settled"):
            if key in section:
                stop = section[key]
                settle = f", {stop['settle_s']:.2f} s of steps in place" if stop.get("settle_s") else ""
                lines.append(f"stopping (each moving command walked 1-2.5 s{settle}, then a stand command for "
                             f"{stop['stand_s']:.0f} s): {stop['falls_after_stop']} of {stop['runs']} fell after "
                             f"the stop ({stop['falls_walking']} before it)")
        if "stand_reaching" in section:
            reach = section["stand_reaching"]
            lines.append(f"the same with the right arm held out forward: {reach['drift_m'] * 100:.1f} cm, "
                         f"{np.degrees(reach['yaw_drift_rad']):.1f} deg yaw (falls {reach['falls']})")
        lines.append("")
    if "random_commands" in result:
        r = result["random_commands"]
        lines.append(f"random commands (training simulator, randomised mass and friction, no pushes): {r['falls']} "
                     f"falls in {r['minutes']:.1f} robot-minutes ({r['falls_per_minute']:.2f} per minute)")
    if "export_max_abs_difference" in result:
        lines.append(f"exported policy against the training actor: max |difference| "
                     f"{result['export_max_abs_difference']:.2e} rad")
    return "\n".join(lines)


WIDTH, HEIGHT, MARGIN = 960, 640, 70
PANELS = (("episode_length_s", "episode length (s, before a fall or the 20 s time-out)"),
          ("tracking", "velocity tracking reward (0..1, exp kernel of the error)"))


def reward_weights(run: Path, iteration: int) -> dict:
    """The reward weights in force at ``iteration``: the run's config (its last stage's) with the
    stages that began after ``iteration`` undone (stages.jsonl records what each one replaced)."""
    weights = dict(json.loads((run / "config.json").read_text())["reward"])
    stages_path = run / "stages.jsonl"
    stages = [json.loads(line) for line in stages_path.read_text().splitlines() if line.strip()] \
        if stages_path.is_file() else []
    for stage in reversed(stages):
        if stage["from_iteration"] >= iteration:
            weights.update(stage.get("replaced", {}).get("reward", {}))
    return weights


def _series(rows: list[dict], key: str, run: Path) -> np.ndarray:
    if key == "tracking":  # the two tracking terms, each divided by the weight it had then
        out = []
        for r in rows:
            w = reward_weights(run, r["iteration"])
            out.append((r["r.lin_vel"] / w["lin_vel"] + r["r.ang_vel"] / w["ang_vel"]) / 2)
        return np.array(out)
    return np.array([np.nan if r[key] is None else r[key] for r in rows], dtype=float)


def _smooth(y: np.ndarray, window: int) -> np.ndarray:
    out = np.empty_like(y)
    for i in range(len(y)):
        part = y[max(0, i - window + 1):i + 1]
        part = part[np.isfinite(part)]
        out[i] = part.mean() if len(part) else np.nan
    return out


def plot_learning_curve(progress: str | Path, out: str | Path) -> list[dict]:
    """Two panels against training wall time, with the sample count on the top axis of each and a
    vertical line where a new stage (stages.jsonl beside the progress file) began. Returns the rows
    plotted (one per iteration)."""
    by_iteration = {}  # after a resume the iterations since the last checkpoint run again: keep the latest
    for line in Path(progress).read_text().splitlines():
        if line.strip():
            row = json.loads(line)
            by_iteration[row["iteration"]] = row
    rows = [by_iteration[i] for i in sorted(by_iteration)]
    if not rows:
        raise ValueError(f"{progress} has no iterations")
    minutes = np.array([r["time_s"] for r in rows]) / 60
    stages_path = Path(progress).parent / "stages.jsonl"
    stage_starts = [json.loads(line)["from_iteration"] for line in stages_path.read_text().splitlines()
                    if line.strip()] if stages_path.is_file() else []
    iterations = np.array([r["iteration"] for r in rows])
    samples = np.array([r["samples"] for r in rows]) / 1e6
    image = Image.new("RGB", (WIDTH, HEIGHT), "white")
    draw = ImageDraw.Draw(image)
    panel_h = (HEIGHT - 2 * MARGIN) // 2
    window = max(1, len(rows) // 100)
    for k, (key, title) in enumerate(PANELS):
        top = MARGIN // 2 + k * (panel_h + MARGIN)
        box = (MARGIN, top + 20, WIDTH - 30, top + 20 + panel_h - 30)
        y = _smooth(_series(rows, key, Path(progress).parent), window)
        finite = y[np.isfinite(y)]
        lo, hi = (0.0, 1.0) if not len(finite) else (min(0.0, finite.min()), max(finite.max(), 1e-6) * 1.05)
        draw.rectangle(box, outline="black")
        draw.text((box[0], top), title, fill="black")
        x0, y0, x1, y1 = box
        t_max = max(minutes[-1], 1e-6)
        for frac in np.linspace(0, 1, 6):
            px = x0 + frac * (x1 - x0)
            draw.line([(px, y1), (px, y1 + 4)], fill="black")
            draw.text((px - 12, y1 + 6), f"{frac * t_max:.0f}", fill="black")
            index = min(int(np.searchsorted(minutes, frac * t_max)), len(rows) - 1)
            draw.text((px - 12, y0 - 14 if k else y0 - 14), "" if frac == 0 else f"{samples[index]:.1f}M", fill="gray")
            py = y1 - frac * (y1 - y0)
            draw.line([(x0 - 4, py), (x0, py)], fill="black")
            draw.text((x0 - 48, py - 6), f"{lo + frac * (hi - lo):.2f}", fill="black")
        for start in stage_starts:
            index = min(int(np.searchsorted(iterations, start)), len(rows) - 1)
            px = x0 + minutes[index] / t_max * (x1 - x0)
            draw.line([(px, y0), (px, y1)], fill=(200, 200, 200), width=1)
            draw.text((px + 3, y0 + 3), f"stage from it {start}", fill="gray")
        points = [(x0 + m / t_max * (x1 - x0), y1 - (v - lo) / (hi - lo) * (y1 - y0))
                  for m, v in zip(minutes, y) if np.isfinite(v)]
        if len(points) > 1:
            draw.line(points, fill=(31, 119, 180), width=2)
        draw.text(((x0 + x1) // 2 - 110, y1 + 20), "training wall time (min); grey: samples", fill="black")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    image.save(out)
    return rows
