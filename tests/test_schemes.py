"""A scheme is a row of ``hybrid_drake.schemes.SCHEMES``: a new scheme that
reuses existing blocks is one row — the diagram, the fused engine, the
analysis and the plots take it from the row, no name of a scheme is
dispatched on elsewhere."""

import ast
import dataclasses
import pathlib

import numpy as np
import pytest

import hybrid_drake
from hybrid_drake.schemes import SCHEMES

PACKAGE = pathlib.Path(hybrid_drake.__file__).parent


@pytest.fixture
def new_row(monkeypatch):
    """Figure 4's row under another name, drawn in black: one row added."""
    row = dataclasses.replace(SCHEMES["stable"], name="figure-4-again", figure="a test", style=("k", ":", 1.0, 1))
    monkeypatch.setitem(SCHEMES, row.name, row)
    return row.name


@pytest.mark.parametrize("engine", ["blocks", "fused"])
def test_a_new_row_runs_and_is_analysed_as_the_row_it_copies(new_row, engine):
    from hybrid_drake.analysis.stability import contact_stability_regimes
    from hybrid_drake.tasks.contact_tasks import build_task_simulation, make_task, run_task, task_gains

    task = make_task("wall-slide", duration=0.6)
    gains = task_gains("two-link")
    runs = [run_task(build_task_simulation(task, scheme, gains, engine=engine)) for scheme in (new_row, "stable")]
    np.testing.assert_array_equal(runs[0].normal_force, runs[1].normal_force)
    assert runs[0].scheme == new_row and runs[0].problems == runs[1].problems
    if engine == "fused":
        z = [max(float(np.max(r.max_abs_z)) for r in contact_stability_regimes(task, scheme, 3, gains).results)
             for scheme in (new_row, "stable")]
        assert z[0] == z[1] < 1.0


def test_a_new_row_is_drawn_as_its_row_says(new_row):
    from hybrid_drake.plotting import scheme_style

    assert scheme_style(new_row) == {"color": "k", "ls": ":", "lw": 1.0, "zorder": 1}
    assert scheme_style("stable")["color"] == "tab:blue"


def test_no_scheme_name_is_compared_outside_the_table():
    """No ``scheme == "…"`` (or ``!=``, ``in (...)``) on a scheme's name in
    the package outside schemes.py: what differs is a field of the row (a
    stability verdict, "stable", is not a scheme)."""
    names = set(SCHEMES)
    found = []
    for path in PACKAGE.rglob("*.py"):
        if path.name == "schemes.py":
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Compare):
                constants = [c for c in [node.left, *node.comparators] if isinstance(c, ast.Constant)]
                for c in node.comparators:
                    if isinstance(c, (ast.Tuple, ast.List, ast.Set)):
                        constants += [e for e in c.elts if isinstance(e, ast.Constant)]
                if any(c.value in names for c in constants) and "verdict" not in ast.unparse(node):
                    found.append(f"{path.relative_to(PACKAGE)}:{node.lineno}")
    assert found == []
