"""`train --fraction F` (the reference's key): the first share of the training images, in the set's order;
validation keeps its whole split; a share outside (0, 1] is one line."""

import pytest
from tiny_recipe import TINY

from gnv2.train.config import resolve_config
from gnv2.train.trainer import Trainer
from gnv2.utils.errors import ConfigError


def trainer_for(tiny_data, tmp_path, **overrides):
    trainer = Trainer("yolov8n", tiny_data, resolve_config(**dict(TINY, out=str(tmp_path), **overrides)))
    trainer.before_train()
    return trainer


def test_fraction_trains_on_the_first_share_and_validates_on_all(tiny_data, tmp_path, capsys):
    whole = trainer_for(tiny_data, tmp_path / "a")
    part = trainer_for(tiny_data, tmp_path / "b", fraction=0.25)
    full, first = whole.train_loader.dataset, part.train_loader.dataset
    assert len(full) == 32 and first.files == full.files[:8]
    assert all((a == b).all() for a, b in zip(first.labels, full.labels[:8]))
    assert len(part.train_loader) == 2  # batch 4
    assert part.val_loader.dataset.files == whole.val_loader.dataset.files
    assert "fraction 0.25: training on the first 8 of 32 images (validation on all of its split)" in \
        capsys.readouterr().out
    tiny = trainer_for(tiny_data, tmp_path / "c", fraction=0.001)
    assert len(tiny.train_loader.dataset) == 1  # never an empty set


@pytest.mark.parametrize("value", [0, 1.5, -0.2])
def test_a_share_outside_zero_to_one_is_refused(value):
    with pytest.raises(ConfigError, match=rf"fraction {value}: the share of the training images to train on, in \(0, 1\]"):
        resolve_config(fraction=value)
