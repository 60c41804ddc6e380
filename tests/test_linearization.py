"""Drake's linearization of the whole closed loop against the analytic Eq. 57."""

import numpy as np
import pytest

from hybrid_drake.analysis import an_hollerbach as ah
from hybrid_drake.analysis.linearization import ClosedLoopLinearizer
from hybrid_drake.diagrams import CASE2_KP, CASE2_KV, CASE2_SELECTION, BuildClosedLoop, HybridGains

# Figure -> does Eq. 57 use (SJ)⁺(SJ) (True) or J⁻¹SJ (False)?
STABLE_MAPPING = {"craig-raibert": False, "zhang-paul": False, "stable": True, "generalized": True}


def configurations(seed, count=60):
    """Seeded configurations away from the singular θ2 = 0, π: σ_min(J) above
    the default policy's damping threshold, where every mapping is exact."""
    rng = np.random.default_rng(seed)
    theta1 = rng.uniform(-np.pi, np.pi, count)
    theta2 = rng.uniform(np.radians(30), np.radians(150), count) * rng.choice([-1, 1], count)
    return np.column_stack([theta1, theta2])


def matched_roots(eigenvalues, num_structural):
    order = np.argsort(np.abs(eigenvalues), kind="stable")
    return np.sort_complex(eigenvalues[order[num_structural:]])


@pytest.mark.parametrize("scheme", list(STABLE_MAPPING))
def test_linearized_eigenvalues_equal_eq57(linearizers, scheme):
    linearizer = linearizers[scheme]
    checked = 0
    for q in configurations(seed=57):
        analysis = linearizer.eigenanalysis(q)
        A57 = ah.closed_loop_matrix(q[0], q[1], CASE2_SELECTION, CASE2_KP, CASE2_KV, STABLE_MAPPING[scheme])
        expected = np.linalg.eigvals(A57)
        assert analysis.num_structural == 2       # S has rank 1: one unselected direction
        roots = np.sort_complex(analysis.roots)
        reference = matched_roots(expected, 2)
        np.testing.assert_allclose(roots, reference, rtol=1e-8, atol=0)
        # The structural pair, deflated on N(G) x N(G): a defective double zero
        # (±√(round-off) numerically), kept apart from the roots.
        assert np.all(np.abs(analysis.structural) < 1e-6)
        checked += 1
    assert checked >= 50


@pytest.mark.parametrize("scheme", list(STABLE_MAPPING))
def test_state_matrix_equals_eq57_and_drake_linearize(linearizers, scheme):
    linearizer = linearizers[scheme]
    for q in configurations(seed=58, count=4):
        state, inputs, _ = linearizer.free_space_equilibrium(q)
        A = linearizer.state_matrix(state, inputs)
        A57 = ah.closed_loop_matrix(q[0], q[1], CASE2_SELECTION, CASE2_KP, CASE2_KV, STABLE_MAPPING[scheme])
        np.testing.assert_allclose(A, A57, rtol=1e-10, atol=1e-9)
        np.testing.assert_allclose(linearizer.drake_linearize(state, inputs), A, rtol=1e-12, atol=1e-12)


def test_state_matrix_matches_finite_differences(linearizers):
    """A second, derivative-free method: central differences of ẋ(x)."""
    linearizer = linearizers["zhang-paul"]
    q = np.radians([20.0, 75.0])
    state, inputs, _ = linearizer.free_space_equilibrium(q)
    diagram, context = linearizer.diagram, linearizer.context
    for name, value in inputs.items():
        diagram.GetInputPort(name).FixValue(context, value)

    def xdot(x):
        context.SetContinuousState(x)
        return diagram.EvalTimeDerivatives(context).CopyToVector()

    h = 1e-6
    A_fd = np.column_stack([(xdot(state + h * e) - xdot(state - h * e)) / (2 * h) for e in np.eye(state.size)])
    np.testing.assert_allclose(linearizer.state_matrix(state, inputs), A_fd, rtol=1e-6, atol=1e-4)


def test_original_scheme_unstable_and_stable_scheme_stable_in_case2(linearizers):
    """The paper's Figures 6 and 5: J⁻¹SJ has a right-half-plane root at
    θ2 = 70°, (SJ)⁺ has none over −90°…90° (checked against Eq. 57)."""
    unstable = linearizers["zhang-paul"].eigenanalysis(np.radians([0.0, 70.0]))
    assert unstable.max_real_part > 0
    expected = np.max(ah.eigenvalues(0.0, np.radians(70.0), CASE2_SELECTION, CASE2_KP, CASE2_KV).real)
    assert unstable.max_real_part == pytest.approx(expected, rel=1e-8)
    for theta2 in np.linspace(-90, 90, 37):
        assert linearizers["stable"].eigenanalysis(np.radians([0.0, theta2])).max_real_part < 0


