"""`gnv2 data check|convert|synth`: check a dataset, convert annotations to the YOLO layout, make barn data."""

import json

from gnv2.utils.errors import UserError


def add_arguments(p):
    sub = p.add_subparsers(dest="data_command", required=True, parser_class=type(p))
    c = sub.add_parser("check", help="read every image and label once and list every problem")
    c.add_argument("--data", required=True, help="data.yaml (or its folder)")
    c.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    c.add_argument("--workers", type=int, default=None, help="reader threads (default: up to 8)")
    c.set_defaults(_data=_check)

    v = sub.add_parser("convert", help="COCO / VOC / LabelMe -> YOLO layout, or YOLO -> COCO json")
    v.add_argument("--from", dest="fmt", required=True, choices=["coco", "voc", "labelme", "yolo"],
                   help="source format (yolo: write the COCO json of one split)")
    v.add_argument("src", help="coco: a .json or a folder of them; voc/labelme: a folder; yolo: data.yaml")
    v.add_argument("--out", required=True, help="output folder (yolo: a .json file or a folder)")
    v.add_argument("--images", default=None, help="folder of the images when they are not beside the annotations")
    v.add_argument("--val-fraction", type=float, default=0.2,
                   help="share held out as val when the source defines no split (default 0.2)")
    v.add_argument("--seed", type=int, default=0, help="seed of that hold-out")
    v.add_argument("--names", default=None, help="comma-separated class order (default: sorted / COCO id order)")
    v.add_argument("--split", default="val", help="yolo -> coco: which split to write (default val)")
    v.set_defaults(_data=_convert)

    s = sub.add_parser("synth", help="synthetic barn scenes (person, cow) in the YOLO layout")
    s.add_argument("--out", required=True, help="output folder (created; an earlier synth set is replaced)")
    s.add_argument("--n", type=int, default=500, help="number of images (default 500)")
    s.add_argument("--imgsz", type=int, default=320, help="square image side in pixels (default 320)")
    s.add_argument("--seed", type=int, default=0, help="same seed -> byte-identical files")
    s.add_argument("--val-fraction", type=float, default=0.2, help="share of images in val (default 0.2)")
    s.set_defaults(_data=_synth)


def run(args):
    return args._data(args)


def _check(args):
    from gnv2.datasets.check import check_dataset
    from gnv2.datasets.config import load_data_config

    report = check_dataset(load_data_config(args.data), workers=args.workers)
    if args.json:
        print(json.dumps(report.to_dict(), indent=1))
    else:
        for problem in report.problems:
            print(problem)
        per_class = ", ".join(f"{k} {v}" for k, v in report.per_class.items() if v)
        print(f"{report.images} images ({report.backgrounds} backgrounds), {report.labels} label files, "
              f"{report.boxes} boxes [{per_class}]; {len(report.problems)} problems")
    return 0 if report.ok else 1


def _convert(args):
    if not 0 <= args.val_fraction < 1:
        raise UserError(f"--val-fraction must be in [0, 1), got {args.val_fraction}")
    if args.fmt == "yolo":
        from gnv2.datasets.convert_coco import write_coco_json

        print(f"wrote {write_coco_json(args.src, args.out, split=args.split)}")
        return 0
    from gnv2.datasets.convert import convert

    names = [n.strip() for n in args.names.split(",")] if args.names else None
    summary = convert(args.fmt, args.src, args.out, images_dir=args.images, val_fraction=args.val_fraction,
                      seed=args.seed, names=names)
    splits = ", ".join(f"{k} {v}" for k, v in summary["splits"].items())
    print(f"wrote {summary['data']}: {summary['images']} images ({splits}), {summary['boxes']} boxes, "
          f"{len(summary['names'])} classes; {summary['dropped']} boxes dropped")
    return 0


def _synth(args):
    from gnv2.datasets.synth import generate
    from gnv2.utils.checks import MAX_IMGSZ, check_count

    if not 0 <= args.val_fraction < 1:
        raise UserError(f"--val-fraction must be in [0, 1), got {args.val_fraction}")
    check_count(args.n, "n", 1)
    check_count(args.imgsz, "imgsz", 32, MAX_IMGSZ)  # the bound of gnv2.utils.checks
    print(f"wrote {generate(args.out, n=args.n, imgsz=args.imgsz, seed=args.seed, val_fraction=args.val_fraction)}")
    return 0
