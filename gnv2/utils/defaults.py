"""The one source of every training, augmentation and validation default: configs/train/default.yaml.

augment, eval and train all read their defaults here (not from gnv2.train, which they must not import),
so no module keeps a copy of a value that could drift from the file users read.
"""

from pathlib import Path

import yaml

DEFAULT_CONFIG = Path(__file__).resolve().parents[1] / "configs" / "train" / "default.yaml"
DEPLOY_DEFAULTS = Path(__file__).resolve().parents[1] / "configs" / "deploy" / "defaults.yaml"
TRAIN_KEY_ALIASES = {"project": "out"}  # the reference's name -> the training key (a flag, keyword or YAML key)


def load_defaults() -> dict:
    """A fresh dict of configs/train/default.yaml (callers may change it)."""
    return yaml.safe_load(DEFAULT_CONFIG.read_text())


def load_deploy_defaults() -> dict:
    """A fresh dict of configs/deploy/defaults.yaml: imgsz, conf, iou, max_det where a model file says none
    (the deploy card's fallbacks; the exporter, the runtime and the CLI's help all read them here)."""
    return yaml.safe_load(DEPLOY_DEFAULTS.read_text())
