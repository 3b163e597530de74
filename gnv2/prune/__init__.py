"""Structured channel pruning on Torch-Pruning's dependency graph: ``prune(weights, data, gflops=0.6)``.

A room beside ``ablate``: it uses train (the fine-tunes), export (latency after pruning) and models (the
``widths`` a pruned definition records); ablate may import it, nothing below does.
"""

__all__ = ["prune", "prune_model"]


def __getattr__(name):
    if name in __all__:
        from gnv2.prune import run

        return getattr(run, name)
    raise AttributeError(name)
