"""Run ONNX files through OpenCV's DNN module: ``python opencv_forward.py INPUT.npy OUT_DIR MODEL.onnx...``.

A script, not a test module: the export tests run it with the distribution's Python (``python3-opencv``,
the OpenCV a C++ program on that system links), which has numpy and cv2 but not gnv2 or torch. For each
model it writes ``OUT_DIR/<model stem>.npy`` (the first output) or the import error, and prints one
JSON line: the OpenCV version and, per model, "ok" or the error's last line.
"""

import json
import sys
from pathlib import Path

import cv2
import numpy as np


def forward(model, x):
    net = cv2.dnn.readNetFromONNX(str(model))
    net.setPreferableBackend(cv2.dnn.DNN_BACKEND_OPENCV)
    net.setPreferableTarget(cv2.dnn.DNN_TARGET_CPU)
    net.setInput(x)
    return net.forward()


def main(argv):
    x = np.load(argv[0])
    out_dir = Path(argv[1])
    status = {}
    for model in argv[2:]:
        try:
            np.save(out_dir / (Path(model).stem + ".npy"), forward(model, x))
            status[model] = "ok"
        except cv2.error as e:
            lines = [line.strip() for line in str(e).splitlines() if line.strip()]
            status[model] = " | ".join(lines)[-400:]
    print(json.dumps({"opencv": cv2.__version__, "models": status}))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
