"""Stability of a contact task: closed-loop eigenvalues in contact.

For ``samples`` points along the task's path, the closed loop (the
environment's compliance, the sensor filter and the force integrator in it)
is brought to equilibrium by Newton's method on Drake's own linearization and
linearized there.  With ``time_step`` h > 0 (the default, 1 ms) it is the
discrete loop exactly as ``simulate`` builds and steps it — same plant,
contact, sensor and controller diagram, same delays — and the eigenvalues are
z-plane values (stable: |z| < 1); with h = 0 the continuous loop (hydroelastic
contact only).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from hybrid_drake.analysis.linearization import (ClosedLoopLinearizer, Eigenanalysis, NoEquilibriumError, analyses_json,
                                                 solve_equilibrium)
from hybrid_drake.diagrams import BuildClosedLoop, HybridGains, MakeArmPlant, check_constraint_frame
from hybrid_drake.blocks.kinematics import UnreachableError, inverse_kinematics
from hybrid_drake.blocks.null_space import posture_matrices
from hybrid_drake.blocks.pseudoinverse import SingularityPolicy
from hybrid_drake.tasks.scenarios import sphere_penetration
from hybrid_drake.tasks.contact_tasks import Task, loop_options, task_gains, tool_frame_selection


@dataclass
class ContactStability:
    """In-contact eigenanalysis along a task's path."""

    task: Task
    scheme: str
    path_positions: np.ndarray            # tangential offsets s (m)
    configurations: list = field(default_factory=list)   # joint angles (rad)
    states: list = field(default_factory=list)           # full equilibrium states
    analyses: list = field(default_factory=list)
    damping_units: str | None = None       # of each analysis' damping_lambda

    @property
    def max_real_parts(self) -> np.ndarray:
        return np.array([a.max_real_part for a in self.analyses])

    @property
    def max_abs_z(self) -> np.ndarray:
        return np.array([a.max_abs_z for a in self.analyses])

    def to_json(self) -> dict:
        return {
            "robot": self.task.robot, "scheme": self.scheme, "task": self.task.name,
            "force": self.task.force, "contact": self.task.scenario.contact.name,
            "path_position_m": self.path_positions.tolist(),
            "configurations": [np.asarray(q).tolist() for q in self.configurations],
            **analyses_json(self.analyses, self.damping_units),
        }


