"""In-contact stability of wall-slide, against an independent model of the loop.

Drake's in-contact eigenvalues (``contact_stability``) are checked against a
plain-numpy model of the same closed loop, written here from the paper's
block diagrams and the arm's closed forms, without Drake or the package's
controller blocks:

* arm (An & Hollerbach, Eqs. 58–60; planar, gravity does no work):
  M(θ) θ̈ = τ − J(θ)ᵀ f_wall.  Coriolis terms are left out: they are
  quadratic in θ̇, so their derivative vanishes at an equilibrium (θ̇ = 0),
  and so does the derivative of M(θ)⁻¹, which multiplies a zero residual.
* environment: the tool is a sphere of radius r centred at the tip x(θ); it
  just touches the wall at the task's origin, so its penetration is
  d = n·(x − origin) and the force it exerts on the wall is f_wall = F(d) n,
  with the hydroelastic pressure field p = E·depth/h integrated over the
  spherical cap: F(d) = ∫₀^a (E/h)(d − ρ²/(2r) …) 2πρ dρ = π E d² (r − d/3)/h,
  exactly (cap volume π d² (r − d/3) times E/h), and stiffness
  k(d) = F'(d) = π E d (2r − d)/h.
* sensor: first-order filter ḟ_m = (f_wall − f_m)/τ_s.
* controller, with S the selection, S⊥ = I − S = n nᵀ:
  position, "stable" (Figure 4): Kp (SJ)⁺(x_d − x) + Kv (SJ)⁺(ẋ_d − Jθ̇);
  position, "zhang-paul" (Figure 2): Kp G(θ_d − θ) + Kv G(θ̇_d − θ̇), G = J⁻¹SJ;
  force (both): (S⊥J)ᵀ f_d + kf (S⊥J)ᵀ(f_d − f_m) + ki z + kd (S⊥J)ᵀ(−Jθ̇),
  ż = (S⊥J)ᵀ(f_d − f_m).
  (Read off junctions.ForceErrorJunction [f_d; f_d − f; −ẋ], the S_perp →
  J_transpose path and ForceControlLaw τ_d + K_f τ_es + K_i ∫τ_es + K_d τ_v;
  PositionControlLaw Kp θ_es + Kv θ̇_es with the mapping applied to both rows.)

State [θ, θ̇, z, f_m] (Drake's order, checked below).  The equilibrium is
found by Newton's method with a finite-difference Jacobian and minimum-norm
(lstsq) steps — one integrator direction, the one orthogonal to (S⊥J)ᵀ n, is
driven by nothing, so the equilibria form a curve and the minimum-norm steps
keep the start's value along it, as ``solve_equilibrium`` does — from the
same start Drake uses.  It is linearized by central differences, and also in
closed form (a linear model of the arm on a linear spring of stiffness k(d)),
the two checked against each other.

The wall is frictionless with zero Hunt–Crossley dissipation, and the tool
mesh is fine (resolution hint 1 mm), so Drake's hydroelastic force is the
exact sphere law to well under 1%.
"""

import math

import numpy as np
import pytest

from hybrid_drake.analysis import an_hollerbach as ah
from hybrid_drake.tasks.scenarios import TOOL_MASS
from hybrid_drake.analysis.stability import ContactLinearizer, contact_stability
from hybrid_drake.tasks.contact_tasks import make_task, task_gains

SCHEMES = ("stable", "zhang-paul")
SAMPLES = 3                      # s = 0, 0.1, 0.2 m along the slide
MESH_RESOLUTION = 1e-3           # m; 1.5 mm gives the very same mesh, 0.8 mm a finer one

