"""Where a model's time goes in OpenVINO, and how much work each stage is: per-layer perf counts summed per
operator type and per model stage (backbone / neck / head), and GFLOPs per stage.

The ONNX Runtime side is ``gnv2.export.bench.op_profile`` (its profiler's kernel events); both put a node in
its stage by the layer index in its exported name (``/layers.N/...``, ``gnv2.export.bench.layer_stages``),
and count what carries no layer name (reorders, the runtime's own layout changes) as ``layout``. Dividing a
stage's milliseconds by its GFLOPs shows which stage a runtime runs badly: dense convolutions ride AMX,
depthwise convolutions and attention do not.
"""

import re

import torch

from gnv2.runtime.backends import cpu_threads

LAYER = re.compile(r"/layers\.(\d+)/")
SKIPPED = ("NOT_RUN", "OPTIMIZED_OUT")


def stage_of(name, stages):
    found = LAYER.search(name)
    return (stages or {}).get(int(found.group(1)), "other") if found else "layout"


def openvino_profile(xml, x, stages, threads=None, precision="fp32", runs=10):
    """(per op type, per stage) of an IR's CPU perf counts over ``runs`` frames: [{op|stage, ms, share}]."""
    import openvino.properties as props
    import openvino.properties.hint as hints

    from gnv2.runtime.openvino_backend import import_openvino, read_ir

    core = import_openvino().Core()
    _, model = read_ir(core, xml)
    config = {hints.inference_precision: "f32" if precision == "fp32" else precision, "PERF_COUNT": True,
              hints.performance_mode: hints.PerformanceMode.LATENCY, props.num_streams: 1,
              props.inference_num_threads: int(threads or cpu_threads()), "ENABLE_CPU_PINNING": False}
    compiled = core.compile_model(model, "CPU", config)
    fused_from = original_layers(compiled)
    request = compiled.create_infer_request()
    request.infer({0: x})  # warm-up: first-run kernel selection is not the steady state
    per_op, per_stage = {}, {}
    for _ in range(runs):
        request.infer({0: x})
        for info in request.profiling_info:
            if str(info.status).rsplit(".", 1)[-1] in SKIPPED:
                continue
            us = info.real_time.total_seconds() * 1e6
            op = f"{info.node_type} ({info.exec_type})"
            per_op[op] = per_op.get(op, 0.0) + us
            stage = node_stage(info.node_name, fused_from, stages)
            per_stage[stage] = per_stage.get(stage, 0.0) + us
    return shares(per_op, "op", runs), shares(per_stage, "stage", runs)


def node_stage(name, fused_from, stages):
    """The stage of a runtime node: by its own name, else by the layers fused into it (``original_layers``)."""
    return stage_of(name if LAYER.search(name) else fused_from.get(name, ""), stages)


def original_layers(compiled) -> dict:
    """{runtime node name: the original layers fused into it, comma-joined}: a node the CPU plugin renamed
    while fusing (a conv that took in a multiply, say) keeps its stage through the layers it took in."""
    names = {}
    for op in compiled.get_runtime_model().get_ordered_ops():
        rt = op.get_rt_info()
        if "originalLayersNames" in rt:
            names[op.get_friendly_name()] = str(rt["originalLayersNames"].astype(str))
    return names


def shares(micros, label, runs):
    """[{label: key, ms per frame, share of the total}], largest first."""
    total = sum(micros.values()) or 1.0
    top = sorted(micros.items(), key=lambda kv: -kv[1])
    return [{label: k, "ms": round(us / runs / 1e3, 3), "share": round(us / total, 4)} for k, us in top]


def stage_gflops(model, imgsz, stages):
    """{stage: GFLOPs} of one 1x3xSxS frame: torch's FLOP counter per top-level layer (convolutions and
    matmuls, 2 per multiply-accumulate), summed by stage; per-element ops (BN, activations) are not counted."""
    from torch.utils.flop_counter import FlopCounterMode

    counter = FlopCounterMode(display=False, depth=None)
    with torch.no_grad(), counter:
        model.eval()(torch.zeros(1, 3, int(imgsz), int(imgsz)))
    counts = counter.get_flop_counts()
    root = type(model).__name__
    out = {}
    for index, stage in stages.items():
        flops = sum(counts.get(f"{root}.layers.{index}", {}).values())
        out[stage] = out.get(stage, 0.0) + flops / 1e9
    return out


def stage_table(results):
    """Markdown: per (model, size, runtime) and stage, ms per frame, GFLOPs and ms per GFLOP."""
    lines = ["| model | imgsz | runtime | stage | ms | share | GFLOPs | ms / GFLOP |", "|---|---:|---|---|---:|---:|---:|---:|"]
    order = {"backbone": 0, "neck": 1, "head": 2}
    for r in results:
        for s in sorted(r["stages"], key=lambda s: order.get(s["stage"], 3)):
            gflops = r["gflops"].get(s["stage"])
            per = f"{s['ms'] / gflops:.2f}" if gflops else "—"
            lines.append(f"| {r['model']} | {r['imgsz']} | {r['runtime']} | {s['stage']} | {s['ms']:.2f} | "
                         f"{100 * s['share']:.1f}% | {'—' if gflops is None else f'{gflops:.2f}'} | {per} |")
    return "\n".join(lines)


def op_lines(results, top=6):
    return "\n".join(f"{r['model']} @ {r['imgsz']} {r['runtime']}: "
                     + ", ".join(f"{p['op']} {100 * p['share']:.1f}%" for p in r["ops"][:top]) for r in results)
