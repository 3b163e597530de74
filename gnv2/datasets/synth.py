"""Synthetic barn scenes in the YOLO layout (names [person, cow]): the default data of demos and tests.

A scene is a wall and a floor with texture, stall rails and posts (the many straight lines of a real
cowshed), hay and buckets as distractors, then cows and people placed far-to-near with perspective
scale, some partly behind others or behind a foreground rail or cut by the frame, and finally light
gradients, brightness changes, motion blur and sensor noise. About one image in ten is empty.
Image ``i`` depends only on (seed, i), and files are written with fixed encoder settings, so the same
seed always gives byte-identical files.
"""

from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from gnv2.datasets.imageio import encode_image
from gnv2.datasets.labels import format_label_lines, pixel_to_normalized
from gnv2.datasets.synth_objects import draw_cow, draw_person, mask_box
from gnv2.datasets.yolo_writer import holdout, require_empty_out
from gnv2.utils.checks import check_out_dir
from gnv2.utils.fileio import atomic_write_bytes, atomic_write_text, make_dirs
from gnv2.utils.errors import UserError

NAMES = ("person", "cow")
PERSON, COW = 0, 1
WALLS = [(150, 150, 146), (60, 95, 130), (200, 200, 196), (85, 85, 90), (120, 140, 150)]
FLOORS = [(120, 125, 125), (60, 80, 100), (95, 165, 195), (95, 100, 100), (70, 110, 130)]
METAL = [(175, 175, 170), (140, 145, 150), (60, 140, 200), (40, 110, 40)]
MARKER = "# gnv2 synthetic barn dataset"


def _texture(rng, shape, cells, amplitude):
    """Smooth random variation (upsampled coarse noise) plus fine grain, as float32 (H, W, 1)."""
    h, w = shape
    coarse = cv2.resize(rng.normal(0, 1, (cells, cells)).astype(np.float32), (w, h), interpolation=cv2.INTER_CUBIC)
    fine = rng.normal(0, 0.35, (h, w)).astype(np.float32)
    return ((coarse + fine) * amplitude)[..., None]


def _colour(rng, palette, jitter=15):
    base = np.array(palette[int(rng.integers(len(palette)))], np.float32)
    return base + rng.uniform(-jitter, jitter, 3).astype(np.float32)


