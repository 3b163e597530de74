"""A gnv2 ``.pt`` checked from its pickle alone before ``torch.load`` materialises anything.

``torch.load(weights_only=True)`` runs no code, but it allocates every storage the pickle declares and
trusts the zip's sizes. So the pickle is first walked by the restricted unpickler with nothing read: the
members' sizes, each storage's declared bytes and each view's extent are checked (``ckpt_archive``),
and a file of the reference's classes is recognised without torch's refusal.
"""

from gnv2.models.ckpt_archive import UNREADABLE, Refusal, TorchZip
from gnv2.models.reference_ckpt import ForeignGlobal, RestrictedUnpickler
from gnv2.utils.errors import CheckpointError

def unsafe_message(path, name):
    return (f"{path}: refused: it holds {name}, which only unsafe unpickling could load; gnv2 weights hold "
            "tensors and plain data only")


def scan_archive(path) -> bool:
    """Refuse (CheckpointError) a file whose members, storages or views lie; True for a reference-format file."""
    with TorchZip(path) as archive:
        unpickler = RestrictedUnpickler(archive.pickle_bytes(), archive)
        try:
            unpickler.load()
        except ForeignGlobal as e:
            if not _is_reference(unpickler):
                raise CheckpointError(unsafe_message(path, e.name)) from None
        except Refusal as e:
            raise CheckpointError(f"{path}: refused: {e}") from None
        except UNREADABLE as e:
            raise CheckpointError(f"{path}: not a readable weights file (corrupt or truncated?): {type(e).__name__}"
                                  f"{': ' + str(e).splitlines()[0][:120] if str(e) else ''}") from None
    return _is_reference(unpickler)


def _is_reference(unpickler):
    return any(module.startswith("ultralytics.") for module, _ in unpickler.stand_ins)
