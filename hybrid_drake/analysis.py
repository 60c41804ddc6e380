"""Stability analysis of the closed loops by Drake's linearization.

``ClosedLoopLinearizer`` converts a closed-loop diagram to AutoDiffXd once and
then, at each equilibrium, seeds the state with the identity and reads the
state matrix A = ∂ẋ/∂x off the gradient of ``EvalTimeDerivatives``: the same
computation as ``pydrake.systems.primitives.Linearize``, without converting the
diagram again for every configuration of a sweep.

Also here: the paper's sufficient conditions for kinematic stability
(Conditions I and II, Eqs. 37–39, 44–56) and Appendix A's Theorems I–III as
numerical checks.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Iterable, Sequence

import numpy as np
from pydrake.autodiffutils import AutoDiffXd, ExtractGradient, InitializeAutoDiff
from pydrake.systems.primitives import Linearize
from pydrake.systems.framework import InputPortSelection, OutputPortSelection

from hybrid_drake.diagrams import ClosedLoop
from hybrid_drake.mappings import (DEFAULT_RCOND, closed_loop_joint_mapping, numerical_rank, pseudoinverse,
                                   values_of)

ZERO_TOLERANCE = 1e-9


@dataclass
class Eigenanalysis:
    """Closed-loop eigenvalues at one equilibrium.

    ``structural`` are the eigenvalues that the structure forces to zero (a
    direction without position feedback, an integrator with nothing to
    integrate), identified by count from the mapping's rank and taken as the
    ones nearest the origin; ``roots`` are the others, and ``max_real_part``
    the largest real part among the roots.
    """

    eigenvalues: np.ndarray
    num_structural: int
    jacobian: np.ndarray | None = None

    @property
    def order(self) -> np.ndarray:
        return np.argsort(np.abs(self.eigenvalues), kind="stable")

    @property
    def structural(self) -> np.ndarray:
        return self.eigenvalues[self.order[: self.num_structural]]

    @property
    def roots(self) -> np.ndarray:
        return self.eigenvalues[self.order[self.num_structural:]]

    @property
    def max_real_part(self) -> float:
        roots = self.roots
        return float(np.max(roots.real)) if roots.size else float("nan")

    @property
    def stable(self) -> bool:
        """All roots in the open left half plane."""
        return self.max_real_part < 0.0


class ClosedLoopLinearizer:
    """Linearizes a ``ClosedLoop`` at equilibria (diagram converted once)."""

    def __init__(self, closed_loop: ClosedLoop):
        self.closed_loop = closed_loop
        self.diagram = closed_loop.diagram
        self.context = self.diagram.CreateDefaultContext()
        self.plant_context = closed_loop.plant.GetMyContextFromRoot(self.context)
        self.diagram_ad = self.diagram.ToAutoDiffXd()
        self.context_ad = self.diagram_ad.CreateDefaultContext()
        self.num_states = self.context.num_continuous_states()
        if self.context.num_discrete_state_groups() or self.num_states == 0:
            raise ValueError("linearization needs a continuous closed loop (time_step = 0)")
        self._fixed: dict = {}
        kinematics = closed_loop.controller.blocks["forward_kinematics"]
        self._kinematics = kinematics
        self._kinematics_context = kinematics.CreateDefaultContext()
        controller_ad = self.diagram_ad.GetSubsystemByName(closed_loop.controller_system.get_name())
        kinematics_ad = controller_ad.GetSubsystemByName("forward_kinematics")
        self._kinematics_context_ad = kinematics_ad.GetMyContextFromRoot(self.context_ad)
        self._kinematics_ad = kinematics_ad.GetOutputPort("task_state")
        self._jacobian_ad = kinematics_ad.GetOutputPort("jacobian")
        reference = closed_loop.controller.position_reference
        self._zero_inputs = {self.diagram.get_input_port(i).get_name(): np.zeros(self.diagram.get_input_port(i).size())
                             for i in range(self.diagram.num_input_ports())
                             if self.diagram.get_input_port(i).get_name() != reference}

    # Equilibria.
    def free_space_equilibrium(self, q) -> tuple[np.ndarray, dict, np.ndarray]:
        """State, inputs and task Jacobian of the free-space equilibrium at
        joint angles q: zero velocity, the reference equal to the current
        pose, zero forces and zero null-space inputs."""
        q = np.asarray(q, dtype=float)
        controller = self.closed_loop.controller
        n = controller.num_joints
        state = np.zeros(self.num_states)
        state[:n] = q                     # the plant's state [q; v] comes first
        x, J = self.task_state(q)
        if controller.position_reference == "desired_joint_state":
            reference = state[: 2 * n].copy()
        else:
            reference = np.concatenate([x, np.zeros(controller.task_size)])
        return state, {controller.position_reference: reference, **self._zero_inputs}, J

    def task_state(self, q, v=None) -> tuple[np.ndarray, np.ndarray]:
        """(x, J) of the controller's kinematics at joint angles q."""
        n = self.closed_loop.controller.num_joints
        v = np.zeros(n) if v is None else v
        self._kinematics.GetInputPort("estimated_state").FixValue(self._kinematics_context, np.concatenate([q, v]))
        m = self.closed_loop.controller.task_size
        x = self._kinematics.GetOutputPort("task_state").Eval(self._kinematics_context)[:m]
        J = self._kinematics.GetOutputPort("jacobian").Eval(self._kinematics_context).reshape(m, n)
        return x, J

    # Linearization.
    def _fix_inputs(self, inputs: dict) -> None:
        for name, value in inputs.items():
            value = np.asarray(value, dtype=float)
            last = self._fixed.get(name)
            if last is None or not np.array_equal(last, value):
                port = self.diagram_ad.GetInputPort(name)
                port.FixValue(self.context_ad, np.array([AutoDiffXd(v) for v in value], dtype=object))
                self._fixed[name] = value.copy()

    def _set_state(self, state) -> None:
        self.context_ad.SetContinuousState(InitializeAutoDiff(np.asarray(state, dtype=float)).reshape(-1))

    def _derivatives_gradient(self) -> np.ndarray:
        derivatives = self.diagram_ad.EvalTimeDerivatives(self.context_ad).CopyToVector()
        return ExtractGradient(derivatives).reshape(self.num_states, self.num_states)

    def state_matrix(self, state, inputs: dict) -> np.ndarray:
        """A = ∂ẋ/∂x of the closed loop at (state, inputs), by AutoDiffXd."""
        self._fix_inputs(inputs)
        self._set_state(state)
        return self._derivatives_gradient()

    def drake_linearize(self, state, inputs: dict) -> np.ndarray:
        """The same A from ``pydrake.systems.primitives.Linearize`` (which
        converts the diagram on every call): a second method for tests."""
        for name, value in inputs.items():
            self.diagram.GetInputPort(name).FixValue(self.context, np.asarray(value, dtype=float))
        self.context.SetContinuousState(np.asarray(state, dtype=float))
        system = Linearize(self.diagram, self.context, input_port_index=InputPortSelection.kNoInput,
                           output_port_index=OutputPortSelection.kNoOutput)
        return system.A()

    def num_structural_zeros(self, J) -> int:
        """2(n − rank G) for the position mapping G at the task Jacobian J,
        plus one per force-integrator state."""
        controller = self.closed_loop.controller
        G = closed_loop_joint_mapping(controller.position_mapping, J, controller.selection)
        n = controller.num_joints
        return 2 * (n - numerical_rank(G)) + (self.num_states - 2 * n)

    def eigenanalysis(self, q) -> Eigenanalysis:
        """Closed-loop eigenvalues of the free-space equilibrium at q.

        The reference x_d = x(q) and J are read off the converted diagram's
        own kinematics block (its values), whose cached result the time
        derivatives then reuse: one kinematics pass per configuration."""
        controller = self.closed_loop.controller
        n, m = controller.num_joints, controller.task_size
        state = np.zeros(self.num_states)
        state[:n] = q
        self._set_state(state)
        kinematics = self._kinematics_ad.Eval(self._kinematics_context_ad)
        J = values_of(self._jacobian_ad.Eval(self._kinematics_context_ad)).reshape(m, n)
        if controller.position_reference == "desired_joint_state":
            reference = state[: 2 * n]
        else:
            reference = np.concatenate([values_of(kinematics[:m]), np.zeros(m)])
        self._fix_inputs({controller.position_reference: reference, **self._zero_inputs})
        A = self._derivatives_gradient()
        return Eigenanalysis(np.linalg.eigvals(A), self.num_structural_zeros(J), J)