# Tolerances.
#
# Eigenvalues: |λ_model − λ_Drake| ≤ EIGENVALUE_RTOL |λ_Drake| for every
# non-structural root (all have |λ| ≥ 9).  The only modelling difference
# is the contact law: Drake's faceted sphere (1 mm mesh) gives 0.64–0.68%
# less force than F(d) at the same depth (CONTACT_FORCE_RTOL below), but at
# an equilibrium the force is fixed at f_d and what enters the eigenvalues is
# the stiffness there, and Drake's effective stiffness at f_d is only
# ≤ 0.09% below k(d) (CONTACT_STIFFNESS_RTOL).  The largest relative
# eigenvalue discrepancy measured is 4.5e-4 at these 3 samples and 5.0e-4
# over 11 samples of the slide (the lightly damped ~76–89 rad/s contact pair:
# ω ∝ √k turns 0.07% in k into ~0.04%, the rest from the ~10 µm deeper
# equilibrium).  1e-3 is the tightest round bound with a 2x margin over that.
# A finer mesh (0.8 mm) brings the discrepancy down to 1.0e-4 (stiffness error
# to 0.015%), which is what shows the remaining difference is the mesh.
EIGENVALUE_RTOL = 1e-3
CONTACT_FORCE_RTOL = 1e-2        # exact law at Drake's equilibrium depth vs f_d (measured ≤ 0.68%)
CONTACT_STIFFNESS_RTOL = 2e-3    # Drake's ∂ḟ_m/∂θ vs k(d) n nᵀJ/τ_s (measured ≤ 7.6e-4, 8.6e-4 over 11 samples)
DEPTH_RTOL = 1e-2                # Drake's equilibrium penetration vs the model's (measured ≤ 0.35%)
TANGENTIAL_ATOL = 1e-6           # m; model's and Drake's tips along the wall (measured ≤ 1.3e-7)
# Closed-form A vs central differences of the nonlinear model: truncation
# O(h²) and rounding O(ε/h) with h = 1e-6, relative to each block's scale
# (measured ≤ 1.5e-9).
LINEARIZATION_RTOL = 1e-7
STRUCTURAL_RTOL = 1e-12          # |structural zero| / max |λ| (measured ≤ 3e-17, both)


# ----------------------------------------------------------------------------
# The independent model (plain numpy).

def contact_force(d, E, h, r):
    """F(d) = π E d² (r − d/3)/h, zero out of contact."""
    d = max(d, 0.0)
    return math.pi * E * d * d * (r - d / 3.0) / h


def contact_stiffness(d, E, h, r):
    """k(d) = F'(d) = π E d (2r − d)/h."""
    d = max(d, 0.0)
    return math.pi * E * d * (2.0 * r - d) / h


def penetration(f, E, h, r):
    """The depth at which F(d) = f: Newton on the cubic from the small-depth
    estimate d ≈ √(f h/(π E r))."""
    d = math.sqrt(f * h / (math.pi * E * r))
    for _ in range(30):
        d -= (contact_force(d, E, h, r) - f) / contact_stiffness(d, E, h, r)
    assert abs(contact_force(d, E, h, r) - f) < 1e-12 * f
    return d


def inverse_kinematics(x, elbow=1.0):
    """Closed-form IK of the two-link arm (the task's elbow branch, θ2 > 0)."""
    c2 = (x @ x - ah.L1**2 - ah.L2**2) / (2.0 * ah.L1 * ah.L2)
    theta2 = elbow * math.acos(c2)
    theta1 = math.atan2(x[1], x[0]) - math.atan2(ah.L2 * math.sin(theta2), ah.L1 + ah.L2 * math.cos(theta2))
    return np.array([theta1, theta2])


def jacobian_derivatives(q):
    """[∂J/∂θ1, ∂J/∂θ2] of Eq. 58."""
    s1, c1 = math.sin(q[0]), math.cos(q[0])
    s12, c12 = math.sin(q[0] + q[1]), math.cos(q[0] + q[1])
    d2 = np.array([[-ah.L2 * c12, -ah.L2 * c12], [-ah.L2 * s12, -ah.L2 * s12]])
    d1 = np.array([[-ah.L1 * c1, 0.0], [-ah.L1 * s1, 0.0]]) + d2
    return [d1, d2]


