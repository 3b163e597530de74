"""`gnv2 track --weights W --source image|folder|video|camera|URL|pipeline --out DIR [tracker options]`.

The source and detector flags are ``gnv2 predict``'s (``predict.add_source_arguments``); the tracker's
defaults are ``TrackerConfig``'s. Ctrl-C writes what it has, prints the summary and exits 130.
"""

from gnv2.cli.predict import add_source_arguments, print_summary, source_settings


def add_arguments(p):
    add_source_arguments(p, "runs/track")
    p.add_argument("--track-high", type=float, default=None,
                   help="score from which a detection is matched first and may start a track (default 0.5)")
    p.add_argument("--track-low", type=float, default=None,
                   help="lowest score the second stage uses to keep a track through a weak frame; the model runs "
                        "at min(--conf, this) while detections keep --conf (default 0.1)")
    p.add_argument("--track-buffer", type=float, default=None,
                   help="seconds a track whose detection dropped out is remembered, to take its id back (default 1.0)")
    p.add_argument("--mask-hold", type=float, default=None,
                   help="seconds such a track's predicted box stays in the dynamic mask, <= --track-buffer "
                        "(default 0.5; 0: no hold)")


def run(args):
    settings = source_settings(args)
    from gnv2.runtime.predict import StreamInterrupted
    from gnv2.runtime.track import track

    code = 0
    try:
        records = track(args.weights, args.source, args.out, track_high=args.track_high, track_low=args.track_low,
                        track_buffer=args.track_buffer, mask_hold=args.mask_hold, **settings)
    except StreamInterrupted as e:
        records, code = e.records, 130
    ids = {t["id"] for r in records for t in r["tracks"]}
    print_summary(records, code, args.out, f"{len(ids)} track(s)")
    return code
