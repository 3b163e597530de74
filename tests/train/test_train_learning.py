"""yolov8n learns the synthetic barn set: val mAP50 >= 0.5 at imgsz 160 on a CPU budget, loss falling."""

import csv
import json

from gnv2.cli import main as gnv2_main


def test_yolov8n_reaches_map50_on_synth(trained_synth):
    m = trained_synth.metrics
    print(f"learning test: mAP50 {m['mAP50']:.3f} mAP50-95 {m['mAP50-95']:.3f} "
          f"in {trained_synth.train_seconds:.0f} s of training")
    assert m["mAP50"] >= 0.5
    assert set(m["per_class"]) == {"person", "cow"}
    with open(trained_synth.run_dir / "results.csv") as f:
        total = [float(r["train/total_loss"]) for r in csv.DictReader(f)]
    assert len(total) >= 5
    assert total[-1] < 0.6 * total[0]
    assert sum(b < a for a, b in zip(total, total[1:])) >= 0.7 * (len(total) - 1)  # falling almost every epoch
    for name in ("results.png", "PR_curve.png", "confusion_matrix.png", "val_batch0_pred.jpg"):
        assert (trained_synth.run_dir / name).stat().st_size > 10_000, name
    assert "lr0: 0.002" in (trained_synth.run_dir / "args.yaml").read_text()


def test_gnv2_val_reproduces_training_metrics(trained_synth, capsys, tmp_path):
    code = gnv2_main(["val", "--weights", str(trained_synth.weights), "--data", str(trained_synth.data),
                      "--json", "--workers", "0", "--out", str(tmp_path)])  # its run folder, not in the cwd
    assert code == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert set(out) == {"mAP50", "mAP50-95", "P", "R", "per_class"}
    # best.pt is stored in FP16, metrics.json was measured on the FP32 EMA: equal up to rounding noise
    assert abs(out["mAP50"] - trained_synth.metrics["mAP50"]) < 0.01
    assert abs(out["mAP50-95"] - trained_synth.metrics["mAP50-95"]) < 0.01
    assert out["per_class"]["cow"]["n"] > 0
