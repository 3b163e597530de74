"""The `gnv2` command line: one sub-module per command, each with ``add_arguments`` and ``run``.

This layer only parses arguments, calls the Python API and prints. A ``UserError`` from below becomes one
line on stderr and its exit code; anything else is a bug and keeps its traceback.
"""

import argparse
import importlib
import sys

from gnv2.cli.key_value import KEY_VALUE_COMMANDS, KeyValueError, command_parser, translate
from gnv2.utils.errors import UserError

# command name -> (module under gnv2.cli, one-line help)
COMMANDS = {
    "profile": ("profile", "params, GFLOPs and size of zoo models"),
    "data": ("data", "check, convert and synthesize datasets"),
    "augment": ("augment", "offline x5 expansion of a train split"),
    "train": ("train", "train a detector"),
    "val": ("val", "evaluate weights (.pt or .onnx) on a dataset split"),
    "ablate": ("ablate", "run an ablation grid and write its report"),
    "export": ("export", "export weights to ONNX / FP16 / INT8 / TensorRT"),
    "convert": ("convert", "YOLOv8-reference weights (yolov8s.pt ...) to gnv2 weights, running nothing in them"),
    "predict": ("predict", "run a detector on images, a video, a camera or a stream"),
    "track": ("track", "give detections track ids (ByteTrack) and a person/cow mask that holds through dropouts"),
    "bench": ("bench", "latency of models and formats, side by side"),
    "prune": ("prune", "structured channel pruning to a GFLOPs ratio, fine-tuned with distillation"),
}


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser():
    parser = _Parser(prog="gnv2", description="Barn-robot detector training, ablation and export.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name, (module_name, help_text) in COMMANDS.items():
        module = importlib.import_module(f"gnv2.cli.{module_name}")
        p = sub.add_parser(name, help=help_text, description=help_text)
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


# Commands whose OpenMP spin is shortened before torch loads (gnv2.train.shorten_openmp_spin): training, with
# its dataloader workers, and those timing the torch model beside other runtimes in one process, where torch's
# spinning threads would slow whichever runner comes next (gnv2.export.bench).
SHORT_SPIN_COMMANDS = ("train", "ablate", "prune", "bench", "profile")


def main(argv=None):
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv and argv[0] in SHORT_SPIN_COMMANDS:
        from gnv2.train import shorten_openmp_spin

        shorten_openmp_spin()
    parser = build_parser()
    if argv and argv[0] in KEY_VALUE_COMMANDS:  # `gnv2 train epochs=3` as well as `--epochs 3`
        try:
            argv = argv[:1] + translate(argv[1:], command_parser(parser, argv[0]))
        except KeyValueError as e:
            print(e, file=sys.stderr)
            return 2
    args = parser.parse_args(argv)
    try:
        code = args._run(args)
    except UserError as e:
        print(f"gnv2 {args.command}: error: {e}", file=sys.stderr)
        return e.exit_code
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    return int(code or 0)
