"""The channel-importance criteria ``gnv2 prune --importance`` offers, by name, without importing torch.

The command line builds its parser from these (so ``gnv2 --help`` and a refused flag answer without loading
torch and Torch-Pruning); ``gnv2.prune.graph.IMPORTANCES`` maps each name to its Torch-Pruning criterion.
"""

IMPORTANCE_NAMES = ("l2", "l1", "bn", "random")
DEFAULT_IMPORTANCE = "l2"  # data-free and deterministic: a group's L2 norm over every coupled tensor
