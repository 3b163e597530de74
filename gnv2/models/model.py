"""DetectionModel: the layers a model YAML describes, run in order, with the head's strides worked out."""

import copy

import torch
from torch import nn

from gnv2.models.conv import fuse_children
from gnv2.models.parser import build_layers, pick_scale, read_rows
from gnv2.models.widths import apply_widths


class DetectionModel(nn.Module):
    """A YOLO-style detector built from a config dict.

    ``yaml`` holds the resolved config (with the chosen scale and nc) so that weights files can rebuild the
    model without the original YAML file.
    """

    def __init__(self, cfg: dict, nc=None, names=None, scale=None, source="<config>", lines=None, model_name=None):
        super().__init__()
        cfg = copy.deepcopy(cfg)
        if names is not None:
            names = [str(n) for n in (names.values() if isinstance(names, dict) else names)]
            nc = nc or len(names)
            if len(names) != nc:
                raise ValueError(f"{len(names)} names given for nc={nc}")
        nc = int(nc or cfg.get("nc", 80))
        if nc < 1:
            raise ValueError(f"nc must be >= 1, got {nc}")
        scale, scaling = pick_scale(cfg, scale, source)
        rows = read_rows(cfg, source, lines)
        self.layers, self.save = build_layers(rows, nc, scaling, source)
        if cfg.get("widths"):  # a pruned model's inner widths (gnv2.models.widths)
            apply_widths(self, cfg["widths"], source)
        cfg.update(nc=nc, scale=scale)
        self.yaml = cfg
        self.model_name = model_name or cfg.get("name") or str(source)
        self.nc = nc
        self.names = names or [f"class{i}" for i in range(nc)]
        if cfg.get("end2end") is not None:  # a converted YOLOv10 checkpoint's own decoding (v10Detect.set_end2end)
            if not hasattr(self.head, "set_end2end"):
                raise ValueError(f"{source}: end2end is a YOLOv10 (v10Detect head) setting; this head has none")
            self.head.set_end2end(cfg["end2end"])
        self.end2end = bool(getattr(self.head, "end2end", False))
        self.stride = self._measure_strides()
        self.head.stride = self.stride.clone()
        self.head.bias_init()

    @property
    def head(self):
        """The last row (the detect head); a property so it is not registered twice as a child."""
        return self.layers[-1]

    def forward(self, x):
        outputs = []
        for m in self.layers:
            if m.f != -1:
                x = outputs[m.f] if isinstance(m.f, int) else [x if j == -1 else outputs[j] for j in m.f]
            x = m(x)
            outputs.append(x if m.i in self.save else None)
        return x

    def _measure_strides(self, size=256):
        """Input size over each head input's size, from one dry run in train mode (the head's raw outputs).

        The dry run updates every BN's running statistics; they are put back exactly as they were, so a
        pretrained backbone keeps its ImageNet statistics and a fresh model keeps the defaults (0 / 1 / 0).
        """
        shapes = []
        hook = self.head.register_forward_pre_hook(lambda m, inp: shapes.extend(t.shape[-1] for t in inp[0]))
        bn_buffers = [b for m in self.modules() if isinstance(m, nn.modules.batchnorm._NormBase)
                      for b in m.buffers(recurse=False)]
        saved = [b.clone() for b in bn_buffers]
        was_training = self.training
        self.train()
        try:
            with torch.no_grad():
                self.forward(torch.zeros(1, 3, size, size))
        finally:
            hook.remove()
            self.train(was_training)
            with torch.no_grad():
                for b, s in zip(bn_buffers, saved):
                    b.copy_(s)
        return torch.tensor([size / s for s in shapes], dtype=torch.float32)

    def fuse(self):
        """Fold BN into convs (and any re-parameterisable branches) for inference; children first."""
        return fuse_children(self)
