"""The blocks' mathematics checked against independent computations.

Every expected value here is derived by hand, from numpy's SVD/pinv, or by
central finite differences, never from the library itself.  Written to kill
the mutants mutmut leaves alive in the block modules (see the mutation-testing
report); every random draw is seeded.
"""

import math

import numpy as np
import pytest
from pydrake.autodiffutils import ExtractGradient, ExtractValue, InitializeAutoDiff
from pydrake.math import RotationMatrix
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import PassThrough

from hybrid_drake.blocks.control_laws import (CONTACT, LOST, force_command, force_law_matrices, force_law_step,
                                       gain_vector, in_contact, integral_bound, position_law_matrix,
                                       PositionControlLaw)
from hybrid_drake.blocks.junctions import error_matrix, force_signal_matrix
from hybrid_drake.blocks.linear_blocks import LinearBlock, block_matrix
from hybrid_drake.blocks.mappings import (closed_loop_joint_mapping, null_space_projector, selected_pseudoinverse,
                                   zhang_paul)
from hybrid_drake.blocks.null_space import NullSpaceProjection
from hybrid_drake.blocks.pseudoinverse import (SingularityPolicy, as_policy, inverse, largest_singular_value,
                                        numerical_rank, pseudoinverse, singular_gains)
from hybrid_drake.blocks.selection import (SelectionProjection, orthonormal_range, selection_matrix,
                                    validate_projection)
from hybrid_drake.blocks.sensing import AddForceSensor, SensorFilter, SensorOptions, sensor_sample


# ---------------------------------------------------------------- references

def reference_damping2(sigma_min, damping, threshold):
    """λ² of the module doc, written out."""
    if damping == 0.0:
        return 0.0
    if threshold == 0.0:
        return damping ** 2
    return damping ** 2 * (1.0 - (sigma_min / threshold) ** 2) if sigma_min < threshold else 0.0


def reference_pinv(A, rcond, damping, threshold, scale):
    """A⁺ = V diag(g(σ)) Uᵀ, g(σ) = σ/(σ² + λ²) above rcond·scale, from numpy's SVD."""
    U, s, Vt = np.linalg.svd(np.asarray(A, dtype=float), full_matrices=False)
    lam2 = reference_damping2(s[-1] if s.size else 0.0, damping, threshold)
    g = np.array([si / (si * si + lam2) if si > rcond * scale else 0.0 for si in s])
    return Vt.T @ np.diag(g) @ U.T


def matrix_with_singular_values(rng, m, n, sigmas):
    U, _ = np.linalg.qr(rng.standard_normal((m, m)))
    V, _ = np.linalg.qr(rng.standard_normal((n, n)))
    S = np.zeros((m, n))
    S[:len(sigmas), :len(sigmas)] = np.diag(sigmas)
    return U @ S @ V.T


def evaluate(system, inputs: dict, output: str):
    context = system.CreateDefaultContext()
    for name, value in inputs.items():
        system.GetInputPort(name).FixValue(context, np.asarray(value, dtype=float))
    return system.GetOutputPort(output).Eval(context)


# ------------------------------------------------------------ pseudoinverse

def test_largest_singular_value_matches_numpy_svd_for_every_shape():
    rng = np.random.default_rng(101)
    for shape in [(1, 3), (1, 1), (2, 2), (2, 3), (3, 2), (3, 3), (2, 5)]:
        for _ in range(5):
            A = rng.standard_normal(shape)
            expected = np.linalg.svd(A, compute_uv=False)[0]
            assert largest_singular_value(A) == pytest.approx(expected, rel=1e-12), shape
    A = rng.standard_normal((2, 3))
    assert largest_singular_value(InitializeAutoDiff(A, np.eye(6))) == pytest.approx(
        np.linalg.svd(A, compute_uv=False)[0], rel=1e-12)


def test_policy_rejects_rcond_of_one_or_more():
    for rcond in (1.0, 1.5):
        with pytest.raises(ValueError):
            SingularityPolicy(rcond=rcond)
    assert SingularityPolicy(rcond=0.999).rcond == 0.999