def _rail(img, y, thickness, colour, width):
    """A horizontal pipe with a highlight above and a shadow below (reads as metal at any size)."""
    c = tuple(int(v) for v in colour)
    t = max(2, int(thickness))
    cv2.line(img, (0, int(y)), (width, int(y)), c, t, cv2.LINE_AA)
    hi = tuple(int(min(255, v * 1.35 + 20)) for v in colour)
    cv2.line(img, (0, int(y - t * 0.25)), (width, int(y - t * 0.25)), hi, max(1, t // 4), cv2.LINE_AA)
    lo = tuple(int(v * 0.5) for v in colour)
    cv2.line(img, (0, int(y + t * 0.55)), (width, int(y + t * 0.55)), lo, max(1, t // 5), cv2.LINE_AA)


def _post(img, x, y0, y1, thickness, colour):
    c = tuple(int(v) for v in colour)
    cv2.line(img, (int(x), int(y0)), (int(x), int(y1)), c, max(2, int(thickness)), cv2.LINE_AA)
    edge = tuple(int(v * 0.6) for v in colour)
    xe = int(x + thickness * 0.4)
    cv2.line(img, (xe, int(y0)), (xe, int(y1)), edge, max(1, int(thickness) // 5), cv2.LINE_AA)


def _wall_and_floor(rng, s, horizon):
    img = np.empty((s, s, 3), np.float32)
    img[:horizon] = _colour(rng, WALLS) + _texture(rng, (horizon, s), 6, 12)
    img[horizon:] = _colour(rng, FLOORS) + _texture(rng, (s - horizon, s), 8, 16)
    img = np.clip(img, 0, 255).astype(np.uint8)
    if rng.random() < 0.5:  # plank or block joints on the wall
        step = int(s * rng.uniform(0.06, 0.15))
        joint = tuple(int(v) for v in img[horizon // 2, s // 2] * 0.7)
        vertical = rng.random() < 0.5
        for k in range(step, s if vertical else horizon, step):
            p, q = ((k, 0), (k, horizon)) if vertical else ((0, k), (s, k))
            cv2.line(img, p, q, joint, 1, cv2.LINE_AA)
    if rng.random() < 0.4:  # a bright window
        w, h = int(s * rng.uniform(0.12, 0.25)), int(horizon * rng.uniform(0.3, 0.5))
        x, y = int(rng.uniform(0, s - w)), int(rng.uniform(0.05, 0.4) * horizon)
        cv2.rectangle(img, (x, y), (x + w, y + h), (235, 240, 240), -1)
        cv2.line(img, (x + w // 2, y), (x + w // 2, y + h), (70, 70, 70), max(1, s // 160))
    vx = int(s * rng.uniform(0.2, 0.8))  # floor grooves converge to a vanishing point on the horizon
    groove = tuple(int(v) for v in img[min(s - 1, horizon + 5), s // 2] * 0.72)
    for bx in np.linspace(-s, 2 * s, int(rng.integers(6, 14))):
        cv2.line(img, (vx, horizon), (int(bx), s), groove, 1, cv2.LINE_AA)
    cv2.line(img, (0, horizon), (s, horizon), (45, 45, 45), max(2, s // 80), cv2.LINE_AA)
    return img


def _straw_and_distractors(rng, img, horizon):
    s = img.shape[0]
    if rng.random() < 0.6:
        n = s // 3
        x0, y0 = rng.uniform(0, s, n), rng.uniform(horizon, s, n)
        ang, ln = rng.uniform(0, np.pi, n), rng.uniform(2, s / 40 + 3, n)
        colours = rng.uniform([60, 150, 190], [110, 210, 240], (n, 3))
        for x, y, a, l, c in zip(x0, y0, ang, ln, colours):
            cv2.line(img, (int(x), int(y)), (int(x + l * np.cos(a)), int(y + l * np.sin(a))), c.tolist(), 1)
    for _ in range(int(rng.integers(0, 3))):
        w = s * rng.uniform(0.1, 0.22)
        x, y = rng.uniform(0, s - w), rng.uniform(horizon, s - w * 0.5)
        if rng.random() < 0.5:  # hay bale
            cv2.rectangle(img, (int(x), int(y)), (int(x + w), int(y + w * 0.55)), (70, 160, 200), -1)
            for k in range(1, 4):
                yy = int(y + w * 0.55 * k / 4)
                cv2.line(img, (int(x), yy), (int(x + w), yy), (50, 120, 160), 1)
        else:  # bucket
            pts = np.array([[x, y], [x + w * 0.6, y], [x + w * 0.5, y + w * 0.5], [x + w * 0.1, y + w * 0.5]])
            cv2.fillPoly(img, [pts.astype(np.int32)], tuple(int(v) for v in _colour(rng, METAL, 25)), cv2.LINE_AA)


def _stalls(rng, img, horizon, front: bool):
    """Rails and posts: behind the animals (the stall) or, for ``front``, a gate in front of them."""
    s = img.shape[0]
    colour = _colour(rng, METAL, 10)
    n_rails = int(rng.integers(1, 3)) if front else int(rng.integers(2, 4))
    lo, hi = (horizon * 0.6, s * 0.85) if front else (horizon * 0.35, horizon + (s - horizon) * 0.35)
    for y in np.sort(rng.uniform(lo, hi, n_rails)):
        _rail(img, y, s * rng.uniform(0.012, 0.028), colour, s)
    if front and rng.random() < 0.5:
        return
    step = s * rng.uniform(0.22, 0.4)
    for x in np.arange(rng.uniform(0, step), s, step):
        y1 = s if front else horizon + (s - horizon) * rng.uniform(0.2, 0.5)
        _post(img, x, 0 if front else horizon * rng.uniform(0, 0.3), y1, s * rng.uniform(0.02, 0.045), colour)


def _overlaps_too_much(box, boxes):
    """True when ``box`` would hide most of an earlier object (or be mostly hidden behind one)."""
    for b in boxes:
        iw = min(box[2], b[2]) - max(box[0], b[0])
        ih = min(box[3], b[3]) - max(box[1], b[1])
        if iw <= 0 or ih <= 0:
            continue
        inter = iw * ih
        smaller = min((box[2] - box[0]) * (box[3] - box[1]), (b[2] - b[0]) * (b[3] - b[1]))
        if inter / smaller > 0.55:
            return True
    return False


def _place_objects(rng, img, horizon):
    """Draw 0-4 cows/people far-to-near; returns (image, [(cls, x1, y1, x2, y2), ...])."""
    s = img.shape[0]
    count = int(rng.choice([0, 1, 2, 3, 4], p=[0.1, 0.3, 0.3, 0.2, 0.1]))
    feet = np.sort(rng.uniform(horizon + 0.25 * (s - horizon), s * 1.04, count))
    placed = []
    for foot in feet:
        depth = (foot - horizon) / (s - horizon)
        cls = COW if rng.random() < 0.6 else PERSON
        for _ in range(6):
            canvas = img.copy()
            x = rng.uniform(0.06, 0.94) * s
            if cls == COW:
                mask = draw_cow(rng, canvas, foot, x, s * rng.uniform(0.17, 0.4) * (0.75 + 0.35 * depth))
            else:
                mask = draw_person(rng, canvas, foot, x, s * rng.uniform(0.3, 0.58) * (0.75 + 0.35 * depth))
            box = mask_box(mask)
            if box is None or box[2] - box[0] < 3 or box[3] - box[1] < 3:
                continue
            if not _overlaps_too_much(box, [p[1:] for p in placed]):
                img = canvas
                placed.append((cls, *box))
                break
    return img, placed


def _motion_blur(rng, img):
    k = int(rng.integers(1, max(2, img.shape[0] // 64) + 1)) * 2 + 1
    kernel = np.zeros((k, k), np.float32)
    a = rng.uniform(0, np.pi)
    c, r = k // 2, k / 2
    cv2.line(kernel, (int(c - r * np.cos(a)), int(c - r * np.sin(a))), (int(c + r * np.cos(a)), int(c + r * np.sin(a))),
             1.0, 1)
    return cv2.filter2D(img, -1, kernel / max(kernel.sum(), 1e-6))


def _camera(rng, img):
    """Light falloff across the frame, exposure, blur and sensor noise."""
    s = img.shape[0]
    a = rng.uniform(0, 2 * np.pi)
    ramp = (np.cos(a) * np.arange(s)[None, :] + np.sin(a) * np.arange(s)[:, None]) / s
    gain = rng.uniform(0.55, 1.35) * (1 + rng.uniform(0, 0.45) * (ramp - ramp.mean()))
    out = img.astype(np.float32) * gain[..., None].astype(np.float32)
    if rng.random() < 0.3:
        out = _motion_blur(rng, out)
    out += rng.normal(0, rng.uniform(1.5, 5), out.shape).astype(np.float32)
    return np.clip(out, 0, 255).astype(np.uint8)


def render_scene(seed: int, index: int, imgsz: int):
    """One barn image and its boxes: (BGR uint8 image, classes (N,), boxes (N, 4) xyxy pixels)."""
    rng = np.random.default_rng([seed, index])
    horizon = int(imgsz * rng.uniform(0.3, 0.55))
    img = _wall_and_floor(rng, imgsz, horizon)
    _stalls(rng, img, horizon, front=False)
    _straw_and_distractors(rng, img, horizon)
    img, placed = _place_objects(rng, img, horizon)
    if rng.random() < 0.45:
        _stalls(rng, img, horizon, front=True)
    img = _camera(rng, img)
    arr = np.array(placed, np.float32).reshape(-1, 5)
    return img, arr[:, 0].astype(np.int64), arr[:, 1:]


def _data_yaml(val: bool) -> str:
    lines = [MARKER, "path: .", "train: images/train", f"val: {'images/val' if val else 'images/train'}",
             "names:"] + [f"  {i}: {n}" for i, n in enumerate(NAMES)]
    return "\n".join(lines) + "\n"


def _prepare_out(out: Path):
    """Refuse to write into a folder that holds something other than an earlier synthetic set."""
    yaml_file = check_out_dir(out) / "data.yaml"  # writable (probed), not a file
    if not (yaml_file.is_file() and yaml_file.read_text().startswith(MARKER)):
        require_empty_out(out, "folder is not empty and is not a gnv2 synthetic dataset")
    else:
        for sub in ("images", "labels"):
            for f in sorted((out / sub).rglob("*"), reverse=True):
                f.unlink() if f.is_file() else f.rmdir()


def generate(out_dir, n: int = 500, *, imgsz: int, seed: int = 0, val_fraction: float = 0.2,
             workers: int = 4) -> Path:
    """Write ``n`` barn images with labels (``val_fraction`` of them held out as val, seeded) and a data.yaml."""
    if n < 1 or imgsz < 32:
        raise UserError(f"synth needs n >= 1 and imgsz >= 32 (got n={n}, imgsz={imgsz})")
    out = Path(out_dir)
    _prepare_out(out)
    val = holdout(n, val_fraction, seed)
    for split in ("train", "val"):
        make_dirs(out / "images" / split)
        make_dirs(out / "labels" / split)

    def write(i):
        img, classes, boxes = render_scene(seed, i, imgsz)
        split = "val" if i in val else "train"
        atomic_write_bytes(out / "images" / split / f"{i:05d}.jpg", encode_image(img, ".jpg", quality=90))
        text = format_label_lines(classes, pixel_to_normalized(boxes, imgsz, imgsz))
        atomic_write_text(out / "labels" / split / f"{i:05d}.txt", text)

    with ThreadPoolExecutor(max(1, workers)) as pool:
        list(tqdm(pool.map(write, range(n)), total=n, desc="synth", leave=False, disable=n < 200))
    atomic_write_text(out / "data.yaml", _data_yaml(bool(val)))
    return out / "data.yaml"
