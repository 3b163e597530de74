"""data.yaml resolution (folders, lists, .txt lists, names forms) and the image -> label path rule."""

from pathlib import Path

import cv2
import numpy as np
import pytest

from gnv2.datasets import label_path_for, load_data_config
from gnv2.utils.errors import ConfigError


def _image(path: Path):
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), np.zeros((8, 8, 3), np.uint8))
    return path


@pytest.fixture()
def layout(tmp_path):
    root = tmp_path / "ds"
    for split, n in (("train", 3), ("val", 2)):
        for i in range(n):
            _image(root / "images" / split / f"{split}{i}.jpg")
    _image(root / "images" / "train" / "sub" / "deep.png")
    (root / "images" / "train" / "notes.md").write_text("not an image")
    return root


def test_folder_splits_resolve_against_path_relative_to_the_yaml(layout):
    (layout / "data.yaml").write_text("path: .\ntrain: images/train\nval: images/val\nnames: [person, cow]\n")
    cfg = load_data_config(layout / "data.yaml")
    assert cfg["path"] == layout.resolve() and cfg["names"] == ["person", "cow"] and cfg["nc"] == 2
    assert [p.name for p in cfg["train"]] == ["deep.png", "train0.jpg", "train1.jpg", "train2.jpg"]
    assert len(cfg["val"]) == 2 and cfg["test"] is None
    assert load_data_config(layout)["train"] == cfg["train"]  # the folder works as well as the file


def test_list_of_folders_txt_list_and_names_mapping(layout, tmp_path):
    (layout / "val.txt").write_text("./images/val/val0.jpg\n\nimages/val/val1.jpg\n")
    cfg_file = tmp_path / "elsewhere" / "data.yaml"
    cfg_file.parent.mkdir()
    cfg_file.write_text(f"path: {layout}\ntrain: [images/train, images/val]\nval: val.txt\n"
                        "names:\n  1: cow\n  0: person\n")
    cfg = load_data_config(cfg_file)
    assert len(cfg["train"]) == 6 and [p.name for p in cfg["val"]] == ["val0.jpg", "val1.jpg"]
    assert cfg["names"] == ["person", "cow"]


@pytest.mark.parametrize("text, message", [
    ("path: .\ntrain: images/train\nval: images/nowhere\nnames: [a]\n", "data.yaml:3 "),
    ("path: .\ntrain: images/train\nnames:\n  0: a\n  2: b\n", "without gaps"),
    ("path: .\ntrain: images/train\nnc: 3\nnames: [a, b]\n", "data.yaml:3: nc=3"),
    ("path: .\ntrain: images/train\n", "missing 'names'"),
    ("path: missing_root\ntrain: images/train\nnames: [a]\n", "data.yaml:1: "),
    ("train: [unclosed\n", "not valid YAML"),
])
def test_bad_configs_name_file_and_line(layout, text, message):
    (layout / "data.yaml").write_text(text)
    with pytest.raises(ConfigError, match=message) as e:
        load_data_config(layout / "data.yaml")
    assert "data.yaml" in str(e.value)


def test_label_path_swaps_images_for_labels_then_looks_beside(tmp_path):
    img = _image(tmp_path / "images" / "train" / "a.jpg")
    assert label_path_for(img) == tmp_path / "labels" / "train" / "a.txt"  # neither exists: the swap
    beside = img.with_suffix(".txt")
    beside.write_text("0 0.5 0.5 0.1 0.1\n")
    assert label_path_for(img) == beside
    swapped = tmp_path / "labels" / "train" / "a.txt"
    swapped.parent.mkdir(parents=True)
    swapped.write_text("")
    assert label_path_for(img) == swapped  # the usual layout wins when both exist
    deep = _image(tmp_path / "images" / "x" / "images" / "b.jpg")
    assert label_path_for(deep) == tmp_path / "images" / "x" / "labels" / "b.txt"  # the last images/ folder
    flat = _image(tmp_path / "flat" / "c.jpg")
    assert label_path_for(flat) == tmp_path / "flat" / "c.txt"