class ContactLoopModel:
    """The closed loop of ``scheme`` on the wall, state [θ, θ̇, z, f_m]."""

    def __init__(self, task, scheme):
        material = task.scenario.surfaces[0].material
        self.E, self.h = material.hydroelastic_modulus, material.slab_thickness
        self.r = task.scenario.tool.radius
        self.tau_s = task.scenario.sensor.time_constant
        self.origin, self.n, self.t = task.origin, task.normal, task.tangent
        self.S = task.selection
        self.S_perp = np.eye(2) - self.S
        # A wall in the plane: S = t tᵀ, S⊥ = n nᵀ.
        np.testing.assert_allclose(self.S, np.outer(self.t, self.t), atol=1e-15)
        gains = task_gains(task.arm)          # the arm's shipped gains, which contact_stability uses by default
        self.Kp, self.Kv = np.diag(gains.kp), np.diag(gains.kv)
        self.kf, self.ki, self.kd = gains.force_kf, gains.force_ki, gains.force_kd
        self.f_d = task.force * task.normal
        self.e = self.n if np.max(self.n) >= -np.min(self.n) else -self.n    # the law's force direction E⊥
        self.m_tool = TOOL_MASS
        self.I_tool = 0.4 * TOOL_MASS * self.r ** 2                   # solid sphere about its centre
        self.scheme = scheme
        self.depth = penetration(task.force, self.E, self.h, self.r)

    # References and the starting point, as in the paper's set-up.
    def references(self, s):
        x_d = self.origin + s * self.t
        return x_d, inverse_kinematics(x_d)

    def start(self, s):
        """Tip pressed to the depth where F = f_d, at rest, f_m = f_d, ξ = 0."""
        x_d, _ = self.references(s)
        return np.concatenate([inverse_kinematics(x_d + self.depth * self.n), np.zeros(3), self.f_d])

    def mass_matrix(self, q):
        """Eq. 60 plus the tool: a sphere of mass m at the tip, on link 2."""
        J = ah.jacobian(*q)
        return ah.mass_matrix(q[1]) + self.m_tool * J.T @ J + self.I_tool * np.ones((2, 2))

    def selected_pseudoinverse(self, J):
        """(SJ)⁺ = (t tᵀJ)⁺ = Jᵀt tᵀ/‖Jᵀt‖² (a rank-one SJ)."""
        w = J.T @ self.t
        return np.outer(w, self.t) / (w @ w)

    def zhang_paul_mapping(self, J):
        return np.linalg.solve(J, self.S @ J)

    def derivatives(self, X, s):
        q, v, xi, f_m = X[0:2], X[2:4], X[4], X[5:7]
        x_d, q_d = self.references(s)
        J = ah.jacobian(*q)
        x, xdot = ah.tip_position(*q), J @ v
        f_wall = contact_force(self.n @ (x - self.origin), self.E, self.h, self.r) * self.n
        if self.scheme == "stable":
            P = self.selected_pseudoinverse(J)
            tau = self.Kp @ P @ (x_d - x) + self.Kv @ P @ (np.zeros(2) - xdot)
        else:
            G = self.zhang_paul_mapping(J)
            tau = self.Kp @ G @ (q_d - q) + self.Kv @ G @ (np.zeros(2) - v)
        e = self.e
        w = e * (e @ self.f_d + self.kf * (e @ (self.f_d - f_m)) + self.ki * xi + self.kd * (e @ (-xdot)))
        tau = tau + (self.S_perp @ J).T @ w
        qddot = np.linalg.solve(self.mass_matrix(q), tau - J.T @ f_wall)
        # The wrist F/T sensor reads the force on the wall plus the tool's m a
        # (a = J q̈ at rest, to first order).
        sensed = f_wall + self.m_tool * (J @ qddot)
        return np.concatenate([v, qddot, [e @ (self.f_d - f_m)], (sensed - f_m) / self.tau_s])

    def finite_difference_matrix(self, X, s, step=1e-6):
        A = np.zeros((7, 7))
        for i in range(7):
            e = np.zeros(7)
            e[i] = step * max(1.0, abs(X[i]))
            A[:, i] = (self.derivatives(X + e, s) - self.derivatives(X - e, s)) / (2.0 * e[i])
        return A

    def equilibrium(self, s, tolerance=1e-9, max_iterations=40):
        """Newton with finite-difference Jacobians and minimum-norm steps."""
        X = self.start(s)
        scale = None
        for _ in range(max_iterations):
            residual = self.derivatives(X, s)
            scale = scale or max(1.0, np.max(np.abs(residual)))
            if np.max(np.abs(residual)) < tolerance * scale:
                return X
            X = X - np.linalg.lstsq(self.finite_difference_matrix(X, s), residual, rcond=1e-12)[0]
        raise AssertionError(f"model equilibrium not found at s = {s} (residual {np.max(np.abs(residual)):.2e})")

    def linear_matrix(self, X, s):
        """Closed-form A at an equilibrium X: the arm on a linear spring of
        stiffness k = k(d), with the control laws linearized."""
        q, xi, f_m = X[0:2], X[4], X[5:7]
        x_d, q_d = self.references(s)
        J, dJ = ah.jacobian(*q), jacobian_derivatives(q)
        d = self.n @ (ah.tip_position(*q) - self.origin)
        F, k = contact_force(d, self.E, self.h, self.r), contact_stiffness(d, self.E, self.h, self.r)
        M_inv = np.linalg.inv(self.mass_matrix(q))
        n, S_perp = self.n, self.S_perp
        if self.scheme == "stable":
            # τ_p = Kp P(θ)(x_d − x(θ)) + Kv P(θ)(−J θ̇), P = (SJ)⁺ = w tᵀ/(wᵀw), w = Jᵀt.
            P = self.selected_pseudoinverse(J)
            w = J.T @ self.t
            e_x = x_d - ah.tip_position(*q)
            dP = [np.outer(dJj.T @ self.t, self.t) / (w @ w)
                  - 2.0 * (w @ (dJj.T @ self.t)) * np.outer(w, self.t) / (w @ w) ** 2 for dJj in dJ]
            d_position = self.Kp @ (np.column_stack([dPj @ e_x for dPj in dP]) - P @ J)
            d_velocity = -self.Kv @ P @ J
        else:
            # τ_p = Kp G(θ)(θ_d − θ) + Kv G(θ)(−θ̇), ∂G/∂θ_j = −J⁻¹ J_j G + J⁻¹ S J_j.
            G = self.zhang_paul_mapping(J)
            e_q = q_d - q
            dG = [np.linalg.solve(J, -dJj @ G + self.S @ dJj) for dJj in dJ]
            d_position = self.Kp @ (np.column_stack([dGj @ e_q for dGj in dG]) - G)
            d_velocity = -self.Kv @ G
        # Force law and wall: Jᵀ[e(e·((1 + kf) f_d − kf f_m) + ki ξ − kd e·Jθ̇)] − Jᵀ n F(d(θ)).
        e = self.e
        pushed = e * (e @ ((1.0 + self.kf) * self.f_d - self.kf * f_m) + self.ki * xi) - n * F
        d_force = np.column_stack([dJj.T @ pushed for dJj in dJ]) - k * np.outer(J.T @ n, n @ J)
        A = np.zeros((7, 7))
        A[0:2, 2:4] = np.eye(2)
        A[2:4, 0:2] = M_inv @ (d_position + d_force)
        A[2:4, 2:4] = M_inv @ (d_velocity - self.kd * J.T @ S_perp @ J)
        A[2:4, 4] = M_inv @ J.T @ e * self.ki
        A[2:4, 5:7] = -self.kf * M_inv @ J.T @ S_perp
        A[4, 5:7] = -e
        # Sensor: ḟ_m = (F n + m J q̈ − f_m)/τ_s, q̈ linear in the state (rows 2:4).
        A[5:7, :] = self.m_tool * J @ A[2:4, :] / self.tau_s
        A[5:7, 0:2] += k * np.outer(n, n @ J) / self.tau_s
        A[5:7, 5:7] += -np.eye(2) / self.tau_s
        return A


