"""The layering of docs/architecture.md, enforced: which package may import which.

- the shared modules (``zenfdi.*`` but the CLI) import no role package;
- agents and plant never import each other, the orchestrator or the CLI; the orchestrator not the CLI;
- only ``zenfdi.bus.zenoh_bus`` imports ``zenoh``; only the Dask campaign modules import ``distributed``;
- nothing imports a private name (``_x``) from another package.

``__main__`` modules are entry points (``python -m zenfdi.agents``) and may import the CLI.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from tests.conftest import ROOT

PACKAGE_DIRS = {
    "zenfdi": ROOT / "zenfdi",
    "zenfdi.agents": ROOT / "agents",
    "zenfdi.plant": ROOT / "plant",
    "zenfdi.orchestrator": ROOT / "orchestrator",
}
ROLES = ("zenfdi.agents", "zenfdi.plant", "zenfdi.orchestrator", "zenfdi.cli")
FORBIDDEN = {
    "shared": ROLES,
    "zenfdi.agents": ("zenfdi.plant", "zenfdi.orchestrator", "zenfdi.cli"),
    "zenfdi.plant": ("zenfdi.agents", "zenfdi.orchestrator", "zenfdi.cli"),
    "zenfdi.orchestrator": ("zenfdi.cli",),
    "zenfdi.cli": (),
}


def modules() -> dict[str, Path]:
    """Every module of the installed package, by dotted name."""
    found: dict[str, Path] = {}
    for package, folder in PACKAGE_DIRS.items():
        for path in folder.rglob("*.py"):
            relative = path.relative_to(folder).with_suffix("")
            parts = [p for p in relative.parts if p != "__init__"]
            name = ".".join([package, *parts])
            if package == "zenfdi" and parts and f"zenfdi.{parts[0]}" in PACKAGE_DIRS:
                continue
            found[name] = path
    return found


def layer(module: str) -> str:
    for role in ROLES:
        if module == role or module.startswith(role + "."):
            return role
    return "shared"


def imports(path: Path) -> list[tuple[str, list[str]]]:
    """(imported module, names) for every import in the file, at any depth."""
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out += [(alias.name, []) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.append((node.module, [alias.name for alias in node.names]))
    return out


ALL = modules()


def test_every_package_folder_is_seen():
    assert {
        "zenfdi.wire",
        "zenfdi.agents.core",
        "zenfdi.plant.dynamics",
        "zenfdi.orchestrator.run",
        "zenfdi.orchestrator.analysis.scoring",
        "zenfdi.cli",
        "zenfdi.bus.zenoh_bus",
    } <= set(ALL)


@pytest.mark.parametrize("module", sorted(m for m in ALL if not m.endswith("__main__")))
def test_imports_follow_the_layers(module):
    own = layer(module)
    for imported, names in imports(ALL[module]):
        if not imported.startswith("zenfdi"):
            continue
        target = layer(imported)
        assert target == own or target not in FORBIDDEN[own], f"{module} ({own}) imports {imported} ({target})"
        if layer(imported) != own or imported.split(".")[:2] != module.split(".")[:2]:
            private = [n for n in names if n.startswith("_") and n != "__version__"]
            assert not private, f"{module} imports private {private} from {imported}"


def test_only_the_zenoh_bus_imports_zenoh():
    importers = {m for m, path in ALL.items() for imported, _ in imports(path) if imported.split(".")[0] == "zenoh"}
    assert importers == {"zenfdi.bus.zenoh_bus"}


def test_only_the_cluster_modules_import_dask():
    importers = {
        m
        for m, path in ALL.items()
        for imported, _ in imports(path)
        if imported.split(".")[0] in ("dask", "distributed")
    }
    assert importers == {
        "zenfdi.orchestrator.cluster",
        "zenfdi.orchestrator.worker_task",
        "zenfdi.orchestrator.loopback",
    }
