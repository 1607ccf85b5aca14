"""The layout rules of docs/architecture.md, checked on the source: layering, no cycles, sizes."""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PRODUCT = ("kinematics", "factors", "app")
LAYER = {"kinematics": 0, "factors": 1, "app": 2}
CHECKED = (*PRODUCT, "benchmarks")  # no cycles in the benchmark drivers either
MAX_MODULE_LINES = 400
MAX_FUNCTION_LINES = 60
# declarative: argument tables, not logic
DECLARATIVE: set[tuple[str, str]] = set()  # none: every function, the CLI parser's included, stays small


def _modules(packages: tuple[str, ...] = PRODUCT) -> dict[str, Path]:
    out = {}
    for package in packages:
        for path in (ROOT / package).rglob("*.py"):
            if "migrations" in path.parts:
                continue
            name = ".".join(path.relative_to(ROOT).with_suffix("").parts)
            out[name.removesuffix(".__init__")] = path
    return out


def _imports(path: Path, modules: dict[str, Path] | None = None) -> set[str]:
    """Every module ``path`` imports, at any level (functions, TYPE_CHECKING blocks included);
    ``from package import module`` counts as importing the module."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
            found.update(f"{node.module}.{a.name}" for a in node.names if f"{node.module}.{a.name}" in (modules or {}))
        elif isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
    return found


def test_imports_point_one_way_and_never_into_benchmarks_or_tests():
    for name, path in _modules().items():
        layer = LAYER[name.split(".")[0]]
        for imported in _imports(path):
            top = imported.split(".")[0]
            assert top not in ("benchmarks", "tests"), f"{name} imports {imported}"
            if top in LAYER:
                assert LAYER[top] <= layer, f"{name} (layer {layer}) imports {imported}"


def test_no_import_cycles_at_any_level():
    # function-level imports count: a cycle hidden in a function is still a cycle between two concepts
    modules = _modules(CHECKED)
    graph = {name: {m for m in _imports(path, modules) if m in modules and m != name} for name, path in modules.items()}
    state: dict[str, int] = {}

    def visit(node: str, stack: list[str]) -> None:
        state[node] = 1
        for nxt in graph[node]:
            if state.get(nxt) == 1:
                raise AssertionError("import cycle: " + " -> ".join([*stack, node, nxt]))
            if nxt not in state:
                visit(nxt, [*stack, node])
        state[node] = 2

    for name in graph:
        if name not in state:
            visit(name, [])


def test_a_cycle_in_a_function_is_found(tmp_path):
    a, b = tmp_path / "a.py", tmp_path / "b.py"
    a.write_text("import b\n")
    b.write_text("def f():\n    from a import x\n")
    assert "a" in _imports(b) and "b" in _imports(a)


def test_modules_and_functions_stay_small():
    for path in _modules().values():
        rel = str(path.relative_to(ROOT))
        assert len(path.read_text().splitlines()) <= MAX_MODULE_LINES, rel
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and (rel, node.name) not in DECLARATIVE:
                lines = node.end_lineno - node.lineno + 1
                assert lines <= MAX_FUNCTION_LINES, f"{rel}:{node.name} has {lines} lines"


def _product_packages() -> set[str]:
    """Every product package (a folder with an ``__init__.py``) as ``factors/solve/``, migrations aside."""
    found = set()
    for top in PRODUCT:
        for init in (ROOT / top).rglob("__init__.py"):
            if "migrations" not in init.parts:
                found.add(init.parent.relative_to(ROOT).as_posix() + "/")
    return found


def test_the_architecture_page_names_every_package_and_only_packages_that_exist():
    text = (ROOT / "docs" / "architecture.md").read_text()
    layout = text[text.index("## The layout") : text.index("## Where does a change go")]
    named, stack = set(), []
    for line in layout.splitlines():
        match = re.match(r"^( *)([a-z_]+/)", line)
        if not match:
            continue
        depth = len(match.group(1)) // 2
        stack[depth:] = [match.group(2)]
        named.add("".join(stack))
    product = {n for n in named if n.split("/")[0] in PRODUCT}
    missing = _product_packages() - product
    assert not missing, f"packages docs/architecture.md does not draw: {sorted(missing)}"
    for name in named:
        assert (ROOT / name).is_dir(), f"docs/architecture.md draws {name}, which does not exist"
    # the "where does a change go" table names real files and folders
    table = text[text.index("## Where does a change go") : text.index("## factors/ (the estimator)")]
    for path in re.findall(r"`((?:kinematics|factors|app|benchmarks)/[\w/.<>]*)`", table):
        if "<" in path:
            path = path[: path.index("<")]
        assert (ROOT / path).exists(), f"the change table names {path}, which does not exist"


def test_every_package_says_what_belongs_in_it():
    for package in _product_packages():
        init = ROOT / package / "__init__.py"
        assert ast.get_docstring(ast.parse(init.read_text())), f"{package}__init__.py has no docstring"
