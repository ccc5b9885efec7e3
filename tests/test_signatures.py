"""Typed seams: the pure model and the cores' constructors say what they take.

The pure model (``inspection``) sits below the scenario and must not receive it erased to
``Any`` (the layers contract would then hold only because the type is hidden); the cores are
built from a typed :class:`~swarm_fdir.scenario.Scenario`. Read from the source (the AST), so a
``TYPE_CHECKING``-only annotation counts as well.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

CORE_CONSTRUCTORS = {  # class -> its package (found in any module there: modules get split)
    "SimCore": "sim",
    "AgentCore": "agents",
    "GroundCore": "ground",
    "FdirDetector": "ground",
    "GlobalCheck": "ground",
    "ShadowSwarm": "ground",
    "CommsCore": "comms",
}


def _functions(tree: ast.AST) -> list[ast.FunctionDef | ast.AsyncFunctionDef]:
    return [n for n in ast.walk(tree) if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef)]


def _problems(fn: ast.FunctionDef | ast.AsyncFunctionDef) -> list[str]:
    """The parameters of ``fn`` without an annotation or annotated with ``Any``."""
    args = fn.args
    params = [*args.posonlyargs, *args.args, *args.kwonlyargs]
    params += [a for a in (args.vararg, args.kwarg) if a is not None]
    out = []
    for i, p in enumerate(params):
        if i == 0 and p.arg in ("self", "cls"):
            continue
        if p.annotation is None:
            out.append(f"{fn.name}({p.arg}): no annotation")
        elif "Any" in ast.unparse(p.annotation).replace(".", " ").split():
            out.append(f"{fn.name}({p.arg}): Any")
    if fn.returns is not None and "Any" in ast.unparse(fn.returns).split():
        out.append(f"{fn.name} -> Any")
    return out


def test_the_problem_finder_sees_an_untyped_and_an_any_parameter() -> None:
    tree = ast.parse("def f(self, a, b: Any, c: int) -> Any: ...")
    assert _problems(_functions(tree)[0]) == ["f(a): no annotation", "f(b): Any", "f -> Any"]


@pytest.mark.parametrize("source", sorted((ROOT / "inspection").glob("*.py")), ids=lambda p: p.name)
def test_the_pure_model_takes_plain_typed_parameters(source: Path) -> None:
    tree = ast.parse(source.read_text())
    problems = [msg for fn in _functions(tree) for msg in _problems(fn)]
    assert not problems, problems
    names = {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)}
    assert "Scenario" not in names  # the scenario reaches the model as its own config types


@pytest.mark.parametrize("cls, package", sorted(CORE_CONSTRUCTORS.items()))
def test_core_constructors_take_a_typed_scenario(cls: str, package: str) -> None:
    trees = [ast.parse(path.read_text()) for path in sorted((ROOT / package).glob("*.py"))]
    (klass,) = [
        n for t in trees for n in ast.walk(t) if isinstance(n, ast.ClassDef) and n.name == cls
    ]
    (init,) = [n for n in klass.body if isinstance(n, ast.FunctionDef) and n.name == "__init__"]
    assert not _problems(init), _problems(init)
    annotations = {a.arg: ast.unparse(a.annotation) for a in init.args.args if a.annotation}
    assert annotations.get("scenario") == "Scenario", annotations
