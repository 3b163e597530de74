"""`key=value` arguments beside --flags for train / val / predict / export: the same parse, switches as
true/false, flag values left alone, and an unknown key named with the nearest one."""

import pytest
import yaml

from gnv2.cli import build_parser, main
from gnv2.cli.key_value import command_parser, translate


def parsed(argv):
    parser = build_parser()
    return vars(parser.parse_args(argv[:1] + translate(argv[1:], command_parser(parser, argv[0]))))


@pytest.mark.parametrize("key_values, flags", [
    (["train", "model=yolov8s", "data=d.yaml", "epochs=3", "imgsz=64", "plots=false", "cos_lr=true",
      "close-mosaic=2", "lr0=1e-3", "device=cpu"],
     ["train", "--model", "yolov8s", "--data", "d.yaml", "--epochs", "3", "--imgsz", "64", "--no-plots", "--cos-lr",
      "--close-mosaic", "2", "--lr0", "1e-3", "--device", "cpu"]),
    (["train", "--data", "d.yaml", "epochs=3", "--imgsz", "64", "amp=False", "resume=true"],  # mixed
     ["train", "--data", "d.yaml", "--epochs", "3", "--imgsz", "64", "--no-amp", "--resume"]),
    (["val", "model=w.pt", "data=d.yaml", "split=test", "half=true", "max_det=5", "save_json=false"],
     ["val", "--weights", "w.pt", "--data", "d.yaml", "--split", "test", "--half", "--max-det", "5"]),
    (["predict", "model=w.onnx", "--source", "rtsp://cam/live?user=a", "conf=0.4"],
     ["predict", "--weights", "w.onnx", "--source", "rtsp://cam/live?user=a", "--conf", "0.4"]),
    (["export", "weights=w.pt", "format=onnx-int8", "dynamic=true", "no_parity=true", "nms=false"],
     ["export", "--weights", "w.pt", "--format", "onnx-int8", "--dynamic", "--no-parity"]),
    (["train", "data=d.yaml", "project=p", "name=n"], ["train", "--data", "d.yaml", "--out", "p", "--name", "n"]),
    # the reference's switches for what gnv2 always does are taken as said
    (["predict", "model=w.onnx", "--source", "rtsp://cam/live?user=a", "save=True"],
     ["predict", "--weights", "w.onnx", "--source", "rtsp://cam/live?user=a"]),
    (["export", "weights=w.pt", "simplify=true", "int8=true"], ["export", "--weights", "w.pt", "--int8"]),
    # ... and for what it never does (no windows), the reference's default
    (["track", "model=w.onnx", "--source", "rtsp://cam/live?user=a", "show=False", "vid_stride=2"],
     ["track", "--weights", "w.onnx", "--source", "rtsp://cam/live?user=a", "--vid-stride", "2"]),
    (["train", "data=d.yaml", "freeze=[0,1]", "fraction=0.5"], ["train", "--data", "d.yaml", "--freeze", "[0, 1]",
                                                                "--fraction", "0.5"]),
])
def test_key_value_parses_like_the_flags(key_values, flags):
    got, want = parsed(key_values), parsed(flags)
    assert got == want
    assert want.get("epochs") in (None, 3) and want.get("source", "rtsp://cam/live?user=a") == "rtsp://cam/live?user=a"


@pytest.mark.parametrize("argv, message", [
    (["train", "data=d.yaml", "epocs=3"], "gnv2 train: error: unknown argument epocs=3; did you mean epochs=?"),
    (["val", "weights=w.pt", "confidence=0.2"],
     "gnv2 val: error: unknown argument confidence=0.2; did you mean conf=?"),
    (["predict", "model=w.pt", "zzz=1"], "gnv2 predict: error: unknown argument zzz=1; `gnv2 predict --help` lists"),
    (["train", "data=d.yaml", "plots=maybe"], "gnv2 train: error: plots=maybe: plots is a switch; give plots=true"),
    (["predict", "model=w.pt", "source=a.jpg", "save=false"],
     "gnv2 predict: error: save=false: gnv2 predict always writes the annotated images or video"),
    (["export", "weights=w.pt", "simplify=false"], "gnv2 export: error: simplify=false: every ONNX export is simplified"),
    (["train", "data=d.yaml", "save=true"], "gnv2 train: error: unknown argument save=true"),  # only where it is so
    (["predict", "model=w.pt", "source=a.jpg", "show=true"],
     "gnv2 predict: error: show=true: gnv2 opens no windows (opencv-python-headless has none); the annotated frames"),
])
def test_unknown_or_bad_key_is_one_line_exit_2(argv, message, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith(message) and err.count("\n") == 1


def test_train_with_key_values_end_to_end(tmp_path, capsys):
    from gnv2.datasets.synth import generate

    data = generate(tmp_path / "synth", n=8, imgsz=64, seed=0, val_fraction=0.25)
    code = main(["train", "model=yolov8n", f"data={data}", "epochs=1", "imgsz=64", "batch=4", "workers=0",
                 "plots=false", "conv_kernel=direct", f"out={tmp_path}", "name=kv"])
    assert code == 0, capsys.readouterr().err
    args = yaml.safe_load((tmp_path / "kv" / "args.yaml").read_text())
    assert (args["epochs"], args["imgsz"], args["batch"], args["plots"], args["model"]) == (1, 64, 4, False, "yolov8n")
    assert (tmp_path / "kv" / "weights" / "best.pt").is_file()
