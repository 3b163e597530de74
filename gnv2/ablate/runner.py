"""Run a grid's rows: each in its own folder, under its own lock, resumable, failures recorded.

The training call is a parameter (``train_fn(model, data, run_dir, resume=None, **settings) -> run_dir``)
so the runner can be exercised with any trainer; the default is ``gnv2.train.train``.

Per row:  the runs it needs (teacher, unpruned parent) settled first -> lock -> done already? skip
          -> finished run folder? adopt -> last.pt? resume -> else fresh -> profile -> train (or, a prune
          row, ``gnv2 prune`` of the parent's weights into <row>/prune) -> metrics from the run's own
          metrics.json -> row.json -> unlock.
A row that raises is recorded as failed (message in row.json, traceback in error.txt) and the grid
goes on; Ctrl-C marks the row interrupted and stops. Rows another process holds are retried at the
end until they are settled, so the last process to finish writes a complete report.
"""

import json
import shutil
import time
import traceback
from pathlib import Path

from tqdm import tqdm

from gnv2.ablate.lock import HOST, RowLock, read_holder
from gnv2.ablate.plan import RunSpec
from gnv2.ablate.profiles import FIELDS as PROFILE_FIELDS, ProfileCache
from gnv2.ablate.state import (GRID_FILE, TRAIN_DIR, fingerprint, log_attempt, read_row, read_run_metrics, row_weights,
                               write_row)
from gnv2.train.config import resolve_config
from gnv2.utils.errors import ConfigError
from gnv2.utils.fileio import atomic_write_text


def train_with_gnv2(model, data, run_dir, resume=None, **settings):
    """The default ``train_fn``: ``gnv2.train.train`` into ``run_dir`` (or continuing ``resume``)."""
    from gnv2.train import train

    run_dir = Path(run_dir)
    if resume is not None:  # the checkpoint's own config continues; only device/workers may change
        return Path(train(model, data, resume=str(resume), device=settings.get("device"),
                          workers=settings.get("workers")))
    return Path(train(model, data, out=str(run_dir.parent), name=run_dir.name, exist_ok=True, **settings))


def write_layout(out_dir: Path, layout: dict):
    """DIR/grid.json: the tables and row ids; a DIR holding a different grid is refused."""
    path = Path(out_dir) / GRID_FILE
    if path.is_file():
        old = json.loads(path.read_text())
        shape = lambda g: [(t["name"], [r["runs"] for r in t["rows"]]) for t in g["tables"]]  # noqa: E731
        if shape(old) != shape(layout):
            raise ConfigError(f"{out_dir} already holds the results of a different grid (or --seeds); "
                              "use another --out")
    atomic_write_text(path, json.dumps(layout, indent=1, default=str) + "\n")


def _finished_run(run_dir: Path, epochs: int) -> bool:
    """A run folder whose training ran to its last epoch (e.g. trained by torchrun outside the grid)."""
    weights = run_dir / "weights"
    return (read_run_metrics(run_dir).get("epochs_done") == epochs
            and ((weights / "best.pt").is_file() or (weights / "last.pt").is_file()))


