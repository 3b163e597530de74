"""The one layout test the training reformulations share: is this a channels-last CPU map?"""

import torch


def channels_last_cpu_map(x: torch.Tensor) -> bool:
    """A 4-D CPU tensor laid out channels-last and not also NCHW-contiguous (a map with C > 1 and H*W > 1):
    the layout the trainer hands the model on the CPU, and the one each view and kernel choice relies on."""
    return (x.device.type == "cpu" and x.dim() == 4 and x.is_contiguous(memory_format=torch.channels_last)
            and not x.is_contiguous())
