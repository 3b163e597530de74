"""The checkpoint fuzz run, in a process of its own so that its peak memory is its own
(``test_fuzz_checkpoints.py`` starts it): ``python fuzz_checkpoints_child.py WORKDIR EXAMPLES``.

Both readers (a gnv2 ``.pt``; a reference-layout checkpoint) get valid files mutated four ways: bytes of
the zip flipped or replaced (mostly in the pickle and the zip directory, where a flip means something),
the file truncated, members swapped or their declared sizes changed, and the unpickled structure given
values of other types (huge ints, deep nesting, views with negative or huge strides and sizes) and
re-saved. Every example must load or raise one CheckpointError naming the file; nothing may appear in
the working folder. Prints one JSON line: examples run, outcomes, and the peak RSS before and after.
"""

import copy
import json
import os
import resource
import sys
import zipfile
from pathlib import Path

import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests/: the hostile package

from hostile import ckpt_cases as c  # noqa: E402
from reference_layout import as_reference_module, reference_classes  # noqa: E402

from gnv2.models.io import load_weights  # noqa: E402
from gnv2.utils.errors import CheckpointError  # noqa: E402

OUTCOMES = {"loaded": 0, "refused": 0}


def peak():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def read(path):
    """The one promise: loads, or one CheckpointError line naming the file; nothing written beside it."""
    try:
        load_weights(path)
        OUTCOMES["loaded"] += 1
    except CheckpointError as e:
        assert "\n" not in str(e) and str(path) in str(e), str(e)
        OUTCOMES["refused"] += 1
    assert sorted(os.listdir(".")) == ["inputs"] and os.listdir("inputs") == [path.name], os.listdir(".")
    path.unlink()


def regions(path):
    """(start, end) of the zip's central directory and of the whole file."""
    size = path.stat().st_size
    with zipfile.ZipFile(path) as z:
        return [(z.start_dir, size), (0, size)]


def flipped(data: bytes, draw, start=0, end=None):
    """``data`` with 1-6 bytes in [start, end) replaced."""
    changed, end = bytearray(data), len(data) if end is None else end
    for i in draw.draw(st.lists(st.integers(start, max(end - 1, start)), min_size=1, max_size=6)):
        changed[i] = draw.draw(st.integers(0, 255))
    return bytes(changed)


SMALL_INTS = st.one_of(st.integers(-3, 40), st.sampled_from([2**31, 2**63, 2**70, -(2**63), 2**28]))
LEAVES = st.one_of(st.none(), st.booleans(), SMALL_INTS, st.floats(allow_nan=True), st.text(max_size=8),
                   st.binary(max_size=8))


@st.composite
def views(draw):
    dims = draw(st.integers(0, 4))
    storage = c.storage_of(draw(st.integers(0, 64)), draw(st.sampled_from([torch.float16, torch.float32])))
    return c.View(storage, draw(SMALL_INTS), [draw(SMALL_INTS) for _ in range(dims)],
                  [draw(SMALL_INTS) for _ in range(dims)])


@st.composite
def deep(draw):
    value = draw(LEAVES)
    for _ in range(draw(st.sampled_from([10, 200, 5000]))):
        value = [value]
    return value


VALUES = st.one_of(LEAVES, views(), deep(), st.lists(LEAVES, max_size=4), st.dictionaries(LEAVES, LEAVES, max_size=3),
                   st.builds(torch.zeros, st.lists(st.integers(0, 5), max_size=4)))
FUZZ = dict(derandomize=True, database=None, deadline=None, suppress_health_check=list(HealthCheck))


