"""The package's import graph has no circle, not even one hidden by an import
inside a function: every ``hybrid_drake`` import anywhere in a module (top
level or deferred) is an edge, and the graph must be acyclic."""

import ast
import pathlib

import pytest

import hybrid_drake

PACKAGE = pathlib.Path(hybrid_drake.__file__).parent


def _modules() -> dict[str, pathlib.Path]:
    modules = {}
    for path in PACKAGE.rglob("*.py"):
        parts = ("hybrid_drake",) + path.relative_to(PACKAGE).with_suffix("").parts
        modules[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return modules


def import_graph(with_packages: bool = False) -> dict[str, set[str]]:
    """Module → the package modules it imports anywhere in its text; with
    ``with_packages`` also each imported module's parent packages (importing
    a.b.c runs a/__init__ and a/b/__init__ first)."""
    modules = _modules()
    graph = {}
    for name, path in modules.items():
        targets = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("hybrid_drake"):
                targets.add(node.module)
                targets.update(f"{node.module}.{alias.name}" for alias in node.names)
            elif isinstance(node, ast.Import):
                targets.update(alias.name for alias in node.names if alias.name.startswith("hybrid_drake"))
        if with_packages:
            targets |= {".".join(t.split(".")[:k]) for t in set(targets) for k in range(2, t.count(".") + 1)}
        graph[name] = {t for t in targets if t in modules and t != name and not name.startswith(t + ".")}
    return graph


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on_stack, found = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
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
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_the_circle_finder_finds_a_circle():
    assert circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_import_circle_between_modules():
    assert circles(import_graph()) == []


def test_one_spatial_axes():
    """The task-row names are defined once (blocks/axes.py) and everyone
    uses that tuple, in Drake's [ω; v] order."""
    from hybrid_drake.blocks import axes, kinematics
    from hybrid_drake import models

    assert axes.SPATIAL_AXES == ("rx", "ry", "rz", "x", "y", "z")
    assert models.SPATIAL_AXES is axes.SPATIAL_AXES and kinematics.SPATIAL_AXES is axes.SPATIAL_AXES
    definers = [name for name, path in _modules().items()
                if any(isinstance(node, ast.Assign) and any(getattr(t, "id", None) == "SPATIAL_AXES" for t in node.targets)
                       for node in ast.walk(ast.parse(path.read_text())))]
    assert definers == ["hybrid_drake.blocks.axes"]


def test_no_import_circle_through_packages():
    """Importing a module runs its packages' __init__ first: with those edges
    too there is no circle."""
    assert circles(import_graph(with_packages=True)) == []


def test_blocks_import_only_blocks():
    """blocks/ is a floor of its own: nothing in it imports the figures,
    the analysis or the tasks (the stability monitor is a block, and the
    tasks' simulation takes it from here, not from analysis/)."""
    graph = import_graph()
    upward = {(name, target) for name, targets in graph.items() if name.startswith("hybrid_drake.blocks")
              for target in targets if not target.startswith("hybrid_drake.blocks")}
    assert upward == set()
    assert "hybrid_drake.analysis.monitor" not in graph["hybrid_drake.tasks.contact_tasks"]


def test_old_monitor_import_still_works():
    from hybrid_drake.analysis import monitor
    from hybrid_drake.blocks import stability_monitor

    assert monitor.KinematicStabilityMonitor is stability_monitor.KinematicStabilityMonitor
    assert monitor.kinematic_margins is stability_monitor.kinematic_margins


def test_the_arm_plant_is_parsed_once_per_robot_and_time_step(monkeypatch):
    """MakeArmPlant parses a named robot once per process (the same
    finalized plant back), a plant carrying a load each time."""
    import hybrid_drake.models
    from hybrid_drake.diagrams import MakeArmPlant, _arm_plant

    _arm_plant.cache_clear()
    parses = []
    parse = hybrid_drake.models.load_arm
    monkeypatch.setattr(hybrid_drake.models, "load_arm", lambda *a, **k: parses.append(a[1]) or parse(*a, **k))
    first = MakeArmPlant("three-link")
    assert MakeArmPlant("three-link") is first and first.is_finalized() and len(parses) == 1
    assert MakeArmPlant("three-link", 1e-3) is not first and len(parses) == 2
    loaded = MakeArmPlant("three-link", load=lambda plant: None)
    assert loaded is not first and len(parses) == 3
    # The tool's load is a value: the loaded plant is parsed once too, and carries the tool's mass.
    from hybrid_drake.tasks.scenarios import TOOL_MASS, ToolLoad

    tool = MakeArmPlant("three-link", load=ToolLoad("end_effector", 0.01))
    assert MakeArmPlant("three-link", load=ToolLoad("end_effector", 0.01)) is tool and len(parses) == 4
    assert MakeArmPlant("three-link", load=ToolLoad("end_effector", 0.02)) is not tool and len(parses) == 5
    mass = [plant.CalcTotalMass(plant.CreateDefaultContext()) for plant in (first, tool)]
    assert mass[1] - mass[0] == pytest.approx(TOOL_MASS, rel=1e-12)
    _arm_plant.cache_clear()


# The floors, lowest first: a module may import its own floor's modules and
# those below, never above (a module's floor is that of the longest prefix
# named here).  Imports inside functions count (``import_graph``).
LAYERS = (
    ("hybrid_drake.text", "hybrid_drake.progress", "hybrid_drake.runs", "hybrid_drake.drake_messages",
     "hybrid_drake.schemes"),
    ("hybrid_drake.blocks",),
    ("hybrid_drake.models", "hybrid_drake.gains"),
    ("hybrid_drake.engines", "hybrid_drake.diagrams"),
    ("hybrid_drake.tasks",),
    ("hybrid_drake.analysis",),
    ("hybrid_drake.studies",),
    ("hybrid_drake.application", "hybrid_drake.outputs", "hybrid_drake.plotting"),
    ("hybrid_drake.cli",),
)


def floor_of(module: str) -> int:
    """The floor of ``module`` (``LAYERS``); KeyError for a module no floor names."""
    best = None
    for level, prefixes in enumerate(LAYERS):
        for prefix in prefixes:
            if (module == prefix or module.startswith(prefix + ".")) and (best is None or len(prefix) > len(best[1])):
                best = (level, prefix)
    if best is None:
        raise KeyError(f"{module}: no floor in LAYERS")
    return best[0]


def upward_edges(graph: dict[str, set[str]]) -> set[tuple[str, str]]:
    return {(name, target) for name, targets in graph.items() if name != "hybrid_drake"
            for target in targets if floor_of(target) > floor_of(name)}


def test_the_floor_finder_names_an_upward_edge():
    graph = {"hybrid_drake.tasks.definitions": {"hybrid_drake.studies.tuning", "hybrid_drake.blocks.axes"},
             "hybrid_drake.studies.tuning": {"hybrid_drake.tasks.definitions"}}
    assert upward_edges(graph) == {("hybrid_drake.tasks.definitions", "hybrid_drake.studies.tuning")}
    assert floor_of("hybrid_drake.engines.kernel") == floor_of("hybrid_drake.diagrams") == 3


def test_every_module_has_a_floor_and_no_import_points_up():
    """blocks → engines/diagrams → tasks → analysis → studies → the
    application → cli: 0 edges from a lower floor to a higher one."""
    graph = import_graph()
    for module in graph:
        if module != "hybrid_drake":
            floor_of(module)
    assert sorted(upward_edges(graph)) == []
