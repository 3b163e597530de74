"""The runtime: the one door to a model file (``loader``), and what a robot runs (``detector``).

``loader.load_model`` / ``open_backend`` / ``open_predictor`` turn a zoo name, a model YAML, a gnv2 ``.pt``,
an ``.onnx`` or an ``.engine`` into a model or a runner with its names, stride and trained size;
``detector.Detector`` with ``dynamic_mask`` and ``filter_keypoints`` is the deploy runtime a SLAM front end
calls (also ``gnv2.Detector``; ``Detector.stream`` runs it over ``sources``: files, cameras, URLs,
pipelines). It sits below train, eval and export, which all load models through it.
"""