def fuzz_bytes(name, source, examples):
    data, spans, pkl = source.read_bytes(), regions(source), c.pickle_bytes(source)
    target = Path("inputs") / f"{name}.pt"

    @settings(max_examples=examples, **FUZZ)
    @given(st.data())
    def run(draw):
        how = draw.draw(st.sampled_from(["pickle", "pickle", "pickle", "flip", "truncate", "swap", "claim", "numel"]))
        if how == "pickle":  # the pickle's bytes changed, re-zipped with a right CRC: the unpickler meets them
            cut = draw.draw(st.integers(0, len(pkl)))
            c.repickle(source, target, flipped(pkl, draw) if draw.draw(st.booleans()) else pkl[:cut])
        elif how == "flip":
            target.write_bytes(flipped(data, draw, *spans[draw.draw(st.sampled_from([0, 1]))]))
        elif how == "truncate":
            target.write_bytes(data[: draw.draw(st.integers(0, len(data) - 1))])
        elif how == "swap":
            names = [n for n, _ in c.members(source)]
            a, b = draw.draw(st.sampled_from(names)), draw.draw(st.sampled_from(names))
            content = dict(c.members(source))
            c.rezip(source, target, replace={a: content[b], b: content[a]})
        elif how == "claim":
            c.rezip(source, target)
            c.claim_size(target, draw.draw(st.sampled_from([n for n, _ in c.members(source)])),
                         draw.draw(st.integers(0, 2**32 - 1)))
        else:
            _, key = c.largest_storage(source)
            c.repickle(source, target, c.patch_numel(c.pickle_bytes(source), key, draw.draw(SMALL_INTS)))
        read(target)

    run()


def fuzz_gnv2_structure(source, examples):
    base = torch.load(source, weights_only=True)
    keys = sorted(base) + [f"model.{k}" for k in list(base["model"])[:6]] + ["names.0", "names.9"]
    target = Path("inputs") / "gnv2-structure.pt"

    @settings(max_examples=examples, **FUZZ)
    @given(st.sampled_from(keys), VALUES)
    def run(key, value):
        def change(ckpt):
            outer, _, inner = key.partition(".")
            if inner and isinstance(ckpt[outer], dict):
                ckpt[outer][inner] = value
            elif inner:
                ckpt[outer] = [value] + list(ckpt[outer])[1:]
            else:
                ckpt[outer] = value

        c.write_changed(base, target, change)
        read(target)

    run()


def fuzz_reference_structure(model, examples):
    target = Path("inputs") / "ref-structure.pt"
    fields = ["_parameters", "_buffers", "_modules", "_non_persistent_buffers_set", "names", "yaml", "nc", "training"]

    with reference_classes() as named:
        base = as_reference_module(model, named)
        modules = ["", "model", "model.0", "model.0.conv", "model.22", "model.22.dfl.conv"]

        @settings(max_examples=examples, **FUZZ)
        @given(st.sampled_from(modules), st.sampled_from(fields + ["weight", "train_args"]), VALUES)
        def run(where, field, value):
            ref = copy.deepcopy(base)
            module = ref.get_submodule(where) if where else ref
            extra = {}
            if field == "train_args":
                extra = {"train_args": value}
            elif field == "weight":  # a tensor of the model replaced (a parameter where it has one)
                (module._buffers if "weight" in module._buffers else module._parameters)["weight"] = value
            else:
                module.__dict__[field] = value
            c.deep_save({"model": ref, "ema": None, "train_args": {}, **extra}, target)
            read(target)

        run()


def main(workdir, examples):
    os.chdir(workdir)
    Path("inputs").mkdir()
    sources = Path(workdir).parent / f"{Path(workdir).name}-sources"
    sources.mkdir()
    model = c.tiny_model()
    gnv2, ref = c.write_gnv2(model, sources / "gnv2.pt"), c.write_reference(model, sources / "ref.pt")
    load_weights(gnv2), load_weights(ref)  # warm-up: every import and one model of each kind
    settings(max_examples=examples, **FUZZ)(given(VALUES)(lambda value: None))()  # and the generator's own memory
    base, peaks = peak(), []
    for family in (lambda: fuzz_bytes("gnv2", gnv2, examples), lambda: fuzz_bytes("ref", ref, examples),
                   lambda: fuzz_gnv2_structure(gnv2, examples), lambda: fuzz_reference_structure(model, examples)):
        family()
        peaks.append(peak())
    print(json.dumps({"examples": 4 * examples, "outcomes": OUTCOMES, "base": base, "peak": peak(), "peaks": peaks,
                      "file_bytes": max(gnv2.stat().st_size, ref.stat().st_size)}))


if __name__ == "__main__":
    main(Path(sys.argv[1]), int(sys.argv[2]))