def without_structural_zero(eigenvalues):
    """The roots: every eigenvalue (the loop has no structural zero in contact)."""
    return eigenvalues


def paired(model, drake):
    """``model`` reordered to pair with ``drake`` (minimum total distance over
    all pairings; 7 roots, 5040 permutations)."""
    from itertools import permutations

    perms = np.array(list(permutations(range(len(drake)))))
    cost = np.abs(model[None, :] - drake[:, None])        # cost[i, j]: drake i with model j
    best = perms[np.argmin(cost[np.arange(len(drake)), perms].sum(axis=1))]
    return model[best]


# ----------------------------------------------------------------------------
# Fixtures: Drake's analysis and the model's, at the same samples.

@pytest.fixture(scope="module")
def task():
    task = make_task("wall-slide", friction=0.0, contact=f"hydroelastic-sap-{MESH_RESOLUTION * 1e3:g}mm")
    wall = task.scenario.surfaces[0]
    wall.material = wall.material.replace(hunt_crossley_dissipation=0.0)
    assert wall.material.hunt_crossley_dissipation == 0.0 and wall.material.friction == 0.0
    return task


@pytest.fixture(scope="module", params=SCHEMES)
def comparison(request, task):
    scheme = request.param
    drake = contact_stability(task, scheme, samples=SAMPLES, time_step=0.0)
    linearizer = ContactLinearizer(task, scheme, time_step=0.0)
    model = ContactLoopModel(task, scheme)
    samples = []
    for s, state, analysis in zip(drake.path_positions, drake.states, drake.analyses):
        X = model.equilibrium(s)
        A_fd = model.finite_difference_matrix(X, s)
        samples.append({
            "s": float(s), "drake_state": state, "drake": analysis,
            "drake_A": linearizer.linearizer.state_matrix(state, linearizer.references(s)),
            "references": linearizer.references(s),
            "X": X, "A_fd": A_fd, "A_linear": model.linear_matrix(X, s),
            "eigenvalues": np.linalg.eigvals(A_fd),
        })
    return {"scheme": scheme, "result": drake, "model": model, "linearizer": linearizer, "samples": samples}