@dataclass
class RootLocus:
    """Eigenvalues of a closed loop over a sweep of configurations."""

    scheme: str
    configurations: np.ndarray            # joint angles, rad, one row each
    analyses: list = field(default_factory=list)
    conditions: list = field(default_factory=list)     # KinematicStabilityConditions, if asked for

    @property
    def max_real_parts(self) -> np.ndarray:
        return np.array([a.max_real_part for a in self.analyses])

    def to_json(self, theta1_deg: float, theta2_deg: Sequence[float]) -> dict:
        return {
            "scheme": self.scheme,
            "theta1_deg": float(theta1_deg),
            "theta2_deg": [float(t) for t in theta2_deg],
            "eigenvalues": [[[float(z.real), float(z.imag)] for z in a.eigenvalues] for a in self.analyses],
            "structural_zeros": [[[float(z.real), float(z.imag)] for z in a.structural] for a in self.analyses],
            "max_real_part": [a.max_real_part for a in self.analyses],
            **({"condition_I": [c.condition_I for c in self.conditions],
                "condition_II": [c.condition_II for c in self.conditions]} if self.conditions else {}),
        }


def root_locus(linearizer: ClosedLoopLinearizer, configurations: Iterable[Sequence[float]],
               progress: Callable[[int, int], None] | None = None, conditions: bool = False) -> RootLocus:
    """Eigenanalysis at each configuration (joint angles, rad); with
    ``conditions``, also the paper's Conditions I and II for the scheme's
    joint mapping there."""
    configurations = np.atleast_2d(np.asarray(list(configurations), dtype=float))
    controller = linearizer.closed_loop.controller
    result = RootLocus(controller.scheme, configurations)
    for i, q in enumerate(configurations):
        analysis = linearizer.eigenanalysis(q)
        result.analyses.append(analysis)
        if conditions:
            J, S = analysis.jacobian, controller.selection
            G = closed_loop_joint_mapping(controller.position_mapping, J, S)
            result.conditions.append(kinematic_stability_conditions(G, J, S))
        if progress is not None:
            progress(i + 1, len(configurations))
    return result


