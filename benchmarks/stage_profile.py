"""Where YOLOv8s' and GNV2's time goes, per runtime: backbone / neck / head ms, ms per GFLOP, and top operators.

    .venv/bin/python benchmarks/stage_profile.py [--models yolov8s gnv2] [--imgsz 320 640] [--threads 2] [--runs 20]
        [--data ../shared/data/coco256/data.yaml]

Each model is exported once per size (FP32 ONNX, and its OpenVINO IR where openvino is installed) and
profiled with the runtime's own profiler: ONNX Runtime's kernel events (``gnv2.export.bench.op_profile``)
and OpenVINO's per-layer perf counts at FP32 and, where the CPU computes BF16 natively, BF16
(``gnv2.export.stage_profile``); with ``--data``, also the OpenVINO INT8 IR (NNCF, calibrated on its images as
``gnv2 export --format openvino-int8`` does), its float rest at each of those precisions. Profiled runs are
slower than plain ones (the profiler's own cost, per node); the stage shares and ms per GFLOP are what
compare. Random weights: latency does not depend on them.
"""

import argparse
import json
import sys
import tempfile
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gnv2.export.bench import layer_stages, op_profile, timing_input  # noqa: E402
from gnv2.export.exporter import export  # noqa: E402
from gnv2.export.stage_profile import op_lines, openvino_profile, stage_gflops, stage_table  # noqa: E402
from gnv2.runtime.formats import FORMATS  # noqa: E402
from gnv2.runtime.loader import load_model  # noqa: E402
from gnv2.utils.cpu import cpu_model, has_native_bf16  # noqa: E402
from gnv2.utils.errors import UnsupportedError  # noqa: E402


def profile_one(name, imgsz, threads, runs, workdir, log, data=None):
    model = load_model(name).model
    stages = layer_stages(model)
    gflops = stage_gflops(model, imgsz, stages)
    x = timing_input(imgsz).numpy()
    quiet = lambda *a: None  # noqa: E731
    onnx = export(model, "onnx", imgsz=imgsz, out=Path(workdir) / f"{name}-{imgsz}.onnx", parity=False, log=quiet)
    ops, per_stage = op_profile(onnx, x, threads, stages, runs)
    results = [dict(model=name, imgsz=imgsz, runtime="onnxruntime fp32", stages=per_stage, ops=ops, gflops=gflops)]
    try:
        FORMATS["openvino"].require()
    except UnsupportedError as e:
        log(f"openvino skipped: {e}")
        return results
    irs = {"openvino": export(model, "openvino", imgsz=imgsz, out=Path(workdir) / f"{name}-{imgsz}.xml",
                              parity=False, log=quiet)}
    if data:
        irs["openvino-int8"] = export(model, "openvino-int8", imgsz=imgsz, data=data, parity=False, log=quiet,
                                      out=Path(workdir) / f"{name}-{imgsz}-int8.xml")
    for fmt, xml in irs.items():
        for precision in ("fp32", "bf16") if has_native_bf16() else ("fp32",):
            ops, per_stage = openvino_profile(xml, x, stages, threads, precision, runs)
            runtime = f"{fmt} {precision}" + (" rest" if fmt.endswith("int8") else "")
            results.append(dict(model=name, imgsz=imgsz, runtime=runtime, stages=per_stage, ops=ops, gflops=gflops))
    return results


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--models", nargs="+", default=["yolov8s", "gnv2"])
    ap.add_argument("--imgsz", nargs="+", type=int, default=[320, 640])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--data", default=None, help="a dataset YAML: also profile the OpenVINO INT8 IR calibrated on it")
    ap.add_argument("--json", default=None, help="also write the results here")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    results = []
    with tempfile.TemporaryDirectory(prefix="gnv2_stage_") as tmp:
        for imgsz in a.imgsz:
            for name in a.models:
                results += profile_one(name, imgsz, a.threads, a.runs, tmp, print, a.data)
    print(f"CPU: {cpu_model()}; {a.threads} threads, batch 1, {a.runs} profiled frames")
    print(stage_table(results))
    print(op_lines(results))
    if a.json:
        Path(a.json).write_text(json.dumps(results, indent=1) + "\n")


if __name__ == "__main__":
    main()