# ----------------------------------------------------------------------------
# Tests.

def test_drake_state_layout_is_joints_rates_integral_sensor(task):
    """Drake's continuous state is [θ (2), θ̇ (2), ξ (1: one force direction), f_m (2)]."""
    linearizer = ContactLinearizer(task, "stable", time_step=0.0)
    loop = linearizer.loop
    context = loop.diagram.CreateDefaultContext()
    loop.plant.GetMyMutableContextFromRoot(context).SetContinuousState([1.0, 2.0, 3.0, 4.0])
    law = loop.controller.blocks["force_control_law"]
    law.GetMyMutableContextFromRoot(context).SetContinuousState([5.0])
    loop.extras["sensor_filter"].GetMyMutableContextFromRoot(context).SetContinuousState([6.0, 7.0])
    np.testing.assert_array_equal(context.get_continuous_state_vector().CopyToVector(), np.arange(1.0, 8.0))
    np.testing.assert_allclose(loop.extras["sensor_filter"].A(), -np.eye(2) / task.scenario.sensor.time_constant)


def test_contact_law_formulas_against_a_numerical_cap_integral(task):
    """F(d) = π E d²(r − d/3)/h is (E/h)·(depth of the cap) integrated over it,
    and k = F'."""
    m = task.scenario.surfaces[0].material
    r = task.scenario.tool.radius
    for d in (1e-3, 2.8e-3, 5e-3):
        rho = np.linspace(0.0, math.sqrt(2 * r * d - d * d), 20001)
        depth = d - (r - np.sqrt(r * r - rho**2))              # sphere surface below the wall
        integrand = m.hydroelastic_modulus / m.slab_thickness * depth * 2 * math.pi * rho
        integral = np.sum(0.5 * (integrand[1:] + integrand[:-1]) * np.diff(rho))
        assert integral == pytest.approx(contact_force(d, m.hydroelastic_modulus, m.slab_thickness, r), rel=1e-7)
        step = 1e-8
        slope = (contact_force(d + step, m.hydroelastic_modulus, m.slab_thickness, r)
                 - contact_force(d - step, m.hydroelastic_modulus, m.slab_thickness, r)) / (2 * step)
        assert slope == pytest.approx(contact_stiffness(d, m.hydroelastic_modulus, m.slab_thickness, r), rel=1e-7)