def instability_onset(linearizer: ClosedLoopLinearizer, configuration: Callable[[float], np.ndarray],
                      stable_at: float, unstable_at: float, tolerance: float = 1e-6) -> float:
    """Bisects for the parameter where the largest real root crosses zero,
    between a stable and an unstable value (e.g. θ2 in degrees)."""
    def growing(p):
        return linearizer.eigenanalysis(configuration(p)).max_real_part >= 0.0

    if growing(stable_at) or not growing(unstable_at):
        raise ValueError("instability_onset needs a stable and an unstable end of the interval")
    a, b = stable_at, unstable_at
    while abs(b - a) > tolerance:
        middle = 0.5 * (a + b)
        a, b = (a, middle) if growing(middle) else (middle, b)
    return 0.5 * (a + b)


@dataclass
class KinematicStabilityConditions:
    """The paper's sufficient conditions for a joint mapping θ_es = G θ_e
    (plus an optional null-space term N z_θ with z_θ = Z θ_e).

    condition_I_range / condition_I_null: the smallest eigenvalue of the
    symmetric part of P G' and (I − P) G', with P = (SJ)⁺(SJ) (Eq. 45) and
    G' the full mapping: Eq. 46 holds for every θ_e iff both are ≥ 0.
    condition_II_gain: the largest singular value of G', ‖θ_es‖ ≤ ‖θ_e‖ for
    every θ_e iff it is ≤ 1 (Eq. 39 in the Euclidean norm).
    """

    condition_I_range: float
    condition_I_null: float
    condition_II_gain: float

    @property
    def condition_I(self) -> bool:
        return min(self.condition_I_range, self.condition_I_null) >= -ZERO_TOLERANCE

    @property
    def condition_II(self) -> bool:
        return self.condition_II_gain <= 1.0 + ZERO_TOLERANCE

    @property
    def satisfied(self) -> bool:
        return self.condition_I and self.condition_II


def _min_symmetric_eigenvalue(A: np.ndarray) -> float:
    return float(np.min(np.linalg.eigvalsh(0.5 * (A + A.T))))


