"""The suite's own layout: no test module imports another (shared helpers live in clouds.py and
blender_env.py, shared fixtures in conftest.py)."""

from __future__ import annotations

import ast
from pathlib import Path

TESTS = Path(__file__).resolve().parent


def _imported_modules(tree: ast.AST) -> set[str]:
    """Every module name an ``import`` or ``from ... import`` anywhere in ``tree`` can load (inside
    functions too): the top package, a module under ``tests.``, a relative module, and the names
    of ``from <package> import name``."""
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            modules = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            modules = [node.module] if node.module else []
            names.update(alias.name for alias in node.names)     # a package's submodules
        else:
            continue
        for m in modules:
            parts = m.split(".")
            names.update([parts[0], parts[-1]])
    return names


def _test_module_imports() -> dict[str, set[str]]:
    """{file name: the test modules and conftest it imports} for every module in tests/."""
    forbidden = {p.stem for p in TESTS.glob("test_*.py")} | {"conftest"}
    found = {}
    for path in sorted(TESTS.glob("*.py")):
        bad = _imported_modules(ast.parse(path.read_text(), filename=str(path))) & forbidden
        if bad:
            found[path.name] = bad
    return found


def test_no_test_module_imports_another():
    assert _test_module_imports() == {}


def test_the_import_check_sees_imports_inside_functions():
    tree = ast.parse("def f():\n    from test_fit_slab import Deck\n    import tests.test_twin\n"
                     "from .test_hull import x\nfrom tests import test_cli\n")
    assert _imported_modules(tree) >= {"test_fit_slab", "test_twin", "test_hull", "test_cli"}

