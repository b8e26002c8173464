"""No library function takes a model, a log or a robot as ``Any``.

The objects the stages pass each other have types of their own: a log is an
:class:`ursafe.experiment.log.Log`, a robot an :class:`ursafe.model.robot.Robot`, a
model the observers' :class:`ursafe.observers.dynamics.DynamicsModel` (or the
:class:`~ursafe.observers.dynamics.RobotDynamics`, or the identified
:class:`ursafe.estimation.model_file.IdentifiedModel`; a small ``Protocol`` where a lower
stage cannot name the type). This test reads every function signature of the package
(the generated model code left out): a parameter named ``model``, ``log``, ``robot``,
``models``, ``logs`` or ``robots`` must not be annotated ``Any`` as a whole or as its
element type: ``Any``, ``Any | None``, ``dict[str, Any]`` (logs by name),
``Sequence[Any]``, ``Sequence[tuple[str, Any]]`` (named logs) are reported.

A container of mappings (``robots: Sequence[dict[str, Any]]``: a fleet manifest's robot
entries) is not a robot object and is not reported.
"""

from __future__ import annotations

import ast
from pathlib import Path

import ursafe

PACKAGE = Path(ursafe.__file__).parent
#: the parameter names of the objects that must be typed
NAMES = {"model", "log", "robot", "models", "logs", "robots"}


def _is_any(node: ast.expr) -> bool:
    """``Any`` itself, or a union with ``Any`` in it."""
    if isinstance(node, ast.Name):
        return node.id == "Any"
    if isinstance(node, ast.Attribute):
        return node.attr == "Any"
    if isinstance(node, ast.BinOp) and isinstance(node.op, ast.BitOr):
        return _is_any(node.left) or _is_any(node.right)
    if isinstance(node, ast.Subscript) and ast.unparse(node.value).endswith(("Optional", "Union")):
        s = node.slice
        return any(_is_any(e) for e in (s.elts if isinstance(s, ast.Tuple) else [s]))
    return False


def _element(node: ast.expr) -> ast.expr | None:
    """The element (value) type of a subscripted container: the last argument."""
    if not isinstance(node, ast.Subscript):
        return None
    s = node.slice
    return s.elts[-1] if isinstance(s, ast.Tuple) and s.elts else s


def _untyped(ann: ast.expr | None) -> bool:
    """Whether ``ann`` leaves the object ``Any``: as a whole, as its element type or as
    a slot of its tuple elements (``(name, log)`` pairs)."""
    if ann is None:
        return False
    if isinstance(ann, ast.Constant) and isinstance(ann.value, str):
        ann = ast.parse(ann.value, mode="eval").body
    if _is_any(ann):
        return True
    if isinstance(ann, ast.BinOp) and isinstance(ann.op, ast.BitOr):
        return _untyped(ann.left) or _untyped(ann.right)
    elem = _element(ann)
    if elem is None:
        return False
    if _is_any(elem):
        return True
    if isinstance(elem, ast.Subscript) and ast.unparse(elem.value) in ("tuple", "Tuple"):
        s = elem.slice
        return any(_is_any(e) for e in (s.elts if isinstance(s, ast.Tuple) else [s]))
    return False


def _modules() -> list[Path]:
    return [f for f in sorted(PACKAGE.rglob("*.py")) if not f.name.startswith("_generated")]


def _violations() -> list[str]:
    bad = []
    for f in _modules():
        tree = ast.parse(f.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if not isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                continue
            a = node.args
            params = [*a.posonlyargs, *a.args, *a.kwonlyargs]
            params += [p for p in (a.vararg, a.kwarg) if p is not None]
            for p in params:
                if p.arg in NAMES and _untyped(p.annotation):
                    rel = f.relative_to(PACKAGE.parent)
                    ann = ast.unparse(p.annotation) if p.annotation else ""
                    bad.append(f"{rel}:{node.lineno} {node.name}({p.arg}: {ann})")
    return bad


def test_no_model_log_or_robot_parameter_is_any() -> None:
    bad = _violations()
    assert not bad, (
        "parameters named model/log/robot (or models/logs/robots) annotated Any; give "
        "them their type (Log, Robot, DynamicsModel, RobotDynamics, IdentifiedModel or "
        "a Protocol of what is used):\n" + "\n".join(bad)
    )


def test_the_check_sees_an_any_parameter(tmp_path, monkeypatch) -> None:
    """The check itself, on a synthetic module: ``Any`` as the whole type or the element
    type is reported; a concrete type, another parameter name or a container of
    mappings is not."""
    pkg = tmp_path / "ursafe"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text(
        "def f(model: Any, log: Any | None = None) -> None: ...\n"
        "def g(logs: dict[str, Any], robots: Sequence[Any]) -> None: ...\n"
        "def h(logs: Sequence[tuple[str, Any]], *, robot: 'Any' = None) -> None: ...\n"
        "def k(model: DynamicsModel, log: Log, robot: Robot | None, other: Any) -> None: ...\n"
        "def m(robots: Sequence[dict[str, Any]], logs: Sequence[tuple[str, Log]]) -> None:"
        " ...\n"
        "class C:\n"
        "    def __init__(self, model: Optional[Any]) -> None: ...\n"
    )
    (pkg / "sub" / "_generated_x.py").write_text("def f(model: Any) -> None: ...\n")
    monkeypatch.setattr(__import__(__name__, fromlist=["x"]), "PACKAGE", pkg)
    found = _violations()
    assert [v.split(" ", 1)[1] for v in found] == [
        "f(model: Any)",
        "f(log: Any | None)",
        "g(logs: dict[str, Any])",
        "g(robots: Sequence[Any])",
        "h(logs: Sequence[tuple[str, Any]])",
        "h(robot: 'Any')",
        "__init__(model: Optional[Any])",
    ]
    assert found[0].startswith("ursafe/a.py:1 ")
