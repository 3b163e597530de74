"""The dynamic mask from tracks: ``detector.dynamic_mask``'s rules (classes, dilated pixel rectangles) on what
``ByteTracker.update`` reports, matched boxes and the predicted boxes of tracks lost for at most ``hold_s``.

A track is reported from its ``min_hits``-th detection (at once on a stream's first frame) and only from a
detection of score >= ``new_track``, so a new or a faint object is in the tracks' mask later than in the
detections' one; pass the frame's ``detections`` at the deploy confidence and the mask holds both, so
tracking only ever adds to what the detector alone would mask (``detector.tracked_detections``, which
``Detector.track`` uses too); examples/slam_frontend (``--replay``, ``--conf``) computes the same mask.
"""

from gnv2.runtime.detector import DYNAMIC_CLASSES, dynamic_mask, reject_rects, tracked_detections


def tracked_mask(tracked, frame_shape, names, classes=DYNAMIC_CLASSES, dilate=8, detections=None):
    """uint8 (H, W) mask, 255 on every reported track (and detection) of ``classes`` grown by ``dilate`` px."""
    return dynamic_mask(tracked_detections(tracked, names, detections), frame_shape, classes, dilate)


def tracked_rects(tracked, names, classes=DYNAMIC_CLASSES, dilate=8, detections=None):
    """(K, 4) int half-open pixel rectangles of that mask (``reject_rects``)."""
    return reject_rects(tracked_detections(tracked, names, detections), classes, dilate)
