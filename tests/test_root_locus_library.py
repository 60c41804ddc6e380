"""The root-locus drivers as library calls (hybrid_drake.analysis.reproduce):
the same loci as the CLI, checked against the analytic Eq. 57."""

import json

import numpy as np
import pytest

from hybrid_drake.analysis import an_hollerbach as ah
from hybrid_drake.analysis.reproduce import (REPRODUCE_RUNS, ReproducedLocus, reproduce_total, root_locus_sweep,
                                             sweep_configurations, theta2_sweep)
from hybrid_drake.cli import main
from hybrid_drake.diagrams import CASE2_KP, CASE2_KV, CASE2_SELECTION

THETA2 = np.array([85.0, 78.0, 71.0])


@pytest.mark.parametrize("scheme", ["zhang-paul", "stable"])
def test_theta2_sweep_is_eq57(scheme):
    _, locus = theta2_sweep(scheme, 0.0, THETA2, CASE2_SELECTION, CASE2_KP, CASE2_KV)
    assert len(locus.analyses) == len(locus.conditions) == THETA2.size
    for theta2, analysis in zip(THETA2, locus.analyses):
        expected = ah.eigenvalues(0.0, np.radians(theta2), CASE2_SELECTION, CASE2_KP, CASE2_KV, scheme == "stable")
        roots = expected[np.argsort(np.abs(expected))[2:]]       # less Eq. 57's two structural zeros
        np.testing.assert_allclose(np.sort_complex(analysis.roots), np.sort_complex(roots), rtol=1e-8)
    # (SJ)⁺SJ meets both conditions everywhere; J⁻¹SJ is unstable here, so a condition fails.
    satisfied = [c.satisfied for c in locus.conditions]
    assert all(satisfied) if scheme == "stable" else not any(satisfied)


def test_root_locus_sweep_of_any_joint_holds_the_others():
    assert sweep_configurations(1, [10.0, 20.0], [5.0, 0.0, -3.0]) == [[5.0, 10.0, -3.0], [5.0, 20.0, -3.0]]
    _, locus = root_locus_sweep("stable", "two-link", 0, [0.0, 40.0], [0.0, 80.0], CASE2_SELECTION,
                                CASE2_KP, CASE2_KV)
    np.testing.assert_allclose(locus.configurations, np.radians([[0.0, 80.0], [40.0, 80.0]]))
    for (theta1, theta2), analysis in zip(locus.configurations, locus.analyses):
        expected = ah.eigenvalues(theta1, theta2, CASE2_SELECTION, CASE2_KP, CASE2_KV, True)
        roots = expected[np.argsort(np.abs(expected))[2:]]
        np.testing.assert_allclose(np.sort_complex(analysis.roots), np.sort_complex(roots), rtol=1e-8)


def test_the_cli_writes_the_library_locus(tmp_path):
    path = tmp_path / "locus.json"
    assert main(["root-locus", "--scheme", "zhang-paul", "--theta2=85:71:3", "--json", str(path)]) == 0
    _, locus = theta2_sweep("zhang-paul", 0.0, np.linspace(85, 71, 3), CASE2_SELECTION, CASE2_KP, CASE2_KV)
    expected = locus.to_json(0.0, np.linspace(85, 71, 3), robot="two-link", joint="joint2",
                             joint_values_deg=np.linspace(85, 71, 3),
                             configuration_deg=sweep_configurations(1, np.linspace(85, 71, 3), [0.0, 0.0]))
    data = json.loads(path.read_text())
    assert data == json.loads(json.dumps(expected))


def test_reproduced_locus_summary():
    _, locus = theta2_sweep("zhang-paul", 0.0, THETA2, CASE2_SELECTION, CASE2_KP, CASE2_KV)
    result = ReproducedLocus("zhang-paul", "J⁻¹SJ", "figure6", THETA2, locus, None, None)
    worst = int(np.argmax(locus.max_real_parts))
    assert result.summary() == {"scheme": "zhang-paul", "mapping": "J⁻¹SJ", "theta2_range": "85°→71°",
                                "max_real_part": float(locus.max_real_parts[worst]),
                                "at_theta2_deg": THETA2[worst], "unstable_from_theta2_deg": None,
                                "conditions_met_fraction": 0.0}
    assert result.unstable_somewhere
    assert reproduce_total() == sum(span[2] for *_, span in REPRODUCE_RUNS) == 2 * 201 + 2 * 1801


