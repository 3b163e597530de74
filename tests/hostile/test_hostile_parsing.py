"""Issue 18, numbers and text that parse badly, the silently wrong empty value, and the image pixel cap.

Each row of a table is one hostile input for one command: a latin-1 byte, a duplicate key, a wrong
type or an unknown key in each of the four YAML formats (data, model, train config, grid) and in a
.txt image list; numbers that overflow, are NaN or are absurdly large for several flags; ``key=``
with nothing after it; images whose header promises 400 M pixels. Every row asserts, through
tests/hostile/harness.py: the exit code, exactly one ``gnv2 CMD: error:`` line (naming file:line
where a file is at fault), no traceback, the inputs byte-identical and nothing written. The bulk runs
``gnv2.cli.main`` in this process (a child process costs seconds of start-up on a loaded machine);
one row of each kind also runs as a real ``python -m gnv2`` child.
"""

import struct
import zlib

import cv2
import numpy as np
import pytest
from harness import Result, assert_one_error, assert_unchanged, run_gnv2, snapshot

from gnv2.cli import main

MODEL = ("nc: 2\nbackbone:\n  - [-1, 1, Conv, [16, 3, 2]]\n  - [-1, 1, Conv, [32, 3, 2]]\n"
         "  - [-1, 1, Conv, [32, 3, 2]]\n  - [-1, 1, Conv, [64, 3, 2]]\n  - [-1, 1, Conv, [64, 3, 2]]\n"
         "head:\n  - [[2, 3, 4], 1, Detect, [nc]]\n")
GRID = "name: t\nrows:\n  - yolov8n\n  - {model: yolov5n, overrides: {lr0: 0.02}}\n"
TRAIN_CFG = "epochs: 1\nlr0: 0.01\nplots: false\n"


def png_header(width, height):
    """A PNG whose IHDR says ``width`` x ``height`` (its pixel data is a token: the header is what counts)."""
    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\0" * 64)) + chunk(b"IEND", b"")


def jpeg_header(width, height):
    """A JPEG whose baseline frame header (SOF0) says ``width`` x ``height``, with an end marker."""
    sof = struct.pack(">BHHB", 8, height, width, 3) + b"\x01\x11\x00\x02\x11\x00\x03\x11\x00"
    scan = b"\xff\xda\x00\x02" + b"\x00" * 16 + b"\xff\xd9"
    return b"\xff\xd8\xff\xc0" + struct.pack(">H", len(sof) + 2) + sof + scan


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    from gnv2.datasets.synth import generate
    from gnv2.models import build_model
    from gnv2.models.io import save_weights

    root = tmp_path_factory.mktemp("parsing")
    data = generate(root / "synth", n=4, imgsz=64, seed=0, val_fraction=0.5)
    pt = save_weights(build_model("yolov8n", nc=2, names=["person", "cow"]), root / "w.pt")
    return {"root": root, "data": data, "synth": data.parent, "pt": pt}


NAMES = "names: [person, cow]\n"


def data_text(env, **replace):
    text = f"path: {env['synth']}\ntrain: images/train\nval: images/val\nnames: [person, cow]\n"
    for old, new in replace.items():
        text = text.replace(old, new)
    return text


def inline(argv, capsys) -> Result:
    """``gnv2 ARGV`` in this process, as the harness's Result (an exception other than the CLI's own exit
    propagates and fails the test: a traceback)."""
    capsys.readouterr()
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as e:  # argparse's own one-line refusal
        rc = e.code
    captured = capsys.readouterr()
    return Result(rc, captured.out, captured.err)


def refused(env, tmp_path, capsys, command, argv, files, *words):
    """Write ``files`` (name -> bytes) into tmp_path, run, and check every promise of a refusal."""
    for name, content in files.items():
        (tmp_path / name).write_bytes(content if isinstance(content, bytes) else content.encode())
    out = tmp_path / "runs"
    argv = [str(a).format(tmp=tmp_path, out=out, **env) for a in argv]
    before = snapshot(tmp_path, env["synth"], env["pt"])
    line = assert_one_error(inline(argv, capsys), command, *words)
    assert_unchanged(before, tmp_path, env["synth"], env["pt"])
    assert not out.exists(), f"{out} was written"
    return line


