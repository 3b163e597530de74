"""``key=value`` arguments as the reference's users type them (``gnv2 train model=yolov8n epochs=3``).

They are rewritten into the command's own ``--flags`` before argparse sees them, so both spellings
meet the same parser, types and checks, and may be mixed. A key that is no flag of the command is one
line naming it and the nearest flag; ``model=`` means ``--weights`` for the commands that take weights.
"""

import argparse
import difflib
import numbers
import re

from gnv2.utils.defaults import load_defaults
from gnv2.utils.yaml_io import BOOL_HINT, as_bool

KEY_VALUE_COMMANDS = ("train", "val", "predict", "track", "export")
# The reference's switches for what gnv2 always (True) or never (False) does, which no flag sets: said the way
# gnv2 works (`save=true`, `show=false`) they are taken, said the other way they are one line with the reason
FIXED_SWITCHES = {
    ("predict", "save"): (True, "gnv2 predict always writes the annotated images or video and the detections' JSON "
                                "to --out"),
    ("track", "save"): (True, "gnv2 track always writes the annotated video and the tracks' JSON to --out"),
    ("export", "simplify"): (True, "every ONNX export is simplified with onnxslim"),
    ("predict", "show"): (False, "gnv2 opens no windows (opencv-python-headless has none); the annotated frames "
                                 "are written to --out"),
    ("track", "show"): (False, "gnv2 opens no windows (opencv-python-headless has none); the annotated video is "
                               "written to --out"),
}
_KEY_VALUE = re.compile(r"^([A-Za-z_][A-Za-z0-9_-]*)=(.*)$", re.S)


class KeyValueError(Exception):
    """A key=value argument no flag of the command takes; the message is the line to print."""


def command_parser(parser, name):
    """The sub-parser of command ``name`` (argparse keeps them in a private action)."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return action.choices[name]
    raise KeyError(name)


def _long_options(action):
    """An action's own long options: ``--plots`` of ``--plots/--no-plots``; ``--no-parity`` when that is all."""
    options = [o for o in action.option_strings if o.startswith("--")]
    if isinstance(action, argparse.BooleanOptionalAction):
        options = [o for o in options if not o.startswith("--no-")]
    return options


def _flags(parser):
    """{key: (option, action)} for the command's long options: ``--max-det`` is ``max_det`` and ``max-det``."""
    flags = {}
    for action in parser._actions:  # argparse offers no public way to list a parser's options
        for option in _long_options(action):
            flags[option[2:]] = flags[option[2:].replace("-", "_")] = (option, action)
    return flags


def _is_switch(action) -> bool:
    return action.nargs == 0 or isinstance(action, argparse.BooleanOptionalAction)


def _no_value(key, action, command) -> KeyValueError:
    """``epochs=``: an empty value would silently mean "the default", so it is refused."""
    if _is_switch(action):
        write = f"{key}=true or {key}=false"
    else:
        default = load_defaults().get(action.dest, action.default)
        numeric = action.type in (int, float) or (isinstance(default, numbers.Number) and not isinstance(default, bool))
        write = f"{key}={'N' if numeric else 'VALUE'}"
    return KeyValueError(f"gnv2 {command}: error: {key}= has no value; write {write} or leave it out")


def _as_flag(key, value, option, action, command):
    """The argv tokens one ``key=value`` stands for; switches take the one boolean vocabulary (gnv2.utils.yaml_io)."""
    if not value.strip():
        raise _no_value(key, action, command)
    word = as_bool(value)
    if action.nargs == 0 or (action.nargs == "?" and word is True):
        if word is True:
            return [option]
        if word is False:  # off: the --no- form of a --x/--no-x pair, else a plain switch is left out
            return [f"--no-{option[2:]}"] if isinstance(action, argparse.BooleanOptionalAction) else []
        raise KeyValueError(f"gnv2 {command}: error: {key}={value}: {key} is a switch; give {key}=true or "
                            f"{key}=false ({BOOL_HINT})")
    return [option, value]


def translate(argv, parser):
    """``argv`` (after the command name) with every ``key=value`` turned into the command's ``--flag``.

    A token that is the value of the flag before it (``--source rtsp://h/x?a=b``) is left as it is.
    """
    command = parser.prog.split()[-1]
    flags = _flags(parser)
    if "weights" in flags and "model" not in flags:
        flags["model"] = flags["weights"]
    out, expects_value = [], False
    for token in argv:
        match = None if expects_value or token.startswith("-") else _KEY_VALUE.match(token)
        if match is None:
            out.append(token)
            action = flags.get(token[2:], (None, None))[1] if token.startswith("--") else None
            expects_value = action is not None and action.nargs not in (0, "?")
            continue
        key, value = match.groups()
        if (command, key) in FIXED_SWITCHES and key not in flags:
            state, reason = FIXED_SWITCHES[command, key]
            if as_bool(value) is not state:
                raise KeyValueError(f"gnv2 {command}: error: {key}={value}: {reason}; it cannot be turned "
                                    f"{'off' if state else 'on'}, leave {key}= out")
            expects_value = False
            continue
        if key not in flags:
            known = sorted(k for k in flags if "-" not in k)
            near = difflib.get_close_matches(key, known, n=1, cutoff=0.6)
            near = near or [k for k in known if key.startswith(k)][-1:]  # confidence= -> conf=
            hint = f"; did you mean {near[0]}=?" if near else f"; `gnv2 {command} --help` lists the keys"
            raise KeyValueError(f"gnv2 {command}: error: unknown argument {key}={value}{hint}")
        out += _as_flag(key, value, *flags[key], command)
        expects_value = False
    return out
