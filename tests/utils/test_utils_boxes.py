"""scale_boxes undoes a letterbox; the format helpers are inverses of each other."""

import cv2
import numpy as np
import pytest
import torch

from gnv2.utils.boxes import clip_boxes, ltwh2xyxy, scale_boxes, xywh2xyxy, xyxy2ltwh, xyxy2xywh


def letterbox(image, size):
    """Resize keeping aspect ratio and pad to size x size, centred; returns the image and its ratio_pad."""
    h, w = image.shape[:2]
    r = min(size / h, size / w)
    nw, nh = round(w * r), round(h * r)
    padw, padh = (size - nw) / 2, (size - nh) / 2
    resized = cv2.resize(image, (nw, nh), interpolation=cv2.INTER_LINEAR)
    top, left = round(padh - 0.1), round(padw - 0.1)
    out = cv2.copyMakeBorder(resized, top, size - nh - top, left, size - nw - left, cv2.BORDER_CONSTANT, value=0)
    return out, ((nw / w, nh / h), (left, top))


@pytest.mark.parametrize("shape", [(300, 500), (480, 200), (256, 256)])
def test_scale_boxes_inverts_a_real_letterbox(shape):
    image = np.zeros(shape + (3,), dtype=np.uint8)
    box = np.array([[40, 30, 150, 120]], dtype=np.float32)  # x1, y1, x2, y2
    x1, y1, x2, y2 = box[0].astype(int)
    image[y1:y2, x1:x2] = 255
    boxed, ratio_pad = letterbox(image, 320)
    ys, xs = np.nonzero(boxed[..., 0] > 127)
    found = np.array([[xs.min(), ys.min(), xs.max() + 1, ys.max() + 1]], dtype=np.float32)  # in letterbox pixels
    back = scale_boxes(torch.from_numpy(found), ratio_pad, orig_shape=shape)
    tolerance = 1.5 / min(ratio_pad[0])  # one letterbox pixel of rounding, in original pixels
    np.testing.assert_allclose(back.numpy(), box, atol=tolerance)


def test_scale_boxes_is_exact_inverse_of_the_forward_map_and_clips():
    (r, pad) = (0.64, 0.64), (0.0, 64.0)
    orig = np.array([[10.0, 20.0, 110.0, 220.0, 0.9, 2.0]])
    forward = orig.copy()
    forward[:, [0, 2]] = forward[:, [0, 2]] * r[0] + pad[0]
    forward[:, [1, 3]] = forward[:, [1, 3]] * r[1] + pad[1]
    back = scale_boxes(forward, (r, pad))
    np.testing.assert_allclose(back, orig)  # score and class columns untouched
    assert forward[0, 0] != back[0, 0]  # a copy, not in place
    spilling = np.array([[-5.0, 30.0, 340.0, 300.0]])  # reaches into the padding
    clipped = scale_boxes(spilling, (r, pad), orig_shape=(300, 500))
    assert clipped[0].tolist() == [0.0, 0.0, 500.0, 300.0]


def test_format_conversions_round_trip():
    xyxy = torch.tensor([[10.0, 20.0, 30.0, 60.0]])
    assert xyxy2xywh(xyxy).tolist() == [[20.0, 40.0, 20.0, 40.0]]
    assert xyxy2ltwh(xyxy).tolist() == [[10.0, 20.0, 20.0, 40.0]]
    assert torch.equal(xywh2xyxy(xyxy2xywh(xyxy)), xyxy)
    arr = np.array([[10.0, 20.0, 20.0, 40.0]], dtype=np.float32)
    out = ltwh2xyxy(arr)
    assert isinstance(out, np.ndarray) and out.dtype == np.float32 and out.tolist() == [[10, 20, 30, 60]]
    assert clip_boxes(np.array([[-1, -1, 9, 9]]), (5, 8)).tolist() == [[0.0, 0.0, 8.0, 5.0]]
