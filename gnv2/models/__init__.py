"""The model zoo: module families (one file each), the YAML DSL, ``build_model`` and ``profile``.

Importing this package registers every module family, so YAML rows can name them.
"""

from gnv2.models import block, conv, head  # noqa: F401  (registration)
from gnv2.models import attention, downsample, efficientnet, ghostnetv2  # noqa: F401  (registration)
from gnv2.models import timm_backbone, vanillanet, yolov10  # noqa: F401  (registration)
from gnv2.models.registry import register, registered_names
from gnv2.models.zoo import build_model, list_models, resolve

__all__ = ["build_model", "list_models", "resolve", "register", "registered_names"]
