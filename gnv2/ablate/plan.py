"""From a grid to the list of training runs, and which of them this process (shard) takes.

A run is one (model, train settings, seed). Rows of different tables that name the same model with
the same settings (the paper's baselines recur: yolov8s in Tables 3 and 6, gnv2 in 5 and 6) share one
run, so the paper grid trains 16 models, not 20. A run's id is ``<table>-<label>-s<seed>`` of the first
row that names it: stable across reruns and machines, and safe as a folder name.

A run may need others: its teacher row's run of the same seed, and (a ``prune:`` row) the run of its
unpruned model, shared with the row that trains it unpruned if the table has one, else a run of its own
(``<id>-unpruned``) that no table shows. Runs come in an order that puts what a run needs first.
"""

import json
import os
import re
from dataclasses import dataclass, field

from gnv2.train.config import resolve_config
from gnv2.utils.errors import ConfigError, UserError

_UNSAFE = re.compile(r"[^A-Za-z0-9_.-]+")


@dataclass
class RunSpec:
    run_id: str
    model: str
    label: str
    seed: int
    settings: dict                              # train settings (seed included), before train defaults
    members: list = field(default_factory=list)  # [(table, label)] rows whose numbers this run gives
    teacher: object = None                      # the teacher's RunSpec, or a .pt path, or None
    prune: dict = None                          # gnv2 prune's options: this run prunes ``parent``'s weights
    parent: object = None                       # the unpruned run (a prune run only)

    def needs(self) -> list:
        """The runs that must be done before this one: its teacher row's and its unpruned parent's."""
        return [r for r in (self.teacher, self.parent) if isinstance(r, RunSpec)]

    def recipe(self) -> dict:
        """Teacher and prune options, as row.json and the fingerprint record them ({} for a plain run)."""
        out = {}
        if self.teacher is not None:
            out["teacher"] = self.teacher.run_id if isinstance(self.teacher, RunSpec) else str(self.teacher)
        if self.prune is not None:
            out.update(prune=dict(self.prune), parent=self.parent.run_id)
        return out

    def describe(self) -> dict:
        """What row.json records of the run."""
        return {"run_id": self.run_id, "model": self.model, "label": self.label, "seed": self.seed,
                "settings": self.settings, "members": [list(m) for m in self.members], **self.recipe()}


def slug(text: str) -> str:
    s = _UNSAFE.sub("_", str(text)).strip("._-")
    return s or "row"


def run_id(table: str, label: str, seed: int) -> str:
    return f"{slug(table)}-{slug(label)}-s{seed}"


def _row_settings(table, row, cli_overrides, where):
    settings = dict(table.train)
    settings.update(row.overrides)
    settings.update({k: v for k, v in cli_overrides.items() if v is not None})
    try:
        resolved = resolve_config(**settings)
    except ConfigError as e:
        raise ConfigError(f"{where}: {e}") from None
    return {k: resolved[k] for k in settings}, resolved["seed"]


def _dependency_order(rows):
    """Row indices with each row after its teacher row and a prune row after the unpruned row it prunes."""
    labels = {r.label: i for i, r in enumerate(rows)}
    unpruned = {(r.model, json.dumps(r.overrides, sort_keys=True, default=str), r.teacher): i
                for i, r in enumerate(rows) if r.prune is None}
    order, placed = [], set()

    def place(i):
        if i in placed:
            return
        placed.add(i)
        row = rows[i]
        if row.teacher in labels:
            place(labels[row.teacher])
        twin = unpruned.get((row.model, json.dumps(row.overrides, sort_keys=True, default=str), row.teacher))
        if row.prune is not None and twin is not None:
            place(twin)
        order.append(i)

    for i in range(len(rows)):
        place(i)
    return order


