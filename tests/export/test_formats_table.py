"""One table of formats: the exporter, bench, the grid's latency, open_backend and the CLI choices all read
it, so a new format is one entry (and its writer and runner modules)."""

import argparse
import importlib.util
import shutil
from dataclasses import replace

import pytest

from export_helpers import one_torch_thread_per_module  # noqa: F401 (autouse fixture)
from gnv2.cli import bench as bench_cli
from gnv2.cli import export as export_cli
from gnv2.export.bench import bench_variants, latency_formats
from gnv2.export.exporter import default_out, export
from gnv2.models import build_model
from gnv2.runtime.formats import (BENCH_FORMATS, EXPORT_FORMATS, FORMATS, Format, format_of_file, get_format,
                                  open_file, resolve)
from gnv2.runtime.loader import open_backend
from gnv2.utils.errors import UnsupportedError, UserError

EXPECTED = ("torch", "onnx", "onnx-opencv", "onnx-fp16", "onnx-int8", "engine", "openvino", "openvino-int8")


def installed(fmt):
    return fmt.needs is None or importlib.util.find_spec(fmt.needs) is not None


def test_the_table_holds_every_format_with_lazily_named_modules():
    assert tuple(FORMATS) == EXPECTED
    for fmt in FORMATS.values():
        assert fmt.extension in (".pt", ".onnx", ".engine", ".xml")
        for dotted in filter(None, (fmt.writer, fmt.runner)):
            assert ":" in dotted and dotted.startswith("gnv2.")
            if installed(fmt) and fmt.name != "engine":  # engine: tensorrt imported only inside its functions
                assert callable(resolve(dotted)), dotted
    assert get_format("onnx").parity_tol == 1e-4 and get_format("onnx-int8").int8 and get_format("openvino-int8").int8
    assert "bf16" in get_format("openvino").precisions and get_format("onnx").precisions == ("fp32",)


def test_cli_choices_and_default_names_come_from_the_table():
    parser = argparse.ArgumentParser()
    export_cli.add_arguments(parser)
    choices = next(a.choices for a in parser._actions if a.dest == "format")
    assert tuple(choices) == EXPORT_FORMATS == EXPECTED[1:]
    model = build_model("yolov8n", nc=2)
    assert {f: default_out(model, None, f).name for f in ("onnx-int8", "openvino", "engine")} == {
        "onnx-int8": "yolov8n-int8.onnx", "openvino": "yolov8n.xml", "engine": "yolov8n.engine"}
    bench_parser = argparse.ArgumentParser()
    bench_cli.add_arguments(bench_parser)
    help_text = next(a.help for a in bench_parser._actions if a.dest == "formats")
    assert all(name in help_text for name in BENCH_FORMATS)
    assert latency_formats(int8=True) == ["onnx", "onnx-int8"]


def test_open_backend_picks_the_runner_by_the_tables_suffix(tmp_path):
    assert format_of_file("a/b.onnx").name == "onnx" and format_of_file("m.XML").name == "openvino"
    assert format_of_file("m.pt").name == "torch" and format_of_file("m.tflite") is None
    assert open_file(tmp_path / "m.tflite") is None
    with pytest.raises(UserError, match="unknown weights kind '.tflite'"):
        (tmp_path / "m.tflite").write_bytes(b"x")
        open_backend(tmp_path / "m.tflite")


def test_bench_all_times_every_installed_format_at_each_native_precision():
    amx = [label for _, _, label in bench_variants(["all"], flags={"amx_bf16"}, log=lambda *a: None)]
    avx2 = [label for _, _, label in bench_variants(["all"], flags={"avx2"}, log=lambda *a: None)]
    if installed(FORMATS["openvino"]):
        assert "openvino:bf16" in amx and "openvino:fp32" in amx and "openvino-int8:bf16" in amx
        assert "openvino:fp32" in avx2 and not any(label.endswith(":bf16") for label in avx2)
    assert {"torch", "onnx", "onnx-fp16", "onnx-int8"} <= set(amx) and "engine" not in amx
    forced = [label for _, _, label in bench_variants(["onnx", "openvino"], precision="fp32", flags={"amx_bf16"})]
    assert forced == ["onnx", "openvino:fp32"]
    with pytest.raises(UserError, match="unknown \\['tflite'\\]"):
        bench_variants(["tflite"])


def test_a_missing_runtime_is_one_line_naming_the_install(monkeypatch):
    monkeypatch.setitem(FORMATS, "openvino", replace(FORMATS["openvino"], needs="no_such_module_gnv2"))
    with pytest.raises(UnsupportedError, match="pip install 'gnv2\\[openvino\\]'"):
        export("yolov8n", "openvino", imgsz=64, log=lambda *a: None)


def test_a_new_format_is_one_entry(tmp_path, monkeypatch):
    """An entry whose writer is any callable (here shutil.copyfile: it takes the FP32 ONNX and the output
    path and nothing else) is exported, named, opened and parity-checked with no other change."""
    monkeypatch.setitem(FORMATS, "onnx-copy", Format("onnx-copy", "-copy.onnx", "gnv2.runtime.backends:OnnxBackend",
                                                      "shutil:copyfile", parity_tol=1e-4))
    lines = []
    out = export(build_model("yolov8n", nc=2), "onnx-copy", imgsz=64, out=tmp_path / "m-copy.onnx", log=lines.append)
    assert out.is_file() and "[ok]" in lines[-1]
    assert open_backend(out).card.format == "onnx-copy" and shutil.copyfile is resolve("shutil:copyfile")