def test_policy_replace_changes_only_the_given_fields():
    policy = SingularityPolicy(rcond=1e-3, damping=0.2, damping_threshold=0.3)
    assert policy.replace(damping=0.7, rcond=None) == SingularityPolicy(rcond=1e-3, damping=0.7,
                                                                        damping_threshold=0.3)


def test_damping_squared_is_the_module_doc_formula():
    assert SingularityPolicy(damping=1.0, damping_threshold=0.0).damping_squared(0.3) == (1.0, 0.0)
    # λ² = λ_max²(1 − (σ/ε)²), dλ²/dσ = −2 λ_max² σ / ε²
    assert SingularityPolicy(damping=0.5, damping_threshold=1.0).damping_squared(0.5) == pytest.approx(
        (0.25 * 0.75, -2 * 0.25 * 0.5))
    # at σ_min = ε the damping has switched off, derivative included
    assert SingularityPolicy(damping=0.5, damping_threshold=0.2).damping_squared(0.2) == (0.0, 0.0)


def test_as_policy_of_a_number_is_that_rcond_undamped():
    assert as_policy(0.01) == SingularityPolicy(rcond=0.01, damping=0.0, damping_threshold=0.0)


def test_inverse_float_and_autodiff():
    rng = np.random.default_rng(7)
    A = rng.standard_normal((3, 3)) + 3 * np.eye(3)
    np.testing.assert_allclose(inverse(A) @ A, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(inverse(A), np.linalg.inv(A), rtol=1e-12)
    # d(A⁻¹) = −A⁻¹ dA A⁻¹ along the direction dA
    dA = rng.standard_normal((3, 3))
    Ai = np.linalg.inv(A)
    B = inverse(InitializeAutoDiff(A, dA.reshape(-1, 1, order="F")))
    np.testing.assert_allclose(ExtractValue(B), Ai, rtol=1e-12)
    np.testing.assert_allclose(ExtractGradient(B).reshape(3, 3, order="F"), -Ai @ dA @ Ai, atol=1e-12)


def test_singular_gains_threshold_is_strict_and_empty_is_fully_damped():
    policy = SingularityPolicy(rcond=0.2, damping=0.0, damping_threshold=0.0)
    g, retained, lam2, dlam2 = singular_gains(np.array([5.0, 2.0, 1.0]), policy, 5.0)   # threshold 1.0
    np.testing.assert_array_equal(retained, [True, True, False])
    np.testing.assert_allclose(g, [0.2, 0.5, 0.0])
    g, retained, lam2, dlam2 = singular_gains(np.zeros(0), SingularityPolicy(), 1.0)
    assert g.size == 0 and retained.size == 0
    assert lam2 == pytest.approx(0.05 ** 2) and dlam2 == 0.0       # σ_min = 0: full damping


def test_one_row_threshold_is_strict_and_relative_to_scale():
    A = np.array([[3.0, 4.0]])                                      # σ = 5
    undamped = SingularityPolicy(rcond=0.1, damping=0.0, damping_threshold=0.0)
    np.testing.assert_array_equal(pseudoinverse(A, undamped, 50.0), np.zeros((2, 1)))   # σ = rcond·scale
    np.testing.assert_array_equal(pseudoinverse(A, undamped, 100.0), np.zeros((2, 1)))  # σ < rcond·scale
    np.testing.assert_allclose(pseudoinverse(A, undamped, 40.0), A.T / 25.0, rtol=1e-14)


def test_two_by_two_closed_form_retention_and_damping():
    undamped = lambda rcond: SingularityPolicy(rcond=rcond, damping=0.0, damping_threshold=0.0)  # noqa: E731
    # σ_min = 1e-3 below rcond·scale = 1e-2: truncated, not inverted
    np.testing.assert_allclose(pseudoinverse(np.diag([10.0, 1e-3]), undamped(1e-3), 10.0),
                               np.diag([0.1, 0.0]), atol=1e-15)
    # σ_min exactly at the threshold (1.0 = 0.25 · 4) is dropped
    np.testing.assert_allclose(pseudoinverse(np.diag([4.0, 1.0]), undamped(0.25), 4.0),
                               np.diag([0.25, 0.0]), atol=1e-15)
    # the threshold is rcond times the scale, not over it
    np.testing.assert_allclose(pseudoinverse(np.diag([10.0, 0.5]), undamped(0.1), 10.0),
                               np.diag([0.1, 0.0]), atol=1e-15)
    # constant damping λ = 1 is applied to a square 2×2 too
    rng = np.random.default_rng(11)
    A = rng.standard_normal((2, 2))
    damped = SingularityPolicy(rcond=1e-6, damping=1.0, damping_threshold=0.0)
    scale = np.linalg.svd(A, compute_uv=False)[0]
    np.testing.assert_allclose(pseudoinverse(A, damped, scale), reference_pinv(A, 1e-6, 1.0, 0.0, scale),
                               atol=1e-13)


def test_two_by_two_undamped_is_exactly_the_adjugate():
    """The documented closed form for a 2×2 without damping: adj(A)/det(A),
    bit for bit (this matrix's SVD route differs in the last bits)."""
    A = np.array([[-0.41435083285637564, -0.2631894934039003], [0.3012744652063969, 0.08216203606436778]])
    det = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
    adjugate = np.array([[A[1, 1], -A[0, 1]], [-A[1, 0], A[0, 0]]]) / det
    np.testing.assert_array_equal(pseudoinverse(A), adjugate)


def test_numeric_policy_is_an_rcond():
    A = np.diag([1.0, 0.05, 2.0])
    np.testing.assert_allclose(pseudoinverse(A, 0.1), np.diag([1.0, 0.0, 0.5]), atol=1e-15)


def test_single_precision_input_is_inverted_in_double():
    rng = np.random.default_rng(5)
    A = rng.standard_normal((3, 3)).astype(np.float32)
    np.testing.assert_allclose(pseudoinverse(A), np.linalg.pinv(A.astype(np.float64)), rtol=1e-11, atol=1e-12)


def test_numerical_rank_against_the_count_of_singular_values():
    assert numerical_rank(np.array([[2.0]])) == 1
    assert numerical_rank(np.zeros((0, 3))) == 0
    A = np.diag([1.0, 0.5])
    assert numerical_rank(A, rcond=0.1, scale=10.0) == 0         # threshold 1: neither strictly above
    assert numerical_rank(A, rcond=0.1, scale=2.0) == 2          # threshold 0.2
    assert numerical_rank(np.diag([4.0, 1.0]), rcond=0.25) == 1   # 1.0 = 0.25 · 4 is not above


@pytest.mark.parametrize("shape, sigmas, policy, scale", [
    ((3, 3), [2.0], SingularityPolicy(), 10.0),                            # two dropped values
    ((2, 3), [1.0, 0.05], SingularityPolicy(rcond=0.1, damping=0.05, damping_threshold=0.5), 1.0),
    ((3, 2), [1.0, 0.05], SingularityPolicy(), 1.0),                      # tall, damping active
    ((3, 4), [1.5, 0.8, 0.3], SingularityPolicy(rcond=0.25, damping=0.1, damping_threshold=0.6), 1.5),
])
def test_autodiff_derivative_matches_finite_differences(shape, sigmas, policy, scale):
    rng = np.random.default_rng(2024 + shape[0] * 10 + shape[1])
    m, n = shape
    A = matrix_with_singular_values(rng, m, n, sigmas)
    args = (policy.rcond, policy.damping, policy.damping_threshold, scale)
    B = pseudoinverse(InitializeAutoDiff(A, np.eye(m * n)), policy, scale)
    np.testing.assert_allclose(ExtractValue(B), reference_pinv(A, *args), atol=1e-12)
    gradient = ExtractGradient(B)                                   # column-major vec(B) by vec(A)
    h = 1e-7
    for k in range(m * n):
        dA = np.zeros(m * n)
        dA[k] = h
        dA = dA.reshape(m, n, order="F")
        fd = (reference_pinv(A + dA, *args) - reference_pinv(A - dA, *args)) / (2 * h)
        np.testing.assert_allclose(gradient[:, k], fd.reshape(-1, order="F"), atol=2e-6)


def test_autodiff_without_derivatives_keeps_none():
    A = np.arange(6.0).reshape(2, 3)
    B = pseudoinverse(InitializeAutoDiff(A, np.zeros((6, 0))))
    assert ExtractGradient(B).shape == (6, 0)
    np.testing.assert_allclose(ExtractValue(B), np.linalg.pinv(A), atol=1e-12)


# ----------------------------------------------------------------- mappings

def test_zhang_paul_and_closed_loop_mapping_use_the_damped_policy():
    rng = np.random.default_rng(31)
    J = matrix_with_singular_values(rng, 2, 2, [1.0, 0.02])        # σ_min < ε: damping active
    S = np.diag([1.0, 0.0])
    expected_inverse = reference_pinv(J, 1e-6, 0.05, 0.1, 1.0)
    np.testing.assert_allclose(zhang_paul(J, S, SingularityPolicy()), expected_inverse @ S @ J, atol=1e-12)
    np.testing.assert_allclose(closed_loop_joint_mapping("zhang_paul", J, S), expected_inverse @ S @ J,
                               atol=1e-12)


def test_null_space_projector_follows_the_policy_threshold():
    rng = np.random.default_rng(37)
    J = matrix_with_singular_values(rng, 2, 2, [1.0, 0.05])
    _, _, Vt = np.linalg.svd(J)
    v2 = Vt[1]
    policy = SingularityPolicy(rcond=0.1, damping=0.05, damping_threshold=0.1)
    np.testing.assert_allclose(null_space_projector(J, None, policy), np.outer(v2, v2), atol=1e-12)
    block = NullSpaceProjection(2, 2, policy=policy)
    z = np.array([0.3, -1.2])
    np.testing.assert_allclose(evaluate(block, {"jacobian": J.reshape(-1), "signal": z}, "joint_signal"),
                               np.outer(v2, v2) @ z, atol=1e-12)


def test_selected_pseudoinverse_accepts_an_integer_selection():
    J = np.array([[1.0, 0.4], [-0.3, 0.9]])
    P = np.array([[1, 0], [0, 0]])                                  # ints
    np.testing.assert_allclose(selected_pseudoinverse(J, P), np.linalg.pinv(np.diag([1.0, 0.0]) @ J),
                               atol=1e-12)


# ---------------------------------------------------------------- selection

def test_selection_matrix_sizes_and_rotation_tolerance():
    np.testing.assert_array_equal(selection_matrix([1]), [[1.0]])
    with pytest.raises(ValueError):
        selection_matrix([])
    R = RotationMatrix.MakeZRotation(0.4).matrix()[:2, :2]
    np.testing.assert_allclose(selection_matrix([1, 0], R), np.outer(R[:, 0], R[:, 0]), atol=1e-15)
    with pytest.raises(ValueError):
        selection_matrix([1, 0], [[1.0, 5e-9], [0.0, 1.0]])        # off-diagonal RᵀR − I = 5e-9 > 1e-9


def test_validate_projection_refusals():
    with pytest.raises(ValueError):
        validate_projection([[1.0, None], [None, 0.0]])
    with pytest.raises(ValueError, match="square"):
        validate_projection([1.0, 0.0])
    with pytest.raises(ValueError, match="square"):
        validate_projection([[0.0, 0.0]])
    with pytest.raises(ValueError, match="symmetric"):
        validate_projection([[1.0, 5e-9], [0.0, 0.0]])       # |S − Sᵀ| = 5e-9 > 1e-9
    with pytest.raises(ValueError, match="idempotent"):
        validate_projection([[1.0, 5e-5], [5e-5, 0.0]])           # (S·S − S)₂₂ = 2.5e-9 > 1e-9


def test_orthonormal_range_basis_and_sign_convention():
    assert orthonormal_range(np.zeros((3, 3))).shape == (3, 0)
    rng = np.random.default_rng(43)
    for _ in range(20):
        Q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
        r = int(rng.integers(1, 3))
        S = Q[:, :r] @ Q[:, :r].T
        E = orthonormal_range(S)
        assert E.shape == (3, r)
        np.testing.assert_allclose(E @ E.T, S, atol=1e-12)
        np.testing.assert_allclose(E.T @ E, np.eye(r), atol=1e-12)
        for column in E.T:
            assert column[np.argmax(np.abs(column))] > 0


def test_selection_projection_block_defaults():
    P = np.diag([0.0, 1.0])
    block = SelectionProjection(P)
    assert block.get_input_port(0).size() == 2
    np.testing.assert_array_equal(block.projection, P)
    u = np.array([3.0, -2.0])
    np.testing.assert_allclose(evaluate(block, {"cartesian_signal": u}, "selected_cartesian_signal"), P @ u)


# -------------------------------------------------------------- linear blocks

def test_linear_block_matrix_and_size_check():
    D = [[1, 2, 0], [0, -1, 3]]                                       # ints
    block = LinearBlock("b", [("u", 1), ("v", 2)], "y", D)
    assert block.matrix.dtype == np.float64
    np.testing.assert_array_equal(block.matrix, np.array(D, dtype=float))
    np.testing.assert_array_equal(block_matrix(block), np.array(D, dtype=float))
    np.testing.assert_array_equal(block_matrix(block.ToAutoDiffXd()), np.array(D, dtype=float))
    np.testing.assert_allclose(evaluate(block, {"u": [2.0], "v": [1.0, -1.0]}, "y"), [4.0, -4.0])
    with pytest.raises(ValueError):
        LinearBlock("b", [("u", 2)], "y", D)


def test_block_matrix_refuses_a_diagram_without_gain():
    builder = DiagramBuilder()
    passthrough = builder.AddSystem(PassThrough(2))
    builder.ExportInput(passthrough.get_input_port())
    builder.ExportOutput(passthrough.get_output_port())
    with pytest.raises(ValueError):
        block_matrix(builder.Build())


def test_junction_matrices():
    desired, measured = np.array([1.0, 2.0, 3.0]), np.array([0.5, -1.0, 4.0])
    np.testing.assert_array_equal(error_matrix(3) @ np.concatenate([desired, measured]), desired - measured)
    fd, f, x, xd = np.array([1.0, 2.0]), np.array([0.5, 3.0]), np.array([9.0, 9.0]), np.array([0.1, -0.2])
    np.testing.assert_array_equal(force_signal_matrix(2) @ np.concatenate([fd, f, x, xd]),
                                  np.concatenate([fd, fd - f, -xd]))


# ------------------------------------------------------------- control laws

def test_gain_vector_conversion():
    with pytest.raises(ValueError):
        gain_vector("kp", [1.0, None], 2)
    gain = gain_vector("kp", [1, 2], 2)
    assert gain.dtype == np.float64
    np.testing.assert_array_equal(gain, [1.0, 2.0])


def test_position_law_matrix_default_is_pd_only():
    kp, kv = np.array([3.0, 4.0]), np.array([0.5, 0.7])
    np.testing.assert_array_equal(position_law_matrix(kp, kv),
                                  [[3.0, 0.0, 0.5, 0.0], [0.0, 4.0, 0.0, 0.7]])
    assert PositionControlLaw(kp, kv, null_space_input=True).null_space_input is True


def _force_setup():
    E = np.array([[0.0], [1.0]])                                    # S⊥ = diag(0, 1)
    return force_law_matrices(E, np.array([2.0]), np.array([5.0]), np.array([0.3]))


def test_force_command_default_is_in_contact():
    M = _force_setup()
    fd, fe, xe = np.array([7.0, 1.0]), np.array([4.0, 0.5]), np.array([1.0, -2.0])
    u, xi = np.concatenate([fd, fe, xe]), np.array([0.2])
    # w = E(Eᵀf_d + K_f Eᵀf_e + K_i ξ + K_d Eᵀẋ_e), E = e_2
    np.testing.assert_allclose(force_command(M, u, xi), [0.0, 1.0 + 2.0 * 0.5 + 5.0 * 0.2 + 0.3 * -2.0])


def test_in_contact_boundary_and_small_forces():
    M = _force_setup()
    # f = f_d − f_e: desired 0.6, measured 0.5 (second axis)
    u = np.concatenate([[0.0, 0.6], [0.0, 0.1], [0.0, 0.0]])
    assert in_contact(M, u, 0.5)
    # measured 0.5 = 0.5 · desired 1.0 exactly: still contact
    u = np.concatenate([[0.0, 1.0], [0.0, 0.5], [0.0, 0.0]])
    assert in_contact(M, u, 0.5)


def test_force_law_step_loses_contact_at_the_loss_time():
    M = _force_setup()
    bound = np.array([np.inf])
    free = np.concatenate([[0.0, 1.0], [0.0, 1.0], [0.0, 0.0]])     # measured force 0
    xi, mode, without = force_law_step(M, bound, 0.25, 0.5, 0.5, free, np.array([0.3]), CONTACT, 0.0)
    assert (mode, without) == (CONTACT, 0.25) and xi[0] == 0.3
    xi, mode, without = force_law_step(M, bound, 0.25, 0.5, 0.5, free, xi, mode, without)
    assert (mode, without) == (LOST, 0.5) and xi[0] == 0.0           # exactly loss_time without contact
    loss_time = 0.5 + 1e-12                                           # 1e-12 tolerance
    assert loss_time - 1e-12 == 0.5
    _, mode, _ = force_law_step(M, bound, 0.25, 0.5, loss_time, free, np.array([0.3]), CONTACT, 0.25)
    assert mode == LOST


def test_integral_bound_per_direction():
    np.testing.assert_array_equal(integral_bound(10.0, np.array([0.0, 0.5, 2.0])), [np.inf, 20.0, 5.0])


# ------------------------------------------------------------------- sensing

def test_sensor_options_validation():
    with pytest.raises(ValueError):
        SensorOptions(noise_std=-1.0).validate(True)
    with pytest.raises(ValueError):
        SensorOptions(bias=[0.0, None]).validate(True)
    SensorOptions(dropouts=[(0.0, 0.1), (0.2, 0.2)]).validate(True)    # starts at 0, empty interval


def test_force_sensor_needs_a_sampled_sensor_for_faults():
    with pytest.raises(ValueError):
        AddForceSensor(None, None, None, None, (0, 1), SensorOptions(bias=1.0), 0.0)


def test_sensor_filter_default_is_continuous():
    tau = 0.01
    system = SensorFilter(2, tau)
    assert system.time_period() == 0.0
    np.testing.assert_allclose(system.A(), -np.eye(2) / tau)
    np.testing.assert_allclose(system.B(), np.eye(2) / tau)
    np.testing.assert_allclose(system.D(), np.zeros((2, 2)))
    discrete = SensorFilter(2, tau, 0.002)
    np.testing.assert_allclose(discrete.A(), math.exp(-0.2) * np.eye(2))


def test_sensor_sample_adds_bias_and_scaled_noise():
    force, bias = np.array([1.0, -2.0]), np.array([0.25, 0.5])
    np.testing.assert_array_equal(sensor_sample(force, bias, 0.0, None, None, False), [1.25, -1.5])
    noise = np.array([2.0, -4.0])
    np.testing.assert_allclose(sensor_sample(force, bias, 0.5, noise, None, False), [2.25, -3.5])
    held = np.array([9.0, 9.0])
    np.testing.assert_array_equal(sensor_sample(force, bias, 0.5, noise, held, True), held)


# ------------------------------------------- one-row pseudoinverse in AutoDiff

@pytest.mark.parametrize("row, policy", [
    ([0.03, -0.04, 0.0], SingularityPolicy()),                                 # σ = 0.05 < ε: damping grows
    ([0.3, -0.4, 0.2], SingularityPolicy()),                                   # σ > ε: exact pseudoinverse
    ([0.3, -0.4, 0.2], SingularityPolicy(damping=0.2, damping_threshold=0.0)),  # constant damping
    ([0.12, 0.05], SingularityPolicy(rcond=0.1, damping=0.3, damping_threshold=0.7)),
])
def test_one_row_autodiff_matches_finite_differences(row, policy):
    a = np.array([row])
    n = a.shape[1]
    scale = 1.0
    args = (policy.rcond, policy.damping, policy.damping_threshold, scale)
    B = pseudoinverse(InitializeAutoDiff(a, np.eye(n)), policy, scale)
    np.testing.assert_allclose(ExtractValue(B), reference_pinv(a, *args), atol=1e-13)
    gradient = ExtractGradient(B)
    h = 1e-7
    for k in range(n):
        da = np.zeros((1, n))
        da[0, k] = h
        fd = (reference_pinv(a + da, *args) - reference_pinv(a - da, *args)) / (2 * h)
        np.testing.assert_allclose(gradient[:, k], fd.reshape(-1, order="F"), atol=1e-5)


def test_one_row_autodiff_at_the_damping_threshold_is_undamped():
    """σ = ε exactly: λ² = 0 with no slope, so d(aᵀ/σ²) = daᵀ/σ² − 2 aᵀ(a·da)/σ⁴."""
    a = np.array([[0.5, 0.5, 0.5, 0.5]])                                       # σ² = 1 exactly
    B = pseudoinverse(InitializeAutoDiff(a, np.eye(4)), SingularityPolicy(damping=0.5, damping_threshold=1.0), 1.0)
    np.testing.assert_allclose(ExtractValue(B), a.T, atol=1e-15)
    np.testing.assert_allclose(ExtractGradient(B), np.eye(4) - 2 * a.T @ a, atol=1e-14)


def test_one_row_autodiff_truncation_is_strict_and_relative_to_scale():
    a = np.array([[3.0, 4.0]])                                                 # σ = 5
    undamped = SingularityPolicy(rcond=0.1, damping=0.0, damping_threshold=0.0)
    for scale in (50.0, 100.0):                                                # σ = and < rcond·scale
        B = pseudoinverse(InitializeAutoDiff(a, np.eye(2)), undamped, scale)
        np.testing.assert_array_equal(ExtractValue(B), np.zeros((2, 1)))
        np.testing.assert_array_equal(ExtractGradient(B), np.zeros((2, 2)))


def test_range_basis_follows_the_values_of_S_not_the_array():
    """A selection changed in place gets its own (SJ)⁺; the cache is bounded."""
    from hybrid_drake.blocks import mappings

    J = np.array([[1.0, 0.4], [-0.3, 0.9]])
    P = np.diag([1.0, 0.0])
    np.testing.assert_allclose(mappings.selected_pseudoinverse(J, P, SingularityPolicy(damping=0.0, damping_threshold=0.0)), np.linalg.pinv(P @ J),
                               atol=1e-12)
    P[:] = np.diag([0.0, 1.0])
    np.testing.assert_allclose(mappings.selected_pseudoinverse(J, P, SingularityPolicy(damping=0.0, damping_threshold=0.0)), np.linalg.pinv(P @ J),
                               atol=1e-12)
    for _ in range(200):
        mappings.selected_pseudoinverse(J, np.diag([1.0, 0.0]), SingularityPolicy(damping=0.0, damping_threshold=0.0))
    assert mappings._range_basis_cached.cache_info().currsize <= 64
