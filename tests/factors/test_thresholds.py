"""Every threshold and tolerance of the estimator has a name: a number far from 1 (a tolerance, a floor, a
resolution) in ``factors/`` stands in ``factors/thresholds.py`` or as a module's own named constant, documented
once, never as a bare literal in the code (docs/architecture.md). The options document's field bounds
(``Field(ge=..., le=...)``) are its declared limits, not tolerances."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _far_from_one(value: object) -> bool:
    return isinstance(value, float) and value != 0 and not 1e-2 <= abs(value) < 1e4


def _unnamed_literals(source: str) -> list[tuple[int, float]]:
    """(line, value) of far-from-one float literals outside named module constants and ``Field(...)`` bounds."""
    tree = ast.parse(source)
    allowed: set[int] = set()
    for node in tree.body:
        targets = (
            node.targets if isinstance(node, ast.Assign) else [node.target] if isinstance(node, ast.AnnAssign) else []
        )
        if any(isinstance(t, ast.Name) and t.id.isupper() for t in targets) and node.value is not None:
            allowed.update(id(n) for n in ast.walk(node.value))
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and getattr(node.func, "id", getattr(node.func, "attr", "")) == "Field":
            allowed.update(id(n) for n in ast.walk(node))
    return [
        (node.lineno, node.value)
        for node in ast.walk(tree)
        if isinstance(node, ast.Constant) and _far_from_one(node.value) and id(node) not in allowed
    ]


def test_no_unnamed_tolerance_in_the_estimator():
    found = []
    for path in sorted((ROOT / "factors").rglob("*.py")):
        if path.name == "thresholds.py":
            continue
        found += [f"{path.relative_to(ROOT)}:{line}: {value!r}" for line, value in _unnamed_literals(path.read_text())]
    assert not found, "unnamed tolerances (name them in factors/thresholds.py):\n" + "\n".join(found)


def test_the_scan_finds_a_bare_tolerance_and_accepts_a_named_one():
    assert _unnamed_literals("def f(x):\n    return x < 1e-9\n") == [(2, 1e-9)]
    assert _unnamed_literals("TOL = 1e-9\ndef f(x):\n    return x < TOL\n") == []
    assert _unnamed_literals("a = Field(1.0, ge=1e-6)\n") == []
    assert _unnamed_literals("x = 0.5 * 2.0\n") == []
