"""The dependency rule of the README, read from the source's imports (``ast``, nothing run).

``gcs`` -> ``planner``, ``bridge``, ``sim``; ``bridge``, ``sim`` -> ``planner``; ``planner``
-> nothing of skylamp's; ``bridge`` never imports ``sim`` (the hardware path does not stand on
the simulator); nothing imports ``gcs``; inside ``gcs`` only the modules that start the
embedded SITL import ``sim``; and no module imports itself through others. For the package
rules every import counts, under ``TYPE_CHECKING`` too (``bridge`` may not even name a type of
``sim``); for cycles every import that runs counts, inside functions as well as at the top, and
only names imported for type checking alone are left out (they never execute).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

pytestmark = pytest.mark.core

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("planner", "sim", "bridge", "gcs")
ALLOWED = {
    "planner": set(),
    "sim": {"planner"},
    "bridge": {"planner"},
    "gcs": {"planner", "bridge", "sim"},
}
# The station's modules (and packages) that start or configure SITL drones; the rest of gcs/
# flies hardware as well and must not need the simulator.
GCS_SIM_USERS = (
    "gcs.sitl.embedded",
    "gcs.sitl.regress",
    "gcs.sitl.sitl_evidence",
    "gcs.sitl.lockstep",
    "gcs.sitl.lockstep_edges",
    "gcs.fuzz",
    "gcs.commands.sim",
    "gcs.commands.fly",
    "gcs.commands.fuzz",
)


def _sim_user(module: str) -> bool:
    return any(module == u or module.startswith(u + ".") for u in GCS_SIM_USERS)


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _type_checking_nodes(tree: ast.Module) -> set[int]:
    """The ids of import nodes under ``if TYPE_CHECKING:``."""
    ids: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            for stmt in node.body:
                ids.update(id(n) for n in ast.walk(stmt))
    return ids


def _imports(path: Path, module: str, *, runtime_only: bool = False) -> set[str]:
    """Every skylamp module (or package) ``path`` names in an import statement."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    skip = _type_checking_nodes(tree) if runtime_only else set()
    found: set[str] = set()
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative: resolve against this module's package
                anchor = package.split(".")
                anchor = anchor[: len(anchor) - (node.level - 1)]
                base = ".".join([*anchor, base] if base else anchor)
            found.add(base)
            found.update(f"{base}.{alias.name}" for alias in node.names)
    return {name for name in found if name.split(".")[0] in PACKAGES}


def _graph(*, runtime_only: bool = False) -> dict[str, set[str]]:
    graph: dict[str, set[str]] = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            module = _module_name(path)
            graph[module] = _imports(path, module, runtime_only=runtime_only)
    return graph


def test_the_graph_is_read() -> None:
    graph = _graph()
    # A reader that found nothing would pass every rule below.
    assert "planner.clock" in graph["bridge.transport"]
    assert "bridge.vehicle" in graph["bridge.server"]
    assert any(name.startswith("sim.") for name in graph["gcs.sitl.embedded"])
    runtime = _graph(runtime_only=True)
    assert "gcs.sitl.embedded" in graph["gcs.run.pipeline"]  # a lazy import, inside a function
    assert "gcs.sitl.embedded" in runtime["gcs.run.pipeline"]
    assert "planner.plan" in graph["gcs.run.pipeline"]  # a TYPE_CHECKING one
    assert "planner.plan" not in runtime["gcs.run.pipeline"]


def test_dependencies_point_one_way() -> None:
    wrong = []
    for module, names in _graph().items():
        pkg = module.split(".")[0]
        for name in sorted(names):
            target = name.split(".")[0]
            if target != pkg and target not in ALLOWED[pkg]:
                wrong.append(f"{module} imports {name}")
    assert wrong == []


def test_only_the_embedded_sitl_paths_of_gcs_import_sim() -> None:
    wrong = [
        f"{module} imports {name}"
        for module, names in _graph().items()
        if module.startswith("gcs") and not _sim_user(module)
        for name in sorted(names)
        if name.split(".")[0] == "sim"
    ]
    assert wrong == []


def test_no_import_cycles() -> None:
    graph = _graph(runtime_only=True)
    edges = {m: {n for n in names if n in graph and n != m} for m, names in graph.items()}
    # Tarjan's strongly connected components: any component of two or more is a cycle.
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(edges[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    assert cycles == []
