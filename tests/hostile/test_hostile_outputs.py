"""Issue 18, outputs: nothing a user gave us is written into or over, clashing names stay apart, a
kill never leaves half a file under a final name, and a file name that is not UTF-8 crashes nothing.

Every case runs ``gnv2`` in a child process (harness.run_gnv2) on the shared tiny inputs
(write_fixtures: an untrained yolov8n, 64 px frames) and checks the exit code, the one error line,
the inputs byte for byte and the output folder for partial files.
"""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from harness import assert_no_partial_files, assert_one_error, assert_unchanged, run_gnv2, snapshot
from write_fixtures import fill, frame, make_env, write_frames

from gnv2.utils.fileio import output_stems

PREDICT = ["predict", "--weights", "{pt}", "--source"]
AUGMENT = ["augment", "--data", "{data}", "--factor", "2", "--out"]
CONVERT = ["data", "convert", "--from", "coco", "{coco}", "--out"]

INTO_SOURCES = {  # argv -> what the one error line says
    "predict-out-is-the-folder": (PREDICT + ["{frames}", "--out", "{frames}"], "is the source folder"),
    "predict-out-new-inside-it": (PREDICT + ["{frames}", "--out", "{frames}/new/deeper"], "lies inside"),
    "predict-out-a-symlink-to-it": (PREDICT + ["{frames}", "--out", "{frames_link}"], "is the source folder"),
    "predict-one-image-into-its-folder": (PREDICT + ["{frames}/f0.png", "--out", "{frames}"], "is the source folder"),
    "augment-out-is-the-dataset": (AUGMENT + ["{synth}"], "is the source folder"),
    "augment-out-under-a-symlink": (AUGMENT + ["{synth_link}/x"], "lies inside the source folder"),
    "convert-out-is-the-source": (CONVERT + ["{coco}"], "is the source folder"),
    "convert-out-inside-it": (CONVERT + ["{coco}/yolo"], "lies inside the source folder"),
    "weights-convert-over-itself": (["convert", "{pt}", "--out", "{pt}"], "is the source file"),
    "export-over-its-weights": (["export", "--weights", "{pt}", "--no-parity", "--out", "{pt}"], "is the source file"),
}


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    return make_env(tmp_path_factory.mktemp("hostile_outputs"))


@pytest.mark.parametrize("case", sorted(INTO_SOURCES))
def test_an_out_into_or_over_a_source_is_refused_before_anything_is_written(case, env, tmp_path):
    argv, words = INTO_SOURCES[case]
    argv = fill(argv, env, tmp_path / "out")
    before = snapshot(env["root"])
    result = run_gnv2(*argv, cwd=tmp_path)
    assert_one_error(result, argv[0], words, "choose an --out outside it")
    assert_unchanged(before, env["root"])  # no input rewritten, no output file anywhere in the inputs
    assert not (env["frames"] / "new").exists() and not (env["synth"] / "x").exists()


@pytest.mark.parametrize("paths, root, expected", [
    (["f/a.jpg", "f/b.png"], "f", ["a", "b"]),
    (["f/a.jpg", "f/a.png", "f/c.jpg"], "f", ["a.jpg", "a.png", "c"]),
    (["f/cam1/b.jpg", "f/cam2/b.jpg"], "f", ["cam1_b.jpg", "cam2_b.jpg"]),
    (["f/A.jpg", "f/a.png"], "f", ["A.jpg", "a.png"]),  # case-blind: apart on a FAT or APFS disk too
    (["f/a.jpg", "f/a.png", "f/a.png.jpg"], "f", ["a.jpg", "a.png", "a.png_2"]),
    (["x/train/a.jpg", "y/train/a.jpg"], None, ["train_a.jpg", "train_a.jpg_2"]),
    ([os.fsdecode(b"f/\xff\xfe.jpg")], "f", ["%FF%FE"]),
])
def test_output_names_stay_the_stem_unless_inputs_clash(paths, root, expected):
    assert output_stems([Path(p) for p in paths], None if root is None else Path(root)) == expected