def kinematic_stability_conditions(G, J, S, null_space_gain=None,
                                   rcond: float = DEFAULT_RCOND) -> KinematicStabilityConditions:
    """Conditions I and II (Eqs. 44–56) for θ_es = G θ_e + [I − J⁺J] Z θ_e."""
    G = np.asarray(G, dtype=float)
    J = np.asarray(J, dtype=float)
    n = J.shape[1]
    SJ = np.asarray(S) @ J
    P = pseudoinverse(SJ, rcond) @ SJ
    full = G.copy()
    if null_space_gain is not None:
        full = full + (np.eye(n) - pseudoinverse(J, rcond) @ J) @ np.asarray(null_space_gain, dtype=float)
    return KinematicStabilityConditions(
        _min_symmetric_eigenvalue(P @ full),
        _min_symmetric_eigenvalue((np.eye(n) - P) @ full),
        float(np.linalg.norm(full, 2)),
    )


def theorem_residuals(P, A, rcond: float = DEFAULT_RCOND) -> dict:
    """Appendix A's Theorems I–III (and P⁺ = P) as residual norms; a theorem
    whose hypothesis fails (R(PA) ≠ R(P), R(A) ≠ R(P)) has residual None."""
    P = np.asarray(P, dtype=float)
    A = np.asarray(A, dtype=float)
    PA_plus = pseudoinverse(P @ A, rcond)
    rank_P = numerical_rank(P, rcond)

    def same_range(B):
        return numerical_rank(B, rcond) == rank_P == numerical_rank(np.hstack([B, P]), rcond)

    return {
        "theorem_I": float(np.linalg.norm(PA_plus @ P - PA_plus)),
        "theorem_II": float(np.linalg.norm(P @ A @ PA_plus - P)) if same_range(P @ A) else None,
        "theorem_III": float(np.linalg.norm(A @ PA_plus - P)) if same_range(A) else None,
        "projection_pseudoinverse": float(np.linalg.norm(pseudoinverse(P, rcond) - P)),
    }


def contact_structural_zeros(linearizer: ClosedLoopLinearizer, J) -> int:
    """Structural zeros in contact: joint directions reached by neither the
    position mapping G nor the force mapping (S⊥J)ᵀ (each a double zero), and
    force-integrator directions outside the range of (S⊥J)ᵀ (single zeros:
    the integral only ever moves along (S⊥J)ᵀ f_e)."""
    controller = linearizer.closed_loop.controller
    n = controller.num_joints
    S = controller.selection
    G = closed_loop_joint_mapping(controller.position_mapping, J, S)
    F = ((np.eye(S.shape[0]) - S) @ J).T
    uncontrolled = n - numerical_rank(np.hstack([G.T, F]))
    law = controller.blocks["force_control_law"]
    integrators = n - numerical_rank(F) if (law.has_integral and law.time_step == 0.0) else 0
    return 2 * uncontrolled + integrators


def solve_equilibrium(linearizer: ClosedLoopLinearizer, state, inputs: dict, tolerance: float = 1e-9,
                      max_iterations: int = 40) -> np.ndarray:
    """Newton's method on ẋ(x) = 0 from ``state``, each step the minimum-norm
    solution of A δx = −ẋ with A from the AutoDiffXd linearization (so a
    manifold of equilibria, e.g. an integrator direction that nothing drives,
    keeps the starting value).  Raises ValueError if it does not converge."""
    x = np.asarray(state, dtype=float).copy()
    linearizer._fix_inputs(inputs)
    scale = None
    for _ in range(max_iterations):
        linearizer._set_state(x)
        derivatives = linearizer.diagram_ad.EvalTimeDerivatives(linearizer.context_ad).CopyToVector()
        residual = np.array([d.value() for d in derivatives])
        A = ExtractGradient(derivatives).reshape(linearizer.num_states, linearizer.num_states)
        scale = scale or max(1.0, np.max(np.abs(residual)))
        if np.max(np.abs(residual)) < tolerance * scale:
            return x
        x = x - np.linalg.lstsq(A, residual, rcond=1e-12)[0]
    raise ValueError(f"no equilibrium found near the start (residual {np.max(np.abs(residual)):.2e})")
