"""Export: ONNX / FP16 / INT8 / TensorRT writers and their parity checks; ``bench`` times formats side by side.

``export(model, format, **opts) -> path`` writes a file and checks it against PyTorch. What loads and runs
the written files (``Detector``, the SLAM masks) is ``gnv2.runtime``; ``read_metadata`` reads what
the writers put in.
"""

from gnv2.export.exporter import FORMATS, export
from gnv2.export.parity import check_parity
from gnv2.runtime.metadata import read_metadata

__all__ = ["FORMATS", "export", "check_parity", "read_metadata"]
