"""The layers of docs/architecture.md, checked against the imports the code really makes."""

import ast
from pathlib import Path

from tests.conftest import ROOT

PACKAGE = ROOT / "taxons"

# bottom to top; a module may import from its own layer and the layers below, never above
LAYERS = {
    "base": {"_fds", "faults", "provenance"},
    "world": {"environment", "maze", "ant", "kuka", "gym"},
    "parts": {"coverage", "novelty", "autoencoder", "methods", "records", "outcome_space"},
    "algorithm": {"job", "search"},
    "edges": {"store", "checkpoint", "pool", "ray_pool", "recording", "figures", "resources"},
    "session": {"run"},
    "interface": {
        "campaign",
        "ray_campaign",
        "report",
        "verify",
        "repertoire",
        "reproduce",
        "cli",
    },
}
LEVEL = {module: level for level, modules in enumerate(LAYERS.values()) for module in modules}


def imports_of(path: Path) -> set[str]:
    """The taxons modules ``path`` imports, at its top or inside functions."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        names = []
        if isinstance(node, ast.ImportFrom) and node.module:
            names = [node.module]
        elif isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        for name in names:
            parts = name.split(".")
            if parts[0] == "taxons" and len(parts) > 1:
                found.add(parts[1])
    return found


def graph() -> dict[str, set[str]]:
    return {path.stem: imports_of(path) for path in PACKAGE.glob("*.py") if path.stem != "__init__"}


def test_every_module_has_a_layer():
    assert set(graph()) == set(LEVEL), "give a new module its layer here and in the doc"


def test_no_module_imports_from_a_layer_above_its_own():
    names = list(LAYERS)
    upward = [
        f"{module} ({names[LEVEL[module]]}) imports {target} ({names[LEVEL[target]]})"
        for module, targets in graph().items()
        for target in targets
        if target in LEVEL and LEVEL[target] > LEVEL[module]
    ]
    assert upward == []


def test_the_imports_make_no_circle():
    edges = graph()
    done, path = set(), []

    def visit(module):
        if module in path:
            raise AssertionError("import circle: " + " -> ".join([*path, module]))
        if module in done:
            return
        path.append(module)
        for target in sorted(edges.get(module, ())):
            visit(target)
        path.pop()
        done.add(module)

    for module in sorted(edges):
        visit(module)
