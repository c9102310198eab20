"""The import graph of bridgetwin_core runs one way: a layer imports only the layers below it.

Every ``import`` / ``from ... import`` in every module (also the ones inside functions, which
load just as surely when they run) is parsed with ast and mapped to the top-level unit it
reaches (a module or subpackage of bridgetwin_core).
"""

from __future__ import annotations

import ast
import os
import sys
from pathlib import Path

import bridgetwin_core

ROOT = Path(bridgetwin_core.__file__).parent

#: Lowest first.  A unit may import its own modules and any unit of a lower layer, never one of
#: its own layer or above.  ``__init__`` is the package facade (``__version__``, the data types).
LAYERS: list[set[str]] = [
    {"errors", "progress"},
    {"files", "catalogue", "voxels", "kinds", "units"},
    {"options"},
    {"params"},
    {"formats"},
    {"geometry"},
    {"model", "clusters"},
    {"__init__"},
    {"mesh", "checks"},
    {"labelled"},
    {"loading"},
    {"fit", "synth"},
    {"ifc"},
    {"evaluation"},
    {"frontends"},           # cli and fleet call each other (batch is a cli command)
    {"__main__"},
]
#: Units that share one layer because they are one front end.
MERGED = {"cli": "frontends", "fleet": "frontends"}


def _unit(parts: list[str]) -> str:
    """The layer unit of a module path inside bridgetwin_core (``[]`` is the package itself)."""
    if not parts:
        return "__init__"
    if (ROOT / parts[0]).is_dir() or (ROOT / f"{parts[0]}.py").exists():
        return MERGED.get(parts[0], parts[0])
    return "__init__"                     # a name defined in the package (``__version__``)


def _imports(path: Path) -> set[str]:
    """Units of bridgetwin_core that the module at ``path`` imports."""
    rel = list(path.relative_to(ROOT).with_suffix("").parts)
    package = rel[:-1]
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name.split(".")[0] == "bridgetwin_core":
                    out.add(_unit(a.name.split(".")[1:2]))
        elif isinstance(node, ast.ImportFrom):
            if node.level == 0:
                mod = (node.module or "").split(".")
                if mod[0] != "bridgetwin_core":
                    continue
                target = mod[1:]
            else:
                target = package[:len(package) - (node.level - 1)] + (node.module or "").split(".")
                target = [t for t in target if t]
            if target:
                out.add(_unit(target[:1]))
            else:                         # ``from .. import name``: each name is a module or not
                out.update(_unit([a.name]) for a in node.names)
    return out


def _layer_of() -> dict[str, int]:
    return {u: i for i, layer in enumerate(LAYERS) for u in layer}


def test_every_unit_has_a_layer():
    layer = _layer_of()
    units = {_unit(list(p.relative_to(ROOT).with_suffix("").parts)[:1]) for p in ROOT.rglob("*.py")}
    missing = sorted(units - set(layer))
    assert not missing, f"put {missing} into tests/test_layers.py LAYERS (which layer does it belong to?)"


def test_a_layer_imports_only_layers_below():
    layer = _layer_of()
    bad = []
    for path in sorted(ROOT.rglob("*.py")):
        own = _unit(list(path.relative_to(ROOT).with_suffix("").parts)[:1])
        for unit in _imports(path) - {own}:
            if unit in layer and own in layer and layer[unit] >= layer[own]:
                bad.append(f"{path.relative_to(ROOT)} ({own}) imports {unit}")
    assert not bad, "imports against the layers:\n" + "\n".join(bad)


def test_fit_does_not_load_the_evaluation(tmp_path):
    """The rule the layers exist for, checked on the running interpreter too: importing every
    fitter loads no module of the evaluation package."""
    import subprocess
    code = ("import sys, bridgetwin_core.fit, bridgetwin_core.geometry\n"
            "print(sorted(m for m in sys.modules if m.startswith('bridgetwin_core.evaluation')))")
    env = {**os.environ, "PYTHONPATH": str(ROOT.parent)}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=tmp_path, env=env)
    assert out.stdout.strip() == "[]"


def test_the_check_sees_an_upward_import(tmp_path, monkeypatch):
    """The parser finds relative, absolute and function-level imports (so the test can fail)."""
    pkg = tmp_path / "bridgetwin_core"
    (pkg / "geometry").mkdir(parents=True)
    (pkg / "evaluation").mkdir()
    (pkg / "fit").mkdir()
    (pkg / "geometry" / "bad.py").write_text(
        "from ..evaluation import x\n"
        "def f():\n    import bridgetwin_core.fit.twin\n    from .. import __version__\n")
    monkeypatch.setattr(sys.modules[__name__], "ROOT", pkg)
    assert _imports(pkg / "geometry" / "bad.py") == {"evaluation", "fit", "__init__"}