def test_force_integrator_adds_only_structural_zeros():
    """With K_i ≠ 0 the force law's integrator states join the loop; at the
    free-space operating point they integrate nothing (f = f_d = 0)."""
    gains = HybridGains(force_kf=0.5, force_ki=2.0)
    linearizer = ClosedLoopLinearizer(BuildClosedLoop("stable", gains=gains))
    q = np.radians([10.0, 60.0])
    analysis = linearizer.eigenanalysis(q)
    # One integrator per force-controlled direction (S⊥ has rank 1), free here.
    assert linearizer.num_states == 5 and analysis.num_structural == 3
    expected = matched_roots(ah.eigenvalues(*q, CASE2_SELECTION, CASE2_KP, CASE2_KV, True), 2)
    np.testing.assert_allclose(np.sort_complex(analysis.roots), expected, rtol=1e-8)


def test_roots_at_the_onset_are_clean(linearizers):
    """At Case 2's onset (θ2 ≈ 79.677°) the crossing root meets the defective
    double zero; deflating N(G) x N(G) keeps the two roots equal to Eq. 57's
    (no split triple zero, no complex artefacts) on both sides."""
    from hybrid_drake.analysis.linearization import instability_onset

    linearizer = linearizers["zhang-paul"]
    onset = instability_onset(linearizer, lambda t: np.radians([0.0, t]), 90.0, 70.0, tolerance=1e-9)
    for theta2 in (onset - 1e-4, onset + 1e-4):
        q = np.radians([0.0, theta2])
        analysis = linearizer.eigenanalysis(q)
        # Independent and accurate here: G = J⁻¹SJ = u vᵀ has rank one (u = J⁻¹e₂,
        # vᵀ = e₂ᵀJ), so det(λ²M + (λKv + Kp) u vᵀ) = 0 leaves the quadratic
        # λ² + (vᵀM⁻¹Kv u) λ + vᵀM⁻¹Kp u = 0 (eigvals of the 4 x 4 Eq. 57 matrix
        # lose digits in the triple cluster at the origin).
        J, M_inverse = ah.jacobian(*q), np.linalg.inv(ah.mass_matrix(q[1]))
        u, v = np.linalg.solve(J, [0.0, 1.0]), J[1]
        reference = np.sort_complex(np.roots([1.0, v @ M_inverse @ np.diag(CASE2_KV) @ u,
                                              v @ M_inverse @ np.diag(CASE2_KP) @ u]).astype(complex))
        roots = np.sort_complex(analysis.roots)
        assert np.all(roots.imag == 0.0)
        np.testing.assert_allclose(roots, reference, rtol=1e-6, atol=1e-9)
    # The crossing root changes sign across the onset, as Eq. 57's does.
    below = linearizer.eigenanalysis(np.radians([0.0, onset - 1e-4])).max_real_part
    above = linearizer.eigenanalysis(np.radians([0.0, onset + 1e-4])).max_real_part
    assert below > 0 > above


# What the analysis did at each configuration (issue 12 §6).

def test_stability_reports_per_equilibrium_where_damping_acted(tmp_path, capsys):
    """The two-link wall slide from (−30°, 25°), Zhang–Paul: at the first
    equilibrium σ_min(J) < ε, so the default damping acts there with λ² =
    λ_max²(1 − (σ_min/ε)²) (σ_min from Eq. 58 at the equilibrium's joint
    angles, numpy's SVD); further along the path it does not."""
    import json

    from hybrid_drake.cli import main

    path = tmp_path / "stability.json"
    assert main(["stability", "--task", "wall-slide", "--scheme", "zhang-paul", "--start=-30,25", "--samples", "3",
                 "--friction", "0", "--json", str(path)]) == 0
    out = capsys.readouterr().out
    data = json.loads(path.read_text())
    sigma = [np.linalg.svd(ah.jacobian(*q), compute_uv=False)[-1] for q in data["configurations"]]
    expected = [0.05 * np.sqrt(max(0.0, 1.0 - (s / 0.1) ** 2)) for s in sigma]
    np.testing.assert_allclose(data["damping_lambda"], expected, rtol=1e-12)
    assert data["damping_active"] == [True, False, False]
    assert (f"damping acted at 1 of 3 configurations (λ up to {expected[0]:.3g} m/rad); the paper's undamped law "
            "differs there") in out
    assert data["deflation_residual"] == [0.0] * 3 and data["deflation"] == ["none"] * 3   # in contact: all driven


