"""IndexedGroup (gnv2.prune.groups) answers as Torch-Pruning's Group does, and a pruning pass with it swapped in
prunes the same channels; the swap is undone afterwards, also when the pass fails."""

import contextlib
import importlib
import random
from types import SimpleNamespace

import pytest
import torch
from torch_pruning._helpers import _HybridIndex
from torch_pruning.dependency.group import Group

import gnv2.prune.graph as graph
from gnv2.models import build_model
from gnv2.prune import prune_model
from gnv2.prune.groups import GRAPH_MODULE, IndexedGroup, indexed_groups


def random_ops(rng, count=400):
    """Dependencies on a few targets and handlers, with short index lists that often repeat."""
    targets, handlers = [object() for _ in range(5)], [len, abs, min]
    for _ in range(count):
        dep = SimpleNamespace(target=rng.choice(targets), handler=rng.choice(handlers))
        start = rng.randrange(4)
        idxs = [_HybridIndex(idx=i, root_idx=i + rng.randrange(2)) for i in range(start, start + rng.randrange(1, 4))]
        yield dep, idxs


def test_lookups_and_merges_answer_as_the_base_group_does():
    rng = random.Random(0)
    for _ in range(20):
        base, indexed = Group(), IndexedGroup()
        answers = []
        for step, (dep, idxs) in enumerate(random_ops(rng)):
            answers.append((base.has_pruning_op(dep, idxs), indexed.has_pruning_op(dep, idxs)))
            if step % 3 == 0:
                base.add_and_merge(dep, idxs), indexed.add_and_merge(dep, idxs)
            elif step % 3 == 1:
                base.add_dep(dep, idxs), indexed.add_dep(dep, idxs)
            elif len(base):  # an item replaced in place, as get_pruning_group does to its merged group
                k = rng.randrange(len(base))
                base[k] = indexed[k] = base[k]._replace(idxs=idxs)
        assert all(a == b for a, b in answers) and any(a for a, _ in answers) and not all(a for a, _ in answers)
        assert [(d, i) for d, i in base.items] == [(d, i) for d, i in indexed.items]


def test_a_pass_with_indexed_groups_prunes_the_same_channels(monkeypatch):
    def pruned(context):
        monkeypatch.setattr(graph, "indexed_groups", context)
        torch.manual_seed(0)
        model = build_model("yolov8n", names=["person", "cow"])
        return prune_model(model, 0.8, count_size=64), model.yaml["widths"], model.state_dict()

    ratio, widths, state = pruned(indexed_groups)
    ratio_0, widths_0, state_0 = pruned(contextlib.nullcontext)
    assert ratio == ratio_0 < 0.8 and widths == widths_0
    assert state.keys() == state_0.keys() and all(torch.equal(state[k], state_0[k]) for k in state)


def test_the_swap_is_undone_also_on_error():
    module = importlib.import_module(GRAPH_MODULE)
    original = module.Group
    with pytest.raises(KeyError):
        with indexed_groups():
            assert module.Group is IndexedGroup
            raise KeyError("a failing pass")
    assert module.Group is original is Group
