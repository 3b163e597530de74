"""`gnv2 export --weights W --format onnx|onnx-opencv|onnx-fp16|onnx-int8|engine|openvino|openvino-int8`:
write a file (the table of formats, gnv2.runtime.formats), check parity. ``--int8`` / ``--half`` (``int8=true``,
``half=true``) are the reference's way to ask for the INT8 / FP16 entry of a format."""


def add_arguments(p):
    from gnv2.runtime.formats import EXPORT_FORMATS
    from gnv2.utils.defaults import load_deploy_defaults

    deploy = load_deploy_defaults()  # the deploy card's fallbacks, stated once
    p.add_argument("--weights", required=True, help="gnv2 .pt weights (or a zoo name for random weights)")
    p.add_argument("--format", default="onnx", choices=EXPORT_FORMATS, help="output format (default onnx)")
    p.add_argument("--int8", action="store_true",
                   help="the reference's int8=True: --format onnx / openvino write onnx-int8 / openvino-int8, an "
                        "engine calibrates INT8 (on --data)")
    p.add_argument("--half", action="store_true",
                   help="the reference's half=True: --format onnx writes onnx-fp16 (an engine is FP16 anyway)")
    p.add_argument("--imgsz", type=int, default=None,
                   help=f"square input size (default: the training size, else {deploy['imgsz']})")
    p.add_argument("--batch", type=int, default=1, help="batch size of the graph (default 1)")
    p.add_argument("--dynamic", action="store_true", help="dynamic batch and image size")
    p.add_argument("--opset", type=int, default=17, help="ONNX opset (default 17)")
    p.add_argument("--nms", action="store_true", help="append score filtering + NMS: output final detections")
    p.add_argument("--conf", type=float, default=None, help="--nms score threshold (default: the best-F1 "
                   f"confidence saved with the weights, else {deploy['conf']})")
    p.add_argument("--iou", type=float, default=None, help=f"--nms IoU threshold (default {deploy['iou']})")
    p.add_argument("--max-det", type=int, default=None,
                   help=f"--nms detections kept per image (default {deploy['max_det']})")
    p.add_argument("--data", default=None, help="data YAML: INT8 calibration (and parity) images")
    p.add_argument("--calib", type=int, default=None, help="INT8 calibration frames (default 300)")
    head = p.add_mutually_exclusive_group()
    head.add_argument("--quantize-head", dest="int8_keep_head", action="store_false", default=None,
                      help="INT8: quantize the head's last class/box convs (openvino-int8's default)")
    head.add_argument("--keep-head-float", dest="int8_keep_head", action="store_true",
                      help="INT8: keep the head's last class/box convs float (onnx-int8's default); the DFL "
                           "and decode stay float in every INT8 format")
    p.add_argument("--int8-weights", default="auto", choices=("auto", "8", "7"),
                   help="INT8 weight bits: 7 avoids onnxruntime's 16-bit saturation on CPUs without VNNI; "
                        "auto (default) writes both and keeps the one closer to FP32 on this CPU")
    p.add_argument("--no-parity", action="store_true", help="skip the parity check after export")
    p.add_argument("--keep-on-parity-fail", action="store_true",
                   help="keep a file that fails its parity check (default: remove it and exit with code 4)")
    p.add_argument("--out", default=None, help="output file (default: next to the weights)")


def run(args):
    from gnv2.export.exporter import export

    path = export(args.weights, args.format, imgsz=args.imgsz, batch=args.batch, dynamic=args.dynamic,
                  opset=args.opset, nms=args.nms, data=args.data, out=args.out, conf=args.conf, iou=args.iou,
                  max_det=args.max_det, calib=args.calib, int8_keep_head=args.int8_keep_head,
                  int8_weights=args.int8_weights, int8=args.int8, half=args.half,
                  parity=not args.no_parity, keep_on_parity_fail=args.keep_on_parity_fail)
    print(f"exported {path}")
    return 0
