"""No function in gnv2 defaults conf, iou, max_det or imgsz to a number: a model's deploy facts come from
its deploy card (``gnv2.runtime.card``), whose fallbacks live in configs/deploy/defaults.yaml only, and
validation's scoring thresholds from configs/train/default.yaml.

Two walks, so neither a nested function nor a generated dataclass ``__init__`` escapes: every signature
reachable by ``inspect`` from every importable module, and every ``def``/``lambda``/dataclass field in the
source (ast).
"""

import ast
import importlib
import inspect
import pkgutil
from numbers import Number
from pathlib import Path

import gnv2

PACKAGE = Path(gnv2.__file__).resolve().parent
WATCHED = {"conf", "iou", "max_det", "imgsz"}


def numeric(value):
    if isinstance(value, (tuple, list)):
        return bool(value) and all(numeric(v) for v in value)
    return isinstance(value, Number) and not isinstance(value, bool)


def functions_of(module):
    for name, obj in vars(module).items():
        if inspect.isfunction(obj) and obj.__module__ == module.__name__:
            yield name, obj
        elif inspect.isclass(obj) and obj.__module__ == module.__name__:
            for attr, member in vars(obj).items():
                member = getattr(member, "__func__", member)  # staticmethod / classmethod
                if inspect.isfunction(member):
                    yield f"{name}.{attr}", member


def offending_params(where, fn):
    return [f"{where}({p.name}={p.default!r})" for p in inspect.signature(fn).parameters.values()
            if p.name in WATCHED and numeric(p.default)]


def signature_offenders():
    offenders, modules = [], 0
    for info in pkgutil.walk_packages(gnv2.__path__, "gnv2."):
        module = importlib.import_module(info.name)
        modules += 1
        for name, fn in functions_of(module):
            offenders += offending_params(f"{info.name}:{name}", fn)
    return offenders, modules


def literal(node):
    try:
        return ast.literal_eval(node)
    except ValueError:
        return None


def offenders_in(text, where):
    offenders = []
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
            args = node.args
            positional = args.posonlyargs + args.args
            pairs = list(zip(positional[len(positional) - len(args.defaults):], args.defaults))
            pairs += [(a, d) for a, d in zip(args.kwonlyargs, args.kw_defaults) if d is not None]
            offenders += [f"{where}:{node.lineno} {a.arg}={ast.unparse(d)}" for a, d in pairs
                          if a.arg in WATCHED and numeric(literal(d))]
        elif isinstance(node, ast.ClassDef):
            offenders += [f"{where}:{f.lineno} {node.name}.{f.target.id}={ast.unparse(f.value)}"
                          for f in node.body if isinstance(f, ast.AnnAssign) and isinstance(f.target, ast.Name)
                          and f.target.id in WATCHED and f.value is not None and numeric(literal(f.value))]
    return offenders


def source_offenders():
    return [o for path in sorted(PACKAGE.rglob("*.py"))
            for o in offenders_in(path.read_text(), path.relative_to(PACKAGE.parent))]


def test_no_signature_in_the_package_defaults_a_deploy_threshold_or_size():
    offenders, modules = signature_offenders()
    assert modules > 100  # the walk reached the whole package, not an empty list
    assert offenders == []


def test_no_def_lambda_or_dataclass_field_in_the_source_defaults_one():
    assert source_offenders() == []


OLD_STYLE = """
def export_onnx(model, out, imgsz=640, conf=0.25, iou=None, *, max_det=300):
    def inner(x, iou=0.7):
        return x
    return lambda y, imgsz=(640, 640): y

@dataclass
class Settings:
    conf: float = 0.25
    imgsz: int = None
"""


def test_the_walkers_see_an_offender():
    """Neither walk is vacuous: the old ``export_onnx(..., imgsz=640, conf=0.25)`` style is caught everywhere."""
    found = offenders_in(OLD_STYLE, "old.py")
    assert sorted(o.split(":", 1)[1] for o in found) == sorted(
        ["2 imgsz=640", "2 conf=0.25", "2 max_det=300", "3 iou=0.7", "5 imgsz=(640, 640)", "9 Settings.conf=0.25"])
    scope = {}
    exec(compile("def f(x, imgsz=640, conf=None, *, max_det=300, iou=True):\n    return x\n", "<t>", "exec"), scope)
    assert offending_params("f", scope["f"]) == ["f(imgsz=640)", "f(max_det=300)"]
