"""Property-based fuzzing of both checkpoint readers (hypothesis: seeded, no example database, no deadline).

The examples run in one child process (``fuzz_checkpoints_child.py``) so that its peak RSS is theirs
alone: valid yolov8n files (gnv2 ``.pt`` and the reference's layout) mutated as bytes, as zip members and
as unpickled structures. Each example loads or is one CheckpointError naming the file, and nothing is
written in the working folder (the child asserts both per example). Here: the child passed, both
outcomes occurred, and the mutated files never raised the peak above the warm-up's by more than
PEAK_SLACK beyond one file's size.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

EXAMPLES = 25  # per mutation family (4 families): 13 s on an idle 2-core Xeon, about 35 s under load
PEAK_SLACK = 96 << 20
CHILD = Path(__file__).with_name("fuzz_checkpoints_child.py")


def test_mutated_checkpoints_load_or_are_one_refusal(tmp_path):
    work = tmp_path / "work"
    work.mkdir()
    proc = subprocess.run([sys.executable, str(CHILD), str(work), str(EXAMPLES)], capture_output=True, text=True,
                          timeout=600, env=dict(os.environ, PYTHONHASHSEED="0", OMP_NUM_THREADS="1"))
    assert proc.returncode == 0, (proc.stdout + proc.stderr)[-6000:]
    report = json.loads(proc.stdout.splitlines()[-1])
    assert report["examples"] == 4 * EXAMPLES
    assert report["outcomes"]["refused"] > 0 and report["outcomes"]["loaded"] > 0, report
    assert sum(report["outcomes"].values()) >= report["examples"]
    assert report["peak"] - report["base"] <= report["file_bytes"] + PEAK_SLACK, report
    assert sorted(p.name for p in work.iterdir()) == ["inputs"]