def test_references_are_the_models(comparison):
    """ContactLinearizer.references: x_d on the wall line (or θ_d by IK), zero
    velocity, f_d along the normal — the model's references."""
    model = comparison["model"]
    for sample in comparison["samples"]:
        refs, (x_d, q_d) = sample["references"], model.references(sample["s"])
        np.testing.assert_allclose(refs["desired_force"], model.f_d, rtol=0, atol=1e-15)
        if comparison["scheme"] == "zhang-paul":
            np.testing.assert_allclose(refs["desired_joint_state"], np.concatenate([q_d, np.zeros(2)]), atol=1e-12)
        else:
            np.testing.assert_allclose(refs["desired_task_state"], np.concatenate([x_d, np.zeros(2)]), atol=1e-15)


def test_model_linearization_equals_its_closed_form(comparison):
    """Central differences of the nonlinear model = the closed-form linear
    model (arm + spring k(d) + control laws), block by block."""
    for sample in comparison["samples"]:
        A_fd, A = sample["A_fd"], sample["A_linear"]
        for rows in (slice(0, 2), slice(2, 4), slice(4, 5), slice(5, 7)):
            for cols in (slice(0, 2), slice(2, 4), slice(4, 5), slice(5, 7)):
                scale = max(np.max(np.abs(A[rows, cols])), np.max(np.abs(A[rows])) * 1e-6, 1e-12)
                np.testing.assert_allclose(A_fd[rows, cols], A[rows, cols], rtol=0,
                                           atol=LINEARIZATION_RTOL * scale, err_msg=f"s = {sample['s']}")


def test_equilibria_agree(comparison):
    """The same equilibrium: at rest, sensor reading f_d, the tip on x_d
    along the wall, pressed in to (nearly) the same depth; Drake's meshed
    contact is within a percent of the exact law in force and a fraction of
    that in stiffness."""
    model = comparison["model"]
    for sample in comparison["samples"]:
        X, state = sample["X"], sample["drake_state"]
        x_d, _ = model.references(sample["s"])
        for Y in (X, state):
            np.testing.assert_allclose(Y[2:4], 0.0, atol=1e-9)
            np.testing.assert_allclose(Y[5:7], model.f_d, atol=1e-8)
        tip_model, tip_drake = ah.tip_position(*X[:2]), ah.tip_position(*state[:2])
        assert abs(model.t @ (tip_drake - tip_model)) < TANGENTIAL_ATOL
        if comparison["scheme"] == "stable":
            # (SJ)⁺(x_d − x) = 0 puts the tip on x_d along the wall.  Zhang–Paul's
            # J⁻¹SJ(θ_d − θ) = 0 only zeroes the linearized tangential error, so
            # pressing in by d leaves a second-order offset (≈ 10 µm), in both.
            assert abs(model.t @ (tip_model - x_d)) < TANGENTIAL_ATOL
        depth_model = model.n @ (ah.tip_position(*X[:2]) - model.origin)
        depth_drake = model.n @ (ah.tip_position(*state[:2]) - model.origin)
        assert depth_model == pytest.approx(model.depth, rel=1e-9)
        assert depth_drake == pytest.approx(depth_model, rel=DEPTH_RTOL)
        assert contact_force(depth_drake, model.E, model.h, model.r) == pytest.approx(
            np.linalg.norm(model.f_d), rel=CONTACT_FORCE_RTOL)
        # Drake's ∂ḟ_m/∂θ = (k_Drake n (nᵀJ) + m J ∂q̈/∂θ)/τ_s: its stiffness at f_d.
        J = ah.jacobian(*state[:2])
        expected = (contact_stiffness(depth_model, model.E, model.h, model.r) * np.outer(model.n, model.n @ J)
                    + model.m_tool * J @ sample["drake_A"][2:4, 0:2]) / model.tau_s
        np.testing.assert_allclose(sample["drake_A"][5:7, 0:2], expected, rtol=0,
                                   atol=CONTACT_STIFFNESS_RTOL * np.max(np.abs(expected)))


