"""Classes the model lacks in the C++ front end (examples/slam_frontend), gnv2.runtime.classes' rule
(tests/runtime/test_missing_classes.py): a name given with --classes that the model lacks is one line
naming it and the model's classes (exit 1, as every failure while running); the default person/cow
missing is a warning on stderr and nothing masked for them, where the old code exited 1 ("none of the
names is among the model's classes"). Run on ``--replay`` streams, whose names line is the model's.
Skips, with the reason, where CMake, a C++ compiler or OpenCV's development files are missing."""

import json
import subprocess

import pytest

from opencv_helpers import build_slam_example

BOXES = "5 5 20 30 0.9 0\n40 10 60 40 0.8 1\n"  # class 0 then class 1


@pytest.fixture(scope="module")
def slam_frontend(tmp_path_factory):
    return build_slam_example(tmp_path_factory.mktemp("slam_build"))


def replay(binary, tmp_path, names, *flags):
    stream = tmp_path / "dets.txt"
    stream.write_text(f"names {names}\nsize 64 48\nframe 0 2\n{BOXES}")
    done = subprocess.run([str(binary), "--replay", str(stream)] + list(flags), capture_output=True, text=True,
                          timeout=60)
    return done.returncode, done.stdout, done.stderr


def test_default_classes_missing_warn_and_mask_the_others(slam_frontend, tmp_path):
    code, out, err = replay(slam_frontend, tmp_path, "person,dog")
    assert code == 0, err
    assert err.strip().splitlines() == ["slam_frontend: warning: the model has no class 'cow' (its 2 classes: "
                                        "person, dog): nothing is masked for it (the default mask classes: "
                                        "person, cow)"]
    assert json.loads(out)["masked_boxes"] == 1  # the person, not the dog


def test_neither_default_class_is_a_warning_and_an_empty_mask(slam_frontend, tmp_path):
    code, out, err = replay(slam_frontend, tmp_path, "sheep,dog")
    assert code == 0, err
    assert "no class 'person' or 'cow'" in err and len(err.strip().splitlines()) == 1
    assert json.loads(out)["masked_boxes"] == 0


def test_a_named_class_the_model_lacks_is_one_line(slam_frontend, tmp_path):
    code, out, err = replay(slam_frontend, tmp_path, "person,dog", "--classes", "person,cow")
    assert code == 1 and out == ""
    assert err.strip().splitlines() == ["slam_frontend: --classes: 'cow' is not among the model's classes "
                                        "(2 classes: person, dog)"]
    code, out, err = replay(slam_frontend, tmp_path, "person,dog", "--classes", "dog")
    assert code == 0 and err == "" and json.loads(out)["masked_boxes"] == 1
