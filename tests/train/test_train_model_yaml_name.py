"""``train model=yolov8n.yaml`` from a folder without that file builds yolov8n from scratch, as the reference
does (issue 21); it used to stop at "model YAML not found"."""

import yaml

from gnv2.models.io import load_weights
from gnv2.train import train

from tiny_recipe import TINY


def test_train_from_zoo_name_dot_yaml_outside_a_checkout(tiny_data, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    run = train("yolov8n.yaml", tiny_data, out=tmp_path / "runs", name="a", **TINY)
    model, _ = load_weights(run / "weights" / "last.pt")
    assert model.yaml["scale"] == "n" and model.nc == 2 and model.model_name == "yolov8n"
    assert sum(p.numel() for p in model.parameters()) == 3011238  # yolov8n at 2 classes
    assert yaml.safe_load((run / "args.yaml").read_text())["model"] == "yolov8n.yaml"
