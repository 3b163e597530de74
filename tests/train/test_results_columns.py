"""results.csv in the reference's columns (its names and order first, gnv2's after), `time` cumulative, a
run folder of the previous layout resuming and plotting, and train's start-up lines (versions, device,
a model summary whose numbers are the model's)."""

import contextlib
import csv
import io
import json
import re

import numpy as np
import pytest
import torch

import gnv2
from gnv2.eval.plots import plot_results_csv, read_results_csv, results_panels
from gnv2.models.profile import count_gflops
from gnv2.models.zoo import build_model
from gnv2.train import train
from gnv2.train.records import LEGACY_COLUMNS, METRIC_COLUMNS, upgrade_rows
from gnv2.train.trainer import Trainer

from tiny_recipe import TINY

REFERENCE = ["epoch", "time", "train/box_loss", "train/cls_loss", "train/dfl_loss", "metrics/precision(B)",
             "metrics/recall(B)", "metrics/mAP50(B)", "metrics/mAP50-95(B)", "val/box_loss", "val/cls_loss",
             "val/dfl_loss", "lr/pg0", "lr/pg1", "lr/pg2"]
OURS = ["train/total_loss", "fitness", "epoch_time_s", "val_time_s"]
RECIPE = dict(TINY, batch=16, nbs=16, epochs=2)  # 32 train images: 2 steps an epoch


class Killed(Exception):
    """Stands in for a kill while epoch 2 validates (epoch 1's last.pt is on disk)."""


def read(path):
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        return reader.fieldnames, list(reader)


@pytest.fixture(scope="module")
def straight(tiny_data, tmp_path_factory):
    """A 2-epoch run (each epoch validated) and what train printed."""
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        run = train("yolov8n", tiny_data, out=tmp_path_factory.mktemp("straight"), name="run", **RECIPE)
    return run, out.getvalue()


def test_reference_columns_head_results_csv_and_time_is_cumulative(straight):
    run, _ = straight
    header, rows = read(run / "results.csv")
    assert header == REFERENCE + OURS
    assert [r["epoch"] for r in rows] == ["1", "2"]
    for r in rows:
        assert all(r[c] != "" for c in header)  # every epoch validated: no empty cell
        assert 0 <= float(r["metrics/mAP50-95(B)"]) <= float(r["metrics/mAP50(B)"]) <= 1
        assert float(r["fitness"]) == pytest.approx(0.1 * float(r["metrics/mAP50(B)"])
                                                    + 0.9 * float(r["metrics/mAP50-95(B)"]), abs=2e-6)
    spent = [float(r["epoch_time_s"]) + float(r["val_time_s"]) for r in rows]
    np.testing.assert_allclose([float(r["time"]) for r in rows], np.cumsum(spent), rtol=1e-5)
    summary = json.loads((run / "metrics.json").read_text())  # what the grid reads, from the new names
    assert summary["curve"] == [float(r["metrics/mAP50(B)"]) for r in rows]
    assert summary["final"]["mAP50-95"] == float(rows[-1]["metrics/mAP50-95(B)"])
    assert summary["final"]["P"] == float(rows[-1]["metrics/precision(B)"])


def test_start_up_lines_name_versions_device_and_the_models_own_numbers(straight):
    _, printed = straight
    assert f"gnv2 {gnv2.__version__}, torch {torch.__version__}, device cpu (" in printed
    found = re.search(r"yolov8n summary: ([\d,]+) layers, ([\d,]+) parameters, ([\d,]+) gradients, "
                      r"([\d.]+) GFLOPs at 64 px", printed)
    assert found, printed[:2000]
    layers, params, grads = (int(found.group(i).replace(",", "")) for i in (1, 2, 3))
    model = build_model("yolov8n", names=["person", "cow"])
    assert params == sum(p.numel() for p in model.parameters()) == 3_011_238
    assert grads == sum(p.numel() for p in model.parameters() if p.requires_grad) < params  # DFL's fixed conv
    assert layers == len(list(model.modules()))
    assert float(found.group(4)) == pytest.approx(count_gflops(model, 64), rel=1e-3)


def as_previous_layout(csv_path):
    """Rewrite a results.csv as the previous version wrote it: its column names and order, no `time`."""
    _, rows = read(csv_path)
    old = {v: k for k, v in METRIC_COLUMNS.items()}
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=LEGACY_COLUMNS, extrasaction="ignore")
    writer.writeheader()
    writer.writerows([{old.get(k, k): v for k, v in r.items()} for r in rows])
    csv_path.write_text(buf.getvalue())
    return rows


