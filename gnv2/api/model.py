"""``gnv2.Model``: what a reference user reaches for first, ``Model("yolov8n.yaml").train(data=...)``, on one
object whose every verb is the function the CLI calls; the object only routes and remembers its model.

- ``Model(spec)``: a zoo name (``yolov8n``), a model YAML (``yolov8n.yaml``), a gnv2 ``.pt`` or an export
  (``.onnx``, ``.engine``, ...). ``.spec`` is what it stands for now.
- ``.train(data, **settings) -> Path``: ``gnv2.train.train``, every key of configs/train/default.yaml a
  keyword; returns the run folder. Afterwards the Model stands for that run's ``weights/best.pt``
  (``.spec``), ``.run_dir`` is the folder, and val / predict / export use those weights.
- ``.val(data, **settings) -> dict``: ``gnv2.eval.validate_weights``; the dict ``gnv2 val --json`` prints
  (mAP50, mAP50-95, P, R, per_class).
- ``.predict(source, **settings) -> list``: ``gnv2.runtime.predict.predict`` for anything ``--source`` takes;
  the records it writes as JSON, one per image or frame (``echo=print``: the CLI's line per image and speed
  line; without ``out`` a new ``runs/predict/exp*`` per call). A BGR array (or a list of them) goes to a
  ``Detector`` instead and gives a ``Detections`` per array, writing nothing.
- ``.export(format="onnx", **settings) -> Path``: ``gnv2.export.export``; the file written (parity-checked).
"""

from pathlib import Path

import numpy as np


class Model:
    """One model and the four verbs on it; see the module docstring for what each returns."""

    def __init__(self, model="yolov8n"):
        self.spec = model if not isinstance(model, (str, Path)) else str(model)
        self.run_dir = None

    def __repr__(self):
        return f"Model({self.spec!r})"

    def train(self, data=None, **settings) -> Path:
        from gnv2.train import train

        self.run_dir = Path(train(self.spec, data, **settings))
        self.spec = str(self.run_dir / "weights" / "best.pt")
        return self.run_dir

    def val(self, data, **settings) -> dict:
        from gnv2.eval.validate import validate_weights

        return validate_weights(self.spec, data, **settings).as_dict()

    def predict(self, source, **settings) -> list:
        if is_frames(source):
            from gnv2.runtime.detector import Detector

            frames = [source] if isinstance(source, np.ndarray) else list(source)
            return Detector(self.spec, **settings).detect_batch(frames)
        from gnv2.runtime.predict import predict

        return predict(self.spec, source, **settings)

    def export(self, format="onnx", **settings) -> Path:
        from gnv2.export import export

        return Path(export(self.spec, format, **settings))


def is_frames(source) -> bool:
    """An image array, or a list or tuple of them (not a path, a camera index or a URL)."""
    if isinstance(source, np.ndarray):
        return True
    return isinstance(source, (list, tuple)) and len(source) > 0 and all(isinstance(f, np.ndarray) for f in source)