TRAIN = ["train", "--data", "{data}", "--epochs", "1", "--imgsz", "64", "--out", "{out}"]
CHECK = ["data", "check", "--data"]
DCHECK = CHECK + ["{tmp}/d.yaml"]
WITH_MODEL, WITH_CONFIG = TRAIN + ["--model", "{tmp}/m.yaml"], TRAIN + ["--config", "{tmp}/c.yaml"]
GRID_LIST = ["ablate", "--grid", "{tmp}/g.yaml", "--list", "--out", "{out}"]

LATIN1 = {  # the kind: a byte 0xe9 (latin-1 'e acute') in every file a user gives us; (argv, files, words)
    "data-yaml-data-check": (DCHECK, {"d.yaml": lambda env, tmp: b"# caf\xe9 barn\n" + data_text(env).encode()},
                             "d.yaml:1:", "column 6"),
    "data-yaml-train": (TRAIN[:2] + ["{tmp}/d.yaml"] + TRAIN[3:],
                        {"d.yaml": lambda env, tmp: b"names: [caf\xe9]\n" + data_text(env, **{NAMES: ""}).encode()},
                        "d.yaml:1:", "column 12"),
    "model-yaml": (WITH_MODEL, {"m.yaml": MODEL.encode() + b"# \xe9\n"}, "m.yaml:10:", "column 3"),
    "train-config": (WITH_CONFIG, {"c.yaml": b"epochs: 1\nname: caf\xe9\n"}, "c.yaml:2:",
                     "column 10"),
    "grid": (GRID_LIST, {"g.yaml": GRID.encode() + b"# \xe9\n"},
             "g.yaml:5:"),
    "txt-image-list": (CHECK + ["{tmp}/l.yaml"], {"list.txt": b"a.jpg\nimages/caf\xe9.jpg\n", "l.yaml": lambda env, tmp:
                       f"path: {env['synth']}\ntrain: {tmp}/list.txt\n{NAMES}".encode()}, "list.txt:2:", "column 11"),
    "txt-image-list-train": (TRAIN[:2] + ["{tmp}/l.yaml"] + TRAIN[3:], {"list.txt": b"\xe9\n", "l.yaml":
                             lambda env, tmp:
                             f"path: {env['synth']}\ntrain: {tmp}/list.txt\nval: images/val\n{NAMES}".encode()},
                             "list.txt:1:", "column 1"),
}


@pytest.mark.parametrize("case", sorted(LATIN1))
def test_a_latin1_byte_is_one_line_naming_file_line_and_column(case, env, tmp_path, capsys):
    argv, files, *words = LATIN1[case]
    files = {name: content(env, tmp_path) if callable(content) else content for name, content in files.items()}
    refused(env, tmp_path, capsys, argv[0], argv, files, "not UTF-8 text (byte 0xe9", *words)


DUPLICATES = {  # the kind: a key given twice (YAML itself keeps the last one without a word)
    "data": (DCHECK, "d.yaml", "names: [a, b]\n", "names", 5, 4),
    "data-nested": (DCHECK, "d.yaml", "roboflow: {project: x, project: y}\n", "project", 5, 5),
    "model": (WITH_MODEL, "m.yaml", "nc: 3\n", "nc", 10, 1),
    "train-config": (WITH_CONFIG, "c.yaml", "lr0: 0.02\n", "lr0", 4, 2),
    "grid": (GRID_LIST, "g.yaml", "name: u\n", "name", 5, 1),
}
BASE = {"d.yaml": None, "m.yaml": MODEL, "c.yaml": TRAIN_CFG, "g.yaml": GRID}


@pytest.mark.parametrize("case", sorted(DUPLICATES))
def test_a_duplicate_key_is_refused_with_both_lines(case, env, tmp_path, capsys):
    argv, name, extra, key, line, first = DUPLICATES[case]
    text = (BASE[name] or data_text(env)) + extra
    refused(env, tmp_path, capsys, argv[0], argv, {name: text}, f"{name}:{line}: duplicate key {key!r}",
            f"(first at line {first})")


