"""The rooms of docs/architecture.md, enforced: the test reads the room table of that page.

Each row of the table names a room (one or more module prefixes), its floor and the rooms it must
never import. The rules:

- every module of the package lies in exactly one room (the longest prefix wins), and every room
  holds a module;
- a module imports only its own room or rooms on a lower floor, never one the table forbids it
  ("analysis reads results, runs nothing": no bus, no shell, no processes);
- only ``zenfdi.bus.zenoh_bus`` imports ``zenoh``; only the Dask campaign modules import ``distributed``;
- nothing imports a private name (``_x``) from another room; no relative imports;
- unit tests are laid out like the package: ``tests/unit/<room path>/``, live Zenoh tests in
  ``tests/live/``, helpers in ``tests/support/``.

``__main__`` modules are entry points (``python -m zenfdi.agents``) and may import the CLI. The
package containers ``zenfdi`` (its version) and ``zenfdi.orchestrator`` belong to no room.
"""

from __future__ import annotations

import ast
import re
from dataclasses import dataclass
from pathlib import Path

import pytest

from tests.conftest import ROOT

PACKAGE_DIRS = {
    "zenfdi": ROOT / "zenfdi",
    "zenfdi.agents": ROOT / "agents",
    "zenfdi.plant": ROOT / "plant",
    "zenfdi.orchestrator": ROOT / "orchestrator",
}
CONTAINERS = {"zenfdi", "zenfdi.orchestrator"}
ZENOH_IMPORTERS = {"zenfdi.bus.zenoh_bus"}
DASK_IMPORTERS = {
    "zenfdi.orchestrator.campaign.cluster",
    "zenfdi.orchestrator.campaign.worker_task",
    "zenfdi.orchestrator.campaign.loopback",
}


@dataclass(frozen=True)
class Room:
    """One row of the room table: its module prefixes, floor and forbidden rooms."""

    prefixes: tuple[str, ...]
    floor: int
    never: tuple[str, ...]

    @property
    def name(self) -> str:
        return self.prefixes[0]


def read_rooms(page: Path = ROOT / "docs" / "architecture.md") -> list[Room]:
    """The rows of the table under the ``## Rooms`` heading of the page."""
    text = page.read_text()
    section = text.split("\n## Rooms", 1)[1].split("\n## ", 1)[0]
    rows = [line for line in section.splitlines() if line.startswith("| `")]
    rooms = []
    for row in rows:
        cells = [cell.strip() for cell in row.strip().strip("|").split("|")]
        rooms.append(
            Room(
                prefixes=tuple(re.findall(r"`([\w.]+)`", cells[0])),
                floor=int(cells[1]),
                never=tuple(re.findall(r"`([\w.]+)`", cells[3])),
            )
        )
    return rooms


ROOMS = read_rooms()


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


ALL = modules()


def within(module: str, prefix: str) -> bool:
    return module == prefix or module.startswith(prefix + ".")


def room_of(module: str) -> Room | None:
    """The room of the longest prefix that holds ``module``."""
    best: tuple[int, Room] | None = None
    for room in ROOMS:
        for prefix in room.prefixes:
            if within(module, prefix) and (best is None or len(prefix) > best[0]):
                best = (len(prefix), room)
    return best[1] if best else None


