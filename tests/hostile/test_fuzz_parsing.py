"""Issue 18, property-based: the YAML reader (all four formats) and the key=value parser on mutated
valid inputs. Every example ends in success or one UserError (argparse's own exit 2 for a flag) — never
another exception, never a file written — and a child process running the worst payloads stays under
a stated peak memory. Seeded (derandomize), no example database, no deadline; about 30 s together.
"""

import collections
import os
import re
import subprocess
import sys
import textwrap

import pytest
from harness import assert_unchanged, snapshot
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gnv2.cli.key_value import KeyValueError
from gnv2.utils.errors import UserError

MODEL = ("nc: 2\nscales:\n  n: [0.33, 0.25, 1024]\nbackbone:\n  - [-1, 1, Conv, [16, 3, 2]]\n"
         "  - [-1, 1, Conv, [32, 3, 2]]\n  - [-1, 1, C2f, [32, True]]\n  - [-1, 1, Conv, [64, 3, 2]]\n"
         "  - [-1, 1, Conv, [64, 3, 2]]\nhead:\n  - [[2, 3, 4], 1, Detect, [nc]]\n")
TRAIN_CFG = "epochs: 3\nimgsz: 64\nbatch: 4\nlr0: 0.01\nplots: false\noptimizer: SGD\nname: fuzz\ncos_lr: on\n"
GRID = ("tables:\n  - name: t3\n    baseline: v8\n    train: {epochs: 2, imgsz: 64}\n    rows:\n"
        "      - {model: yolov8n, label: v8}\n      - {model: yolov5n, overrides: {lr0: 0.02}}\n"
        "train: {batch: 4}\n")
SWAPS = ["1", "2", "32", "0.5", "true", "a",  # values that often keep the file valid, then others of every type
         "two", "-1", "0", "1.0e400", ".nan", "-.inf", "[]", "{}", "''", "null", "yes", "Off", "9" * 30, "[[[[1]]]]",
         '"a\\0b"', "!!binary aGk=", "!!set {a}", "*x", "&x 1", "{a: 1, a: 2}", "~", "1e9", "\\xe9", "[a, {b: c}]"]
KEYS = ["nc", "names", "path", "train", "val", "epochs", "rows", "backbone", "head", "roboflow", "lr", "zzz", "plots",
        "scales", "tables", "1", "null", "? [a]"]
SCALAR = re.compile(rb"(?<=[\s\[,:])[A-Za-z0-9_.+-]+(?=[\s\],}]|$)")
FUZZ = settings(derandomize=True, database=None, deadline=None, max_examples=80,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])


@st.composite
def mutated(draw, text: str) -> bytes:
    """``text`` after up to three edits: a random byte, an inserted key line, a value swapped for another (often
    of another type), or a line dropped. No edit at all is the valid text itself."""
    data = text.encode()
    for _ in range(draw(st.integers(0, 3))):
        kind = draw(st.sampled_from(["byte", "key", "swap", "swap", "drop"]))
        lines = data.split(b"\n")
        if kind == "byte" and data:
            at = draw(st.integers(0, len(data) - 1))
            data = data[:at] + bytes([draw(st.integers(0, 255))]) + data[at + 1:]
        elif kind == "key":
            indent, key, value = (draw(st.sampled_from(options)) for options in (["", "  ", "    "], KEYS, SWAPS))
            line = f"{indent}{key}: {value}"
            lines.insert(draw(st.integers(0, len(lines))), line.encode().replace(b"\\xe9", b"\xe9"))
            data = b"\n".join(lines)
        elif kind == "swap":
            spots = list(SCALAR.finditer(data))
            if spots:
                m = spots[draw(st.integers(0, len(spots) - 1))]
                new = draw(st.sampled_from(SWAPS)).encode().replace(b"\\xe9", b"\xe9")
                data = data[:m.start()] + new + data[m.end():]
        elif len(lines) > 1:
            del lines[draw(st.integers(0, len(lines) - 1))]
            data = b"\n".join(lines)
    return data


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    from gnv2.datasets.synth import generate

    return generate(tmp_path_factory.mktemp("fuzz") / "synth", n=4, imgsz=32, seed=0, val_fraction=0.5).parent


OUTCOMES = collections.Counter()  # (test, "ok" | "refused"): the fuzzing must reach both


