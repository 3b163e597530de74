"""`gnv2 convert WEIGHTS.pt --out W.pt`: a YOLOv8-reference checkpoint (yolov8s.pt ...) as gnv2 weights.

The reference's file is a pickle of its own classes; gnv2 reads it with a restricted unpickler that runs
nothing (gnv2.models.reference_ckpt), finds the zoo model with the same tensors and writes plain gnv2
weights. Any command that takes weights reads such a file the same way; this writes it once.
"""


def add_arguments(p):
    p.add_argument("weights", help="reference-format checkpoint (e.g. yolov8s.pt) or gnv2 weights")
    p.add_argument("--out", required=True, help="gnv2 weights file to write")


def run(args):
    from gnv2.models.io import convert_weights
    from gnv2.runtime.card import describe
    from gnv2.runtime.loader import load_model, model_card
    from gnv2.utils.checks import check_out_file, check_out_not_in_sources

    out = check_out_not_in_sources(check_out_file(args.out), [args.weights])
    model, ckpt = convert_weights(args.weights, out)
    source = "reference checkpoint" if ckpt.get("converted_from") == "reference" else "gnv2 weights"
    print(f"{args.weights} ({source}): {model.model_name}, {model.nc} classes ({', '.join(model.names[:5])}"
          f"{', ...' if model.nc > 5 else ''}), {len(ckpt['model'])} tensors{_kept(model, ckpt)} -> {out}")
    print(f"deploy card: {describe(model_card(load_model(out)))}")  # what predict/export will use for it
    return 0


def _kept(model, ckpt):
    """What else the file said that the .pt keeps: its trained size, a YOLOv10's decoding."""
    size = (ckpt.get("config") or {}).get("imgsz")
    said = [f"trained at {size}"] if size else []
    if "end2end" in model.yaml:
        said.append("end2end " + ("true: one-to-one top-k" if model.end2end else "false: one-to-many + NMS"))
    return "".join(f", {s}" for s in said)
