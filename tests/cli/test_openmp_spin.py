"""Commands that train, or time the torch model beside other runtimes, shorten OpenMP's spin before torch
loads (a fresh interpreter each, since OpenMP reads the setting once); the others leave it alone, and a value
the user set wins."""

import os
import subprocess
import sys

import pytest

PROBE = """
import os, sys
from gnv2.cli import main
assert "torch" not in sys.modules, "gnv2.cli loaded torch before the command could set OpenMP up"
try:
    main([sys.argv[1], "--help"])
except SystemExit:
    pass
print("GOMP_SPINCOUNT=" + str(os.environ.get("GOMP_SPINCOUNT")))
"""


def spin_seen(command, env_value=None):
    env = {k: v for k, v in os.environ.items() if k != "GOMP_SPINCOUNT"}
    if env_value is not None:
        env["GOMP_SPINCOUNT"] = env_value
    out = subprocess.run([sys.executable, "-c", PROBE, command], env=env, capture_output=True, text=True,
                         check=True).stdout
    return out.strip().splitlines()[-1].partition("=")[2]


@pytest.mark.parametrize("command, expected", [("bench", "10000"), ("train", "10000"), ("predict", "None")])
def test_timing_and_training_commands_shorten_the_spin(command, expected):
    assert spin_seen(command) == expected


def test_a_value_the_user_set_wins():
    assert spin_seen("bench", "300000") == "300000"
