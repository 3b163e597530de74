"""``ablate(grid, data, ...)``: the whole of ``gnv2 ablate`` as one call (the CLI only parses and prints)."""

from pathlib import Path

from gnv2.ablate.grid import check_settings, load_grid
from gnv2.ablate.plan import expand, layout_json, parse_shard, select_shard, shard_from_env
from gnv2.ablate.report import write_report
from gnv2.ablate.runner import GridRunner, write_layout
from gnv2.ablate.state import read_row
from gnv2.datasets import load_data_config
from gnv2.utils.checks import check_out_dir
from gnv2.utils.errors import UserError
from gnv2.utils.fileio import make_dirs
from gnv2.utils.yaml_io import parse_yaml, plain

PAPER_NAMES = ("person", "cow")  # the paper's classes: what --profile-only assumes without --data


def default_out(grid) -> Path:
    return Path("runs") / "ablate" / Path(grid).stem


def parse_sets(pairs) -> dict:
    """['lr0=0.002', 'optimizer=AdamW'] -> {'lr0': 0.002, 'optimizer': 'AdamW'} (values read as YAML scalars)."""
    out = {}
    for pair in pairs or ():
        key, sep, value = str(pair).partition("=")
        if not sep or not key.strip():
            raise UserError(f"--set expects KEY=VALUE, got {pair!r}")
        if not value.strip():  # "the default" without a word otherwise (gnv2 train epochs= is refused too)
            raise UserError(f"--set {key.strip()}= has no value; write {key.strip()}=VALUE or leave it out")
        out[key.strip()] = plain(parse_yaml(value, f"--set {key.strip()}"))
    return check_settings(out, "--set")


def ablate(grid, data=None, out=None, epochs=None, imgsz=None, device=None, batch=None, workers=None,
           shard=None, seeds=1, profile_only=False, settings=None, train_fn=None, profiles=None, env=None,
           list_only=False, latency=False, int8=False, latency_rounds=20, log=print) -> dict:
    """Run this process's share of ``grid`` into ``out`` and rewrite the report from every row there.

    ``settings`` are train settings applied to every row on top of the grid (like the named ones);
    ``shard`` is 'i/N' (1-based); without it a Slurm job array's task picks the share (``env``
    defaults to os.environ). Returns {out, report, shard, outcomes, records}; with ``list_only`` nothing
    runs and it returns {out, shard, runs (this shard's RunSpecs), status (of every run)}.
    ``latency`` (the CLI's default; off here, where trainers and profilers are stand-ins) times every
    done or profiled row of ``out`` on the CPU before the report (``gnv2.ablate.latency``), ``int8`` adds
    the onnx-int8 export, ``latency_rounds`` interleaved rounds each.
    """
    parsed = load_grid(grid)
    overrides = dict(check_settings(settings, "settings"))
    overrides.update({k: v for k, v in {"epochs": epochs, "imgsz": imgsz, "device": device, "batch": batch,
                                        "workers": workers}.items() if v is not None})
    runs, layout = expand(parsed, seeds, overrides)
    if data is None and not (profile_only or list_only):
        raise UserError("--data DATA.yaml is needed to train the grid (or use --profile-only for complexity only)")
    if data is not None:
        data_cfg = load_data_config(data)
        nc, names = int(data_cfg["nc"]), list(data_cfg["names"])
    else:
        nc, names = len(PAPER_NAMES), list(PAPER_NAMES)
    which = parse_shard(shard) if shard else shard_from_env(env)
    out = Path(out) if out is not None else default_out(grid)
    if list_only:
        return {"out": out, "shard": which, "runs": select_shard(runs, which),
                "status": {r.run_id: read_row(out / r.run_id).get("status", "pending") for r in runs}}
    make_dirs(check_out_dir(out))  # a file in the way or a read-only folder: one line, before any row runs
    write_layout(out, layout_json(layout, seeds, nc, names))
    mine = select_shard(runs, which)
    if which:
        log(f"shard {which[0]}/{which[1]}: {len(mine)} of {len(runs)} runs")
    runner = GridRunner(out, data=data, nc=nc, train_fn=train_fn, profiles=profiles, log=log)
    outcomes = runner.run(mine, profile_only=profile_only)
    if latency:
        from gnv2.ablate.latency import measure_latency

        measure_latency([out], out, int8=int8, rounds=latency_rounds, log=log)
    written = write_report([out], out)
    return {"out": out, "report": written["report"], "shard": which, "outcomes": outcomes,
            "records": written["records"], "drawn": written["drawn"]}
