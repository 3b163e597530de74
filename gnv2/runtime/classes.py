"""Which classes a caller means, checked against the model's: one rule for ``Detector(classes=...)`` and
``gnv2 predict --classes`` (which detections to keep) and for the dynamic mask's classes; the C++ front end
(examples/slam_frontend, ``class_indices``) applies the same rule.

A class the user names that the model lacks is a mistake worth one line naming it and the model's classes
(an always-empty selection would look like "nothing there"). The default mask classes (``DYNAMIC_CLASSES``,
the paper's person and cow) are not the user's choice: a model without one of them gets a warning and an
empty mask for that class, so a detector of other classes still runs. The default is told apart by identity
(``classes is DYNAMIC_CLASSES``): a caller who spells out ``("person", "cow")`` has named them.
"""

import logging
import numbers

from gnv2.utils.errors import UserError

LOG = logging.getLogger("gnv2.runtime")
DYNAMIC_CLASSES = ("person", "cow")
SHOWN_NAMES = 8  # a refusal lists the model's first few classes, not all 80 of COCO


def shown_names(names):
    """``3 classes: person, dog, cat`` (the first SHOWN_NAMES, then ``...``), for messages."""
    names = list(names)
    head = ", ".join(str(n) for n in names[:SHOWN_NAMES])
    return f"{len(names)} classes: {head}{', ...' if len(names) > SHOWN_NAMES else ''}"


def as_list(classes):
    """``classes`` as a list: one name or index alone, or any iterable of them."""
    return [classes] if isinstance(classes, (str, numbers.Integral)) else list(classes)


def split_known(classes, names):
    """(sorted model indices of the ``classes`` the model has, those it lacks as given): names or indices."""
    ids, missing = set(), []
    for c in as_list(classes):
        if isinstance(c, str):
            known = c in names
            index = names.index(c) if known else None
        else:
            known = isinstance(c, numbers.Integral) and not isinstance(c, bool) and 0 <= int(c) < len(names)
            index = int(c) if known else None
        if known:
            ids.add(index)
        else:
            missing.append(c)
    return sorted(ids), missing


def missing_error(missing, names, what="classes"):
    return UserError(f"{what} {missing} are not among the model's classes ({shown_names(names)}); name classes "
                     f"the model has (or their indices 0-{len(names) - 1})")


def class_ids(classes, names, what="classes"):
    """Sorted model indices of ``classes`` (names or indices): any the model lacks is one UserError naming it.

    The default mask classes are the exception: those the model lacks are left out without a word (the
    Detector warns once, ``mask_classes``), so ``dynamic_mask(dets, shape)`` works for any model."""
    names = list(names)
    ids, missing = split_known(classes, names)
    if missing and classes is not DYNAMIC_CLASSES:
        raise missing_error(missing, names, what)
    return ids


def mask_classes(classes, names, warned=None):
    """The mask classes of ``classes`` the model has, as given (a tuple). Named ones it lacks: the UserError
    of ``class_ids``; default ones it lacks: a warning (once per name when ``warned``, a set, is kept by the
    caller) and nothing masked for them."""
    names = list(names)
    class_ids(classes, names)  # raises for named ones
    _, missing = split_known(classes, names)
    new = [c for c in missing if warned is None or c not in warned]
    if new:
        LOG.warning("the model has no class %s (its %s): nothing is masked for %s (the default mask classes: "
                    "%s)", " or ".join(repr(c) for c in new), shown_names(names), "it" if len(new) == 1 else "them",
                    ", ".join(DYNAMIC_CLASSES))
        if warned is not None:
            warned.update(new)
    return tuple(c for c in as_list(classes) if c not in missing)
