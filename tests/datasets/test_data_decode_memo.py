"""Without the image cache each process keeps its recent decodes: fewer decodes, the same batches."""

import numpy as np
import pytest
import torch

from gnv2.datasets import build_dataloader, generate, load_data_config
from gnv2.datasets import image_cache, loader as loader_module
from gnv2.datasets.image_cache import DecodeMemo, memo_capacity


@pytest.fixture(scope="module")
def synth(tmp_path_factory):
    return load_data_config(generate(tmp_path_factory.mktemp("memo") / "barn", n=20, imgsz=96, seed=4))


def _counting(dataset):
    """Count the decodes of ``dataset`` (files read and decoded, not memo or cache hits)."""
    calls = []
    decode = dataset.decode
    dataset.decode = lambda i: (calls.append(i), decode(i))[1]
    return calls


def _epochs(loader, n=2):
    out = []
    for epoch in range(n):
        loader.dataset.set_epoch(epoch)
        out += [(b["images"], b["targets"]) for b in loader]
    return out


def test_memo_keeps_the_last_images_and_drops_the_least_recently_used():
    decoded = []
    memo = DecodeMemo(2)

    def decode(i):
        decoded.append(i)
        return np.full((2, 2, 3), i, np.uint8)

    for i in (0, 1, 0, 2, 0, 1):
        assert memo.get(i, decode)[0, 0, 0] == i
    assert decoded == [0, 1, 2, 1]  # 1 was the least recently used when 2 came in
    assert not memo.get(0, decode).flags.writeable


def test_memo_capacity_shrinks_to_the_memory_auto_may_use(monkeypatch):
    monkeypatch.setattr(image_cache, "available_bytes", lambda: 4 * 1000 * 1000)
    assert memo_capacity(128, image_bytes=1000, processes=2) == 128
    assert memo_capacity(128, image_bytes=100_000, processes=2) == 5  # a quarter of 4 MB over 2 x 100 kB
    monkeypatch.setattr(image_cache, "available_bytes", lambda: None)
    assert memo_capacity(128, image_bytes=100_000, processes=2) == 128


def test_memo_decodes_each_image_once_and_batches_equal_the_uncached_and_the_cached_ones(synth, monkeypatch):
    kw = dict(augment=True, hyp={}, seed=3, workers=0, cache="none")
    memo = build_dataloader(synth["train"], synth["names"], 64, 4, **kw)
    n = len(memo.dataset)
    assert memo.dataset.memo.capacity == n  # 8 batches of 4 hold the whole 16-image split
    decodes = _counting(memo.dataset)
    got = _epochs(memo)
    assert sorted(decodes) == list(range(n))  # 2 epochs of mosaics (8 reads per image), one decode each

    monkeypatch.setattr(loader_module, "MEMO_BATCHES", 0)
    plain = build_dataloader(synth["train"], synth["names"], 64, 4, **kw)
    assert plain.dataset.memo.capacity == 0
    plain_decodes = _counting(plain.dataset)
    want = _epochs(plain)
    assert len(plain_decodes) >= 4 * 2 * n  # each mosaic decodes its 4 tiles
    cached = build_dataloader(synth["train"], synth["names"], 64, 4, **dict(kw, cache="ram"))
    assert cached.dataset.images is not None and cached.dataset.memo.capacity == 0
    for other in (want, _epochs(cached)):
        assert len(got) == len(other)
        assert all(torch.equal(a[0], b[0]) and torch.equal(a[1], b[1]) for a, b in zip(got, other))


def test_val_loader_keeps_no_memo(synth):
    loader = build_dataloader(synth["val"], synth["names"], 64, 2, augment=False, cache="none")
    assert loader.dataset.memo.capacity == 0


def test_collate_refuses_items_of_different_sizes(synth):
    loader = build_dataloader(synth["val"], synth["names"], 64, 2, augment=False, cache="none")
    items = [loader.dataset[0], dict(loader.dataset[1], image=np.zeros((32, 64, 3), np.uint8))]
    with pytest.raises(ValueError, match="expected"):
        loader.collate_fn(items)
