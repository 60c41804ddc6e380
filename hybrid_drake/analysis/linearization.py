"""Stability analysis of the closed loops by Drake's linearization.

``ClosedLoopLinearizer`` converts a closed-loop diagram to AutoDiffXd once and
then, at each equilibrium, seeds the state with the identity and reads the
state matrix off the gradients:

* continuous loop (``time_step`` = 0): A = ∂ẋ/∂x from ``EvalTimeDerivatives``
  (the same A as ``pydrake.systems.primitives.Linearize``, without converting
  the diagram again per configuration); eigenvalues λ, stable if Re λ < 0.
* discrete loop (``time_step`` = h > 0, built as the simulation builds it):
  A_d = ∂x⁺/∂x from ``EvalUniquePeriodicDiscreteUpdate`` with the stacked
  discrete state of every group seeded — one simulator step, its delays
  included; eigenvalues z, stable if |z| < 1, reported also as the s-plane
  equivalents ln(z)/h.  (``Linearize`` refuses more than one discrete group.)
  The force law's contact-mode states are logic, not dynamics: their rows
  and columns vanish in contact and they are left out.

Structural roots are deflated, not picked by size: the candidate subspace
of joint directions that no feedback of the controller reaches (free space:
N(G) for the position mapping G in the controller's joint metric, less what
the generalized scheme's null-space term N = I − J⁺_W J drives; in contact
also N(S⊥J)) is cut down to its largest A-invariant part V
(``largest_invariant_part``: what the structure misses — friction at the
tool reaching the self-motion's rate, G's change along the self-motion
times Zhang–Paul's non-zero θ_e in contact — leaves V and its roots stay
among the roots, counted in ``deflation_coupled``; an invariant part
whose roots are not at z = 1 (s = 0) is driven too — the operational-space
posture's self-motion modes, decoupled by its dynamically consistent null
space — and is not deflated).  V carries the structural roots (z = 1
discrete); the roots are the eigenvalues of A
restricted to the complement, Wᵀ A W with [V W] orthonormal: together they
are A's eigenvalues.  The residual ‖AV − V(VᵀAV)‖/max(1, ‖A‖) is reported
per configuration (``deflation_residual``, at round-off); above
``DEFLATION_TOLERANCE`` (a guard) nothing would be deflated and the analysis
would say so (``deflation``, ``deflation_summary``).

Each analysis also records the λ with which the controller's singularity
policy damped its inverse there (``damping_lambda``, 0: the paper's
undamped law; ``damping_summary``), since a damped mapping is not the law of
the paper's Eq. 57.

Also here: the paper's sufficient conditions for kinematic stability
(Conditions I and II, Eqs. 37–39, 44–56) and Appendix A's Theorems I–III as
numerical checks.
"""

from __future__ import annotations

import functools
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Sequence

import numpy as np
from pydrake.autodiffutils import AutoDiffXd, ExtractGradient, ExtractValue, InitializeAutoDiff
from pydrake.geometry import CollisionFilterDeclaration, GeometrySet
from pydrake.systems.primitives import Linearize
from pydrake.systems.framework import InputPortSelection, OutputPortSelection

from hybrid_drake.diagrams import ClosedLoop
from hybrid_drake.models import collision_geometries
from hybrid_drake.blocks.mappings import (closed_loop_joint_mapping, joint_metric_factor, null_space_projector,
                                          numerical_rank, pseudoinverse, range_projector, values_of)
from hybrid_drake.blocks.pseudoinverse import DEFAULT_RCOND, as_policy, largest_singular_value
from hybrid_drake.blocks.stability_monitor import (ZERO_TOLERANCE, KinematicStabilityConditions,  # noqa: F401
                                                  kinematic_stability_conditions,  # (re-exported)
                                                  kinematic_stability_conditions_many)
from hybrid_drake.text import counted

SUBSPACE_RCOND = 1e-9
DEFLATION_TOLERANCE = 1e-6    # largest relative residual of an invariant subspace that is deflated
INVARIANCE_TOLERANCE = 1e-10  # relative leak of a direction counted as invariant (largest_invariant_part)
STRUCTURAL_TOLERANCE = 1e-6   # |z − 1| (or |s|/‖A‖) of a root on the undriven subspace


class NoEquilibriumError(ValueError):
    """Newton's method found no equilibrium (``solve_equilibrium``): a
    property of the loop at that configuration (out of reach, singular), not
    a bug or bad input, which raise other errors.  ``residual``: the largest
    |r(x)| where Newton stopped (None where it did not run: out of reach)."""

    def __init__(self, message: str, residual: float | None = None):
        super().__init__(message)
        self.residual = residual


def null_basis(A, rcond: float = SUBSPACE_RCOND) -> np.ndarray:
    """Orthonormal basis (columns) of N(A), from the SVD."""
    return null_and_row_bases(A, rcond)[0]


def null_and_row_bases(A, rcond: float = SUBSPACE_RCOND) -> tuple[np.ndarray, np.ndarray]:
    """Orthonormal bases (columns) of N(A) and of its complement, the row
    space of A, from one SVD."""
    A = np.atleast_2d(np.asarray(A, dtype=float))
    n = A.shape[1]
    if A.size == 0:
        return np.eye(n), np.zeros((n, 0))
    _, s, Vt = np.linalg.svd(A)
    scale = s[0] if s.size and s[0] > 0 else 1.0
    rank = int(np.count_nonzero(s > rcond * scale))
    return Vt[rank:].T, Vt[:rank].T


