"""What the product imports is what ``pip install subcal`` installs (``make serve`` installs no test extras)."""

from __future__ import annotations

import ast
import re
import sys
import tomllib
from importlib.metadata import packages_distributions
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PRODUCT = ("kinematics", "factors", "app")


def _declared() -> set[str]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    names = [re.split(r"[<>=!~\[ ;]", d, maxsplit=1)[0] for d in project["dependencies"]]
    return {n.lower().replace("_", "-") for n in names}


def _imported_top_levels() -> set[str]:
    found = set()
    for package in PRODUCT:
        for path in (ROOT / package).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                    found.add(node.module.split(".")[0])
                elif isinstance(node, ast.Import):
                    found.update(a.name.split(".")[0] for a in node.names)
    return found - set(PRODUCT) - set(sys.stdlib_module_names) - {"__future__"}


def test_every_third_party_import_of_the_product_is_a_dependency():
    providers = packages_distributions()
    declared = _declared()
    missing = {}
    for module in sorted(_imported_top_levels()):
        dists = {d.lower().replace("_", "-") for d in providers.get(module, [module])}
        if not dists & declared:
            missing[module] = sorted(dists)
    assert not missing, f"imported by the product but only a test extra or not declared: {missing}"


def test_the_client_needs_httpx_and_httpx_is_a_dependency():
    source = (ROOT / "app" / "client.py").read_text()
    assert "import httpx" in source and "httpx" in _declared()
