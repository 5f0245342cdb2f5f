import subprocess
import sys

import pytest
import yaml

from robots import DEFAULT_SPEC_PATH, default_spec, load_spec
from schemas.config_files import ConfigError


def test_default_robot_has_the_paper_layout():
    spec = default_spec()
    sizes = {group: len(joints) for group, joints in spec.groups.items()}
    assert sizes == {"left_leg": 6, "right_leg": 6, "waist": 3, "head": 3, "left_arm": 7, "right_arm": 7,
                     "left_hand": 6, "right_hand": 6}
    assert spec.num_joints == 44 and spec.num_upper_body == 29 and spec.num_legs == 12
    assert [spec.joint_names[i] for i in spec.upper_body_indices[:3]] == ["head_yaw", "head_pitch", "head_roll"]
    assert {c.name for c in spec.cameras} == {"head_rgb", "head_depth", "left_wrist_rgb", "right_wrist_rgb"}


def test_hash_is_stable_across_processes():
    code = "from robots import default_spec; print(default_spec().hash)"
    other = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert other == default_spec().hash and len(other) == 16


def edited_spec(tmp_path, edit):
    data = yaml.safe_load(DEFAULT_SPEC_PATH.read_text())
    edit(data)
    path = tmp_path / "spec.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_hash_changes_with_any_joint_property(tmp_path):
    def loosen(data):
        data["joints"][0]["upper"] += 0.01
    assert load_spec(edited_spec(tmp_path, loosen)).hash != default_spec().hash


@pytest.mark.parametrize("edit, field, words", [
    (lambda d: d["joints"][1].update(name=d["joints"][0]["name"]), "", "duplicate joint names"),
    (lambda d: d["joints"][0].update(default=5.0), "joints[0]", "outside"),
    (lambda d: d["joints"][0].update(lower=1.0, upper=0.0, default=0.5), "joints[0]", "must be below"),
    (lambda d: d["joints"].append(dict(d["joints"][0], name="stray_hip")), "", "not contiguous"),
    (lambda d: d.update(upper_body_groups=["head", "tail"]), "", "groups with no joints: ['tail']"),
    (lambda d: d["joints"][0].update(velocity_limit=-1), "joints[0].velocity_limit", "greater than 0"),
    (lambda d: d["joints"][0].update(colour="red"), "joints[0].colour", "unknown field"),
])
def test_bad_specs_say_file_field_and_problem(tmp_path, edit, field, words):
    path = edited_spec(tmp_path, edit)
    with pytest.raises(ConfigError) as caught:
        load_spec(path)
    text = str(caught.value)
    assert str(path) in text and words in text
    assert any(f == field or f.startswith(field) for f, _ in caught.value.problems)
