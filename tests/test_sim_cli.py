"""`chorus sim render` and `chorus bench sim` from the command line."""

import json

import av
import numpy as np
import pytest
from PIL import Image

from tests.conftest import chorus


@pytest.mark.parametrize("task", ["none", "dishwasher", "wiping"])
def test_render_writes_a_picture_of_each_scene(tmp_path, task):
    out = tmp_path / f"{task}.png"
    result = chorus("sim", "render", str(out), "--task", task, "--width", "160", "--height", "120")
    assert result.returncode == 0, result.stderr
    image = np.asarray(Image.open(out))
    assert image.shape == (120, 160, 3) and image.std() > 5


def test_render_writes_a_video_from_the_head_camera(tmp_path):
    out = tmp_path / "head.mp4"
    result = chorus("sim", "render", str(out), "--task", "none", "--camera", "head_camera", "--seconds", "0.5",
                    "--width", "64", "--height", "64", "--fps", "10")
    assert result.returncode == 0, result.stderr
    with av.open(str(out)) as container:
        frames = [frame.to_ndarray(format="rgb24") for frame in container.decode(video=0)]
    assert len(frames) == 5 and frames[0].shape == (64, 64, 3)


@pytest.mark.parametrize("args, words", [
    (["x.gif"], "write a .png or an .mp4"),
    (["x.mp4"], "a video needs --seconds"),
    (["x.png", "--camera", "nowhere"], "no camera 'nowhere'"),
    (["x.png", "--task", "juggling"], "unknown task 'juggling'"),
    (["x.png", "--width", "5"], "must be within 16..4096"),
])
def test_render_rejects_bad_arguments_clearly(tmp_path, args, words):
    result = chorus("sim", "render", *[str(tmp_path / a) if a.startswith("x.") else a for a in args])
    assert result.returncode == 2 and words in " ".join(result.stderr.split())


def test_bench_sim_reports_a_real_time_factor_for_each_configuration():
    result = chorus("bench", "sim", "--seconds", "0.3", "--json", timeout=300)
    assert result.returncode == 0, result.stderr
    rows = json.loads(result.stdout)
    assert {(r["task"], r["mode"]) for r in rows} == {(t, m) for t in ("dishwasher", "wiping")
                                                       for m in ("physics", "state", "scene", "cameras")}
    assert all(r["real_time_factor"] > 0 for r in rows)
