"""Can this CPU run INT8 faster than FP32 at all? onnxruntime's own kernels, one op each, side by side.

    .venv/bin/python benchmarks/export_int8_kernels.py [--threads 1]

Times a 1024^3 MatMul (FP32) against MatMulInteger (u8 x s8 -> s32) and a 128-channel 3x3 conv at 80x80
(FP32 vs static QDQ INT8). If INT8 is not ~2x faster here, no export setting makes an INT8 detector
2x faster on this machine (AVX2 without VNNI is such a CPU); the ratio is a property of the hardware.
"""

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import onnx
import torch
from onnx import TensorProto, helper, numpy_helper

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gnv2.runtime.backends import make_session  # noqa: E402


def matmul_model(int8, n=1024):
    rng = np.random.default_rng(0)
    if int8:
        a = helper.make_tensor_value_info("a", TensorProto.UINT8, [n, n])
        b = numpy_helper.from_array(rng.integers(-127, 127, (n, n)).astype(np.int8), "b")
        node, out_type = helper.make_node("MatMulInteger", ["a", "b"], ["y"]), TensorProto.INT32
    else:
        a = helper.make_tensor_value_info("a", TensorProto.FLOAT, [n, n])
        b = numpy_helper.from_array(rng.random((n, n), dtype=np.float32), "b")
        node, out_type = helper.make_node("MatMul", ["a", "b"], ["y"]), TensorProto.FLOAT
    y = helper.make_tensor_value_info("y", out_type, [n, n])
    model = helper.make_model(helper.make_graph([node], "mm", [a], [y], [b]),
                              opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    feed = rng.integers(0, 255, (n, n)).astype(np.uint8) if int8 else rng.random((n, n), dtype=np.float32)
    return model, {"a": feed}, 2 * n ** 3


def conv_models(tmp):
    from onnxruntime.quantization import CalibrationDataReader, QuantFormat, QuantType, quantize_static

    net = torch.nn.Sequential(torch.nn.Conv2d(128, 128, 3, 1, 1), torch.nn.ReLU()).eval()
    x = torch.rand(1, 128, 80, 80)
    fp32, int8 = Path(tmp) / "conv.onnx", Path(tmp) / "conv_int8.onnx"
    torch.onnx.export(net, x, str(fp32), dynamo=False, opset_version=17, input_names=["x"])

    class Reader(CalibrationDataReader):
        def __init__(self):
            self.left = 4

        def get_next(self):
            self.left -= 1
            return {"x": torch.rand(1, 128, 80, 80).numpy()} if self.left >= 0 else None

    quantize_static(str(fp32), str(int8), Reader(), quant_format=QuantFormat.QDQ, per_channel=True,
                    activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8)
    return fp32, int8, {"x": x.numpy()}, 2 * 128 * 128 * 9 * 80 * 80


def median_seconds(session, feed, runs):
    session.run(None, feed)
    times = []
    for _ in range(runs):
        t = time.perf_counter()
        session.run(None, feed)
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--runs", type=int, default=10)
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        rows = []
        for int8 in (False, True):
            model, feed, ops = matmul_model(int8)
            path = Path(tmp) / f"mm{int(int8)}.onnx"
            onnx.save(model, str(path))
            rows.append(("matmul 1024^3", "int8" if int8 else "fp32", median_seconds(make_session(path, args.threads),
                                                                                     feed, args.runs), ops))
        fp32, int8, feed, ops = conv_models(tmp)
        for fmt, path in (("fp32", fp32), ("int8", int8)):
            rows.append(("conv 128ch 3x3 80x80", fmt, median_seconds(make_session(path, args.threads), feed, args.runs),
                         ops))
    print("| kernel | type | median ms | G(FL)OPS |\n|---|---|---:|---:|")
    for name, fmt, sec, ops in rows:
        print(f"| {name} | {fmt} | {sec * 1e3:.2f} | {ops / sec / 1e9:.1f} |")
    for i in (0, 2):
        print(f"{rows[i][0]}: int8 / fp32 latency = {rows[i + 1][2] / rows[i][2]:.2f}")


if __name__ == "__main__":
    main()