def test_a_run_folder_of_the_previous_layout_resumes_and_plots(tiny_data, tmp_path, monkeypatch):
    real_validate = Trainer.validate

    def killed_at_epoch_2(self, records=None):
        if len(self.run.rows()) == 1:
            raise Killed
        return real_validate(self, records)

    monkeypatch.setattr(Trainer, "validate", killed_at_epoch_2)
    with pytest.raises(Killed):
        train("yolov8n", tiny_data, out=tmp_path, name="old", **dict(RECIPE, plots=True))
    monkeypatch.setattr(Trainer, "validate", real_validate)
    csv_path = tmp_path / "old" / "results.csv"
    (epoch1,) = as_previous_layout(csv_path)
    header, _ = read(csv_path)
    assert "P" in header and "time" not in header and "metrics/mAP50(B)" not in header
    assert "metrics" in results_panels(read_results_csv(csv_path))  # the old names still plot
    plot_results_csv(csv_path, tmp_path / "old.png")
    assert (tmp_path / "old.png").stat().st_size > 10_000

    run = train(resume=tmp_path / "old")
    header, rows = read(run / "results.csv")
    assert header == REFERENCE + OURS and [r["epoch"] for r in rows] == ["1", "2"]
    kept = {k: v for k, v in epoch1.items() if k != "time"}  # the old row's numbers, under the new names
    assert {k: rows[0][k] for k in kept} == kept
    assert float(rows[0]["time"]) == pytest.approx(float(epoch1["epoch_time_s"]) + float(epoch1["val_time_s"]),
                                                   rel=1e-5)
    assert float(rows[1]["time"]) > float(rows[0]["time"])
    summary = json.loads((run / "metrics.json").read_text())
    assert summary["epochs_done"] == 2 and summary["curve"][0] == float(epoch1["metrics/mAP50(B)"])
    assert (run / "results.png").stat().st_size > 10_000


def test_upgrade_rows_reads_the_previous_and_the_padded_reference_layout():
    old = [{"epoch": "1", "P": "0.5", "mAP50": "0.25", "epoch_time_s": "2", "val_time_s": "1"},
           {"epoch": "2", "P": "", "mAP50": "", "epoch_time_s": "3", "val_time_s": "0"}]
    new = upgrade_rows(old)
    assert [r["time"] for r in new] == ["3", "6"]
    assert new[0]["metrics/precision(B)"] == "0.5" and new[1]["metrics/mAP50(B)"] == "" and "P" not in new[0]
    padded = [{"                  epoch": "1", "                   time": "7.5", "   metrics/mAP50(B)": "0.1"}]
    assert upgrade_rows(padded) == [{"epoch": "1", "time": "7.5", "metrics/mAP50(B)": "0.1"}]
    assert upgrade_rows(upgrade_rows(old)) == new


def test_a_fresh_run_into_an_existing_folder_starts_its_records_anew(straight, tmp_path):
    """exist_ok into a finished run's folder: results.csv holds the new run's epochs only, its time from 0,
    and the old run's metrics.json and distill.csv are gone before the first epoch (a crash does not look done)."""
    import shutil

    old, _ = straight
    folder = tmp_path / "run"
    shutil.copytree(old, folder)
    (folder / "distill.csv").write_text("epoch,teacher_s\n1,0.5\n")
    first_time = float(read(folder / "results.csv")[1][-1]["time"])
    with contextlib.redirect_stdout(io.StringIO()):
        run = train("yolov8n", tiny_data_of(old), out=tmp_path, name="run", exist_ok=True, **dict(RECIPE, epochs=1))
    assert run == folder
    _, rows = read(folder / "results.csv")
    assert [r["epoch"] for r in rows] == ["1"]
    assert float(rows[0]["time"]) == pytest.approx(float(rows[0]["epoch_time_s"]) + float(rows[0]["val_time_s"]),
                                                   rel=1e-5) and float(rows[0]["time"]) < first_time
    assert not (folder / "distill.csv").exists() and json.loads((folder / "metrics.json").read_text())["epochs_done"] == 1


def tiny_data_of(run):
    import yaml

    return yaml.safe_load((run / "args.yaml").read_text())["data"]
