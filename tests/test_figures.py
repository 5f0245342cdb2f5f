"""``chorus figures``: the committed figures drawn again from the committed evaluation reports."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image

from episodes.figures import FiguresFile, draw
from schemas.config_files import ConfigError, load_yaml_model
from tests.conftest import ROOT, chorus

FIGURES = ROOT / "docs" / "figures.yaml"
# figsize x 100 dpi: stage bars widen with the stages and rows they hold, the re-plan plot is 8 x 3 inches
SIZES = {"table1_dishwasher.png": (1108, 400), "shipped_choice_policy.png": (1108, 400),
         "shipped_choice_policy_choices.png": (800, 300)}


def test_the_committed_figures_are_drawn_from_the_committed_reports(tmp_path):
    ran = chorus("figures", str(FIGURES), "--images", str(tmp_path))
    assert ran.returncode == 0, ran.stdout + ran.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(SIZES)
    for name, size in SIZES.items():
        with Image.open(tmp_path / name) as drawn, Image.open(ROOT / "docs" / "images" / name) as committed:
            assert drawn.format == "PNG" and drawn.size == committed.size == size
            assert np.asarray(drawn.convert("L")).std() > 10  # bars and text, not a blank canvas


def test_figures_refuse_what_is_not_a_report_and_name_it(tmp_path):
    (tmp_path / "notes.json").write_text(json.dumps({"episodes": 3}))
    report = json.loads((ROOT / "docs/results/dishwasher/bc_corrections.json").read_text())
    (tmp_path / "bc.json").write_text(json.dumps(report))
    for figure, message in (({"kind": "stages", "out": "a.png", "title": "t", "rows": {"x": "notes.json"}},
                             r"notes.json: not a `chorus policy eval --report` file \(task: Field required\)"),
                            ({"kind": "stages", "out": "a.png", "title": "t", "rows": {"x": "gone.json"}},
                             "gone.json: No such file"),
                            ({"kind": "choices", "out": "b.png", "label": "bc", "report": "bc.json"},
                             "no successful episode; name one with seed"),
                            ({"kind": "choices", "out": "b.png", "label": "bc", "report": "bc.json", "seed": 7},
                             "no episode of seed 7")):
        with pytest.raises(ValueError, match=message):
            draw(FiguresFile.model_validate({"figures": [figure]}), tmp_path, tmp_path / "images")
    spec = tmp_path / "figures.yaml"
    spec.write_text("figures:\n  - {kind: stages, out: ../a.png, title: t, rows: {x: bc.json}}\n")
    with pytest.raises(ConfigError, match="out must be a file name ending in .png"):
        load_yaml_model(FiguresFile, spec)
