"""The layers of docs/architecture.md, checked against the imports the code really makes.

The subpackages are the floors (``util`` at the bottom, ``cli`` at the top); inside them the
layers below order the modules further. A module may import from its own layer and those
below, never from above, and no imports go round in a circle.
"""

import ast
from pathlib import Path

from tests.conftest import ROOT

PACKAGE = ROOT / "taxons"

PACKAGES = ["util", "envs", "core", "io", "run", "tools", "cli"]  # bottom to top

# bottom to top, each inside one package, in the packages' order
LAYERS = {
    "base": {
        "util.fds",
        "util.faults",
        "util.clock",
        "util.provenance",
        "util.allowed",
    },
    "world": {
        "envs.environment",
        "envs.registry",
        "envs.extras",
        "envs.maze",
        "envs.ant",
        "envs.kuka",
        "envs.gym",
    },
    "parts": {
        "core.config",
        "core.coverage",
        "core.novelty",
        "core.autoencoder",
        "core.methods",
        "core.records",
        "core.outcome_space",
    },
    "algorithm": {"core.job", "core.search"},
    "storage": {
        "io.space",
        "io.store",
        "io.store.schema",
        "io.store.layout",
        "io.store.lock",
        "io.store.hdf5",
        "io.store.reader",
        "io.store.writer",
        "io.digest",
        "io.checkpoint",
        "io.recording",
        "io.recording.files",
        "io.recording.blueprint",
        "io.recording.world",
        "io.recording.recorder",
        "io.recording.replay",
        "io.figures",
    },
    "evaluators": {"run.pool", "run.ray_pool", "run.resources"},
    "session": {"run.validation", "run.control", "run.session"},
    "campaigns": {"run.campaign", "run.scheduler", "run.ray_campaign"},
    "tools": {
        "tools.report",
        "tools.report.statistics",
        "tools.report.rendering",
        "tools.report.make",
        "tools.verify",
        "tools.repertoire",
        "tools.reproduce",
        "tools.status",
        "tools.view",
    },
    "interface": {"cli.common", "cli.runs", "cli.stores", "cli.repertoire", "cli.__main__"},
}
LEVEL = {module: level for level, modules in enumerate(LAYERS.values()) for module in modules}


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports_of(path: Path) -> set[str]:
    """The taxons modules ``path`` imports (dotted below ``taxons``), at its top or inside
    functions; ``from taxons.envs import maze`` counts as importing ``envs.maze``."""
    modules = {module_name(p) for p in PACKAGE.rglob("*.py")}
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        names = []
        if isinstance(node, ast.ImportFrom) and node.module:
            names = [node.module] + [f"{node.module}.{alias.name}" for alias in node.names]
        elif isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        for name in names:
            parts = name.split(".")
            if parts[0] == "taxons" and len(parts) > 1 and ".".join(parts[1:]) in modules:
                found.add(".".join(parts[1:]))
    return found


def graph() -> dict[str, set[str]]:
    """Every module's imports; a package inside a floor (``io.store``) is a module of its
    floor with its face, the floors' own faces are not."""
    return {
        module_name(path): imports_of(path)
        for path in PACKAGE.rglob("*.py")
        if path.name != "__init__.py" or len(path.relative_to(PACKAGE).parts) > 2
    }


def test_every_module_has_a_layer():
    assert set(graph()) == set(LEVEL), "give a new module its layer here and in the doc"


def test_the_layers_stack_in_the_packages_order():
    floors = [
        {PACKAGES.index(module.split(".")[0]) for module in modules}
        for modules in LAYERS.values()
    ]
    assert all(len(floor) == 1 for floor in floors), "a layer lies inside one package"
    order = [floor.pop() for floor in floors]
    assert order == sorted(order)


def test_no_module_imports_from_a_layer_above_its_own():
    names = list(LAYERS)
    upward = [
        f"{module} ({names[LEVEL[module]]}) imports {target} ({names[LEVEL[target]]})"
        for module, targets in graph().items()
        for target in targets
        if target in LEVEL and LEVEL[target] > LEVEL[module]
    ]
    assert upward == []


def test_a_package_face_imports_nothing_of_another_package_but_util():
    """A subpackage's ``__init__`` hands names on lazily, so importing ``taxons.run.pool`` in
    a spawned evaluator does not import the run session (and torch) along with it; the
    CLI's face is its command group, which gathers its own package's commands."""
    for init in PACKAGE.glob("*/__init__.py"):
        packages = {m.split(".")[0] for m in imports_of(init)}
        assert packages <= {"util", init.parent.name}, init
        if init.parent.name != "cli":
            assert packages <= {"util"}, init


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