WRONG = {  # the kind: a value of the wrong type, or a number out of all reason, in a file
    "data-nc-two": (DCHECK, "d.yaml", {"names:": "nc: two\nnames:"}, "d.yaml:4: 'nc' must be an integer"),
    "data-nc-inf": (DCHECK, "d.yaml", {"names:": "nc: .inf\nnames:"}, "'nc' must be an integer"),
    "data-names-number": (DCHECK, "d.yaml", {"[person, cow]": "5"}, "'names' must be a list"),
    "data-train-mapping": (DCHECK, "d.yaml", {"images/train": "{a: 1}"}, "d.yaml:2", "expected a path"),
    "model-nc-two": (WITH_MODEL, "m.yaml", {"nc: 2": "nc: two"}, "m.yaml:1: 'nc' must be an"),
    "model-repeats-huge": (WITH_MODEL, "m.yaml", {"[-1, 1, Conv, [16": "[-1, 99999999, Conv, [16"},
                           "m.yaml:3", "repeats must be an integer from 1 to 100"),
    "model-channels-huge": (WITH_MODEL, "m.yaml", {"[16, 3, 2]": "[1600000000, 3, 2]"},
                            "m.yaml:3", "out of range"),
    "train-epochs-three": (WITH_CONFIG, "c.yaml", {"epochs: 1": "epochs: three"},
                           "c.yaml:1: --epochs three: expected a whole number from 1 to 1000000"),
    "train-lr0-nan": (WITH_CONFIG, "c.yaml", {"lr0: 0.01": "lr0: .nan"},
                      "c.yaml:2: --lr0 nan: expected a finite number"),
    "train-plots-maybe": (WITH_CONFIG, "c.yaml", {"plots: false": "plots: maybe"},
                          "c.yaml:3: --plots 'maybe' is not a boolean; use true/false, yes/no or on/off"),
    "train-plots-one": (WITH_CONFIG, "c.yaml", {"plots: false": "plots: 1"}, "is not a boolean"),
    "train-name-list": (WITH_CONFIG, "c.yaml", {"epochs: 1": "name: [a, b]"},
                        "c.yaml:1: --name must be a single value"),
    "train-alias": (WITH_CONFIG, "c.yaml", {"epochs: 1": "epochs: &e 1", "lr0: 0.01": "lr0: *e"},
                    "c.yaml:2: YAML aliases (*name) are not supported"),
    "model-nc-5000-digits": (WITH_MODEL, "m.yaml", {"nc: 2": "nc: " + "9" * 5000}, "a number of more than 4300 digits"),
    "grid-control-character": (GRID_LIST, "g.yaml", {"name: t": "name: t\x07"}, "g.yaml:1: not valid YAML",
                               "character 0x0007 is not allowed"),
    "grid-rows-number": (GRID_LIST, "g.yaml",
                         {"rows:\n  - yolov8n\n  - {model: yolov5n, overrides: {lr0: 0.02}}\n": "rows: 5\n"},
                         "'rows' must be a non-empty list"),
}


@pytest.mark.parametrize("case", sorted(WRONG))
def test_a_wrong_type_is_one_line_naming_file_line_and_key(case, env, tmp_path, capsys):
    argv, name, edits, *words = WRONG[case]
    text = BASE[name] or data_text(env)
    for old, new in edits.items():
        assert old in text
        text = text.replace(old, new)
    refused(env, tmp_path, capsys, argv[0], argv, {name: text}, *words)


UNKNOWN = {  # gnv2's own formats refuse a key they do not know
    "model": (WITH_MODEL, "m.yaml", "activation: relu\n", "m.yaml:10: unknown key 'activation'"),
    "train-config": (WITH_CONFIG, "c.yaml", "lr: 0.1\n", "c.yaml:4: unknown hyper-parameter 'lr'"),
    "grid": (GRID_LIST, "g.yaml", "rowz: []\n", "unknown key 'rowz'"),
}


@pytest.mark.parametrize("case", sorted(UNKNOWN))
def test_an_unknown_key_in_our_own_formats_is_refused(case, env, tmp_path, capsys):
    argv, name, extra, *words = UNKNOWN[case]
    refused(env, tmp_path, capsys, argv[0], argv, {name: BASE[name] + extra}, *words)


@pytest.mark.parametrize("extra, warned", [("vall: images/val\n", ["'vall'"]), ("kpt_shape: [17, 3]\nflip: 1\n",
                                            ["'kpt_shape'", "'flip'"]),
                                           ("roboflow: {workspace: w, project: p}\ndownload: https://x/y.zip\n", [])])
def test_an_unknown_key_in_a_data_yaml_is_only_warned_about(extra, warned, env, tmp_path, caplog):
    from gnv2.datasets import load_data_config

    (tmp_path / "d.yaml").write_text(data_text(env) + extra)
    with caplog.at_level("WARNING"):
        cfg = load_data_config(tmp_path / "d.yaml")
    assert cfg["names"] == ["person", "cow"] and len(cfg["train"]) == 2
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == (1 if warned else 0), lines
    for key in warned:
        assert key in lines[0] and "d.yaml:5: ignoring unknown key" in lines[0]