def test_eigenvalues_match_drake(comparison):
    """Drake's in-contact eigenvalues = the model's, root by root (one
    integrator per force direction: no structural zero)."""
    worst = 0.0
    for sample in comparison["samples"]:
        analysis, eigenvalues = sample["drake"], sample["eigenvalues"]
        assert analysis.num_structural == 0
        drake_roots = analysis.roots
        model_roots = paired(without_structural_zero(eigenvalues), drake_roots)
        relative = np.abs(model_roots - drake_roots) / np.abs(drake_roots)
        worst = max(worst, float(np.max(relative)))
        assert np.all(relative < EIGENVALUE_RTOL), (
            f"{comparison['scheme']} s = {sample['s']}: model {model_roots} vs Drake {drake_roots}")
        # The closed-form linear model gives the same roots.
        linear_roots = paired(without_structural_zero(np.linalg.eigvals(sample["A_linear"])), drake_roots)
        assert np.all(np.abs(linear_roots - drake_roots) < EIGENVALUE_RTOL * np.abs(drake_roots))

    print(f"{comparison['scheme']}: max relative eigenvalue discrepancy {worst:.2e}")


@pytest.mark.parametrize("comparison", ["stable"], indirect=True)
def test_stable_scheme_roots_in_open_left_half_plane(comparison):
    """Figure 4's scheme is stable in contact at every sampled equilibrium."""
    assert np.all(comparison["result"].max_real_parts < 0.0)
    for sample in comparison["samples"]:
        analysis = sample["drake"]
        assert analysis.stable and analysis.max_real_part < 0.0
        assert np.all(analysis.roots.real < 0.0)
        model_roots = without_structural_zero(sample["eigenvalues"])
        assert np.all(model_roots.real < 0.0)
        # Away from the axis by much more than the model–Drake discrepancy.
        slowest = model_roots[np.argmax(model_roots.real)]
        assert slowest.real < -10 * EIGENVALUE_RTOL * abs(slowest)


@pytest.mark.parametrize("comparison", ["zhang-paul"], indirect=True)
def test_zhang_paul_growth_agrees_with_the_model(comparison, record_property):
    """Figure 2's scheme: whatever the sign of its largest real part, Drake and
    the model agree on it at every sample, by a margin above their
    discrepancy.  (Without friction it is positive all along the slide here:
    ≈ +3.9, +14.0, +51.3 1/s at s = 0, 0.1, 0.2 m.)"""
    report = []
    for sample in comparison["samples"]:
        analysis = sample["drake"]
        model_roots = without_structural_zero(sample["eigenvalues"])
        model_max, drake_max = float(np.max(model_roots.real)), analysis.max_real_part
        report.append((sample["s"], model_max, drake_max))
        assert np.sign(model_max) == np.sign(drake_max), f"s = {sample['s']}: model {model_max}, Drake {drake_max}"
        growing = model_roots[np.argmax(model_roots.real)]
        assert abs(model_max) > 10 * EIGENVALUE_RTOL * abs(growing)
        assert drake_max == pytest.approx(model_max, rel=EIGENVALUE_RTOL)
    record_property("zhang_paul_max_real_part", report)
    print("zhang-paul max real part (s, model, Drake):", report)
