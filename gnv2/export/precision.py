"""Which ONNX nodes must stay FP32 when the rest of the graph goes to FP16 or INT8.

Two parts of a YOLOv8-style head are precision-sensitive: the decode tail (DFL softmax and expectation,
anchor arithmetic in input pixels, sigmoid; FP16 spacing is 0.5 px at 640) and the last 1x1 conv of
each box/class branch (its logits feed a softmax over 16 bins, where INT8 steps move boxes by whole
pixels). Both are cheap, so keeping them FP32 costs little time. OpenVINO INT8 keeps only the tail float by
default (its reason and figures: ``gnv2.export.openvino.write_openvino``). Nodes are found by the TorchScript
exporter's scope names (``/layers.22/cv2.0/cv2.0.2/Conv``), derived from the torch module tree.
"""

from torch import nn


def head_scope(model):
    """The ONNX scope component of the head, e.g. ``layers.22``."""
    return f"layers.{len(model.layers) - 1}"


def branch_scopes(head):
    """Scope components of the head's per-level branches (``cv2.0``, ``cv3.1``, ``one2one_cv2.0`` ...)."""
    return {f"{name}.{i}" for name, child in head.named_children() if isinstance(child, nn.ModuleList)
            for i in range(len(child))}


def last_conv_names(head):
    """Relative names (``cv2.0.2``) of the final nn.Conv2d of every Sequential branch in the head."""
    names = []
    for name, module in head.named_modules():
        if isinstance(module, nn.Sequential) and len(module) and isinstance(module[-1], nn.Conv2d):
            names.append(f"{name}.{len(module) - 1}")
    return names


def scope_after(node_name, scope):
    """The part of ``node_name`` after ``/scope/`` (None when the node is not inside ``scope``)."""
    marker = f"/{scope}/"
    i = node_name.find(marker)
    return None if i < 0 else node_name[i + len(marker):]


def full_precision_nodes(proto, model, last_convs=True):
    """Names of the nodes to keep FP32: the head's decode tail, optionally its last branch convs, and any
    post-processing outside the model (in-graph NMS)."""
    head = model.head
    scope = head_scope(model)
    branches = branch_scopes(head)
    final_convs = {f"/{n}/" for n in last_conv_names(head)} if last_convs else set()
    keep = []
    for node in proto.graph.node:
        rest = scope_after(node.name, scope)
        if rest is None:
            if "/layers." not in node.name:  # NMS tail appended around the model
                keep.append(node.name)
            continue
        first = rest.split("/", 1)[0]
        if first not in branches:
            keep.append(node.name)  # decode: DFL, anchors, sigmoid, concat of levels
        elif node.op_type == "Conv" and any(c in f"/{rest}" for c in final_convs):
            keep.append(node.name)
    return keep