def ends_well(call, folder, *also):
    """``call()`` succeeds or raises one UserError; nothing under ``folder`` (or ``also``) changes."""
    before = snapshot(folder, *also)
    test = os.environ.get("PYTEST_CURRENT_TEST", "").split(" ")[0]
    try:
        outcome = "refused" if call() == "refused" else "ok"
    except UserError as e:
        assert str(e) and "\n" not in str(e).strip(), repr(e)
        outcome = "refused"
    OUTCOMES[test, outcome] += 1
    assert_unchanged(before, folder, *also)


def data_yaml(dataset):
    return (f"path: {dataset}\ntrain: images/train\nval: [images/val]\nnc: 2\nnames:\n  0: person\n  1: cow\n"
            "roboflow: {workspace: w, version: 2}\n")


@FUZZ
@given(st.data())
def test_data_yaml_mutations_load_or_refuse_in_one_line(dataset, tmp_path_factory, data):
    from gnv2.datasets import load_data_config

    folder = tmp_path_factory.mktemp("d", numbered=True)
    (folder / "data.yaml").write_bytes(data.draw(mutated(data_yaml(dataset))))
    ends_well(lambda: load_data_config(folder / "data.yaml"), folder, dataset)


@FUZZ
@given(st.data())
def test_train_config_mutations_resolve_or_refuse_in_one_line(tmp_path_factory, data):
    from gnv2.train.config import resolve_config

    folder = tmp_path_factory.mktemp("c", numbered=True)
    (folder / "c.yaml").write_bytes(data.draw(mutated(TRAIN_CFG)))
    ends_well(lambda: resolve_config(folder / "c.yaml", out=str(folder / "runs")), folder)


@FUZZ
@given(st.data())
def test_grid_mutations_load_or_refuse_in_one_line(tmp_path_factory, data):
    from gnv2.ablate.grid import load_grid

    folder = tmp_path_factory.mktemp("g", numbered=True)
    (folder / "g.yaml").write_bytes(data.draw(mutated(GRID)))
    ends_well(lambda: load_grid(folder / "g.yaml"), folder)


@FUZZ
@given(st.data())
def test_model_yaml_mutations_parse_or_refuse_in_one_line(tmp_path_factory, data):
    from gnv2.models.parser import load_model_yaml, pick_scale, read_rows

    folder = tmp_path_factory.mktemp("m", numbered=True)
    (folder / "m.yaml").write_bytes(data.draw(mutated(MODEL)))

    def parse():
        cfg, lines = load_model_yaml(folder / "m.yaml")
        pick_scale(cfg, None, folder / "m.yaml")
        read_rows(cfg, folder / "m.yaml", lines)

    ends_well(parse, folder)


@settings(FUZZ, max_examples=12)
@given(st.data())
def test_model_yaml_mutations_build_or_refuse_in_one_line(tmp_path_factory, data):
    from gnv2.models import build_model

    folder = tmp_path_factory.mktemp("b", numbered=True)
    (folder / "m.yaml").write_bytes(data.draw(mutated(MODEL)))
    ends_well(lambda: build_model(str(folder / "m.yaml")), folder)


KV_KEYS = {"train": ["epochs", "imgsz", "batch", "lr0", "plots", "cos_lr", "seed", "name", "resume", "optimizer",
                     "model", "workers", "momentum", "mosaic", "epocs", "max-det", "device"],
           "val": ["conf", "iou", "imgsz", "batch", "half", "split", "max_det", "model", "workers"],
           "predict": ["conf", "imgsz", "source", "max_det", "threads", "model", "features"],
           "export": ["imgsz", "batch", "format", "dynamic", "nms", "no_parity", "opset", "half"]}
BASE_ARGV = {"train": ["--data", "d.yaml"], "val": ["--weights", "w.pt", "--data", "d.yaml"],
             "predict": ["--weights", "w.pt", "--source", "s.jpg"], "export": ["--weights", "w.pt"]}
KV_VALUES = ["", "3", "-1", "0", "1e309", "nan", "-inf", "99999968", "9" * 40, "true", "Off", "maybe", "1.5", "x=y",
             "[", "{a: 1}", "SGD", "cuda:9", "null", " ", "yes"]


