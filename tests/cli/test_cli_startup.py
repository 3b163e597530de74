"""The command line answers ``--help`` and refuses a bad flag without loading torch or the runtimes: building
the parser imports only what the flags' choices need (torch alone takes seconds to import)."""

import subprocess
import sys

from gnv2.cli import COMMANDS

PROBE = """
import sys
from gnv2.cli import main
for argv in (["--help"], *[[c, "--help"] for c in sys.argv[1:]], ["prune", "--importance", "nonsense"]):
    try:
        main(argv)
    except SystemExit:
        pass
heavy = ("torch", "torch_pruning", "onnx", "onnxruntime", "openvino", "nncf", "matplotlib")
print(",".join(m for m in heavy if m in sys.modules) or "none")
"""


def test_every_commands_help_and_a_refused_choice_load_no_torch():
    done = subprocess.run([sys.executable, "-c", PROBE, *COMMANDS], capture_output=True, text=True, check=True)
    assert "invalid choice: 'nonsense'" in done.stderr  # the refusal really went through argparse
    assert done.stdout.strip().splitlines()[-1] == "none"


def test_the_cli_offers_exactly_the_criteria_the_pruner_knows():
    from gnv2.prune.graph import IMPORTANCES
    from gnv2.prune.importance_names import DEFAULT_IMPORTANCE, IMPORTANCE_NAMES

    assert tuple(IMPORTANCES) == IMPORTANCE_NAMES
    assert DEFAULT_IMPORTANCE in IMPORTANCE_NAMES
