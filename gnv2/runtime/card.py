"""The deploy card: a model file's facts, read once, that every consumer takes instead of re-deriving them.

Names, strides, input size, whether the graph ends in final detections (``end2end``, in-graph ``nms``),
whether it takes any size (``dynamic``), and the thresholds to deploy with (``conf``, ``iou``,
``max_det``). A file that says a value gives it (a trained .pt its size and best-F1 confidence, an export
its metadata, in-graph NMS its baked thresholds); what no file says comes from configs/deploy/defaults.yaml,
the one place those fallbacks live. Built by ``gnv2.runtime.loader`` (``model_card``, ``file_card``) for
.pt, .onnx, OpenVINO IR and .engine alike, so the facts of one model agree in every format.
"""

from dataclasses import dataclass, replace
from types import MappingProxyType

from gnv2.utils.checks import check_count, check_fraction
from gnv2.utils.defaults import load_deploy_defaults

MODEL_FACTS = ("model_name", "names", "stride", "imgsz", "end2end", "nms", "dynamic", "batch", "conf")


@dataclass(frozen=True)
class DeployCard:
    """What a runtime needs to know about a model file; frozen, so no consumer changes it for another."""

    model_name: str
    names: tuple
    stride: tuple
    imgsz: tuple  # (h, w) the file was made for (a .pt: the size it trained at, else the default)
    conf: float  # score threshold to deploy with
    iou: float  # NMS IoU threshold (in-graph NMS: the one baked in)
    max_det: int  # detections kept per image (in-graph NMS: the one baked in)
    end2end: bool = False  # one-to-one head: top-k decoding, no NMS
    nms: object = None  # in-graph NMS settings (read-only {conf, iou, max_det}) or None
    dynamic: bool = False  # takes any batch and any size that is a multiple of the largest stride
    batch: int = 1
    format: str = "torch"
    saved_conf: object = None  # the best-F1 confidence the weights carry (None: conf is the default)

    @property
    def size(self) -> int:
        """The square input size (the first of ``imgsz``)."""
        return int(self.imgsz[0])

    @property
    def max_stride(self) -> int:
        return max(int(s) for s in self.stride)

    def facts(self) -> dict:
        """The model's own facts, independent of the format it was written in (equal for .pt, .onnx, IR)."""
        return {"model_name": self.model_name, "names": list(self.names), "stride": list(self.stride),
                "imgsz": list(self.imgsz), "end2end": self.end2end, "conf": self.saved_conf,
                "nms": None if self.nms is None else dict(self.nms)}

    def with_thresholds(self, conf=None, iou=None, max_det=None):
        """This card with the thresholds a user gave (None keeps the card's), each checked."""
        return replace(self, **check_thresholds(conf, iou, max_det))


def check_thresholds(conf=None, iou=None, max_det=None) -> dict:
    """The thresholds a user gave, checked (one error line each); those left out are not in the dict."""
    given = {}
    if conf is not None:
        given["conf"] = check_fraction(conf, "conf")
    if iou is not None:
        given["iou"] = check_fraction(iou, "iou")
    if max_det is not None:
        given["max_det"] = check_count(max_det, "max_det", 1)
    return given


def card_from_meta(meta, defaults=None) -> DeployCard:
    """The card of a metadata dict (``gnv2.runtime.metadata``): what it says, the deploy defaults for the rest."""
    defaults = load_deploy_defaults() if defaults is None else defaults
    nms = meta.get("nms") or None
    saved = meta.get("conf")
    size = meta.get("imgsz") or defaults["imgsz"]
    size = (int(size), int(size)) if isinstance(size, (int, float)) else tuple(int(s) for s in size)
    return DeployCard(
        model_name=str(meta.get("model_name", "")),
        names=tuple(str(n) for n in meta["names"]),
        stride=tuple(int(s) for s in meta["stride"]),
        imgsz=size,
        conf=float(defaults["conf"] if saved is None else saved),
        iou=float(nms["iou"] if nms else defaults["iou"]),
        max_det=int(nms["max_det"] if nms else defaults["max_det"]),
        end2end=bool(meta.get("end2end")),
        nms=None if nms is None else MappingProxyType(dict(nms)),
        dynamic=bool(meta.get("dynamic")),
        batch=int(meta.get("batch") or 1),
        format=str(meta.get("format", "")),
        saved_conf=None if saved is None else float(saved),
    )


def describe(card) -> str:
    """One line for logs: the facts a user checks before trusting a deployment."""
    where = "saved best-F1" if card.saved_conf is not None else "deploy default"
    post = ("in-graph NMS" if card.nms else "top-k (end2end)" if card.end2end else "NMS")
    return (f"{card.model_name or 'model'} ({card.format}): {len(card.names)} classes, imgsz "
            f"{card.imgsz[0]}x{card.imgsz[1]}{' dynamic' if card.dynamic else ''}, conf {card.conf:g} ({where}), "
            f"iou {card.iou:g}, max_det {card.max_det}, {post}")