@pytest.mark.parametrize("word, value", [(w, True) for w in ("true", "True", "TRUE", "yes", "Yes", "on", "On")] +
                         [(w, False) for w in ("false", "False", "no", "No", "off", "OFF")])
def test_one_boolean_vocabulary_in_yaml_key_value_and_the_api(word, value, tmp_path):
    from gnv2.cli import build_parser
    from gnv2.cli.key_value import command_parser, translate
    from gnv2.train.config import resolve_config

    (tmp_path / "c.yaml").write_text(f"plots: {word}\ncos_lr: {word}\n")
    from_file = resolve_config(tmp_path / "c.yaml")
    from_api = resolve_config(plots=word, cos_lr=word)
    parser = build_parser()
    argv = ["train"] + translate([f"plots={word}", f"cos_lr={word}"], command_parser(parser, "train"))
    args = parser.parse_args(argv)
    assert (from_file["plots"], from_file["cos_lr"], from_api["plots"], from_api["cos_lr"]) == (value,) * 4
    assert (args.plots, args.cos_lr) == (value, value)


NUMBERS = {  # flag values that overflow, are not numbers, or are far beyond any use: the flag and its range
    "train-epochs-1e309": (TRAIN + ["--epochs", "1e309"], "--epochs inf: expected a whole number from 1 to 1000000"),
    "train-epochs-negative": (TRAIN + ["--epochs", "-5"], "epochs must be >= 1"),
    "train-epochs-huge": (TRAIN + ["--epochs", "1" + "0" * 400], "--epochs", "must be <= 1000000"),
    "train-imgsz": (TRAIN + ["--imgsz", "99999968"], "--imgsz 99999968: must be at most 8192"),
    "train-batch-1e9": (TRAIN + ["--batch", "1e9"], "--batch 1000000000: must be <= 4096"),
    "train-lr0-nan": (TRAIN + ["--lr0", "nan"], "--lr0 nan: expected a finite number"),
    "train-momentum-inf": (TRAIN + ["--momentum=-inf"], "--momentum -inf: expected a finite number"),
    "train-seed-huge": (TRAIN + ["--seed", "9" * 30], "--seed", "must be <= 2147483647"),
    "train-workers-float": (TRAIN + ["--workers", "2.5"], "--workers 2.5: expected a whole number from 0 to"),
    "predict-imgsz": (["predict", "--weights", "{pt}", "--source", "{synth}", "--imgsz", "99999968", "--out", "{out}"],
                      "--imgsz 99999968: must be at most 8192"),
    "predict-conf-nan": (["predict", "--weights", "{pt}", "--source", "{synth}", "--conf", "nan", "--out", "{out}"],
                         "--conf nan: must be a number between 0 and 1"),
    "predict-max-det-huge": (["predict", "--weights", "{pt}", "--source", "{synth}", "--max-det", "9" * 25, "--out",
                              "{out}"], "--max-det", "must be <= 2147483647"),
    "val-imgsz": (["val", "--weights", "{pt}", "--data", "{data}", "--imgsz", "99999968"], "must be at most 8192"),
    "val-iou-inf": (["val", "--weights", "{pt}", "--data", "{data}", "--iou", "inf"], "--iou inf: must be a number"),
    "export-imgsz": (["export", "--weights", "{pt}", "--imgsz", "99999968", "--out", "{out}/w.onnx"],
                     "--imgsz 99999968: must be at most 8192"),
    "profile-imgsz": (["profile", "yolov8n", "--imgsz", "99999968"], "--imgsz 99999968: must be at most 8192"),
    "bench-imgsz": (["bench", "--models", "yolov8n", "--imgsz", "1" + "0" * 30], "--imgsz", "must be at most 8192"),
    "synth-imgsz": (["data", "synth", "--out", "{out}", "--imgsz", "99999968"], "--imgsz 99999968: must be <= 8192"),
    "synth-n": (["data", "synth", "--out", "{out}", "--n", "9" * 25], "--n", "must be <= 2147483647"),
    "export-batch": (["export", "--weights", "{pt}", "--batch", "1000000000", "--out", "{out}/w.onnx"],
                     "--batch 1000000000: must be <= 4096"),
    "val-batch": (["val", "--weights", "{pt}", "--data", "{data}", "--batch", "99999"],
                  "--batch 99999: must be <= 4096"),
    "export-imgsz-float": (["export", "--weights", "{pt}", "--imgsz", "1e309", "--out", "{out}/w.onnx"], "--imgsz",
                           "invalid int value"),
}


