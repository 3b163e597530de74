"""Roboflow's export layout: data.yaml beside train/ valid/ test/, each with images/ and labels/, and split
paths written as ``../train/images`` (meant from inside the dataset folder)."""

from pathlib import Path

import cv2
import numpy as np
import pytest

from gnv2.datasets import build_dataloader, label_path_for, load_data_config
from gnv2.utils.errors import ConfigError

ROBOFLOW_YAML = """train: ../train/images
val: ../valid/images
test: ../test/images

nc: 2
names: ['cow', 'person']

roboflow:
  workspace: barn
  project: cows
  version: 3
"""


def roboflow_export(root: Path, yaml_text=ROBOFLOW_YAML):
    """What a Roboflow "YOLOv8" download unpacks to, with one labelled cow per image."""
    for split, n in (("train", 3), ("valid", 2), ("test", 1)):
        for i in range(n):
            image = root / split / "images" / f"{split}_{i}.jpg"
            image.parent.mkdir(parents=True, exist_ok=True)
            cv2.imwrite(str(image), np.full((32, 32, 3), 40 * i, np.uint8))
            label = root / split / "labels" / f"{split}_{i}.txt"
            label.parent.mkdir(parents=True, exist_ok=True)
            label.write_text("0 0.5 0.5 0.25 0.5\n")
    (root / "data.yaml").write_text(yaml_text)
    return root / "data.yaml"


def test_roboflow_relative_paths_resolve_inside_the_dataset_folder(tmp_path):
    data = roboflow_export(tmp_path / "cows.v3i.yolov8")
    cfg = load_data_config(data)
    root = (tmp_path / "cows.v3i.yolov8").resolve()
    assert [p.relative_to(root).as_posix() for p in cfg["train"]] == [f"train/images/train_{i}.jpg" for i in range(3)]
    assert [p.parent.relative_to(root).as_posix() for p in cfg["val"]] == ["valid/images"] * 2
    assert len(cfg["test"]) == 1 and cfg["names"] == ["cow", "person"]
    assert label_path_for(cfg["val"][0]) == root / "valid" / "labels" / "valid_0.txt"
    loader = build_dataloader(cfg["val"], cfg["names"], 32, 2, augment=False, hyp={}, workers=0, shuffle=False)
    targets = next(iter(loader))["targets"]
    assert targets.shape == (2, 6) and targets[:, 1].tolist() == [0.0, 0.0]  # the labels were found and read


def test_a_literal_parent_path_that_exists_wins(tmp_path):
    """A project that really keeps its images one folder up (data.yaml in configs/) is read as written."""
    roboflow_export(tmp_path / "project")
    yaml_file = tmp_path / "project" / "configs" / "data.yaml"
    yaml_file.parent.mkdir()
    yaml_file.write_text(ROBOFLOW_YAML)
    (yaml_file.parent / "train" / "images").mkdir(parents=True)  # a decoy the literal path does not reach
    cfg = load_data_config(yaml_file)
    assert cfg["train"][0].parent.resolve() == (tmp_path / "project" / "train" / "images").resolve()


def test_neither_path_found_names_both(tmp_path):
    data = roboflow_export(tmp_path / "ds", ROBOFLOW_YAML.replace("../valid/images", "../validation/images"))
    with pytest.raises(ConfigError, match=r"data.yaml:2 .*'\.\./validation/images' not found .*ds/validation/images"):
        load_data_config(data)