def test_predict_on_clashing_names_writes_one_pair_per_input(env, tmp_path):
    before = snapshot(env["root"])
    result = run_gnv2(*fill(PREDICT + ["{clash}", "--out", "{out}"], env, tmp_path / "out"), cwd=tmp_path)
    assert result.rc == 0, result.err
    names = sorted(p.name for p in (tmp_path / "out").iterdir())
    stems = ["a.jpg", "a.png", "c", "cam1_b.jpg", "cam2_b.jpg"]
    assert names == sorted(f"{s}{ext}" for s in stems for ext in (".jpg", ".json"))
    images = {s: json.loads((tmp_path / "out" / f"{s}.json").read_text())["image"] for s in stems}
    assert images == {"a.jpg": "a.jpg", "a.png": "a.png", "c": "c.jpg", "cam1_b.jpg": "b.jpg", "cam2_b.jpg": "b.jpg"}
    assert_no_partial_files(tmp_path / "out")
    assert_unchanged(before, env["root"])


def test_augment_keeps_clashing_sources_apart(tmp_path):
    data = tmp_path / "ds"
    write_frames(data / "images" / "train", ["a.jpg", "a.png", "b.jpg"])
    (data / "labels" / "train").mkdir(parents=True)
    for stem in ("a", "b"):
        (data / "labels" / "train" / f"{stem}.txt").write_text("0 0.5 0.5 0.4 0.4\n")
    (data / "data.yaml").write_text("path: .\ntrain: images/train\nnames: [person, cow]\n")
    before = snapshot(data)
    result = run_gnv2("augment", "--data", data / "data.yaml", "--out", tmp_path / "x", "--factor", "2",
                      "--val-fraction", "0", "--workers", "0", cwd=tmp_path)
    assert result.rc == 0, result.err
    images = sorted(p.name for p in (tmp_path / "x" / "images" / "train").iterdir())
    labels = sorted(p.name for p in (tmp_path / "x" / "labels" / "train").iterdir())
    assert len(images) == len(labels) == 6, (images, labels)  # 3 sources x 2: nothing written over another
    assert "train_a.jpg.jpg" in images and "train_a.png.png" in images
    assert_no_partial_files(tmp_path / "x")
    assert_unchanged(before, data)


def test_predict_on_a_folder_with_a_non_utf8_name_does_the_whole_folder(env, tmp_path):
    src = write_frames(tmp_path / "src", ["good.png"])
    for i, (name, suffix) in enumerate([(b"\xff\xfe.jpg", ".jpg"), (b"caf\xe9.png", ".png")]):  # not UTF-8
        with open(os.path.join(os.fsencode(src), name), "wb") as f:  # (a camera's, an old Windows share's)
            f.write(frame(10 + i, 64, suffix))
    before = snapshot(src)
    result = run_gnv2("predict", "--weights", env["pt"], "--source", src, "--out", tmp_path / "out", cwd=tmp_path)
    assert result.rc == 0, result.err  # no segfault (139), every frame done
    assert "3 image(s)" in result.out and "Traceback" not in result.err
    names = sorted(os.listdir(tmp_path / "out"))
    assert names == sorted(["%FF%FE.jpg", "%FF%FE.json", "caf%E9.jpg", "caf%E9.json", "good.jpg", "good.json"])
    assert json.loads((tmp_path / "out" / "caf%E9.json").read_text())["image"] == "caf%E9.png"
    assert_no_partial_files(tmp_path / "out")
    assert_unchanged(before, src)


def _final_jpegs(out: Path):
    return [p for p in out.glob("*.jpg") if not p.name.startswith(".")] if out.exists() else []


def test_sigkill_while_predict_writes_big_frames_leaves_only_whole_files(env, tmp_path):
    src = write_frames(tmp_path / "big", [f"n{i}.jpg" for i in range(4)], size=2400)
    out = tmp_path / "out"
    before = snapshot(src)
    argv = [sys.executable, "-m", "gnv2", "predict", "--weights", str(env["pt"]), "--source", str(src),
            "--out", str(out), "--imgsz", "64"]
    proc = subprocess.Popen(argv, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            env=dict(os.environ, OMP_NUM_THREADS="1"))
    try:
        deadline = time.monotonic() + 240
        while not _final_jpegs(out) and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.02)
        proc.send_signal(signal.SIGKILL)  # mid-way: while the next frame is being encoded or written
        proc.wait(30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert _final_jpegs(out), "predict wrote nothing before the deadline"
    for temp in out.glob(".*.tmp"):  # what a kill may leave; never under a final name
        temp.unlink()
    assert_no_partial_files(out)  # every .jpg decodes in full and ends in FF D9, every .json parses
    assert_unchanged(before, src)