@pytest.mark.parametrize("scheme", ["zhang-paul", "stable"])
def test_conditions_along_the_locus_are_those_at_each_point(scheme):
    """root_locus reuses the G its eigenanalysis took; the Conditions equal
    those from a fresh G at each point's J (Eq. 57's J for the two-link arm)."""
    from hybrid_drake.blocks.mappings import closed_loop_joint_mapping
    from hybrid_drake.blocks.stability_monitor import kinematic_stability_conditions

    linearizer, locus = theta2_sweep(scheme, 0.0, THETA2, CASE2_SELECTION, CASE2_KP, CASE2_KV)
    controller = linearizer.closed_loop.controller
    for theta2, analysis, conditions in zip(THETA2, locus.analyses, locus.conditions):
        J = ah.jacobian(0.0, np.radians(theta2))
        np.testing.assert_allclose(analysis.jacobian, J, atol=1e-12)
        G = closed_loop_joint_mapping(controller.position_mapping, J, CASE2_SELECTION, controller.policy)
        expected = kinematic_stability_conditions(G, J, CASE2_SELECTION, policy=controller.policy)
        np.testing.assert_allclose([conditions.condition_I_range, conditions.condition_I_null,
                                    conditions.condition_II_gain],
                                   [expected.condition_I_range, expected.condition_I_null,
                                    expected.condition_II_gain], rtol=1e-9, atol=1e-12)


def test_locus_json_columns_equal_each_analysis_json():
    """``analyses_json`` builds its lists column by column: each entry equals
    that analysis' own ``to_json`` (continuous and discrete), and the file
    the CLI writes parses back to the same data."""
    import json

    from hybrid_drake.analysis.eigenanalysis import analyses_json
    from hybrid_drake.analysis.reproduce import theta2_sweep
    from hybrid_drake.application.formatting import json_text
    from hybrid_drake.diagrams import CASE2_KP, CASE2_KV, CASE2_SELECTION

    for time_step in (0.0, 1e-3):
        _, locus = theta2_sweep("stable", 0.0, [-30.0, 0.0, 5.0, 60.0], CASE2_SELECTION, CASE2_KP, CASE2_KV,
                                time_step=time_step)
        data = analyses_json(locus.analyses, locus.damping_units)
        for i, analysis in enumerate(locus.analyses):
            assert {key: data[key][i] for key in analysis.to_json()} == analysis.to_json()
        assert json.loads(json_text(data)) == json.loads(json.dumps(data))


@pytest.mark.parametrize("method", ["fork", "spawn"])
def test_a_long_sweep_on_two_processes_is_the_same_locus(method, monkeypatch):
    """The linearizations of a long sweep on worker processes, started by
    fork or spawn (the loop reaches them as a value, ``FreeSpaceLoop``): the
    same roots (Eq. 57's, checked above for one process), in the same
    order, and the same Conditions, as in one process."""
    import hybrid_drake.analysis.linearization as linearization
    import hybrid_drake.runs as runs

    monkeypatch.setenv(runs.START_METHOD_VARIABLE, method)
    monkeypatch.setattr(linearization, "PARALLEL_LOCUS_MIN", 5)
    pooled, run_all = [], runs.run_all

    def on_the_pool(work, items, keep, **kwargs):     # the pool itself, as it is
        pooled.append(kwargs["workers"])
        return run_all(work, items, keep, **kwargs)

    monkeypatch.setattr(runs, "run_all", on_the_pool)
    theta2 = np.linspace(60.0, 89.0, 12)
    _, one = theta2_sweep("zhang-paul", 0.0, theta2, CASE2_SELECTION, CASE2_KP, CASE2_KV)
    _, two = theta2_sweep("zhang-paul", 0.0, theta2, CASE2_SELECTION, CASE2_KP, CASE2_KV, workers=2)
    assert len(two.analyses) == theta2.size
    for a, b in zip(one.analyses, two.analyses):
        np.testing.assert_array_equal(a.roots, b.roots)
    assert [c.satisfied for c in one.conditions] == [c.satisfied for c in two.conditions]
    assert pooled == [2]                                         # the linearizations went to the pool
    assert linearization._WORKER_LINEARIZER == (None, None)     # built in the workers, not here