@st.composite
def key_values(draw):
    command = draw(st.sampled_from(sorted(KV_KEYS)))
    pairs = draw(st.lists(st.tuples(st.sampled_from(KV_KEYS[command]), st.sampled_from(KV_VALUES)), max_size=5))
    return command, [f"{k}={v}" for k, v in pairs]


@pytest.fixture(scope="module")
def parser():
    from gnv2.cli import build_parser

    return build_parser()


@settings(FUZZ, max_examples=200)
@given(key_values())
def test_key_value_argument_lists_parse_or_refuse_in_one_line(parser, tmp_path_factory, capsys, case):
    from gnv2.cli.key_value import command_parser, translate
    from gnv2.train.config import resolve_config
    from gnv2.utils.defaults import load_defaults

    command, tokens = case
    folder = tmp_path_factory.mktemp("kv", numbered=True)

    def parse():
        try:
            argv = translate(tokens, command_parser(parser, command))
            args = parser.parse_args([command, *BASE_ARGV[command], *argv])
        except KeyValueError as e:  # the CLI prints it as its one line
            assert str(e).startswith(f"gnv2 {command}: error: ") and "\n" not in str(e)
            return "refused"
        except SystemExit as e:  # argparse's own one-line refusal of a flag value
            assert e.code == 2
            err = capsys.readouterr().err.strip()
            assert err.startswith(f"gnv2 {command}: error: ") and "\n" not in err, err
            return "refused"
        if command == "train":
            keys = load_defaults()
            resolve_config(**{k: v for k, v in vars(args).items() if k in keys and k != "out"}, out=str(folder / "r"))

    ends_well(parse, folder)


def test_the_fuzzing_reached_both_success_and_refusal():
    tests = {test for test, _ in OUTCOMES}
    if len(tests) < 6:
        pytest.skip("run with the fuzz tests above")
    for test in tests:
        seen = " ".join(f"{t.split('::')[-1]}:{o}:{n}" for (t, o), n in OUTCOMES.items())
        assert OUTCOMES[test, "ok"] and OUTCOMES[test, "refused"], seen


PAYLOADS = textwrap.dedent(r'''
    import struct, zlib
    from gnv2.utils.yaml_io import parse_yaml
    from gnv2.datasets.imageio import decode_image, ImageDecodeError
    from gnv2.utils.errors import ConfigError

    laughs = "a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
        f"{c}: &{c} [*{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}]\n" for p, c in zip("abcdefgh", "bcdefghi"))
    texts = [laughs, "[" * 20000 + "]" * 20000, "k: " + "v" * 1_000_000, "{" + ", ".join(f"k{i}: {i}" for i in
             range(20000)) + ", k1: 0}"]
    refused = 0
    for text in texts:
        try:
            parse_yaml(text, "payload.yaml")
        except ConfigError:
            refused += 1
    def chunk(t, d):
        return struct.pack(">I", len(d)) + t + d + struct.pack(">I", zlib.crc32(t + d))
    side = 12000  # 144 M grey pixels, a 140 KB file: 432 MB once decoded to BGR
    z, row = zlib.compressobj(1), b"\0" * (side + 1)
    idat = b"".join(z.compress(row) for _ in range(side)) + z.flush()
    png = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", side, side, 8, 0, 0, 0, 0)) + chunk(
        b"IDAT", idat) + chunk(b"IEND", b"")
    try:
        decode_image(png)
    except ImageDecodeError:
        refused += 1
    # VmHWM, not ru_maxrss: Linux keeps the forking parent's (pytest's) peak in ru_maxrss across exec
    peak_kb = next(int(l.split()[1]) for l in open("/proc/self/status") if l.startswith("VmHWM:"))
    print(refused, peak_kb // 1024)
''')
PEAK_MB = 300  # python + numpy + OpenCV + PyYAML is about 70 MB; the 12000x12000 PNG alone would be 576 MB


def test_the_worst_payloads_are_refused_under_a_stated_peak_memory():
    out = subprocess.run([sys.executable, "-c", PAYLOADS], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    refused, peak_mb = map(int, out.stdout.split())
    assert refused == 4, out.stdout  # aliases, 20000-deep nesting, a duplicate among 20000 keys, the PNG
    assert peak_mb < PEAK_MB, f"peak {peak_mb} MB"
