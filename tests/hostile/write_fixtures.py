"""The inputs of the output and write-fault tests, built once per module: tiny everything.

An untrained yolov8n saved with ``save_weights``, folders of 64 px frames (one with clashing names),
a 6-image synthetic dataset, a two-image COCO folder and symlinks to three of them. ``fill`` puts
their paths into a case's argv.
"""

import json
import os
from pathlib import Path

import numpy as np

from gnv2.datasets.imageio import encode_image
from gnv2.datasets.synth import generate
from gnv2.models import build_model
from gnv2.models.io import save_weights

NAMES = ["person", "cow"]


def frame(seed, size=64, suffix=".png"):
    """Encoded bytes of a noise frame (noise: a JPEG of it stays big, so its write takes a while)."""
    pixels = np.random.default_rng(seed).integers(0, 256, (size, size, 3), dtype=np.uint8)
    return encode_image(pixels, suffix)


def write_frames(folder: Path, names, size=64):
    for i, name in enumerate(names):
        path = folder / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(frame(i, size, Path(name).suffix))
    return folder


def coco_folder(root: Path):
    root.mkdir(parents=True)
    write_frames(root, ["a.jpg", "b.jpg"])
    images = [{"id": i, "file_name": n, "width": 64, "height": 64} for i, n in enumerate(["a.jpg", "b.jpg"], 1)]
    annotations = [{"id": 1, "image_id": 1, "category_id": 1, "bbox": [8, 8, 20, 20], "iscrowd": 0}]
    categories = [{"id": 1, "name": "person"}, {"id": 2, "name": "cow"}]
    (root / "instances_train.json").write_text(json.dumps({"images": images, "annotations": annotations,
                                                            "categories": categories}))
    return root


def make_env(root: Path) -> dict:
    env = {"root": root}
    env["pt"] = save_weights(build_model("yolov8n", nc=2, names=NAMES), root / "w.pt")
    env["frames"] = write_frames(root / "frames", ["f0.png", "f1.jpg", "sub/f2.png"])
    env["clash"] = write_frames(root / "clash", ["a.jpg", "a.png", "cam1/b.jpg", "cam2/b.jpg", "c.jpg"])
    env["data"] = generate(root / "synth", n=6, imgsz=64, seed=0)
    env["synth"] = env["data"].parent
    env["coco"] = coco_folder(root / "coco")
    for name in ("frames", "synth", "coco"):
        link = root / f"{name}_link"
        os.symlink(env[name], link)
        env[f"{name}_link"] = link
    return env


def fill(argv, env, out):
    """``argv`` with ``{key}`` replaced by the env's paths and ``{out}`` by ``out``."""
    values = {k: str(v) for k, v in env.items()}
    values["out"] = str(out)
    return [a.format(**values) for a in argv]
