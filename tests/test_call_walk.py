"""``simulate`` and ``tune`` go down the layers: followed call by call (a
profile hook on every Python call while the command runs), no function of a
lower floor (``test_imports.LAYERS``) calls a function of a higher one by
name.  What a lower floor calls on an object a higher one handed it (the
environment's ``add_geometry``, the controller handle's properties read by
the stability monitor) is an interface, not a dependency: the caller's
module does not import the callee's (``test_imports.import_graph``).

A callback is not a call back up: a function defined inside another one (a
closure, a lambda: ``<locals>`` in its qualified name), handed down by the
layer that made it, is called by the layer below by design (progress, a
pool's ``keep``); so are the abstract hooks Drake calls (a LeafSystem's
calculation is called from C++, its caller frame the one that advanced the
simulator: the hook sees it as called from inside a C function)."""

import sys

from hybrid_drake.cli import main
from test_imports import floor_of, import_graph


def _walk(run) -> tuple[object, set]:
    """(what ``run()`` returned, {(caller module, callee module, callee
    qualname)} of the calls from a lower floor to a higher one meanwhile)."""
    upward = set()
    floors: dict = {}

    def floor(module):
        if module not in floors:
            try:
                floors[module] = floor_of(module)
            except KeyError:
                floors[module] = None
        return floors[module]

    in_c: dict = {}                 # frame -> its calls into C (Drake's C++) under way

    def hook(frame, event, arg):
        if event == "c_call":
            in_c[frame] = in_c.get(frame, 0) + 1
        elif event in ("c_return", "c_exception"):
            in_c[frame] = in_c.get(frame, 1) - 1
        if event != "call":
            return
        callee = frame.f_globals.get("__name__", "")
        caller_frame = frame.f_back
        if caller_frame is None or not callee.startswith("hybrid_drake") or "<" in frame.f_code.co_qualname:
            return
        if in_c.get(caller_frame, 0) > 0:      # called by Drake (a system's calculation), not by that frame
            return
        caller = caller_frame.f_globals.get("__name__", "")
        if not caller.startswith("hybrid_drake") or caller == callee:
            return
        low, high = floor(caller), floor(callee)
        if low is not None and high is not None and high > low:
            upward.add((caller, callee, frame.f_code.co_qualname))

    sys.setprofile(hook)
    try:
        result = run()
    finally:
        sys.setprofile(None)
    return result, upward


def test_the_walk_finds_a_call_up():
    """The hook itself: a function of blocks/ that calls into studies/ is named."""
    namespace = {"__name__": "hybrid_drake.blocks.axes"}
    exec("from hybrid_drake.studies import tuning\n"
         "def reach_up():\n    return tuning.bandwidths(10.0, 20.0)\n", namespace)
    _, upward = _walk(namespace["reach_up"])
    assert upward == {("hybrid_drake.blocks.axes", "hybrid_drake.studies.tuning", "bandwidths")}
    assert _named(upward) == []         # blocks.axes does not import tuning: as if handed an object
    named = {"hybrid_drake.blocks.axes": {"hybrid_drake.studies.tuning"}}
    assert _named(upward, named) == sorted(upward)      # had it imported tuning, a call back up by name


def _named(upward, graph=None) -> list:
    """The upward calls whose caller's module imports the callee's: a call
    back up by name (the others go through an object handed down)."""
    graph = import_graph(with_packages=True) if graph is None else graph
    return sorted(call for call in upward if call[1] in graph.get(call[0], ()))


def test_simulate_goes_down_the_layers(tmp_path, capsys):
    code, upward = _walk(lambda: main(["simulate", "--robot", "two-link", "--task", "wall-slide", "--duration",
                                       "0.05", "--json", str(tmp_path / "run.json")]))
    assert code == 0, capsys.readouterr().err
    assert _named(upward) == []


def test_tune_goes_down_the_layers(tmp_path, capsys, monkeypatch):
    from hybrid_drake.studies import tuning

    monkeypatch.setattr(tuning, "QUICK_BANDWIDTH_RATIOS", (1.0,))
    monkeypatch.setattr(tuning, "BANDWIDTH_RATIOS", (1.0,))
    grid = ((10.0, 100.0),)
    monkeypatch.setattr(tuning, "SCREEN_FORCE_GRID", grid)
    monkeypatch.setattr(tuning, "FORCE_GRID", grid)
    code, upward = _walk(lambda: main(["tune", "--robot", "two-link", "--task", "wall-slide", "--scheme", "stable",
                                       "--workers", "1", "--out", str(tmp_path / "gains.json")]))
    assert code in (0, 3), capsys.readouterr().err
    assert _named(upward) == []