class GridRunner:
    def __init__(self, out_dir, data=None, nc=2, train_fn=None, profiles=None, stale_after=600.0,
                 heartbeat=30.0, log=print):
        """``stale_after`` seconds without a heartbeat free a lock held from another host (30 s beats)."""
        self.out = Path(out_dir)
        self.data = None if data is None else str(data)
        self.nc = int(nc)
        self.train_fn = train_fn or train_with_gnv2
        self.profiles = profiles or ProfileCache(self.out / "_profiles")
        self.stale_after, self.heartbeat = stale_after, heartbeat
        self.log = log

    def lock_for(self, run_id) -> RowLock:
        return RowLock(self.out / run_id / "lock", stale_after=self.stale_after, heartbeat=self.heartbeat)

    # ------------------------------------------------------------------------------ grid
    def run(self, runs, profile_only=False, poll=5.0) -> dict:
        """{run_id: outcome} with outcome one of done, skipped, failed, busy, profiled.

        Rows another process holds are retried after the others, until that process finishes them
        or its lock goes stale (a killed or requeued job): this process then ends with every row of
        its share settled, and its report is complete.
        """
        outcomes = {}
        if profile_only:
            for spec in tqdm(runs, desc="profile", dynamic_ncols=True):
                outcomes[spec.run_id] = self.profile_row(spec)
            return outcomes
        for k, spec in enumerate(runs, 1):
            self.log(f"[{k}/{len(runs)}] {spec.run_id} ({spec.model})")
            outcomes[spec.run_id] = self.train_row(spec)
        waiting = [s for s in runs if outcomes[s.run_id] == "busy"]
        if waiting:
            self.log(f"waiting for {len(waiting)} row(s) held by other processes: "
                     f"{', '.join(s.run_id for s in waiting)}")
        while waiting:
            time.sleep(poll)
            for spec in waiting:
                outcomes[spec.run_id] = self.train_row(spec, quiet=True)
            waiting = [s for s in waiting if outcomes[s.run_id] == "busy"]
        return outcomes

    # ------------------------------------------------------------------------------ one row
    def profile_row(self, spec) -> str:
        row_dir = self.out / spec.run_id
        lock = self.lock_for(spec.run_id)
        if not lock.acquire():
            return "busy"
        try:
            state = read_row(row_dir)
            if state.get("status") in ("done", "running"):
                return "skipped"
            state.update(spec.describe(), nc=self.nc, status="profiled", error=None)
            try:
                state["profile"] = self.profiles.get(spec.model, self.nc, self._imgsz(spec))
            except Exception as e:  # noqa: BLE001 - the row is recorded, the grid goes on
                state.update(status="failed", error=_one_line(e))
            write_row(row_dir, state)
            return state["status"]
        finally:
            lock.release()

    def train_row(self, spec, quiet=False) -> str:
        row_dir = self.out / spec.run_id
        waiting = self._settle_needs(spec)
        if waiting:
            return waiting
        lock = self.lock_for(spec.run_id)
        if not lock.acquire():
            if not quiet:
                holder = read_holder(lock.path) or {}
                self.log(f"  held by pid {holder.get('pid')} on {holder.get('host')}: another process trains it")
            return "busy"
        try:
            return self._train_locked(spec, row_dir)
        finally:
            lock.release()

    def _settle_needs(self, spec):
        """Train (or wait for) the runs ``spec`` needs: None once all are done, else this row's outcome
        ("busy" while another process holds one; "failed", recorded, when one failed)."""
        for need in spec.needs():
            if self.train_row(need, quiet=True) == "busy":
                return "busy"
            state = read_row(self.out / need.run_id)
            if state.get("status") != "done":
                row_dir = self.out / spec.run_id
                mine = read_row(row_dir)
                mine.update(spec.describe(), nc=self.nc, status="failed",
                            error=f"needs run {need.run_id}, which is {state.get('status', 'pending')}: "
                                  f"{state.get('error') or 'see its row.json'}")
                write_row(row_dir, mine)
                self.log(f"  failed: {mine['error']}")
                return "failed"
        return None

    def _needed_weights(self, need) -> str:
        """The weights a done run stands for (its best.pt, or a prune run's pruned.pt), as an absolute path."""
        weights = row_weights(self.out, read_row(self.out / need.run_id))
        if weights is None:
            raise RuntimeError(f"run {need.run_id} is done but its weights are gone; delete {self.out / need.run_id}")
        return str(weights)

    def _teacher_weights(self, spec):
        """The teacher's weights path: the teacher row's weights, or the .pt the grid named (None: no teacher)."""
        if isinstance(spec.teacher, RunSpec):
            return self._needed_weights(spec.teacher)
        return None if spec.teacher is None else str(spec.teacher)

    def _train_locked(self, spec, row_dir) -> str:
        state = read_row(row_dir)
        fp = fingerprint(spec.model, self.data, spec.settings, spec.recipe())
        run_dir = row_dir / TRAIN_DIR
        if state.get("status") == "done" and state.get("fingerprint") == fp:
            self.log("  finished earlier: skipped")
            return "skipped"
        if self._settings_changed(state, fp, run_dir):
            state.update(status="failed", error=(
                f"trained earlier with other settings ({_diff(state['fingerprint'], fp)}); delete "
                f"{row_dir} or use another --out to train it with the new ones"))
            write_row(row_dir, state)
            self.log(f"  {state['error']}")
            return "failed"
        state.update(spec.describe(), nc=self.nc, fingerprint=fp, status="running", error=None,
                     attempts=int(state.get("attempts", 0)) + 1, host=HOST, started=time.time())
        write_row(row_dir, state)
        try:
            state["profile"] = self.profiles.get(spec.model, self.nc, self._imgsz(spec))
            if spec.prune is not None:
                run_dir = self._prune_or_adopt(spec, row_dir, state)
            else:
                run_dir = self._train_or_adopt(spec, row_dir, run_dir, state)
            metrics = read_run_metrics(run_dir)
            if not metrics:
                raise RuntimeError(f"{run_dir / 'metrics.json'} is missing or unreadable: the training did not finish")
            state.update(status="done", metrics=metrics, finished=time.time(),
                         run_dir=str(run_dir.relative_to(self.out) if run_dir.is_relative_to(self.out) else run_dir))
            (row_dir / "error.txt").unlink(missing_ok=True)
            log_attempt(row_dir, "done")
            self.log(f"  done: mAP50 {metrics['mAP50']:.4f}  mAP50-95 {metrics['mAP50-95']:.4f}")
        except KeyboardInterrupt:
            state.update(status="interrupted", error="interrupted (Ctrl-C); rerun to resume")
            log_attempt(row_dir, "interrupted")
            write_row(row_dir, state)
            raise
        except Exception as e:  # noqa: BLE001 - the row is recorded, the grid goes on
            state.update(status="failed", error=_one_line(e))
            atomic_write_text(row_dir / "error.txt", traceback.format_exc())
            log_attempt(row_dir, f"failed {state['error']}")
            self.log(f"  failed: {state['error']}")
        write_row(row_dir, state)
        return state["status"]

    @staticmethod
    def _settings_changed(state, fp, run_dir) -> bool:
        """A finished or checkpointed run of other settings is kept, never mixed with or overwritten."""
        if state.get("fingerprint") in (None, fp) or not run_dir.exists():
            return False
        return state.get("status") == "done" or (run_dir / "weights" / "last.pt").is_file()

    def _train_or_adopt(self, spec, row_dir, run_dir, state) -> Path:
        """Adopt a finished run folder, resume from last.pt, or train from scratch; the run folder."""
        if _finished_run(run_dir, int(resolve_config(**spec.settings)["epochs"])):
            log_attempt(row_dir, "adopt finished run")
            return run_dir
        resume = run_dir / "weights" / "last.pt"
        resume = resume if resume.is_file() else None
        if resume is None and run_dir.exists():
            shutil.rmtree(run_dir)  # a start that never reached a checkpoint: nothing to keep
        state["trainings"] = int(state.get("trainings", 0)) + 1
        write_row(row_dir, state)
        log_attempt(row_dir, f"train {'resume ' + str(resume) if resume else 'fresh'}")
        settings = dict(spec.settings)
        if spec.teacher is not None:
            settings["teacher"] = self._teacher_weights(spec)
        t0 = time.time()
        run_dir = Path(self.train_fn(spec.model, self.data, run_dir, resume=resume, **settings))
        state["train_seconds"] = float(state.get("train_seconds", 0.0)) + time.time() - t0
        return run_dir

    def _prune_or_adopt(self, spec, row_dir, state) -> Path:
        """``gnv2 prune`` of the parent's weights into <row>/prune (a finished one adopted, a partial one redone);
        the row then stands for prune/pruned.pt: its profile, and the last fine-tune's run folder for metrics."""
        from gnv2.models.io import load_weights
        from gnv2.models.profile import profile_model
        from gnv2.prune import prune

        folder = row_dir / "prune"
        if not (folder / "prune.json").is_file():
            if folder.exists():
                shutil.rmtree(folder)  # a prune killed mid-way: its steps are redone from the parent
            teacher = self._teacher_weights(spec)
            options = dict(spec.prune)
            train_settings = {k: v for k, v in spec.settings.items() if k not in ("epochs", "teacher")}
            log_attempt(row_dir, f"prune {self._needed_weights(spec.parent)}")
            t0 = time.time()
            prune(self._needed_weights(spec.parent), self.data, teacher=teacher or "parent", out=str(row_dir),
                  name="prune", latency=False, log=lambda text: self.log(f"  {text}"), **options, **train_settings)
            state["train_seconds"] = float(state.get("train_seconds", 0.0)) + time.time() - t0
        record = json.loads((folder / "prune.json").read_text())
        model, _ = load_weights(folder / "pruned.pt")
        full = profile_model(spec.model, nc=self.nc, imgsz=self._imgsz(spec), model=model)
        state["profile"] = {"nc": full["nc"], "imgsz": full["imgsz"], **{k: full[k] for k in PROFILE_FIELDS}}
        state["weights"] = str((folder / "pruned.pt").relative_to(self.out))
        return Path(record["steps"][-1]["run"])

    # ------------------------------------------------------------------------------ helpers
    @staticmethod
    def _imgsz(spec) -> int:
        return int(resolve_config(**spec.settings)["imgsz"])


def _one_line(e: BaseException) -> str:
    text = " ".join(str(e).split())
    return f"{type(e).__name__}: {text}" if text else type(e).__name__


def _diff(old: dict, new: dict) -> str:
    parts = [f"{k} {old.get(k)!r} -> {new.get(k)!r}" for k in ("model", "data") if old.get(k) != new.get(k)]
    a, b = old.get("settings", {}), new.get("settings", {})
    parts += [f"{k} {a.get(k)!r} -> {b.get(k)!r}" for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]
    return ", ".join(parts) or "unknown change"
