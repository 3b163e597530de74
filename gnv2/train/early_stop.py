"""``patience``: end a run whose validation fitness has stopped improving, and say so in the run folder.

The best epoch is the one ``best.pt`` holds (``gnv2.eval.metrics.is_new_best``, the one rule), so the
run stops ``patience`` validated epochs after the weights it keeps. Its state is two integers that
travel in every checkpoint, so a killed and resumed run stops at the same epoch as an uninterrupted one.
"""


class EarlyStop:
    def __init__(self, patience: int):
        self.patience = int(patience or 0)  # 0 (or null) turns early stopping off
        self.best_epoch = 0  # 1-based epoch of the best fitness so far; 0 before any validation
        self.stopped_at = None  # the epoch the run stopped after, once it has

    def step(self, epoch: int, is_best: bool) -> bool:
        """After validating ``epoch`` (1-based): True when the run should end here."""
        if is_best:
            self.best_epoch = epoch
        if self.patience > 0 and epoch - self.best_epoch >= self.patience:
            self.stopped_at = epoch
        return self.stopped_at is not None

    def state(self) -> dict:
        return {"best_epoch": self.best_epoch, "stopped_at": self.stopped_at}

    def load(self, state, epoch=0):
        """Continue from a checkpoint's ``state()``; one written before patience existed has none, and
        then patience counts from its ``epoch`` rather than stopping a long run at once."""
        if state:
            self.best_epoch, self.stopped_at = int(state["best_epoch"]), state.get("stopped_at")
        else:
            self.best_epoch = int(epoch)

    def record(self):
        """What metrics.json and args.yaml say about the stop; None for a run that ran all its epochs."""
        if self.stopped_at is None:
            return None
        return {"epoch": int(self.stopped_at), "best_epoch": int(self.best_epoch), "patience": self.patience}

    def message(self) -> str:
        return (f"stopped early at epoch {self.stopped_at} (best {self.best_epoch}): validation fitness did not "
                f"improve for {self.patience} epochs (patience {self.patience}; 0 turns it off)")