@pytest.mark.parametrize("case", sorted(NUMBERS))
def test_a_bad_number_is_one_line_naming_the_flag_and_range(case, env, tmp_path, capsys):
    argv, *words = NUMBERS[case]
    refused(env, tmp_path, capsys, argv[0], argv, {}, *words)


EMPTY = {  # key= with nothing after it: never "the default" without a word
    "train-epochs": (["train", "data={data}", "epochs=", "out={out}"], "epochs= has no value; write epochs=N or leave"),
    "train-imgsz": (["train", "data={data}", "imgsz=", "out={out}"], "imgsz= has no value; write imgsz=N"),
    "train-plots": (["train", "data={data}", "plots=", "out={out}"], "plots= has no value; write plots=true or"),
    "train-model": (["train", "model=", "data={data}", "out={out}"], "model= has no value"),
    "train-flag-form": (TRAIN + ["--epochs", ""], "argument --epochs: has no value"),
    "val-conf": (["val", "weights={pt}", "data={data}", "conf="], "conf= has no value; write conf=N"),
    "predict-source": (["predict", "model={pt}", "source=", "out={out}"], "source= has no value"),
    "export-imgsz": (["export", "weights={pt}", "imgsz=", "out={out}/w.onnx"], "imgsz= has no value; write imgsz=N"),
    "ablate-set": (["ablate", "--grid", "{tmp}/g.yaml", "--set", "epochs=", "--list", "--out", "{out}"],
                   "--set epochs= has no value"),
}


@pytest.mark.parametrize("case", sorted(EMPTY))
def test_an_empty_key_value_is_refused_for_every_command(case, env, tmp_path, capsys):
    argv, *words = EMPTY[case]
    refused(env, tmp_path, capsys, argv[0], argv, {"g.yaml": GRID}, *words)


@pytest.mark.parametrize("suffix, header", [(".png", png_header), (".jpg", jpeg_header)])
def test_predict_refuses_a_huge_image_from_its_header(suffix, header, env, tmp_path, capsys):
    refused(env, tmp_path, capsys, "predict", ["predict", "--weights", "{pt}", "--source", f"{{tmp}}/big{suffix}",
                                               "--out", "{out}"], {f"big{suffix}": header(20000, 20000)},
            "big", "20000x20000 is 400,000,000 pixels, over the limit of 134,217,728", "GNV2_MAX_IMAGE_PIXELS")


def test_the_pixel_limit_is_read_from_the_environment_at_each_call(monkeypatch):
    from gnv2.datasets.imageio import ImageDecodeError, decode_image

    small = cv2.imencode(".png", np.zeros((30, 40, 3), np.uint8))[1].tobytes()
    assert decode_image(small).shape == (30, 40, 3)
    monkeypatch.setenv("GNV2_MAX_IMAGE_PIXELS", "1199")
    with pytest.raises(ImageDecodeError, match="40x30 is 1,200 pixels, over the limit of 1,199"):
        decode_image(small)
    monkeypatch.setenv("GNV2_MAX_IMAGE_PIXELS", "1200")
    assert decode_image(small).shape == (30, 40, 3)


@pytest.mark.parametrize("suffix", [".png", ".jpg", ".bmp", ".webp", ".tiff"])
@pytest.mark.parametrize("size", [(37, 23), (1, 640), (4097, 3)])
def test_header_sizes_match_what_opencv_writes(suffix, size):
    from gnv2.datasets.image_header import image_size

    width, height = size
    ok, encoded = cv2.imencode(suffix, np.full((height, width, 3), 90, np.uint8))
    assert ok and image_size(encoded.tobytes()) == (width, height)
    assert image_size(png_header(20000, 30000)) == (20000, 30000)
    assert image_size(jpeg_header(20000, 30000)) == (20000, 30000)
    assert image_size(encoded.tobytes()[:12]) is None  # cut short: unknown, OpenCV decides


def test_predict_on_a_folder_skips_a_huge_frame_with_one_warning(env, tmp_path):
    frames = tmp_path / "frames"
    frames.mkdir()
    (frames / "a.png").write_bytes(cv2.imencode(".png", np.zeros((64, 64, 3), np.uint8))[1].tobytes())
    (frames / "b.png").write_bytes(png_header(20000, 20000))
    before = snapshot(frames)
    result = run_gnv2("predict", "--weights", env["pt"], "--source", frames, "--out", tmp_path / "pred")
    assert result.rc == 0 and "Traceback" not in result.err and "error" not in result.err, result.err
    assert result.err.count("b.png: 20000x20000 is 400,000,000 pixels, over the limit of 134,217,728") == 1, result.err
    assert sorted(p.name for p in (tmp_path / "pred").iterdir()) == ["a.jpg", "a.json"]
    assert_unchanged(before, frames)


