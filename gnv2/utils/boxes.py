"""Box geometry shared by augmentation, NMS, metrics, the COCO writer and the deploy runtime.

Conversions go through ``torchvision.ops.box_convert`` so there is one definition of each format.
Every helper accepts a torch tensor or a numpy array and returns the same kind it was given, because
validation hands us tensors while augmentation, ONNX runners and the COCO writer work in numpy. torch
is imported only by a conversion, so the data tools (which clip numpy boxes) start without it.
"""

import sys

import numpy as np

# torchvision's names: "xywh" is COCO's top-left + size, "cxcywh" is YOLO's centre + size.
_TV_FORMAT = {"xyxy": "xyxy", "cxcywh": "cxcywh", "ltwh": "xywh"}


def _is_tensor(x):
    torch = sys.modules.get("torch")  # a tensor can only exist once torch is loaded
    return torch is not None and isinstance(x, torch.Tensor)


def _convert(boxes, in_fmt, out_fmt):
    """Convert the first four columns; numpy in, numpy out (the dtype is kept)."""
    import torch
    from torchvision.ops import box_convert

    if isinstance(boxes, torch.Tensor):
        return box_convert(boxes, _TV_FORMAT[in_fmt], _TV_FORMAT[out_fmt])
    arr = np.asarray(boxes)
    out = box_convert(torch.from_numpy(np.ascontiguousarray(arr[..., :4])), _TV_FORMAT[in_fmt], _TV_FORMAT[out_fmt])
    return out.numpy().astype(arr.dtype, copy=False)


def xywh2xyxy(boxes):
    """Centre-size (the model's output) to corners (what NMS and IoU need)."""
    return _convert(boxes, "cxcywh", "xyxy")


def xyxy2xywh(boxes):
    """Corners to centre-size (YOLO label convention)."""
    return _convert(boxes, "xyxy", "cxcywh")


def xyxy2ltwh(boxes):
    """Corners to COCO's [left, top, width, height]."""
    return _convert(boxes, "xyxy", "ltwh")


def ltwh2xyxy(boxes):
    """COCO's [left, top, width, height] to corners."""
    return _convert(boxes, "ltwh", "xyxy")


def _float_copy(boxes):
    """A copy we may write into; integer boxes are promoted because scaling makes fractions."""
    if _is_tensor(boxes):
        return boxes.clone() if boxes.is_floating_point() else boxes.double()
    arr = np.array(boxes, copy=True)
    return arr if np.issubdtype(arr.dtype, np.floating) else arr.astype(np.float64)


def clip_boxes(boxes, shape):
    """Clip xyxy boxes (first four columns) to an image of ``shape`` = (h, w); returns a copy."""
    h, w = shape[:2]
    out = _float_copy(boxes)
    out[..., [0, 2]] = out[..., [0, 2]].clip(0, w)
    out[..., [1, 3]] = out[..., [1, 3]].clip(0, h)
    return out


def scale_boxes(boxes, ratio_pad, orig_shape=None):
    """Map xyxy boxes from the letterboxed network input back to original-image pixels.

    ``ratio_pad`` is the loader's ``((rw, rh), (padw, padh))``: the resize gains and the left/top padding.
    Only the first four columns change, so a whole (N, 6) prediction can be passed. With ``orig_shape``
    = (h, w) the result is clipped to the image, as letterbox padding can push boxes outside it.
    """
    (rw, rh), (padw, padh) = ratio_pad
    out = _float_copy(boxes)
    out[..., [0, 2]] = (out[..., [0, 2]] - padw) / rw
    out[..., [1, 3]] = (out[..., [1, 3]] - padh) / rh
    return clip_boxes(out, orig_shape) if orig_shape is not None else out
