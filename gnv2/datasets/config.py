"""`data.yaml` resolution and the image -> label path rule of the YOLO layout.

A split (train/val/test) may be a folder (searched recursively), a list of folders, a .txt file with
one image path per line, or a single image. Relative paths resolve against ``path``, which itself
resolves against the YAML's folder, so a dataset folder can be moved as a whole.

Roboflow's exports write ``train: ../train/images`` beside ``train/`` in the YAML's own folder: the
path is meant from inside the dataset folder. When the literal ``../x`` does not exist but ``x`` does
(from the same root), that is the one used, as the reference implementation does.
"""

from pathlib import Path

from gnv2.utils.errors import ConfigError
from gnv2.utils.yaml_io import at, check_keys, expect, read_mapping, read_text

IMAGE_SUFFIXES = frozenset({".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp", ".dng", ".pfm", ".mpo"})
SPLITS = ("train", "val", "test")
DATA_KEYS = ("path", *SPLITS, "names", "nc")
QUIET_KEYS = ("roboflow", "download")  # what Roboflow and the reference write there: ignored without a word


def is_image_file(path: Path) -> bool:
    return path.suffix.lower() in IMAGE_SUFFIXES


def images_in(folder) -> list:
    """The image files under ``folder`` (recursively), sorted."""
    return sorted(f for f in Path(folder).rglob("*") if f.is_file() and is_image_file(f))


def label_path_for(image: Path) -> Path:
    """Where the label of ``image`` lives: the usual ``images/ -> labels/`` swap, else beside the image.

    The swap replaces the last ``images`` folder in the path. When that label does not exist but a
    ``.txt`` beside the image does, the beside one is used; when neither exists the swapped path is
    returned (the image is then a background image).
    """
    image = Path(image)
    parts = list(image.parts)
    swapped = None
    for i in range(len(parts) - 2, -1, -1):
        if parts[i] == "images":
            parts[i] = "labels"
            swapped = Path(*parts).with_suffix(".txt")
            break
    beside = image.with_suffix(".txt")
    if swapped is not None and swapped.is_file():
        return swapped
    if beside.is_file():
        return beside
    return swapped if swapped is not None else beside


def _parse_names(raw, where: str):
    if isinstance(raw, (list, tuple)):
        names = [str(n) for n in raw]
    elif isinstance(raw, dict):
        try:
            ids = sorted(int(k) for k in raw)
        except (TypeError, ValueError):
            raise ConfigError(f"{where}: 'names' keys must be integer class ids, got {list(raw)}") from None
        if ids != list(range(len(ids))):
            raise ConfigError(f"{where}: 'names' ids must be 0..{len(ids) - 1} without gaps, got {ids}")
        by_id = {int(k): str(v) for k, v in raw.items()}
        names = [by_id[i] for i in ids]
    else:
        raise ConfigError(f"{where}: 'names' must be a list or a mapping {{id: name}}")
    if not names:
        raise ConfigError(f"{where}: 'names' is empty")
    first = {}
    for i, name in enumerate(names):
        if name in first:  # two ids of one name would merge in every per-class count and plot
            raise ConfigError(f"{where}: 'names' lists {name!r} twice (class {first[name]} and class {i}); "
                              "give each class its own name")
        first[name] = i
    return names


def _images_in_list_file(txt: Path, root: Path, where: str):
    out = []
    for lineno, line in enumerate(read_text(txt, "image list").splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        if "\0" in line:
            raise ConfigError(f"{txt}:{lineno}: a NUL character in an image path ({where})")
        p = Path(line)
        if not p.is_absolute():
            beside_list = txt.parent / p
            p = beside_list if beside_list.exists() else root / p
        if not is_image_file(p):
            raise ConfigError(f"{txt}:{lineno}: {line!r} is not an image file ({where})")
        out.append(p)
    return out


def resolve_entry(item, root: Path) -> Path:
    """A split entry's path: absolute as given, else under ``root``; Roboflow's ``../x`` is ``root/x`` when
    only that exists."""
    p = Path(str(item))
    if p.is_absolute():
        return p
    literal = root / p
    if not literal.exists() and p.parts[:1] == ("..",) and len(p.parts) > 1:
        inside = root.joinpath(*p.parts[1:])
        if inside.exists():
            return inside
    return literal


def list_images(entry, root: Path, where: str):
    """Image paths of one split entry (folder, list of folders, .txt list or image), sorted, unique."""
    entries = entry if isinstance(entry, (list, tuple)) else [entry]
    images = []
    for item in entries:
        if isinstance(item, (dict, list, bool)) or item is None or "\0" in str(item):
            raise ConfigError(f"{where}: expected a path (a folder, a .txt list of images or an image), got {item!r}")
        p = resolve_entry(item, root)
        if p.is_dir():
            images += images_in(p)
        elif p.is_file() and p.suffix.lower() == ".txt":
            images += _images_in_list_file(p, root, where)
        elif p.is_file() and is_image_file(p):
            images.append(p)
        else:
            also = f" nor {root.joinpath(*Path(str(item)).parts[1:])}" if str(item).startswith("../") else ""
            raise ConfigError(f"{where}: {item!r} not found (resolved to {p}{also}); expected a folder, a .txt list "
                              "of images or an image")
    images = sorted(set(images))
    if not images:
        raise ConfigError(f"{where}: no images found in {entry!r} (looked under {root})")
    return images


def load_data_config(path) -> dict:
    """Read a YOLO ``data.yaml``: returns path, train, val, test (lists of image Paths or None), names, nc."""
    yaml_file = Path(path)
    if yaml_file.is_dir():
        yaml_file = yaml_file / "data.yaml"
    if not yaml_file.is_file():
        raise ConfigError(f"{yaml_file}: data config not found")
    cfg = read_mapping(yaml_file, "data config")
    check_keys(cfg, DATA_KEYS, "data config", warn=True, quiet=QUIET_KEYS)

    def where(key):
        return at(cfg, key, source=yaml_file)

    if "names" not in cfg:
        raise ConfigError(f"{yaml_file}: missing 'names' (a list of class names or {{id: name}})")
    names = _parse_names(cfg["names"], where("names"))
    if "nc" in cfg and expect(cfg["nc"], int, "nc", where("nc")) != len(names):
        raise ConfigError(f"{where('nc')}: nc={cfg['nc']} but 'names' lists {len(names)} classes")
    if cfg.get("path") is not None and (not isinstance(cfg["path"], str) or "\0" in cfg["path"]):
        raise ConfigError(f"{where('path')}: 'path' must be a folder path, got {cfg['path']!r}")
    root = Path(str(cfg.get("path") or "."))
    root = (root if root.is_absolute() else yaml_file.parent / root).resolve()
    if not root.is_dir():
        raise ConfigError(f"{where('path')}: dataset root {root} is not a folder")
    if not cfg.get("train"):
        raise ConfigError(f"{yaml_file}: missing 'train' (a folder, list of folders or .txt list of images)")
    out = {"path": root, "names": names, "nc": len(names), "yaml_file": yaml_file.resolve()}
    for split in SPLITS:
        entry = cfg.get(split)
        out[split] = list_images(entry, root, f"{where(split)} ('{split}')") if entry else None
    return out
