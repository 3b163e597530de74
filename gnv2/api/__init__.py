"""``gnv2.Model``: one object with the reference's four verbs, routed to gnv2's own functions (``model.py``)."""

from gnv2.api.model import Model

__all__ = ["Model"]
