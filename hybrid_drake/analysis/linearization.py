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

The roots are deflated of the structural ones (``deflation``: the joint
directions no feedback reaches, cut down to their largest A-invariant part)
and kept as records (``eigenanalysis``); where each part of the state sits
is ``state_layout``'s, equilibria ``equilibrium``'s.

Each analysis also records the λ with which the controller's singularity
policy damped its inverse there (``damping_lambda``, 0: the paper's
undamped law; ``damping_summary``), since a damped mapping is not the law of
the paper's Eq. 57.

Also here: Appendix A's Theorems I–III as numerical checks
(``theorem_residuals``; the sufficient Conditions I and II, Eqs. 37–39,
44–56, are the stability monitor's: ``blocks.stability_monitor``).
"""

from __future__ import annotations

from typing import Callable, Iterable, Sequence

import numpy as np
from pydrake.autodiffutils import AutoDiffXd, ExtractGradient, ExtractValue, InitializeAutoDiff
from pydrake.geometry import CollisionFilterDeclaration, GeometrySet
from pydrake.systems.primitives import Linearize
from pydrake.systems.framework import InputPortSelection, OutputPortSelection

from hybrid_drake.diagrams import ClosedLoop
from hybrid_drake.models import collision_geometries
from hybrid_drake.blocks.mappings import joint_metric_factor, numerical_rank, pseudoinverse, values_of
from hybrid_drake.blocks.pseudoinverse import DEFAULT_RCOND, largest_singular_value
from hybrid_drake.blocks.stability_monitor import kinematic_stability_conditions_many
from hybrid_drake.analysis.deflation import StructuralDeflation
from hybrid_drake.analysis.eigenanalysis import Eigenanalysis, RootLocus
from hybrid_drake.analysis.state_layout import StateLayout, stacked_state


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
        self.layout = StateLayout(closed_loop, self.context, self.discrete)
        self.kept, self.num_states = self.layout.kept, self.layout.num_states
        self.num_all_states = self.layout.num_all_states
        self.deflation = StructuralDeflation(closed_loop, self.layout, self.time_step)
        self._fixed: dict = {}
        controller = closed_loop.controller
        kinematics = controller.forward_kinematics
        self._kinematics = kinematics
        self._kinematics_context = kinematics.CreateDefaultContext()
        controller_ad = self.diagram_ad.GetSubsystemByName(closed_loop.controller_system.get_name())
        kinematics_ad = controller_ad.GetSubsystemByName(kinematics.get_name())     # the handle's block, converted
        self._kinematics_context_ad = kinematics_ad.GetMyContextFromRoot(self.context_ad)
        self._kinematics_ad = kinematics_ad.GetOutputPort("task_state")
        self._jacobian_ad = kinematics_ad.GetOutputPort("jacobian")
        self._orientation_ad = kinematics_ad.GetOutputPort("orientation")
        reference = controller.position_reference
        self._zero_inputs = {self.diagram.get_input_port(i).get_name(): np.zeros(self.diagram.get_input_port(i).size())
                             for i in range(self.diagram.num_input_ports())
                             if self.diagram.get_input_port(i).get_name() != reference}


    # State layout (``StateLayout``).
    @property
    def position_indices(self) -> np.ndarray:
        """Where q sits among the kept (linearized) states."""
        return self.layout.position_indices

    @property
    def velocity_indices(self) -> np.ndarray:
        return self.layout.velocity_indices

    def full_state(self, state) -> np.ndarray:
        """A kept-state vector placed into the whole stacked state."""
        return self.layout.full_state(state)

    def default_state(self, q) -> np.ndarray:
        """Kept state with the plant at q, at rest, everything else zero."""
        return self.layout.default_state(q)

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
        seeded = InitializeAutoDiff(full.reshape(-1, 1), self.layout.seed_gradient).reshape(-1)
        if not self.discrete:
            self.context_ad.SetContinuousState(seeded)
            return
        for i in range(len(self.layout.group_offsets) - 1):
            self.context_ad.SetDiscreteState(i, seeded[self.layout.group_offsets[i]:self.layout.group_offsets[i + 1]])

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


    # Deflation (``StructuralDeflation``), at the selection of the state last set.
    def candidate_subspace(self, J, in_contact: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """``StructuralDeflation.candidate_subspace`` at J and this state's S."""
        return self.deflation.candidate_subspace(J, self.world_selection(), in_contact)

    def invariant_subspace(self, J, in_contact: bool = False, A=None) -> tuple[np.ndarray, np.ndarray | None]:
        """``StructuralDeflation.invariant_subspace`` at J and this state's S."""
        return self.deflation.invariant_subspace(J, self.world_selection(), in_contact, A)

    def joint_mapping(self, J, S) -> np.ndarray:
        """G of θ_es = G θ_e (``StructuralDeflation.joint_mapping``)."""
        return self.deflation.joint_mapping(J, S)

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
        """``StructuralDeflation.analyse_many`` at each (A, J, q), S that of
        the state last set; ``configurations``: joint angles (rad), one per A
        (default: the state last set, for each)."""
        if configurations is None:
            configurations = [self.current_positions()] * len(matrices)
        return self.deflation.analyse_many(matrices, jacobians, self.world_selection(), in_contact, configurations)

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