class ContactLinearizer:
    """A task's closed loop in contact (continuous, or discrete at
    ``time_step`` as simulated), converted once.  With ``movable``, the wall's
    placement is a parameter of the converted diagram's context, so
    ``touch_at`` moves it to any configuration without building again."""

    def __init__(self, task: Task, scheme: str, gains: HybridGains | None = None, time_step: float = 1e-3,
                 policy: SingularityPolicy | None = None, movable: bool = False, z_theta: str = "posture",
                 constraint_frame: str = "world"):
        self.task = self.nominal = task
        self.scenario = dataclasses.replace(task.scenario, movable_surfaces=True) if movable else task.scenario
        moving = check_constraint_frame(constraint_frame) == "end_effector"
        self.loop = BuildClosedLoop(scheme, tool_frame_selection(task) if moving else task.selection,
                                    gains or task_gains(task.arm), robot=task.arm,
                                    time_step=time_step, environment=self.scenario, policy=policy,
                                    constraint_frame=constraint_frame, **loop_options(task, z_theta))
        self.linearizer = ClosedLoopLinearizer(self.loop)
        self.frame, self.axes = task.arm.end_effector, task.arm.task_axes
        self.arm = MakeArmPlant(task.arm)

    def touch_at(self, q) -> None:
        """Moves the task's wall so that the tool touches it at joint angles
        q (``Task.touching_at``: same normal and force), in the converted
        diagram's context, and the generalized scheme's posture θ_ref to the
        task's start there."""
        self.task = self.nominal.touching_at(q, self.arm, self.frame)
        diagram_ad, context_ad = self.linearizer.diagram_ad, self.linearizer.context_ad
        plant_ad = diagram_ad.GetSubsystemByName(self.loop.plant.get_name())
        self.scenario.place_surface(plant_ad, plant_ad.GetMyMutableContextFromRoot(context_ad),
                                                   self.task.scenario.surfaces[0])
        if "posture" in self.loop.extras:
            affine = diagram_ad.GetSubsystemByName("posture").GetSubsystemByName("posture_affine")
            D, y0 = posture_matrices(self.task.q0)
            affine.UpdateCoefficients(affine.A(), affine.B(), affine.f0(), affine.C(), D, y0)

    def references(self, s: float) -> dict:
        """Constant references at arc length s along the task's path: x_d on
        the surface, zero velocity, f_d along the normal."""
        controller = self.loop.controller
        x_d = self.task.origin + self.task.path_offset(s)[0]
        m = x_d.size
        inputs = {"desired_force": self.task.force * self.task.normal}
        if self.loop.diagram.HasInputPort("desired_joint_state"):      # Zhang–Paul's, or z_θ = θ_e's
            q_d = inverse_kinematics(self.arm, [x_d], self.task.q0, self.frame, self.axes)[0]
            inputs["desired_joint_state"] = np.concatenate([q_d, np.zeros(q_d.size)])
        if self.loop.diagram.HasInputPort("desired_task_state"):
            inputs["desired_task_state"] = np.concatenate([x_d, np.zeros(m)])
        for name in controller.null_space_inputs:
            if self.loop.diagram.HasInputPort(name):
                inputs[name] = np.zeros(self.loop.diagram.GetInputPort(name).size())
        return inputs

    def initial_guess(self, s: float, q_start) -> np.ndarray:
        """The tip pressed to the depth at which the contact law gives f_d,
        at rest, the sensor reading f_d, the integrals zero (kept states)."""
        material = self.task.scenario.surfaces[0].material
        depth = sphere_penetration(self.task.force, material, self.task.scenario.tool.radius)
        if self.task.scenario.contact.model == "point":
            depth = self.task.force / self.task.scenario.point_stiffness
        target = self.task.origin + self.task.path_offset(s)[0] + depth * self.task.normal
        q = inverse_kinematics(self.arm, [target], q_start, self.frame, self.axes)[0]
        linearizer = self.linearizer
        context = self.loop.diagram.CreateDefaultContext()
        plant = self.loop.plant
        plant.SetPositionsAndVelocities(plant.GetMyMutableContextFromRoot(context), np.concatenate([q, 0 * q]))
        sensor_filter = self.loop.extras["sensor_filter"]
        f = self.task.force * self.task.normal
        filter_context = sensor_filter.GetMyMutableContextFromRoot(context)
        if linearizer.discrete:
            filter_context.SetDiscreteState(f)
        else:
            filter_context.SetContinuousState(f)
        from hybrid_drake.analysis.linearization import stacked_state

        return stacked_state(context, linearizer.discrete)[linearizer.kept]

    def analyse(self, s: float, q_start) -> tuple[np.ndarray, Eigenanalysis]:
        """(equilibrium state, eigenanalysis) at arc length s, Newton's method
        started from the pressed pose nearest ``q_start``.  Raises
        ``NoEquilibriumError`` where there is none: Newton's method fails, or
        the pressed tip (or x_d) is out of the arm's reach."""
        try:
            inputs = self.references(s)
            guess = self.initial_guess(s, q_start)
        except UnreachableError as error:
            raise NoEquilibriumError(f"no equilibrium: the pressed tip is out of reach ({error})") from error
        state, A = solve_equilibrium(self.linearizer, guess, inputs, with_matrix=True)
        q = state[self.linearizer.position_indices]
        _, J = self.linearizer.task_state(q)
        return state, self.linearizer.analyse(A, J, in_contact=True, q=q)


def contact_stability(task: Task, scheme: str, samples: int = 11, gains: HybridGains | None = None,
                      slide: float | None = None, progress=None, time_step: float = 1e-3,
                      policy: SingularityPolicy | None = None, z_theta: str = "posture",
                      constraint_frame: str = "world") -> ContactStability:
    """Eigenvalues at ``samples`` equilibria spread over ``slide`` metres of
    the wall (default: the task's own path; a task that holds one point, as
    approach does, has one equilibrium), of the loop at ``time_step``, with
    the task's constraint frame fixed in the world or moving with the tool
    (``constraint_frame``, as ``build_task_simulation``)."""
    if samples < 1:
        raise ValueError(f"--samples must be at least 1, got {samples}")
    analysis = ContactLinearizer(task, scheme, gains, time_step, policy, z_theta=z_theta, constraint_frame=constraint_frame)
    slide = task.slide if slide is None else slide
    positions = np.linspace(0.0, slide, samples) if slide > 0 else np.zeros(1)
    samples = positions.size
    result = ContactStability(task, scheme, positions, damping_units=analysis.loop.controller.damping_units)
    q = task.q0
    for i, s in enumerate(positions):
        state, eigen = analysis.analyse(s, q)
        q = state[analysis.linearizer.position_indices]
        result.configurations.append(q.copy())
        result.states.append(state)
        result.analyses.append(eigen)
        if progress is not None:
            progress(i + 1, samples)
    return result