def imports(path: Path) -> list[tuple[str, list[str], int]]:
    """(imported module, names, level) for every import in the file, at any depth; ``from P import m``
    of a module ``m`` counts as importing ``P.m``."""
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out += [(alias.name, [], 0) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            module = node.module or ""
            names = [alias.name for alias in node.names]
            submodules = [n for n in names if f"{module}.{n}" in ALL]
            out += [(f"{module}.{n}", [], node.level) for n in submodules]
            rest = [n for n in names if n not in submodules]
            if rest or not submodules:
                out.append((module, rest, node.level))
    return out


CHECKED = sorted(m for m in ALL if not m.endswith("__main__") and m not in CONTAINERS)


def test_the_room_table_is_read_and_names_the_main_rooms():
    names = {room.name for room in ROOMS}
    assert {
        "zenfdi.wire",
        "zenfdi.bus",
        "zenfdi.processes",
        "zenfdi.agents.thresholds",
        "zenfdi.agents",
        "zenfdi.plant",
        "zenfdi.orchestrator.run",
        "zenfdi.orchestrator.lockstep",
        "zenfdi.orchestrator.campaign",
        "zenfdi.orchestrator.analysis",
        "zenfdi.cli",
    } <= names


def test_every_module_is_in_a_room_and_every_room_holds_a_module():
    homeless = [m for m in CHECKED if room_of(m) is None]
    assert not homeless, f"modules in no room of docs/architecture.md: {homeless}"
    for room in ROOMS:
        for prefix in room.prefixes:
            assert any(within(m, prefix) for m in ALL), f"room {prefix} of docs/architecture.md holds no module"


def test_containers_import_nothing_of_the_package():
    for module in CONTAINERS:
        assert not [i for i, _, _ in imports(ALL[module]) if i.startswith("zenfdi")], module


@pytest.mark.parametrize("module", CHECKED)
def test_imports_follow_the_floors(module):
    own = room_of(module)
    assert own is not None
    for imported, names, level in imports(ALL[module]):
        assert level == 0, f"{module} has a relative import"
        if not imported.startswith("zenfdi") or imported == "zenfdi":
            continue
        target = room_of(imported)
        assert target is not None, f"{module} imports {imported}, which is in no room"
        if target != own:
            assert target.floor < own.floor, (
                f"{module} ({own.name}, floor {own.floor}) imports {imported} ({target.name}, floor {target.floor})"
            )
            private = [n for n in names if n.startswith("_") and n != "__version__"]
            assert not private, f"{module} imports private {private} from {imported}"
        for forbidden in own.never:
            assert not within(imported, forbidden), f"{module} ({own.name}) must never import {forbidden}"


def test_analysis_reads_results_and_runs_nothing():
    analysis = next(room for room in ROOMS if room.name == "zenfdi.orchestrator.analysis")
    assert {"zenfdi.bus", "zenfdi.shell", "zenfdi.processes"} <= set(analysis.never)


def test_only_the_zenoh_bus_imports_zenoh():
    importers = {m for m, path in ALL.items() for imported, _, _ in imports(path) if imported.split(".")[0] == "zenoh"}
    assert importers == ZENOH_IMPORTERS


def test_only_the_cluster_modules_import_dask():
    importers = {
        m
        for m, path in ALL.items()
        for imported, _, _ in imports(path)
        if imported.split(".")[0] in ("dask", "distributed")
    }
    assert importers == DASK_IMPORTERS


def package_folders() -> set[Path]:
    """Every folder of the package, relative to its role folder's parent (``agents/thresholds``)."""
    folders = set()
    for package, folder in PACKAGE_DIRS.items():
        for init in folder.rglob("__init__.py"):
            relative = init.parent.relative_to(ROOT)
            if package == "zenfdi" and len(relative.parts) > 1 and f"zenfdi.{relative.parts[1]}" in PACKAGE_DIRS:
                continue
            folders.add(relative)
    return folders


def test_tests_are_laid_out_like_the_package():
    tests = ROOT / "tests"
    folders = package_folders()
    for path in tests.rglob("test_*.py"):
        relative = path.relative_to(tests)
        if relative.parts[0] == "unit":
            assert Path(*relative.parts[1:-1]) in folders, f"{relative}: expected under tests/unit/<package folder>"
        else:
            assert relative.parts[0] == "live" or relative == Path("test_architecture.py"), (
                f"{relative}: expected under tests/unit/<package folder>/ or tests/live/"
            )


def test_no_import_circle_between_modules():
    """Imports at any depth (inside functions too) form no circle: each room reads downwards."""
    graph = {
        module: {i for i, _, _ in imports(ALL[module]) if i in ALL and i != module and i not in CONTAINERS}
        for module in CHECKED
    }
    done: set[str] = set()

    def visit(module: str, path: list[str]) -> None:
        if module in path:
            circle = [*path[path.index(module) :], module]
            pytest.fail(f"import circle: {' -> '.join(circle)}")
        if module in done:
            return
        for target in sorted(graph.get(module, ())):
            visit(target, [*path, module])
        done.add(module)

    for module in sorted(graph):
        visit(module, [])


def test_only_the_cli_imports_the_ros2_adapter_which_uses_only_the_plants_pure_core():
    adapter = "zenfdi.ros2.adapter"
    plant_core = {"zenfdi.plant.dynamics", "zenfdi.plant.measurement", "zenfdi.plant.noise"}
    for module, path in ALL.items():
        targets = {imported for imported, _, _ in imports(path)}
        if within(module, adapter):
            used = {t for t in targets if within(t, "zenfdi.plant")}
            assert used <= plant_core, f"{module} imports the plant's shell: {used - plant_core}"
        elif any(within(t, adapter) for t in targets):
            assert within(module, "zenfdi.cli"), f"{module} imports the ROS 2 adapter"
