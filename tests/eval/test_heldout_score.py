"""benchmarks/heldout_score.py groups a grid's run folders by row, seeds apart, with each run's own mAP50."""

import json
from pathlib import Path

BENCHMARKS = Path(__file__).resolve().parents[2] / "benchmarks"


def test_runs_are_grouped_by_row_without_their_seed_suffix(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(BENCHMARKS))
    from heldout_score import runs_of

    for name, own in (("seeds-yolov8n-s0", 0.7), ("seeds-yolov8n-s1", 0.6), ("seeds-yolov8n-fp32-s0", 0.5),
                      ("seeds-yolov10n-s2", None), ("notes", None)):
        weights = tmp_path / name / "train" / "weights"
        weights.mkdir(parents=True)
        (weights / "best.pt").write_bytes(b"")
        if own is not None:
            (tmp_path / name / "train" / "metrics.json").write_text(json.dumps({"mAP50": own}))
    rows = runs_of([tmp_path])
    assert sorted(rows) == ["seeds-yolov10n", "seeds-yolov8n", "seeds-yolov8n-fp32"]  # "notes" has no seed
    assert [(seed, own) for seed, _, own in rows["seeds-yolov8n"]] == [(0, 0.7), (1, 0.6)]
    assert [(seed, own) for seed, _, own in rows["seeds-yolov10n"]] == [(2, None)]
    assert rows["seeds-yolov8n-fp32"][0][1] == tmp_path / "seeds-yolov8n-fp32-s0" / "train" / "weights" / "best.pt"