def test_data_check_training_and_val_skip_a_huge_image_with_one_warning(env, tmp_path, capsys, caplog):
    import shutil

    synth = shutil.copytree(env["synth"], tmp_path / "synth")
    (synth / "images" / "train" / "zz_big.png").write_bytes(png_header(30000, 30000))
    data = synth / "data.yaml"
    inputs = [synth / "images", synth / "labels" / "train", synth / "labels" / "val", data]
    before = snapshot(*inputs)
    check = inline(["data", "check", "--data", data], capsys)
    assert check.rc == 1 and "zz_big.png" in check.out and "900,000,000 pixels, over the limit" in check.out, check
    with caplog.at_level("WARNING"):
        result = inline(["train", "--data", data, "--epochs", "1", "--imgsz", "64", "--batch", "2", "--workers", "0",
                         "--no-plots", "--out", tmp_path / "runs", "--name", "r"], capsys)
    assert result.rc == 0, result.err
    skipped = [r.getMessage() for r in caplog.records if "zz_big.png" in r.getMessage()]
    assert len(skipped) == 1 and skipped[0].startswith("skipping") and "over the limit" in skipped[0], skipped
    assert (tmp_path / "runs" / "r" / "weights" / "last.pt").is_file()
    (synth / "images" / "val" / "zz_big.jpg").write_bytes(jpeg_header(40000, 40000))
    inputs.append(synth / "images" / "val" / "zz_big.jpg")
    before = snapshot(*inputs)
    caplog.clear()
    with caplog.at_level("WARNING"):
        result = inline(["val", "--weights", env["pt"], "--data", data, "--imgsz", "64", "--workers", "0"], capsys)
    assert result.rc == 0, result.err
    skipped = [r.getMessage() for r in caplog.records if "zz_big.jpg" in r.getMessage()]
    assert len(skipped) == 1 and "40000x40000 is 1,600,000,000 pixels, over the limit" in skipped[0], skipped
    assert_unchanged(before, *inputs)


@pytest.mark.parametrize("argv, files, words", [
    (["train", "data={tmp}/d.yaml", "epochs=", "out={tmp}/runs"], {}, ["epochs= has no value"]),
    (["data", "check", "--data", "{tmp}/d.yaml"], {"d.yaml": b"names: [caf\xe9]\n"}, ["d.yaml:1: not UTF-8 text"]),
])
def test_as_a_real_child_process(argv, files, words, tmp_path):
    for name, content in files.items():
        (tmp_path / name).write_bytes(content if isinstance(content, bytes) else content.encode())
    before = snapshot(tmp_path)
    result = run_gnv2(*[a.format(tmp=tmp_path) for a in argv], cwd=tmp_path)
    assert_one_error(result, argv[0], *words)
    assert_unchanged(before, tmp_path)
    assert not (tmp_path / "runs").exists()


def test_a_latin1_byte_in_a_label_file_names_its_line_in_data_check_and_training(env, tmp_path, capsys, caplog):
    import shutil

    synth = shutil.copytree(env["synth"], tmp_path / "synth")
    label = sorted((synth / "labels" / "train").glob("*.txt"))[0]
    label.write_bytes(label.read_bytes() + b"0 0.5 0.5 0.1 0.1 # vach\xe9\n")
    line = label.read_bytes().count(b"\n")
    check = inline(["data", "check", "--data", synth / "data.yaml"], capsys)
    assert check.rc == 1 and f"{label.name}:{line}: not UTF-8 text (byte 0xe9)" in check.out, check
    with caplog.at_level("WARNING"):
        result = inline(["train", "--data", synth / "data.yaml", "--epochs", "1", "--imgsz", "64", "--batch", "2",
                         "--workers", "0", "--no-plots", "--out", tmp_path / "runs", "--name", "r"], capsys)
    assert result.rc == 0, result.err
    skipped = [r.getMessage() for r in caplog.records if label.name in r.getMessage()]
    assert len(skipped) == 1 and f"{label.name}:{line}: not UTF-8 text" in skipped[0], skipped
