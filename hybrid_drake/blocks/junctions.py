"""Summing junctions of the block diagrams: the errors x_d − x, θ_d − θ, f_d − f.

The linear junctions are ``LinearBlock``s (Drake's C++ ``Multiplexer`` and
``MatrixGain`` behind ports named for the signals); the matrices are built by
the plain functions below.  Task rows with orientation need the one
nonlinear junction, ``PoseErrorJunction``.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem_
from pydrake.systems.scalar_conversion import TemplateSystem

from hybrid_drake.blocks._template import SCALAR_TYPES
from hybrid_drake.blocks.axes import task_axis_indices
from hybrid_drake.blocks.kinematics import task_error
from hybrid_drake.blocks.linear_blocks import LinearBlock


def error_matrix(size: int) -> np.ndarray:
    """[I, −I]: error = desired − measured."""
    return np.hstack([np.eye(size), -np.eye(size)])


def force_signal_matrix(task_size: int) -> np.ndarray:
    """[f_d; f_e; ẋ_e] = [f_d; f_d − f; −ẋ] from [f_d; f; x; ẋ]."""
    m = task_size
    I, Z = np.eye(m), np.zeros((m, m))
    return np.block([[I, Z, Z, Z], [I, -I, Z, Z], [Z, Z, Z, -I]])


def ErrorJunction(size: int, name: str = "error_junction"):
    """error = desired − measured, e.g. [x_e; ẋ_e] = [x_d − x; ẋ_d − ẋ]
    (Figure 1) or [θ_e; θ̇_e] (Figure 2).

    .. pydrake_system::

        name: ErrorJunction
        input_ports:
        - desired
        - measured
        output_ports:
        - error
    """
    return LinearBlock(name, [("desired", size), ("measured", size)], "error", error_matrix(size))


def ForceErrorJunction(task_size: int, name: str = "force_error"):
    """The force path's Cartesian signals, stacked:
    [f_d; f_e; ẋ_e] = [f_d; f_d − f; −ẋ].

    f_d is the feedforward, f_e the force error of Eq. 5 and −ẋ the
    velocity error (the desired velocity of a force-controlled direction is
    zero) on which the force law adds active damping.  f is the force the
    end effector exerts on the environment, in the task axes.

    .. pydrake_system::

        name: ForceErrorJunction
        input_ports:
        - desired_force
        - measured_force
        - task_state
        output_ports:
        - force_signal
    """
    m = int(task_size)
    return LinearBlock(name, [("desired_force", m), ("measured_force", m), ("task_state", 2 * m)],
                       "force_signal", force_signal_matrix(m))


def pose_error(desired, measured, R_WE, task_axes) -> np.ndarray:
    """[x_e; ẋ_e]: desired − measured, except the rotational rows of x_e,
    which are the rotation vector of R_d R_WEᵀ (world axes; R_d from the
    desired rotational rows, any missing ones taken from the measured
    orientation; ``hybrid_drake.blocks.kinematics.task_error``)."""
    m = len(task_axes)
    R = np.asarray(R_WE).reshape(3, 3)
    return np.concatenate([task_error(desired[:m], measured[:m], R, list(task_axes)),
                           desired[m:] - measured[m:]])


@TemplateSystem.define("PoseErrorJunction_", T_list=SCALAR_TYPES)
def PoseErrorJunction_(T):
    class Impl(LeafSystem_[T]):
        """The position error of Figures 1, 3 and 4 for task rows with
        orientation: [x_e; ẋ_e] = [x_d − x; ẋ_d − ẋ] in the translational rows,
        the rotation vector of R_d R_WEᵀ in the rotational rows of x_e and
        ω_d − ω in those of ẋ_e (``hybrid_drake.blocks.orientation``).  To
        first order it is the linear junction's x_d − x; it is the one
        nonlinear junction, a Python block (``ErrorJunction`` serves
        translational rows).

        .. pydrake_system::

            name: PoseErrorJunction
            input_ports:
            - desired
            - measured
            - orientation
            output_ports:
            - error
        """

        def _construct(self, task_axes, converter=None):
            LeafSystem_[T].__init__(self, converter)
            self.task_axes = task_axis_indices(task_axes)
            m = len(self.task_axes)
            self._desired = self.DeclareVectorInputPort("desired", 2 * m)
            self._measured = self.DeclareVectorInputPort("measured", 2 * m)
            self._orientation = self.DeclareVectorInputPort("orientation", 9)
            self.DeclareVectorOutputPort("error", 2 * m, self._calc_error)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.task_axes, converter=converter)

        def evaluate(self, inputs: dict, state=None) -> dict:
            return {"error": pose_error(inputs["desired"], inputs["measured"], inputs["orientation"],
                                        self.task_axes)}

        def _calc_error(self, context, output):
            output.SetFromVector(pose_error(self._desired.Eval(context), self._measured.Eval(context),
                                            self._orientation.Eval(context), self.task_axes))

    return Impl


PoseErrorJunction = PoseErrorJunction_[None]
