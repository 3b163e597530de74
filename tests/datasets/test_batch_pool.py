"""Reused shared batch buffers: the hand-over protocol, and batches that stay right whatever the main process keeps."""

import gc
from types import SimpleNamespace
from unittest import mock

import pytest
import torch

from gnv2.datasets import build_dataloader, generate, load_data_config
from gnv2.datasets.batch_pool import BatchPool


@pytest.fixture(scope="module")
def synth(tmp_path_factory):
    return load_data_config(generate(tmp_path_factory.mktemp("pool") / "barn", n=40, imgsz=96, seed=4))


def _as_worker(worker_id=0):
    return mock.patch("gnv2.datasets.batch_pool.get_worker_info", return_value=SimpleNamespace(id=worker_id))


def test_a_buffer_is_filled_again_only_after_its_own_generation_is_released():
    pool = BatchPool(workers=2, slots=2)
    with _as_worker(1):
        a, slot_a, gen_a = pool.acquire((2, 3, 8, 8))
        b, slot_b, gen_b = pool.acquire((2, 3, 8, 8))
        assert {slot_a, slot_b} == {2, 3} and a.is_shared() and gen_a != gen_b
        c, slot_c, _ = pool.acquire((2, 3, 8, 8))
        assert slot_c == -1 and c.is_shared()  # both buffers busy: a fresh one
        pool.release(slot_a, gen_b)  # a stale generation frees nothing
        assert pool.acquire((2, 3, 8, 8))[1] == -1
        pool.release(slot_a, gen_a)
        d, slot_d, gen_d = pool.acquire((1, 3, 8, 8))  # a smaller last batch takes the same buffer's start
        assert slot_d == slot_a and gen_d not in (gen_a, gen_b) and d.shape == (1, 3, 8, 8)
        assert d.untyped_storage().data_ptr() == a.untyped_storage().data_ptr()
        pool.release(slot_d, gen_d)
        e, slot_e, _ = pool.acquire((4, 3, 8, 8))  # a larger batch than the buffer: the buffer grows
        assert slot_e == slot_a and e.numel() == 4 * 3 * 8 * 8


def test_the_main_process_gets_plain_tensors_and_no_slot():
    images, slot, _ = BatchPool(workers=1, slots=2).acquire((1, 3, 4, 4))
    assert slot == -1 and images.shape == (1, 3, 4, 4)


def _kw(workers):
    return dict(augment=True, hyp={}, seed=3, shuffle=True, workers=workers)


def test_workers_reuse_buffers_and_batches_equal_single_process_ones(synth):
    want = [b["images"].clone() for b in build_dataloader(synth["train"], synth["names"], 64, 4, **_kw(0))]
    loader = build_dataloader(synth["train"], synth["names"], 64, 4, **_kw(2))
    released = []
    release = loader.pool.release
    loader.pool.release = lambda slot, gen: (released.append((slot, gen)), release(slot, gen))
    got = []
    for epoch in range(2):  # the second epoch runs on buffers the first one handed back
        loader.dataset.set_epoch(epoch)
        for batch in loader:
            got.append(batch["images"].clone())
            del batch
            gc.collect()
    assert all(torch.equal(a, b) for a, b in zip(want, got[:len(want)])) and len(got) == 2 * len(want)
    slots = [s for s, _ in released]
    assert len(set(slots)) < len(slots), "no buffer was filled twice"


def test_batches_the_main_process_keeps_are_never_overwritten(synth):
    want = [b["images"].clone() for b in build_dataloader(synth["train"], synth["names"], 64, 2, **_kw(0))]
    loader = build_dataloader(synth["train"], synth["names"], 64, 2, **_kw(2))
    kept = {}
    for k, batch in enumerate(loader):  # keep every other batch, drop the rest as a training loop does
        if k % 2 == 0:
            kept[k] = batch["images"]
        del batch
        gc.collect()
    assert len(kept) == (len(want) + 1) // 2
    assert all(torch.equal(images, want[k]) for k, images in kept.items())
