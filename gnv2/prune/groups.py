"""Torch-Pruning's dependency group with its lookups indexed, swapped in for the length of one pruning pass.

Torch-Pruning 1.6's ``Group.has_pruning_op`` scans the whole group, comparing index lists, for every edge its
group search crosses, and ``add_and_merge`` scans it again for every item it merges: quadratic in a group's
size. On GNV2 at 64 px that scan was 20.4 of the pass's 27.4 s (cProfile, 72,674 calls). ``IndexedGroup``
answers the same questions from a dict keyed by (target node, handler), in the group's own order, so the
search visits the same nodes and yields the same groups; ``indexed_groups`` puts it where the dependency
graph builds its groups and puts the original back afterwards, also on error.
"""

import contextlib
import importlib

from torch_pruning import _helpers
from torch_pruning.dependency.group import Group

GRAPH_MODULE = "torch_pruning.dependency.graph"  # where DependencyGraph.get_pruning_group names ``Group``


class IndexedGroup(Group):
    """A ``Group`` whose items are also filed by (target, handler); same items, same answers, found by key."""

    def __init__(self):
        super().__init__()
        self._by_key = {}  # (target node, handler) -> positions in self._group, in order
        self._filed_count = 0  # how many of self._group's items _by_key holds

    def _filed(self):
        if self._filed_count != len(self._group):  # an item set or added behind our back: file them all again
            self._by_key = {}
            for i, (dep, _) in enumerate(self._group):
                self._by_key.setdefault((dep.target, dep.handler), []).append(i)
            self._filed_count = len(self._group)
        return self._by_key

    def add_dep(self, dep, idxs):
        self._filed().setdefault((dep.target, dep.handler), []).append(len(self._group))
        self._filed_count += 1
        super().add_dep(dep, idxs)

    def __setitem__(self, k, v):
        super().__setitem__(k, v)
        self._filed_count = -1  # refiled on the next lookup

    def has_pruning_op(self, dep, idxs):
        return any(self._group[i].idxs == idxs for i in self._filed().get((dep.target, dep.handler), ()))

    def add_and_merge(self, dep, idxs):
        """The base's merge: the first item with the same target and handler takes the new indices."""
        positions = self._filed().get((dep.target, dep.handler))
        if not positions:
            self.add_dep(dep, idxs)
            return
        i = positions[0]
        kept, seen = [], set()
        for index in self._group[i].idxs + idxs:
            if index.idx not in seen:
                kept.append(index)
                seen.add(index.idx)
        self._group[i] = _helpers.GroupItem(dep=self._group[i].dep, idxs=kept)


@contextlib.contextmanager
def indexed_groups():
    """Within the block, Torch-Pruning's dependency graph builds ``IndexedGroup``s."""
    graph = importlib.import_module(GRAPH_MODULE)
    original = graph.Group
    graph.Group = IndexedGroup
    try:
        yield
    finally:
        graph.Group = original