def test_directions_the_loop_reaches_are_not_deflated_and_said_so(linearizers):
    """Zhang–Paul's free-space A has the invariant N(G) × N(G) (residual at
    round-off).  Coupling its rate direction into the rest (A + δ w vᵀ, v the
    [0; δv] column, w outside) leaves [δq; 0] invariant: only that one is
    deflated (``partial``, one coupled direction); coupling the position
    direction reaches the rate too (q̇ = v): nothing is deflated.  Either way
    roots and structural roots are every eigenvalue of the perturbed A
    (numpy, on the whole matrix), and the residual is at round-off."""
    from hybrid_drake.analysis.eigenanalysis import analyses_json, deflation_summary

    linearizer = linearizers["zhang-paul"]
    q = np.radians([20.0, 60.0])
    analysis = linearizer.eigenanalysis(q)
    assert analysis.deflation == "deflated" and analysis.invariant_residual < 1e-12
    assert analysis.to_json()["deflation_residual"] == analysis.invariant_residual
    state, inputs, J = linearizer.free_space_equilibrium(q)
    A = linearizer.state_matrix(state, inputs)
    V, W = linearizer.invariant_subspace(J)
    assert V.shape[1] == 2 and np.all(V[linearizer.velocity_indices, 0] == 0.0)
    delta = 1e-3 * np.linalg.norm(A)
    rate_coupled = A + delta * np.outer(W[:, 0], V[:, 1])
    partial = linearizer.analyse(rate_coupled, J, q=q)
    assert partial.deflation == "partial" and partial.coupled_directions == 1 and partial.num_structural == 1
    assert partial.invariant_residual < 1e-12 and abs(partial.structural[0]) < 1e-9     # s = 0: q drifts freely
    position_coupled = A + delta * np.outer(W[:, 0], V[:, 0])
    none = linearizer.analyse(position_coupled, J, q=q)
    assert none.deflation == "none" and none.coupled_directions == 2 and none.num_structural == 0
    for result, matrix in ((partial, rate_coupled), (none, position_coupled)):
        np.testing.assert_allclose(np.sort_complex(result.eigenvalues), np.sort_complex(np.linalg.eigvals(matrix)),
                                   rtol=1e-9, atol=1e-9 * np.linalg.norm(matrix))
    data = analyses_json([analysis, partial, none])
    assert data["deflation"] == ["deflated", "partial", "none"] and data["deflation_coupled"] == [0, 1, 2]
    note = deflation_summary([analysis, partial, none])
    assert data["deflation_note"] == note
    assert note.startswith("at 2 of 3 configurations 3 joint directions that no feedback of the controller reaches "
                           "are still reached by the loop")
    assert deflation_summary([analysis]) is None

@pytest.mark.parametrize("scheme, robot", [("stable", "two-link"), ("zhang-paul", "two-link"),
                                           ("generalized", "three-link")])
def test_batched_analysis_equals_the_general_one(scheme, robot):
    """``analyse_many`` (the batched common case) against ``analyse_one``
    (the general algorithm: largest_invariant_part's iteration, deflate's
    own W) at seeded configurations, the singular θ2 = 0 and damped ones
    among them: the same roots, structural roots, deflation and damping."""
    gains = HybridGains() if robot == "two-link" else HybridGains(kp=[900.0, 400.0, 100.0], kv=[60.0, 30.0, 10.0])
    linearizer = ClosedLoopLinearizer(BuildClosedLoop(scheme, CASE2_SELECTION, gains, robot=robot))
    rng = np.random.default_rng(13)
    n = linearizer.closed_loop.controller.num_joints
    qs = np.vstack([rng.uniform(-2.5, 2.5, (12, n)), np.zeros((1, n)), np.full((1, n), 0.1)])
    qs[-2:, 0] = 0.3
    matrices, jacobians = zip(*(linearizer.free_space_matrix(q) for q in qs))
    batched = linearizer.analyse_many(matrices, jacobians, False, qs)
    controller, S = linearizer.closed_loop.controller, linearizer.world_selection()
    for A, J, q, fast in zip(matrices, jacobians, qs, batched):
        general = linearizer.deflation.analyse_one(A, J, S, False, q, controller.singularity_damping(J, S, q))
        np.testing.assert_allclose(np.sort_complex(fast.roots), np.sort_complex(general.roots), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(np.sort_complex(fast.structural), np.sort_complex(general.structural), atol=1e-12)
        assert (fast.deflation, fast.coupled_directions, fast.damping_lambda) == \
            (general.deflation, general.coupled_directions, general.damping_lambda)
    assert any(a.num_structural for a in batched)
    assert robot != "two-link" or any(a.damping_lambda > 0 for a in batched)     # θ2 = 0, 0.1: damped