def deflate(A: np.ndarray, V: np.ndarray, W: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(roots, structural): eigenvalues of A on the complement of the
    invariant subspace span(V) and on span(V).  ``W``: an orthonormal basis
    of the complement, if known (else from a QR)."""
    N = A.shape[0]
    if V.shape[1] == 0:
        return np.linalg.eigvals(A), np.zeros(0, dtype=complex)
    if W is None:
        Q, _ = np.linalg.qr(np.hstack([V, np.eye(N)]))
        k = V.shape[1]
        V, W = Q[:, :k], Q[:, k:N]
    return np.linalg.eigvals(W.T @ A @ W), np.linalg.eigvals(V.T @ A @ V)


def largest_invariant_part(A: np.ndarray, V: np.ndarray, tolerance: float = INVARIANCE_TOLERANCE) -> np.ndarray:
    """An orthonormal basis of the largest subspace of span(V) (V orthonormal
    columns) that A maps into itself, to ``tolerance`` relative to
    max(1, ‖A‖₂): the fixed point of V ← V·(the right singular vectors of
    (I − VVᵀ)AV with singular value ≤ tolerance), the directions of span(V)
    whose image does not leave it (each pass drops at least one direction;
    the unobservable subspace of (A, Wᵀ), Wonham's V* in ker Wᵀ)."""
    scale = max(1.0, float(np.linalg.norm(A, 2)))
    while V.shape[1]:
        leak = A @ V
        leak = leak - V @ (V.T @ leak)
        _, s, Vt = np.linalg.svd(leak)
        kept = Vt.T[:, s <= tolerance * scale]
        if kept.shape[1] == V.shape[1]:
            return V
        V = V @ kept
    return V


def _stacked_null_and_row_bases(M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``null_and_row_bases`` of each matrix of a stack (count, r, n): the
    right singular vectors Vᵀ (count, n, n) and each one's rank (the
    first rank rows of Vᵀ span its row space, the others its null space)."""
    count, rows, n = M.shape
    if rows == 0:
        return np.broadcast_to(np.eye(n), (count, n, n)), np.zeros(count, dtype=int)
    _, s, Vt = np.linalg.svd(M)
    scale = np.where(s[:, 0] > 0, s[:, 0], 1.0)
    return Vt, np.count_nonzero(s > SUBSPACE_RCOND * scale[:, None], axis=1)


def _split_bases(Vt: np.ndarray, rank: int) -> tuple[np.ndarray, np.ndarray]:
    """(null bases, row bases) as columns, from a stack of Vᵀ of one rank."""
    return Vt[:, rank:].transpose(0, 2, 1), Vt[:, :rank].transpose(0, 2, 1)


def _deflate_invariant(A: np.ndarray, V: np.ndarray, W: np.ndarray, discrete: bool) -> list:
    """For stacks A (count, k, k), V (count, k, c) orthonormal, W its
    orthonormal complement: (roots, structural, residual) per matrix where
    all of span(V) is A-invariant (``largest_invariant_part`` keeps it
    whole) with structural roots (z = 1, or s = 0; ``STRUCTURAL_TOLERANCE``)
    and a residual within ``DEFLATION_TOLERANCE`` — the roots of ``deflate``
    — and None where any of that fails (the general case decides)."""
    count, c = V.shape[0], V.shape[2]
    if c == 0:
        return [(roots, np.zeros(0, dtype=complex), 0.0) for roots in np.linalg.eigvals(A)]
    scale = np.maximum(1.0, np.linalg.norm(A, 2, axis=(1, 2)))
    Vt = V.transpose(0, 2, 1)
    AV = A @ V
    leak = np.linalg.svd(AV - V @ (Vt @ AV), compute_uv=False)
    VAV = (Vt @ A) @ V
    structural = np.linalg.eigvals(VAV)
    distance = np.abs(structural - 1.0) if discrete else np.abs(structural)
    bound = STRUCTURAL_TOLERANCE if discrete else STRUCTURAL_TOLERANCE * scale[:, None]
    residual = (np.linalg.norm(AV - V @ VAV, axis=(1, 2))
                / np.maximum(1.0, np.linalg.norm(A, axis=(1, 2))))
    ok = (np.all(leak <= INVARIANCE_TOLERANCE * scale[:, None], axis=1) & np.all(distance <= bound, axis=1)
          & (residual <= DEFLATION_TOLERANCE))
    roots = np.linalg.eigvals((W.transpose(0, 2, 1) @ A) @ W) if W.shape[2] else np.zeros((count, 0), complex)
    return [(roots[i], structural[i], float(residual[i])) if ok[i] else None for i in range(count)]


MARGINAL_RATE = 1e-6      # 1/s: a largest real part this close to zero is on the boundary
MARGINAL_ABS_Z = 1e-5     # a largest |z| this close to 1 is on the unit circle (eigenvalue round-off near z = 1)


def stability_verdict(value: float, discrete: bool) -> str:
    """``stable``, ``unstable`` or ``marginal`` for a loop's worst root:
    ``value`` its largest |z| (``discrete``) or its largest real part
    (1/s).  Marginal: |value − 1| ≤ MARGINAL_ABS_Z (discrete) or |value| ≤
    MARGINAL_RATE (continuous), a root on the boundary to round-off (e.g.
    an undeflated self-motion of a redundant arm, whose |z| comes out as
    1 ± 1e-6); ``none`` for NaN (no roots but structural ones)."""
    if not np.isfinite(value):
        return "none"
    boundary, tolerance = (1.0, MARGINAL_ABS_Z) if discrete else (0.0, MARGINAL_RATE)
    if abs(value - boundary) <= tolerance:
        return "marginal"
    return "unstable" if value > boundary else "stable"


@dataclass
class Eigenanalysis:
    """Closed-loop eigenvalues at one equilibrium.

    ``roots`` are the eigenvalues of the deflated system, ``structural`` the
    ones on the known invariant subspace (see the module doc).  For a discrete
    loop (``time_step`` h > 0) both are z-plane values; ``s_plane`` gives
    ln(z)/h.  ``max_real_part`` is that of the (s-plane) roots, ``max_abs_z``
    the largest |z| (discrete only).  ``invariant_residual``: the invariant
    subspace's residual (``deflation_residual`` in the JSON);
    ``deflation_skipped``: it exceeded ``DEFLATION_TOLERANCE``, so nothing was
    deflated.  ``damping_lambda``: the λ the controller's damped inverse
    applied at this configuration (0: none; units of the controller's
    ``damping_units``).  ``coupled_directions``: how many candidate
    undriven directions the loop does reach (``deflation_coupled`` in the
    JSON; their roots are among ``roots``).  (An analysis is a record: its
    ``max_real_part`` and ``verdict`` are computed once.)
    """

    roots: np.ndarray
    structural: np.ndarray
    time_step: float = 0.0
    jacobian: np.ndarray | None = None
    invariant_residual: float = 0.0
    deflation_skipped: bool = False
    damping_lambda: float = 0.0
    coupled_directions: int = 0

    @property
    def damping_active(self) -> bool:
        return self.damping_lambda > 0.0

    @property
    def deflation(self) -> str:
        """``deflated`` (every candidate direction), ``partial`` (some
        candidates are reached by the loop: ``coupled_directions``), ``none``
        (nothing to deflate) or ``skipped`` (residual above the tolerance)."""
        if self.deflation_skipped:
            return "skipped"
        if not self.structural.size:
            return "none"
        return "partial" if self.coupled_directions else "deflated"

    @property
    def eigenvalues(self) -> np.ndarray:
        return np.concatenate([self.roots, self.structural])

    @property
    def num_structural(self) -> int:
        return int(self.structural.size)

    @property
    def discrete(self) -> bool:
        return self.time_step > 0

    def to_s_plane(self, z) -> np.ndarray:
        z = np.asarray(z, dtype=complex)
        if not self.discrete:
            return z
        with np.errstate(divide="ignore", invalid="ignore"):      # z = 0 (a delay's roots): −inf
            return np.log(z) / self.time_step

    @property
    def s_plane_roots(self) -> np.ndarray:
        return self.to_s_plane(self.roots)

    @functools.cached_property
    def max_real_part(self) -> float:
        roots = self.s_plane_roots
        return float(np.max(roots.real)) if roots.size else float("nan")

    @property
    def max_abs_z(self) -> float:
        if not self.discrete:
            return float("nan")
        return float(np.max(np.abs(self.roots))) if self.roots.size else float("nan")

    @property
    def stable(self) -> bool:
        """All roots in the open left half plane (inside the unit circle)."""
        if self.discrete:
            return self.max_abs_z < 1.0
        return self.max_real_part < 0.0

    @functools.cached_property
    def verdict(self) -> str:
        """``stable``, ``unstable``, or ``marginal`` when the worst root is on
        the boundary to round-off: the largest real part within
        MARGINAL_RATE of zero, or (discrete) the largest |z| within
        MARGINAL_ABS_Z of 1 (``stability_verdict``)."""
        if abs(self.max_real_part) <= MARGINAL_RATE:
            return "marginal"
        verdict = stability_verdict(self.max_abs_z if self.discrete else self.max_real_part, self.discrete)
        if verdict == "none":           # no roots but structural ones: as ``stable`` says
            return "stable" if self.stable else "unstable"
        return verdict

    def to_json(self) -> dict:
        data = {"eigenvalues": _pairs(self.eigenvalues), "structural_zeros": _pairs(self.structural),
                "max_real_part": self.max_real_part, "deflation": self.deflation,
                "deflation_residual": self.invariant_residual, "deflation_coupled": self.coupled_directions,
                "damping_active": self.damping_active,
                "damping_lambda": self.damping_lambda}
        if self.discrete:
            data["s_plane_eigenvalues"] = _pairs(self.to_s_plane(self.eigenvalues))
            data["max_abs_z"] = self.max_abs_z
        return data


def _sentinel_indices(diagram, fill: Callable, discrete: bool) -> dict:
    """Where each part of the state sits in the stacked state vector: ``fill``
    writes distinct marker values into a scratch context and returns
    {name: markers}; the markers are then found in the stacked vector."""
    context = diagram.CreateDefaultContext()
    markers = fill(context)
    stacked = stacked_state(context, discrete)
    return {name: np.array([int(np.flatnonzero(stacked == v)[0]) for v in values]) for name, values in markers.items()}


def stacked_state(context, discrete: bool) -> np.ndarray:
    """The state the linearization seeds: the continuous state, or every
    discrete group stacked in order."""
    if not discrete:
        return context.get_continuous_state_vector().CopyToVector()
    state = context.get_discrete_state()
    return np.concatenate([state.get_vector(i).CopyToVector() for i in range(state.num_groups())])


def _leave_out_arm_collisions(closed_loop: ClosedLoop, context, diagram_ad) -> int:
    """Filters every contact pair with one of the arm's own collision
    geometries out of the AutoDiffXd diagram's SceneGraph model (before any
    of its contexts exists) and out of ``context`` (the double diagram's:
    a discrete loop's AutoDiffXd context takes its parameters, SceneGraph's
    geometry state among them, from it): the scenario's filter
    (``ContactScenario.add_geometry``, said once by
    ``models.note_arm_collisions``), declared again on the converted
    model so that no pair the AutoDiffXd queries cannot take survives.

    Drake's point-pair penetration in AutoDiffXd supports only a few shape
    pairs (not cylinder–cylinder, box–box, ...); the analysis keeps the pairs
    a contact task needs — the tool against the surfaces, which the
    scenario registers — and the arm's links touch nothing at its
    equilibria (the scenario already filters them against the tool and the
    surfaces, in simulation too).  Returns how many geometries were left out.
    """
    plant, scene_graph = closed_loop.plant, closed_loop.scene_graph
    extras = closed_loop.extras
    scenario = list(extras.get("tool_ids", ())) + list(extras.get("surface_ids", {}).values())
    arm = collision_geometries(plant, exclude=scenario)
    if not arm:
        return 0
    scene_graph_ad = diagram_ad.GetSubsystemByName(scene_graph.get_name())
    declaration = CollisionFilterDeclaration().ExcludeWithin(GeometrySet(arm))
    if scenario:
        declaration.ExcludeBetween(GeometrySet(arm), GeometrySet(scenario))
    scene_graph_ad.collision_filter_manager().Apply(declaration)
    scene_graph.collision_filter_manager(scene_graph.GetMyMutableContextFromRoot(context)).Apply(declaration)
    return len(arm)


class ClosedLoopLinearizer:
    """Linearizes a ``ClosedLoop`` at equilibria (diagram converted once),
    continuous or discrete (see the module doc).  The arm's own collision
    geometries are left out of the converted diagram's contact
    (``_leave_out_arm_collisions``; ``left_out`` says how many)."""

    def __init__(self, closed_loop: ClosedLoop):
        self.closed_loop = closed_loop
        self.diagram = closed_loop.diagram
        self.context = self.diagram.CreateDefaultContext()
        self.plant_context = closed_loop.plant.GetMyContextFromRoot(self.context)
        self.time_step = float(closed_loop.plant.time_step())
        self.discrete = self.time_step > 0
        if self.discrete and self.context.num_continuous_states():
            raise ValueError("a discrete closed loop must not have continuous states")
        self.diagram_ad = self.diagram.ToAutoDiffXd()
        self.left_out = _leave_out_arm_collisions(closed_loop, self.context, self.diagram_ad)
        self.context_ad = self.diagram_ad.CreateDefaultContext()
        if self.discrete:
            self.context_ad.SetTimeStateAndParametersFrom(self.context)
            group_sizes = [self.context.get_discrete_state().get_vector(i).size()
                           for i in range(self.context.num_discrete_state_groups())]
            self._group_offsets = np.concatenate([[0], np.cumsum(group_sizes)]).astype(int)
        self.num_all_states = stacked_state(self.context, self.discrete).size
        if self.num_all_states == 0:
            raise ValueError("the closed loop has no state to linearize")
        self._fixed: dict = {}
        controller = closed_loop.controller
        self._layout = self._find_layout()
        logic = self._layout.get("logic", np.zeros(0, dtype=int))
        self.kept = np.setdiff1d(np.arange(self.num_all_states), logic)
        self.num_states = self.kept.size
        self._seed_gradient = np.zeros((self.num_all_states, self.num_states))    # ∂(stacked state)/∂(kept states)
        self._seed_gradient[self.kept, np.arange(self.num_states)] = 1.0
        # Index sets fixed by the layout, found once (every configuration uses them).
        self._position_indices = np.searchsorted(self.kept, self._layout["q"])
        self._velocity_indices = np.searchsorted(self.kept, self._layout["v"])
        self._other_indices = np.setdiff1d(np.arange(self.num_states),
                                           np.concatenate([self._position_indices, self._velocity_indices]))
        if "integral" in self._layout:
            self._undriven = np.searchsorted(self.kept, self._layout["integral"])
            self._keep_out_of_contact = np.setdiff1d(np.arange(self.num_states), self._undriven)
        self._mappings: dict = {}       # {(id J, id S): (J, S, G)} of the last analyses: root_locus's Conditions reuse G
        kinematics = controller.forward_kinematics
        self._kinematics = kinematics
        self._kinematics_context = kinematics.CreateDefaultContext()
        controller_ad = self.diagram_ad.GetSubsystemByName(closed_loop.controller_system.get_name())
        kinematics_ad = controller_ad.GetSubsystemByName("forward_kinematics")
        self._kinematics_context_ad = kinematics_ad.GetMyContextFromRoot(self.context_ad)
        self._kinematics_ad = kinematics_ad.GetOutputPort("task_state")
        self._jacobian_ad = kinematics_ad.GetOutputPort("jacobian")
        self._orientation_ad = kinematics_ad.GetOutputPort("orientation")
        reference = controller.position_reference
        self._zero_inputs = {self.diagram.get_input_port(i).get_name(): np.zeros(self.diagram.get_input_port(i).size())
                             for i in range(self.diagram.num_input_ports())
                             if self.diagram.get_input_port(i).get_name() != reference}

    # State layout.
    def _find_layout(self) -> dict:
        plant = self.closed_loop.plant
        law = self.closed_loop.controller.force_law
        n = plant.num_positions()
        law_system = self.closed_loop.controller_system

        def fill(context):
            plant_context = plant.GetMyMutableContextFromRoot(context)
            q, v = 1000.0 + np.arange(n), 2000.0 + np.arange(n)
            plant.SetPositionsAndVelocities(plant_context, np.concatenate([q, v]))
            markers = {"q": q, "v": v}
            law_context = law.GetMyMutableContextFromRoot(context) if law_system is not None else None
            if law_context is not None and getattr(law, "has_modes", False):
                logic = np.array([3000.0, 3001.0])
                law_context.SetDiscreteState(law._mode_group, logic)
                markers["logic"] = logic
            if law_context is not None and law.has_integral:
                integral = 4000.0 + np.arange(law.num_directions)
                if law.discrete:
                    law_context.SetDiscreteState(law._integral_group, integral)
                else:
                    law_context.SetContinuousState(integral)
                markers["integral"] = integral
            return markers

        return _sentinel_indices(self.diagram, fill, self.discrete)

    @property
    def position_indices(self) -> np.ndarray:
        """Where q sits among the kept (linearized) states."""
        return self._position_indices

    @property
    def velocity_indices(self) -> np.ndarray:
        return self._velocity_indices

    def full_state(self, state) -> np.ndarray:
        """A kept-state vector placed into the whole stacked state (logic
        states from ``self.logic_state``)."""
        full = np.zeros(self.num_all_states)
        if "logic" in self._layout:
            full[self._layout["logic"]] = self.logic_state
        full[self.kept] = state
        return full

    # The force law's contact mode during linearization: in contact.
    logic_state = np.array([1.0, 0.0])

    def default_state(self, q) -> np.ndarray:
        """Kept state with the plant at q, at rest, everything else zero."""
        state = np.zeros(self.num_states)
        state[self.position_indices] = q
        return state

    # Equilibria.
    def free_space_equilibrium(self, q) -> tuple[np.ndarray, dict, np.ndarray]:
        """State, inputs and task Jacobian of the free-space equilibrium at
        joint angles q: zero velocity, the reference equal to the current
        pose, zero forces and zero null-space inputs."""
        q = np.asarray(q, dtype=float)
        controller = self.closed_loop.controller
        n = controller.num_joints
        state = self.default_state(q)
        x, J = self.task_state(q)
        if controller.position_reference == "desired_joint_state":
            reference = np.concatenate([q, np.zeros(n)])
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
        """Fixes each input port named to its value (no gradient), where it
        differs from the value fixed last (compared by bytes: an unchanged
        input leaves its dependents' caches valid)."""
        for name, value in inputs.items():
            value = np.asarray(value, dtype=float)
            key = value.tobytes()
            if self._fixed.get(name) != key:
                port = self.diagram_ad.GetInputPort(name)
                port.FixValue(self.context_ad, np.array([AutoDiffXd(v) for v in value.reshape(-1)], dtype=object))
                self._fixed[name] = key

    def _set_state(self, state) -> None:
        """Seeds the AutoDiffXd context's state at ``state`` (kept states)
        with the identity gradient over the kept states."""
        full = self.full_state(np.asarray(state, dtype=float))
        seeded = InitializeAutoDiff(full.reshape(-1, 1), self._seed_gradient).reshape(-1)
        if not self.discrete:
            self.context_ad.SetContinuousState(seeded)
            return
        for i in range(len(self._group_offsets) - 1):
            self.context_ad.SetDiscreteState(i, seeded[self._group_offsets[i]:self._group_offsets[i + 1]])

    def _evaluate(self) -> tuple[np.ndarray, np.ndarray]:
        """(residual, A) at the seeded state: ẋ and ∂ẋ/∂x (continuous), or
        x⁺ − x and ∂x⁺/∂x (discrete), over the kept states."""
        if self.discrete:
            values = self.diagram_ad.EvalUniquePeriodicDiscreteUpdate(self.context_ad)
            result = np.concatenate([values.get_vector(i).CopyToVector() for i in range(values.num_groups())])
        else:
            result = self.diagram_ad.EvalTimeDerivatives(self.context_ad).CopyToVector()
        result = result[self.kept]
        value = np.asarray(ExtractValue(result), dtype=float).reshape(-1)
        A = ExtractGradient(result).reshape(self.num_states, self.num_states)
        if self.discrete:
            state = np.asarray(ExtractValue(stacked_state(self.context_ad, True)[self.kept]), dtype=float).reshape(-1)
            value = value - state
        return value, A

    def state_matrix(self, state, inputs: dict) -> np.ndarray:
        """A = ∂ẋ/∂x (continuous) or ∂x⁺/∂x (discrete) of the closed loop at
        (state, inputs), by AutoDiffXd."""
        self._fix_inputs(inputs)
        self._set_state(state)
        return self._evaluate()[1]

    def residual(self, state, inputs: dict) -> np.ndarray:
        """ẋ (continuous) or x⁺ − x (discrete): zero at an equilibrium."""
        self._fix_inputs(inputs)
        self._set_state(state)
        return self._evaluate()[0]

    def drake_linearize(self, state, inputs: dict) -> np.ndarray:
        """The same A from ``pydrake.systems.primitives.Linearize`` (which
        converts the diagram on every call; continuous loops only): a second
        method for tests."""
        if self.discrete:
            raise ValueError("Linearize refuses a loop with several discrete state groups")
        for name, value in inputs.items():
            self.diagram.GetInputPort(name).FixValue(self.context, np.asarray(value, dtype=float))
        self.context.SetContinuousState(np.asarray(state, dtype=float))
        system = Linearize(self.diagram, self.context, input_port_index=InputPortSelection.kNoInput,
                           output_port_index=OutputPortSelection.kNoOutput)
        return system.A()

    def world_selection(self) -> np.ndarray:
        """S in world axes at the last state set: the controller's S, or for
        a tool-fixed constraint frame R S_E Rᵀ there.  (S(θ)'s derivative
        enters A only multiplied by the errors and forces, zero at a
        free-space equilibrium, so this S gives the invariant subspace.)"""
        controller = self.closed_loop.controller
        if not controller.moving_frame:
            return controller.selection
        return controller.world_selection(values_of(self._orientation_ad.Eval(self._kinematics_context_ad)))

    def candidate_subspace(self, J, in_contact: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """(V, W): V (kept states x k) spans the joint directions no feedback
        of the controller reaches, as [δq; 0] and [0; δv] columns; W is an
        orthonormal basis of its complement (S: ``world_selection``).

        Position feedback: G (the controller's, in its joint metric), in
        contact also S⊥J (the wall's stiffness), and the generalized scheme's
        null-space term N = I − J⁺_W J where its z_θ depends on θ (a posture
        or z_θ = α θ_e drives the self-motion); velocity feedback: G, S⊥J
        where the force law damps (k_d > 0) or in contact, and N where z_θ
        depends on θ̇ (the posture, θ_e's rate, the self-motion damping).
        These are candidates: what else reaches them (friction at the tool,
        G's variation with θ times a non-zero θ_e in contact) is found from A
        (``invariant_subspace``)."""
        position_rows, velocity_rows = self._feedback_rows(J, self.world_selection(), in_contact)
        N_q, R_q = null_and_row_bases(position_rows)
        N_v, R_v = null_and_row_bases(velocity_rows)
        V, W = self._place_subspace(N_q[None], R_q[None], N_v[None], R_v[None])
        return V[0], W[0]

    def _feedback_rows(self, J, S, in_contact: bool) -> tuple[np.ndarray, np.ndarray]:
        """The stacked position and velocity feedback rows of
        ``candidate_subspace`` at J, S (their null spaces are the candidates)."""
        controller = self.closed_loop.controller
        G = self.joint_mapping(J, S)
        law = controller.force_law
        contact_rows = (np.eye(S.shape[0]) - S) @ J
        position_rows, velocity_rows = [G], [G]
        posture = self.closed_loop.extras.get("posture") if controller.null_space_inputs else None
        if posture is not None:
            N = null_space_projector(J, None, as_policy(controller.policy).undamped,
                                     joint_metric_factor(controller.joint_metric))
            velocity_rows.append(N)
            if not getattr(posture, "rates_only", False):      # SelfMotionDamping's z_θ = [0; −θ̇]: rates only
                position_rows.append(N)
        if in_contact:
            position_rows.append(contact_rows)
        if in_contact or bool(np.any(law.kd > 0)):
            velocity_rows.append(contact_rows)
        return np.vstack(position_rows), np.vstack(velocity_rows)

    def _place_subspace(self, N_q, R_q, N_v, R_v) -> tuple[np.ndarray, np.ndarray]:
        """(V, W) stacked over configurations (leading axis) from the joint
        null and row bases of the position and velocity rows, placed at the
        kept states' q and v (W: also every other state)."""
        count, N = N_q.shape[0], self.num_states
        nq, rq, nv, rv = N_q.shape[2], R_q.shape[2], N_v.shape[2], R_v.shape[2]
        V = np.zeros((count, N, nq + nv))
        V[:, self.position_indices, :nq] = N_q
        V[:, self.velocity_indices, nq:] = N_v
        others = self._other_indices
        W = np.zeros((count, N, N - nq - nv))
        W[:, self.position_indices, :rq] = R_q
        W[:, self.velocity_indices, rq:rq + rv] = R_v
        W[:, others, rq + rv:] = np.eye(others.size)
        return V, W

    def joint_mapping(self, J, S) -> np.ndarray:
        """G of θ_es = G θ_e for the controller's position mapping at J, S
        (``closed_loop_joint_mapping``, the controller's policy and joint
        metric); those of the last ``analyse_many`` are kept (by the identity
        of J and S), so the Conditions at the same J and S (``root_locus``)
        reuse the ones the subspaces took."""
        known = self._mappings.get((id(J), id(S)))
        if known is not None and known[0] is J and known[1] is S:
            return known[2]
        controller = self.closed_loop.controller
        G = closed_loop_joint_mapping(controller.position_mapping, J, S, controller.policy, controller.joint_metric)
        self._mappings[(id(J), id(S))] = (J, S, G)
        return G

    def invariant_subspace(self, J, in_contact: bool = False, A=None) -> tuple[np.ndarray, np.ndarray | None]:
        """(V, W): the candidate subspace (``candidate_subspace``), or with the
        state matrix ``A`` (over the kept states) its largest A-invariant part
        (``largest_invariant_part``) and W its complement (None when V
        shrank: ``deflate`` completes it)."""
        V, W = self.candidate_subspace(J, in_contact)
        if A is None:
            return V, W
        invariant = largest_invariant_part(A, V)
        return (V, W) if invariant.shape[1] == V.shape[1] else (invariant, None)

    def current_positions(self) -> np.ndarray:
        """The joint angles of the state last set (values)."""
        plant_ad = self.diagram_ad.GetSubsystemByName(self.closed_loop.plant.get_name())
        return values_of(plant_ad.GetPositions(plant_ad.GetMyContextFromRoot(self.context_ad)))

    def analyse(self, A: np.ndarray, J, in_contact: bool = False, q=None) -> Eigenanalysis:
        """Deflated eigenanalysis of A (see the module doc) at the
        configuration q (default: the state last set), with the controller's
        damping there.  Out of contact the force integrator integrates a
        constant (f = f_d = 0 here): its rows are those of a free integrator,
        so its states are deflated too (A is block triangular with them
        last).  (``analyse_many`` at one configuration.)"""
        q = self.current_positions() if q is None else q
        return self.analyse_many([A], [J], in_contact, [q])[0]

    def analyse_many(self, matrices, jacobians, in_contact: bool = False, configurations=None) -> list[Eigenanalysis]:
        """``analyse`` at each (A, J, q), the linear algebra batched over the
        configurations (numpy's stacked SVDs and eigenvalues: the same LAPACK
        calls per matrix, so the same numbers as one at a time).  The batch
        takes the common case — every candidate direction invariant, its roots
        structural, the residual below the guard; for a moving constraint
        frame (S(θ) per configuration) nothing is batched — and
        ``_analyse_one`` the rest.  ``configurations``: joint angles (rad),
        one per A (default: the state last set, for each)."""
        controller = self.closed_loop.controller
        count = len(matrices)
        if configurations is None:
            configurations = [self.current_positions()] * count
        qs = [np.asarray(q, dtype=float) for q in configurations]
        self._mappings = {}             # G per (J, S) of these analyses only
        S = self.world_selection()
        dampings = [controller.singularity_damping(J, S, q) for J, q in zip(jacobians, qs)]
        if controller.moving_frame or count == 0:
            return [self._analyse_one(A, J, in_contact, q, d) for A, J, q, d in zip(matrices, jacobians, qs, dampings)]
        As = np.asarray(matrices, dtype=float).reshape(count, self.num_states, self.num_states)
        rows = [self._feedback_rows(J, S, in_contact) for J in jacobians]
        bases = [_stacked_null_and_row_bases(np.array([r[k] for r in rows])) for k in (0, 1)]
        free_space = not in_contact and "integral" in self._layout
        results: list = [None] * count
        for ranks in sorted(set(zip(bases[0][1].tolist(), bases[1][1].tolist()))):
            group = np.flatnonzero((bases[0][1] == ranks[0]) & (bases[1][1] == ranks[1]))
            (Vq, Wq), (Vv, Wv) = (_split_bases(bases[k][0][group], ranks[k]) for k in (0, 1))
            V, W = self._place_subspace(Vq, Wq, Vv, Wv)
            A = As[group]
            free = np.zeros((group.size, 0), dtype=complex)
            if free_space:
                undriven, keep = self._undriven, self._keep_out_of_contact
                free = np.diagonal(A, axis1=1, axis2=2)[:, undriven].astype(complex)
                off = np.flatnonzero(~np.any(W[:, undriven] != 0.0, axis=(0, 1)))    # W's columns off them
                A, V, W = A[:, keep][:, :, keep], V[:, keep], W[:, keep][:, :, off]
            fast = _deflate_invariant(A, V, W, self.discrete)
            for j, (i, done) in enumerate(zip(group, fast)):
                if done is None:
                    results[i] = self._analyse_one(matrices[i], jacobians[i], in_contact, qs[i], dampings[i])
                    continue
                roots, structural, residual = done
                results[i] = Eigenanalysis(roots, np.concatenate([structural, free[j]]), self.time_step,
                                           jacobians[i], residual, False, dampings[i], 0)
        return results

    def _analyse_one(self, A: np.ndarray, J, in_contact: bool, q, damping: float) -> Eigenanalysis:
        """``analyse`` at one configuration, every case (candidate directions
        the loop reaches, invariant parts that move, the residual guard)."""
        V, W = self.candidate_subspace(J, in_contact)
        free = np.zeros(0, dtype=complex)
        if not in_contact and "integral" in self._layout:
            undriven, keep = self._undriven, self._keep_out_of_contact
            free = np.diag(A)[undriven].astype(complex)
            A, V = A[np.ix_(keep, keep)], V[keep]
            W = W[np.ix_(keep, np.flatnonzero(~np.any(W[undriven] != 0.0, axis=0)))]    # columns off them
        candidates = V.shape[1]
        invariant = largest_invariant_part(A, V)
        if invariant.shape[1] and not self._structural(np.linalg.eigvals(invariant.T @ A @ invariant), A):
            invariant = invariant[:, :0]      # invariant but moving (a null-space posture's own modes): driven
        if invariant.shape[1] < candidates:
            V, W = invariant, None
        residual, skipped = 0.0, False
        if V.shape[1]:
            residual = float(np.linalg.norm(A @ V - V @ (V.T @ A @ V)) / max(1.0, np.linalg.norm(A)))
            if residual > DEFLATION_TOLERANCE:    # (cannot happen after largest_invariant_part; kept as a guard)
                V, W, skipped = V[:, :0], None, True
        roots, structural = deflate(A, V, W)
        return Eigenanalysis(roots, np.concatenate([structural, free]), self.time_step, J, residual, skipped,
                             damping, candidates - invariant.shape[1])

    def _structural(self, eigenvalues, A) -> bool:
        """Whether every eigenvalue is a structural root: z = 1 (discrete) or
        s = 0 (continuous), to ``STRUCTURAL_TOLERANCE`` (relative to
        max(1, ‖A‖) for s; a defective pair is exact only to √ε)."""
        if self.discrete:
            return bool(np.all(np.abs(eigenvalues - 1.0) <= STRUCTURAL_TOLERANCE))
        return bool(np.all(np.abs(eigenvalues) <= STRUCTURAL_TOLERANCE * max(1.0, float(np.linalg.norm(A, 2)))))

    def eigenanalysis(self, q) -> Eigenanalysis:
        """Closed-loop eigenvalues of the free-space equilibrium at q
        (``free_space_matrix``, then ``analyse``)."""
        A, J = self.free_space_matrix(q)
        return self.analyse(A, J, q=q)

    def free_space_matrix(self, q) -> tuple[np.ndarray, np.ndarray]:
        """(A, J): the state matrix of the free-space equilibrium at joint
        angles q (rad) and the task Jacobian there.

        The reference x_d = x(q) and J are read off the converted diagram's
        own kinematics block (its values), whose cached result the linearization
        then reuses: one kinematics pass per configuration."""
        controller = self.closed_loop.controller
        n, m = controller.num_joints, controller.task_size
        self._set_state(self.default_state(q))
        kinematics = self._kinematics_ad.Eval(self._kinematics_context_ad)
        J = values_of(self._jacobian_ad.Eval(self._kinematics_context_ad)).reshape(m, n)
        if controller.position_reference == "desired_joint_state":
            reference = np.concatenate([np.asarray(q, dtype=float), np.zeros(n)])
        else:
            reference = np.concatenate([values_of(kinematics[:m]), np.zeros(m)])
        self._fix_inputs({controller.position_reference: reference, **self._zero_inputs})
        return self._evaluate()[1], J


@dataclass
class RootLocus:
    """Eigenvalues of a closed loop over a sweep of configurations."""

    scheme: str
    configurations: np.ndarray            # joint angles, rad, one row each
    analyses: list = field(default_factory=list)
    conditions: list = field(default_factory=list)     # KinematicStabilityConditions, if asked for
    damping_units: str | None = None                   # of each analysis' damping_lambda

    @property
    def max_real_parts(self) -> np.ndarray:
        return np.array([a.max_real_part for a in self.analyses])

    def to_json(self, theta1_deg: float | None = None, theta2_deg: Sequence[float] | None = None, *,
                robot: str | None = None, joint: str | None = None,
                joint_values_deg: Sequence[float] | None = None,
                configuration_deg: Sequence[Sequence[float]] | None = None) -> dict:
        """The JSON of a locus.  ``theta1_deg``, ``theta2_deg``: a two-link
        θ2 sweep's fields (the paper's figures).  ``robot``, ``joint`` (its
        name), ``joint_values_deg``: a sweep of any joint of any arm, with
        ``configuration_deg`` every joint's angle per point (degrees;
        default: ``configurations`` converted).  Both may be given: a
        two-link θ2 sweep then has every field."""
        general = {}
        if robot is not None:
            configuration_deg = np.degrees(self.configurations) if configuration_deg is None else configuration_deg
            general = {"robot": str(robot), "joint": str(joint),
                       "joint_values_deg": np.asarray(joint_values_deg, dtype=float).reshape(-1).tolist(),
                       "configuration_deg": np.asarray(configuration_deg, dtype=float).tolist()}
        theta = {} if theta1_deg is None else {"theta1_deg": float(theta1_deg),
                                               "theta2_deg": np.asarray(theta2_deg, dtype=float).reshape(-1).tolist()}
        return {
            "scheme": self.scheme,
            **general,
            **theta,
            **analyses_json(self.analyses, self.damping_units),
            **({"condition_I": [c.condition_I for c in self.conditions],
                "condition_II": [c.condition_II for c in self.conditions]} if self.conditions else {}),
        }


def _pairs(values) -> list:
    """[[re, im], ...] of complex values as plain floats (one list per
    analysis for a list of equally long arrays), built by numpy in one go."""
    values = np.asarray(values, dtype=complex)
    return np.stack([values.real, values.imag], axis=-1).tolist()


def _pairs_each(arrays) -> list:
    """``_pairs`` of each array: one stacked conversion when they are all
    the same length."""
    if len({a.size for a in arrays}) <= 1:
        return _pairs(np.array(arrays, dtype=complex))
    return [_pairs(a) for a in arrays]


def analyses_json(analyses, damping_units: str | None = None) -> dict:
    """Per-configuration lists of each ``Eigenanalysis.to_json`` key and of
    the verdicts (``verdicts``: ``Eigenanalysis.verdict``), plus
    ``time_step``, the units of ``damping_lambda`` (if given) and the notes
    of ``damping_summary`` and ``deflation_summary`` (null when there is
    nothing to say).  Built column by column (the same values as
    ``to_json`` per analysis)."""
    if not analyses:
        data = {"eigenvalues": [], "structural_zeros": [], "max_real_part": []}
    else:
        eigenvalues = [a.eigenvalues for a in analyses]
        data = {"eigenvalues": _pairs_each(eigenvalues), "structural_zeros": _pairs_each([a.structural for a in analyses]),
                "max_real_part": [a.max_real_part for a in analyses],
                "deflation": [a.deflation for a in analyses],
                "deflation_residual": [a.invariant_residual for a in analyses],
                "deflation_coupled": [a.coupled_directions for a in analyses],
                "damping_active": [a.damping_active for a in analyses],
                "damping_lambda": [a.damping_lambda for a in analyses]}
        if analyses[0].discrete:
            data["s_plane_eigenvalues"] = _pairs_each([a.to_s_plane(e) for a, e in zip(analyses, eigenvalues)])
            data["max_abs_z"] = [a.max_abs_z for a in analyses]
    data["verdicts"] = [a.verdict for a in analyses]      # stable, marginal or unstable per configuration
    data["time_step"] = analyses[0].time_step if analyses else 0.0
    if damping_units is not None:
        data["damping_lambda_units"] = damping_units
    data["damping_note"] = damping_summary(analyses, damping_units)
    data["deflation_note"] = deflation_summary(analyses)
    return data


def damping_summary(analyses, units: str | None = None) -> str | None:
    """One line saying where the singularity policy's damping acted, or None
    where it acted nowhere."""
    lambdas = np.array([a.damping_lambda for a in analyses], dtype=float)
    active = int(np.count_nonzero(lambdas > 0))
    if not active:
        return None
    unit = f" {units}" if units else ""
    return (f"damping acted at {active} of {counted(lambdas.size, 'configuration')} (λ up to {lambdas.max():.3g}{unit}); "
            "the paper's undamped law differs there")


def deflation_summary(analyses) -> str | None:
    """One line saying where candidate undriven directions turned out to be
    reached by the loop (their roots stay among the roots) or deflation was
    skipped, or None."""
    notes = []
    coupled = [a for a in analyses if a.coupled_directions]
    if coupled:
        notes.append(f"at {len(coupled)} of {len(analyses)} configurations {sum(a.coupled_directions for a in coupled)} "
                     "joint directions that no feedback of the controller reaches are still reached by the loop "
                     "(friction at the tool, G(θ)'s change times a non-zero θ_e, a null-space posture's own modes): "
                     "not deflated, their roots are among the roots")
    skipped = [a for a in analyses if a.deflation_skipped]
    if skipped:
        worst = max(a.invariant_residual for a in skipped)
        notes.append(f"deflation skipped at {len(skipped)} of {counted(len(analyses), 'configuration')}: the joint directions "
                     f"no feedback reaches are not invariant under the loop (residual up to {worst:.2g} > "
                     f"{DEFLATION_TOLERANCE:g}), so their structural roots stay among the roots")
    return "; ".join(notes) or None


PARALLEL_LOCUS_MIN = 400        # configurations per worker below which forking costs more than it saves

# A root-locus worker's linearizer: (what it was built from, the linearizer), built at its first chunk.
_WORKER_LINEARIZER = (None, None)


def _linearize_chunk(rebuild, configurations) -> list:
    """[(A, J, S)] at each configuration (a worker's share) of the
    linearizer ``rebuild.linearizer()`` builds (once per worker)."""
    global _WORKER_LINEARIZER
    if _WORKER_LINEARIZER[0] is not rebuild:
        _WORKER_LINEARIZER = (rebuild, rebuild.linearizer())
    linearizer = _WORKER_LINEARIZER[1]
    out = []
    for q in configurations:
        A, J = linearizer.free_space_matrix(q)
        out.append((A, J, linearizer.world_selection()))
    return out


def _linearize_on_workers(rebuild, configurations, workers: int, progress) -> list:
    """``_linearize_chunk`` of the whole sweep, in ``workers`` contiguous
    chunks on worker processes (``rebuild``, a picklable value, sent to each
    worker, which builds its own linearizer from it: any start method), in
    order."""
    from hybrid_drake.runs import run_all

    chunks = [c for c in np.array_split(configurations, 4 * workers) if len(c)]
    results = [None] * len(chunks)
    done = 0

    def keep(index, linearized):
        nonlocal done
        results[index] = linearized
        done += len(linearized)
        if progress is not None:
            progress(done, len(configurations))

    run_all(_linearize_chunk, chunks, keep, workers=workers, shared=rebuild)
    return [item for chunk in results for item in chunk]


def root_locus(linearizer: ClosedLoopLinearizer, configurations: Iterable[Sequence[float]],
               progress: Callable[[int, int], None] | None = None, conditions: bool = False,
               workers: int = 1, rebuild=None) -> RootLocus:
    """Eigenanalysis at each configuration (joint angles, rad); with
    ``conditions``, also the paper's Conditions I and II for the scheme's
    joint mapping there.  Each configuration is linearized in turn
    (``free_space_matrix``); the analyses (``analyse_many``) and the
    Conditions (``kinematic_stability_conditions_many``) of the whole sweep
    then run batched — except for a moving constraint frame, whose S(θ)
    each configuration's own state gives: analysed as it is linearized.
    ``workers`` > 1 and ``rebuild`` (a picklable value whose
    ``linearizer()`` builds the same linearizer: ``reproduce.FreeSpaceLoop``):
    the linearizations of a sweep of at least ``PARALLEL_LOCUS_MIN``
    configurations per worker run on worker processes (the same matrices;
    a moving frame's sweep stays in this one)."""
    configurations = np.atleast_2d(np.asarray(list(configurations), dtype=float))
    controller = linearizer.closed_loop.controller
    result = RootLocus(controller.scheme, configurations, damping_units=controller.damping_units)
    matrices, jacobians, selections = [], [], []
    if (workers > 1 and rebuild is not None and not controller.moving_frame
            and len(configurations) >= PARALLEL_LOCUS_MIN * workers):
        for A, J, S in _linearize_on_workers(rebuild, configurations, workers, progress):
            matrices.append(A)
            jacobians.append(J)
            selections.append(S)
    else:
        for i, q in enumerate(configurations):
            A, J = linearizer.free_space_matrix(q)
            matrices.append(A)
            jacobians.append(J)
            selections.append(linearizer.world_selection())
            if controller.moving_frame:
                result.analyses.append(linearizer.analyse(A, J, q=q))
            if progress is not None:
                progress(i + 1, len(configurations))
    if not controller.moving_frame:
        result.analyses = linearizer.analyse_many(matrices, jacobians, False, configurations)
    if conditions:
        groups = ([[i] for i in range(len(selections))] if controller.moving_frame    # S(θ) per configuration
                  else [list(range(len(selections)))])
        for at in groups:
            S = selections[at[0]]
            result.conditions.extend(kinematic_stability_conditions_many(
                [linearizer.joint_mapping(jacobians[i], S) for i in at], [jacobians[i] for i in at], S,
                policy=controller.policy, joint_metric=controller.joint_metric))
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


def theorem_residuals(P, A, rcond: float = DEFAULT_RCOND, joint_metric=None) -> dict:
    """Appendix A's Theorems I–III (and P⁺ = P) as residual norms; a theorem
    whose hypothesis fails (R(PA) ≠ R(P), R(A) ≠ R(P)) has residual None.
    (PA)⁺ is the controller's: in the joint metric W = RᵀR (``joint_metric``;
    None: Euclidean) (PA)⁺_W = R⁻¹(P A R⁻¹)⁺, threshold relative to
    σ_max(A R⁻¹), as the mappings' (SJ)⁺_W.  The theorems hold in any joint
    metric: they are the Euclidean theorems for A R⁻¹, whose range is A's."""
    P = np.asarray(P, dtype=float)
    A = np.asarray(A, dtype=float)
    factor = joint_metric_factor(joint_metric)
    B = A if factor is None else A @ factor[1]
    PA_plus = pseudoinverse(P @ B, rcond, largest_singular_value(B))
    if factor is not None:
        PA_plus = factor[1] @ PA_plus
    rank_P = numerical_rank(P, rcond)

    def same_range(B):
        return numerical_rank(B, rcond) == rank_P == numerical_rank(np.hstack([B, P]), rcond)

    return {
        "theorem_I": float(np.linalg.norm(PA_plus @ P - PA_plus)),
        "theorem_II": float(np.linalg.norm(P @ A @ PA_plus - P)) if same_range(P @ A) else None,
        "theorem_III": float(np.linalg.norm(A @ PA_plus - P)) if same_range(A) else None,
        "projection_pseudoinverse": float(np.linalg.norm(pseudoinverse(P, rcond) - P)),
    }


DIVERGED_RESIDUAL = 1e6      # of the first residual: Newton has left the equilibrium's basin


def solve_equilibrium(linearizer: ClosedLoopLinearizer, state, inputs: dict, tolerance: float = 1e-9,
                      max_iterations: int = 40, with_matrix: bool = False):
    """Newton's method on the residual r(x) = ẋ (continuous) or x⁺ − x
    (discrete) from ``state``, each step the minimum-norm solution of
    (∂r/∂x) δx = −r with the Jacobian from the AutoDiffXd linearization (so a
    manifold of equilibria keeps the starting value along it).  Raises
    ``NoEquilibriumError`` (a ValueError) if it does not converge.  ``with_matrix``: returns (x, A),
    A the state matrix at x (``state_matrix``), from the last evaluation."""
    x = np.asarray(state, dtype=float).copy()
    linearizer._fix_inputs(inputs)
    scale = None
    identity = np.eye(linearizer.num_states) if linearizer.discrete else 0.0
    for _ in range(max_iterations):
        linearizer._set_state(x)
        residual, A = linearizer._evaluate()
        scale = scale or max(1.0, np.max(np.abs(residual)))
        if np.max(np.abs(residual)) < tolerance * scale:
            return (x, A) if with_matrix else x
        if np.max(np.abs(residual)) > DIVERGED_RESIDUAL * scale:
            break                                   # Newton is running away: no equilibrium near here
        if not np.all(np.isfinite(residual)) or not np.all(np.isfinite(A)):
            break                                   # diverged: Newton left the region the loop is defined in
        try:
            x = x - np.linalg.lstsq(A - identity, residual, rcond=1e-12)[0]
        except np.linalg.LinAlgError:               # (the SVD of a non-finite step)
            break
    largest = float(np.max(np.abs(residual)))
    raise NoEquilibriumError(f"no equilibrium found near the start (residual {largest:.2e})", residual=largest)
