"""How to build the OpenVINO IR: from the FP32 ONNX export or from the torch module, timed side by side.

    .venv/bin/python benchmarks/openvino_ir.py [--models yolov8s gnv2] [--imgsz 320] [--rounds 40]

Every (model, build, precision) compiled model is timed in the same interleaved rounds (batch 1, 2
threads, latency hint, one stream, one letterboxed real frame), so the ratios hold under whatever else
loads the machine. ``--interference`` instead times an ONNX Runtime session and the torch model in child
processes, alternately without and with an OpenVINO model compiled and run in the same process.

On the 2-core Intel Xeon (Sapphire Rapids, AMX) of the gnv2 project, nc 80, 40 rounds at 320, two runs
while other jobs loaded the machine (load average 7-11 on 2 cores, so the absolute figures are 4-7x
the quiet machine's; the ratios are what holds), median ms:
    | model   | precision | run 1: ONNX-built | torch-built | ratio | run 2: ONNX-built | torch-built | ratio |
    | yolov8s | f32       | 141.4             | 144.9       | 1.025 | 217.0             | 226.7       | 1.045 |
    | yolov8s | bf16      |  49.0             |  52.1       | 1.064 |  71.6             |  79.4       | 1.109 |
    | gnv2    | f32       | 109.5             | 123.6       | 1.129 | 171.4             | 197.9       | 1.155 |
    | gnv2    | bf16      |  47.7             |  59.0       | 1.235 |  78.5             |  97.0       | 1.236 |
So gnv2 builds the IR from ONNX (the torch frontend keeps the anchor arithmetic onnxslim folds away).
"""

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gnv2.export.bench import OnnxRunner, TorchRunner, time_round_robin, timing_input  # noqa: E402
from gnv2.export.onnx import export_onnx  # noqa: E402
from gnv2.models import build_model  # noqa: E402
from gnv2.runtime.openvino_backend import compile_ir, import_openvino  # noqa: E402
from gnv2.utils.cpu import cpu_model  # noqa: E402


def median_ms(seconds):
    return round(1000 * statistics.median(seconds), 2)


def baseline_times(onnx_path, model, x, threads, rounds):
    """ONNX Runtime and torch latency of one model, interleaved: the figures OpenVINO must not move."""
    runners = {"onnxruntime": OnnxRunner(onnx_path, threads), "torch": TorchRunner(model)}
    inputs = {"onnxruntime": x.numpy(), "torch": x}
    return {k: median_ms(v) for k, v in time_round_robin(runners, inputs, rounds, 3).items()}


def ir_runners(ov, core, models, x, threads, tmp):
    """{(model, build, precision): callable} for both builds (from ONNX, from torch) of every model."""
    runners = {}
    for name in models:
        model = build_model(name, nc=80)
        onnx_path, deploy, _ = export_onnx(model, Path(tmp) / f"{name}.onnx", imgsz=x.shape[-1])
        builds = {"onnx": ov.convert_model(str(onnx_path)),
                  "torch": ov.convert_model(deploy, example_input=torch.zeros_like(x))}
        for build, ir in builds.items():
            for precision in ("f32", "bf16"):
                request = compile_ir(core, ir, threads, precision).create_infer_request()
                runners[(name, build, precision)] = lambda a, r=request: r.infer({0: a})
    return runners


def child(onnx_path, model_name, imgsz, with_openvino, threads, rounds):
    """One process's ONNX Runtime and torch latency, optionally with an OpenVINO model compiled and run first."""
    torch.set_num_threads(threads)
    x = timing_input(imgsz)
    model = build_model(model_name, nc=80)
    if with_openvino:
        ov = import_openvino()
        request = compile_ir(ov.Core(), ov.convert_model(onnx_path), threads, "bf16").create_infer_request()
        for _ in range(10):
            request.infer({0: x.numpy()})
    print(json.dumps({"openvino": with_openvino, **baseline_times(onnx_path, model, x, threads, rounds)}))


def interference(a, tmp):
    """Children alternately without and with OpenVINO in the process, so load drift hits both alike."""
    onnx_path = Path(tmp) / f"{a.models[0]}.onnx"
    export_onnx(build_model(a.models[0], nc=80), onnx_path, imgsz=a.imgsz)
    rows = []
    for i in range(2 * a.pairs):
        cmd = [sys.executable, __file__, "--child", str(onnx_path), "--models", a.models[0], "--imgsz", str(a.imgsz), "--rounds",
               str(a.rounds), "--threads", str(a.threads)] + (["--with-openvino"] if i % 2 else [])
        rows.append(json.loads(subprocess.run(cmd, capture_output=True, text=True, check=True).stdout.splitlines()[-1]))
    print(f"# {cpu_model()}, {a.models[0]} at {a.imgsz}, {a.threads} threads, median ms per child process")
    for key in ("onnxruntime", "torch"):
        without = [r[key] for r in rows if not r["openvino"]]
        with_ov = [r[key] for r in rows if r["openvino"]]
        print(f"{key}: without OpenVINO {without}, with an OpenVINO model compiled and run {with_ov}, "
              f"ratio of medians {statistics.median(with_ov) / statistics.median(without):.3f}")


def build_paths(a, tmp):
    x = timing_input(a.imgsz)
    ov = import_openvino()
    t = time.perf_counter()
    runners = ir_runners(ov, ov.Core(), a.models, x, a.threads, tmp)
    built = time.perf_counter() - t
    times = time_round_robin(runners, {k: x.numpy() for k in runners}, a.rounds, 3)
    print(f"# {cpu_model()}, {a.threads} threads, imgsz {a.imgsz}, {a.rounds} interleaved rounds, median ms "
          f"(IRs built and compiled in {built:.0f} s)")
    print("| model | precision | IR from ONNX | IR from torch | torch / onnx |")
    print("|---|---|---|---|---|")
    for name in a.models:
        for precision in ("f32", "bf16"):
            o, t = (median_ms(times[(name, b, precision)]) for b in ("onnx", "torch"))
            print(f"| {name} | {precision} | {o} | {t} | {t / o:.3f} |")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", nargs="+", default=["yolov8s", "gnv2"])
    ap.add_argument("--imgsz", type=int, default=320)
    ap.add_argument("--rounds", type=int, default=40)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--interference", action="store_true", help="ORT/torch latency without and with OpenVINO")
    ap.add_argument("--pairs", type=int, default=2, help="--interference: child processes of each kind")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    ap.add_argument("--with-openvino", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    if a.child:
        return child(a.child, a.models[0], a.imgsz, a.with_openvino, a.threads, a.rounds)
    with tempfile.TemporaryDirectory(prefix="gnv2_ovbench_") as tmp:
        (interference if a.interference else build_paths)(a, tmp)


if __name__ == "__main__":
    main()
