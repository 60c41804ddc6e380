"""Summing junctions of the block diagrams: the errors x_d − x, θ_d − θ, f_d − f.

Each junction is linear, so it is a ``LinearBlock`` (Drake's C++
``Multiplexer`` and ``MatrixGain`` behind ports named for the signals); the
matrices are built by the plain functions below.
"""

from __future__ import annotations

import numpy as np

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
