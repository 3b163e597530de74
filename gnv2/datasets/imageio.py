"""Image decoding as cameras and labelling tools write files: always 3-channel 8-bit BGR out.

JPEGs go through OpenCV's colour decode, which applies the EXIF orientation (what a labelling tool
showed the annotator, hence what the boxes refer to). Other formats are decoded unchanged so that
16-bit depth, grey and alpha can be converted deliberately: 16-bit is scaled by 1/257 (full range to
full range), grey is replicated, and alpha is composited over the padding grey rather than dropped
(transparent pixels often hold black or garbage colour).
"""

from pathlib import Path

import cv2
import numpy as np

from gnv2.augment.geometry import PAD_VALUE
from gnv2.datasets.image_header import pixel_limit_reason
from gnv2.utils.errors import DataError

JPEG_MAGIC = b"\xff\xd8"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


class ImageDecodeError(Exception):
    """Raised with the reason an image file cannot be used."""


def truncation_reason(data: bytes):
    """Why ``data`` looks cut short (None when complete): OpenCV may decode a partial JPEG silently."""
    if data.startswith(JPEG_MAGIC):
        last_scan = data.rfind(b"\xff\xda")
        # FF D9 cannot occur inside entropy-coded data, so an end marker after the last scan means
        # the file is complete even when a camera appended trailing bytes.
        if last_scan < 0 or data.find(b"\xff\xd9", last_scan) < 0:
            return "truncated JPEG (no end-of-image marker after the last scan)"
    elif data.startswith(PNG_MAGIC) and data.rfind(b"IEND") < 0:
        return "truncated PNG (no IEND chunk)"
    return None


def to_bgr8(image):
    """Convert any decoded array (grey, grey+alpha, BGRA, 16-bit, float) to uint8 HxWx3 BGR."""
    if image.dtype == np.uint16:
        image = (image.astype(np.float32) / 257.0 + 0.5).astype(np.uint8)
    elif image.dtype in (np.float32, np.float64):
        image = (np.clip(image, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
    elif image.dtype != np.uint8:
        raise ImageDecodeError(f"unsupported pixel type {image.dtype}")
    if image.ndim == 2:
        return cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    channels = image.shape[2]
    if channels == 1:
        return cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    if channels == 2:  # grey + alpha
        return _composite(cv2.cvtColor(image[..., 0], cv2.COLOR_GRAY2BGR), image[..., 1])
    if channels == 4:
        return _composite(image[..., :3], image[..., 3])
    return image


def _composite(bgr, alpha):
    a = alpha.astype(np.float32)[..., None] / 255.0
    out = bgr.astype(np.float32) * a + np.float32(PAD_VALUE) * (1.0 - a)
    return (out + 0.5).astype(np.uint8)


def decode_image(data: bytes, reduce: int = 1):
    """Decode file bytes to uint8 BGR; ``reduce`` in {1, 2, 4, 8} decodes JPEGs at 1/reduce size (fast)."""
    if not data:
        raise ImageDecodeError("zero-byte file")
    too_large = pixel_limit_reason(data)  # from the header, before a byte is decoded (image_header.py)
    if too_large:
        raise ImageDecodeError(too_large)
    buf = np.frombuffer(data, np.uint8)
    try:
        if data.startswith(JPEG_MAGIC):
            flags = {1: cv2.IMREAD_COLOR, 2: cv2.IMREAD_REDUCED_COLOR_2, 4: cv2.IMREAD_REDUCED_COLOR_4,
                     8: cv2.IMREAD_REDUCED_COLOR_8}[reduce]
            image = cv2.imdecode(buf, flags)
        else:
            image = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
    except cv2.error as e:  # e.g. OpenCV's own OPENCV_IO_MAX_IMAGE_PIXELS check
        raise ImageDecodeError(f"unreadable image (OpenCV: {str(e).strip().splitlines()[-1][:120]})") from None
    if image is None or image.size == 0:
        raise ImageDecodeError("unreadable image (OpenCV cannot decode it)")
    return to_bgr8(image)


def read_image(path, reduce: int = 1, check_complete: bool = False):
    """Read and decode an image file; raises ImageDecodeError with the reason it cannot be used."""
    try:
        data = Path(path).read_bytes()
    except OSError as e:
        raise ImageDecodeError(f"cannot read file: {e.strerror or e}") from None
    if check_complete and data:
        reason = truncation_reason(data)
        if reason:
            raise ImageDecodeError(reason)
    return decode_image(data, reduce)


def read_bgr(path):
    """``read_image`` for tools that stop at an unusable image: the file and the reason in a DataError."""
    try:
        return read_image(path)
    except ImageDecodeError as e:
        raise DataError(f"{path}: {e}") from None


def jpeg_reduce_factor(orig_hw, target: int) -> int:
    """Largest of 1/2/4/8 that still leaves the long side at least ``target`` (JPEG DCT scaling)."""
    long_side = max(orig_hw)
    for factor in (8, 4, 2):
        if long_side // factor >= target:
            return factor
    return 1


def encode_image(image, suffix: str = ".jpg", quality: int = 95) -> bytes:
    """Encode with fixed parameters, so the same pixels always give the same bytes."""
    suffix = suffix.lower()
    if suffix in (".jpg", ".jpeg"):
        params = [cv2.IMWRITE_JPEG_QUALITY, quality]
    elif suffix == ".png":
        params = [cv2.IMWRITE_PNG_COMPRESSION, 3]
    else:
        params = []
    ok, buf = cv2.imencode(suffix, image, params)
    if not ok:
        raise ImageDecodeError(f"cannot encode image as {suffix}")
    return buf.tobytes()
