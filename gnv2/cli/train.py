"""`gnv2 train`: every key of configs/train/default.yaml is a flag; the work is gnv2.train.train()."""

import argparse
import os

import yaml

from gnv2.utils.defaults import TRAIN_KEY_ALIASES, load_defaults

# flags with a short explanation; all other hyper-parameters get a generic help line
_MAIN = {
    "epochs": "total epochs", "imgsz": "train/val image size", "batch": "total batch size (over all ranks)",
    "device": "cpu, cuda, cuda:0 (default: cuda if available)", "workers": "dataloader workers per rank",
    "seed": "random seed", "out": "folder for run folders (--project, the reference's name, too)",
    "name": "run folder name",
    "weights": "start from these weights (gnv2 or YOLOv8-reference .pt): every tensor whose name and shape match",
    "bf16_norm": "under BF16 autocast, BatchNorm in bf16 (the fastest step) or fp32 (nearer FP32 for yolov8n)",
    "freeze": "rows that keep their starting weights: N (the first N; 10 = YOLOv8's backbone) or a list, [0,1,2]",
    "fraction": "train on the first share of the training images, in (0, 1] (validation keeps its split)",
}
_ALIASES = {key: ("--" + alias,) for alias, key in TRAIN_KEY_ALIASES.items()}  # --project as val/predict say


def _value(text):
    """CLI values are numbers where they look like numbers (1e-3 too), else YAML scalars (true, null, SGD).
    An empty value is refused: it would otherwise mean "the default" without a word."""
    if not text.strip():
        raise argparse.ArgumentTypeError("has no value; give one or leave the flag out")
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError:
        return text


def add_arguments(parser):
    parser.add_argument("--model", default="yolov8n",
                        help="zoo name, model YAML or weights .pt (default yolov8n); a .pt of other classes than the "
                             "data's is fine-tuned: its architecture rebuilt for the data's classes, its tensors that "
                             "fit transferred (the count printed, transfer.json)")
    parser.add_argument("--data", help="data.yaml of the dataset")
    parser.add_argument("--config", help="train YAML overriding configs/train/default.yaml")
    parser.add_argument("--resume", nargs="?", const=True, default=None, metavar="RUN_OR_PT",
                        help="continue a stopped run: its folder or last.pt (alone: newest run under --out)")
    hyp = parser.add_argument_group("hyper-parameters (defaults from configs/train/default.yaml)")
    for key, default in load_defaults().items():
        flags = ("--" + key.replace("_", "-"), *_ALIASES.get(key, ()))
        if isinstance(default, bool):
            hyp.add_argument(*flags, dest=key, action=argparse.BooleanOptionalAction, default=None,
                             help=f"(default {default})")
        else:
            hyp.add_argument(*flags, dest=key, type=_value, default=None, metavar=key.upper(),
                             help=f"{_MAIN.get(key, key)} (default {default})")


def run(args):
    from gnv2.train import train
    from gnv2.utils.errors import UserError

    keys = load_defaults()
    overrides = {k: v for k, v in vars(args).items() if k in keys and v is not None}
    if not args.resume and not args.data:
        raise UserError("--data is required (a data.yaml), unless --resume is given")
    run_dir = train(args.model, args.data, config=args.config, resume=args.resume, **overrides)
    if os.environ.get("RANK", "0") == "0":  # under torchrun, rank 0 speaks for the run
        print(f"run folder: {run_dir}")
    return 0
