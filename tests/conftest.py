"""Fixtures shared by the test modules: the generated bridges that several modules read.

pytest puts tests/ on ``sys.path`` (a rootdir conftest and no ``__init__.py``), so the helper
modules ``clouds`` and ``blender_env`` import by name.  Test modules import helpers from those
and take fixtures from here, never import one another (tests/test_layout.py checks it).

A generated bridge is made once per session and is read-only: a test that changes files works on
a copy (``clouds.thinned_copy`` or ``shutil.copytree``).  At the end of the session each bridge
checks that no test changed its files, so a careless test fails loudly instead of quietly
changing what the tests after it read.
"""

from __future__ import annotations

import hashlib
import pickle
from dataclasses import dataclass
from pathlib import Path

import pytest

# before any test module imports bpy (test_batch.py does, to skip without it): bpy must never
# read or write the user's Blender configuration, whatever order the modules are collected in
import blender_env  # noqa: F401


def pytest_terminal_summary(terminalreporter):
    """Say how to run the timing tests when the default run (``-m "not perf"``) left them out."""
    perf = [i for i in terminalreporter.stats.get("deselected", []) if i.get_closest_marker("perf")]
    if perf:
        terminalreporter.write_line(f"{len(perf)} timing tests (marker perf) not run: "
                                    "python -m pytest -m perf")


@dataclass(frozen=True)
class GeneratedBridge:
    """A synth preset written to disk by ``synth.generate``.

    ``folder``: the cluster folder, named after the preset as ``bridgetwin synth`` names it;
    ``meta``: the metadata dict ``generate`` returned; ``stages``: the (stage, fraction in 0..1)
    progress reports it made, in order.
    """
    folder: Path
    meta: dict
    stages: tuple[tuple[str, float], ...]


def _generate(tmp_path_factory, preset: str, seed: int) -> GeneratedBridge:
    from bridgetwin_core import synth
    folder = tmp_path_factory.mktemp(f"{preset}-seed{seed}") / preset
    stages: list[tuple[str, float]] = []
    meta = synth.generate(preset, folder, seed=seed, progress=lambda s, f: stages.append((s, f)))
    return GeneratedBridge(folder, meta, tuple(stages))


def _digest(folder: Path) -> dict[str, str]:
    """{path relative to ``folder``: sha1 of its bytes} of every file under ``folder``."""
    return {str(p.relative_to(folder)): hashlib.sha1(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def _read_only(bridge: GeneratedBridge):
    """Yield ``bridge``; afterwards fail if any test added, removed or changed one of its files."""
    before = _digest(bridge.folder)
    yield bridge
    after = _digest(bridge.folder)
    changed = sorted(k for k in before.keys() | after.keys() if before.get(k) != after.get(k))
    assert not changed, (f"a test changed the shared bridge {bridge.folder} (work on a copy): "
                         f"{changed[:10]}")


@pytest.fixture(scope="session")
def mini_synth(tmp_path_factory):
    """The "mini" preset with seed 0, what ``bridgetwin synth mini`` writes (read-only)."""
    yield from _read_only(_generate(tmp_path_factory, "mini", 0))


@pytest.fixture(scope="session")
def mini(mini_synth) -> Path:
    """The cluster folder of :func:`mini_synth` (read-only)."""
    return mini_synth.folder


@pytest.fixture(scope="session")
def mini_seed3(tmp_path_factory):
    """The "mini" preset with seed 3, the bridge the end-to-end IFC tests twin (read-only)."""
    yield from _read_only(_generate(tmp_path_factory, "mini", 3))


@pytest.fixture(scope="session")
def mini_seed3_clusters(mini_seed3):
    """The ClusterSet loaded from :func:`mini_seed3`'s folder."""
    from bridgetwin_core.loading import load_clusters
    return load_clusters(mini_seed3.folder)


@pytest.fixture(scope="session")
def mini_seed3_model(mini_seed3_clusters):
    """The BridgeModel ``twin`` fits to :func:`mini_seed3_clusters` with the default parameters,
    fitted once for every module that writes or checks it; fails at the end of the session if a
    test changed it (a writer that edits the model it writes would show here)."""
    from bridgetwin_core.fit import twin
    model = twin(mini_seed3_clusters)
    before = pickle.dumps(model)
    yield model
    assert pickle.dumps(model) == before, "a test changed the shared mini_seed3_model"


@pytest.fixture(scope="session")
def skewed_synth(tmp_path_factory):
    """The "skewed" preset with seed 0, what ``bridgetwin synth skewed`` writes (read-only)."""
    yield from _read_only(_generate(tmp_path_factory, "skewed", 0))