def expand(grid, seeds=1, cli_overrides=None):
    """(runs, needed ones first, layout) where layout is [(table, [(row, [run_id per seed])])]."""
    if int(seeds) < 1:
        raise UserError(f"--seeds must be >= 1, got {seeds}")
    cli_overrides = dict(cli_overrides or {})
    runs, by_key, layout = [], {}, []

    def get_run(key_parts, make, where):
        key = json.dumps(key_parts, sort_keys=True, default=str)
        if key not in by_key:
            run = make()
            clash = next((r for r in runs if r.run_id == run.run_id), None)
            if clash is not None:
                raise ConfigError(f"{where}: row id {run.run_id!r} is also the id of row "
                                  f"{clash.label!r}; make the labels differ in letters or digits")
            by_key[key] = run
            runs.append(run)
        return by_key[key]

    for table in grid.tables:
        ids_of = {}
        for index in _dependency_order(table.rows):
            row = table.rows[index]
            where = f"{table.source}, table {table.name!r}, row {index + 1}" + (f", line {row.line}" if row.line else "")
            base, base_seed = _row_settings(table, row, cli_overrides, where)
            ids_of[row.label] = []
            for k in range(int(seeds)):
                settings = dict(base, seed=base_seed + k)
                teacher = row.teacher
                if teacher is not None and not teacher.endswith(".pt"):
                    teacher = next(r for r in runs if r.run_id == ids_of[teacher][k])
                teacher_key = teacher.run_id if isinstance(teacher, RunSpec) else teacher
                rid = run_id(table.name, row.label, settings["seed"])
                parent = None
                if row.prune is not None:
                    parent = get_run([row.model, settings, teacher_key, None], lambda: RunSpec(
                        f"{rid}-unpruned", row.model, f"{row.label} (unpruned)", settings["seed"], settings,
                        teacher=teacher), where)
                run = get_run([row.model, settings, teacher_key, row.prune], lambda: RunSpec(
                    rid, row.model, row.label, settings["seed"], settings, teacher=teacher, prune=row.prune,
                    parent=parent), where)
                run.members.append((table.name, row.label))
                ids_of[row.label].append(run.run_id)
        layout.append((table, [(row, ids_of[row.label]) for row in table.rows]))
    return runs, layout


def layout_json(layout, seeds, nc, names) -> dict:
    """What a report needs to rebuild the tables from row folders alone (and to merge shard folders)."""
    return {
        "seeds": int(seeds), "nc": nc, "names": list(names),
        "tables": [{"name": t.name, "title": t.title, "baseline": t.baseline, "train": t.train,
                    "rows": [{"label": r.label, "model": r.model, "runs": ids,
                              **({"teacher": r.teacher} if r.teacher else {}),
                              **({"prune": r.prune} if r.prune else {})} for r, ids in rows]}
                   for t, rows in layout],
    }


# ---------------------------------------------------------------------------------------------- shards
def parse_shard(text: str):
    """'i/N' with 1 <= i <= N -> (i, N)."""
    m = re.fullmatch(r"\s*(\d+)\s*/\s*(\d+)\s*", str(text))
    if not m:
        raise UserError(f"--shard must look like i/N (e.g. 2/4), got {text!r}")
    i, n = int(m.group(1)), int(m.group(2))
    if n < 1 or not 1 <= i <= n:
        raise UserError(f"--shard {text}: i must be between 1 and N (counted from 1), N >= 1")
    return i, n


def shard_from_env(env=None):
    """(i, N) from a Slurm job array, or None outside one.

    The task's place in the array is (ID - MIN) / STEP, so ``--array=0-3``, ``--array=1-4`` and
    ``--array=0-9:3`` all work; an irregular list (``--array=1,5,6``) cannot be mapped and is refused.
    """
    env = os.environ if env is None else env
    if "SLURM_ARRAY_TASK_ID" not in env:
        return None
    try:
        task = int(env["SLURM_ARRAY_TASK_ID"])
        count = int(env["SLURM_ARRAY_TASK_COUNT"])
        low = int(env.get("SLURM_ARRAY_TASK_MIN", 0))
        step = int(env.get("SLURM_ARRAY_TASK_STEP", 1) or 1)
    except (KeyError, ValueError) as e:
        raise UserError(f"Slurm array environment is incomplete or not numeric ({e}); "
                        "set SLURM_ARRAY_TASK_ID and SLURM_ARRAY_TASK_COUNT, or pass --shard i/N") from None
    offset = task - low
    if count < 1 or offset < 0 or offset % step or offset // step >= count:
        raise UserError(f"SLURM_ARRAY_TASK_ID={task} is not task 1..{count} of an array starting at {low} "
                        f"with step {step}; use a contiguous --array range or --shard i/N")
    return offset // step + 1, count


def select_shard(runs, shard):
    """Every N-th run starting at the i-th (1-based): shards are disjoint and together cover the grid."""
    if shard is None:
        return list(runs)
    i, n = shard
    return list(runs)[i - 1::n]
