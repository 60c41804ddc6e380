"""Selection matrices S and S⊥ = I − S (Eqs. 1, 5, 25) and their block.

S is an orthogonal projection of the task space: the axes selected for
position control in a task (constraint) frame R, ``S = R diag(s) Rᵀ`` with
``s ∈ {0, 1}``.  Its complement ``S⊥ = I − S`` selects the force-controlled
axes.  Anything that is not a symmetric, idempotent matrix of the right size is
refused with a ``ValueError``.

Constraint frames (``constraint_selection``): for task rows drawn from
[ω; v] = rx ry rz x y z (world axes), a constraint frame C with orientation
R_C in the world gives S = R diag(s) Rᵀ with R = blockdiag(R_C, R_C)
restricted to the task rows, s naming C's axes in the task rows' order.  The
frame may be fixed in the world (a table, an incline: S constant) or move
with the tool (``ToolFrameSelection``: S_W = R_WE S_E R_WEᵀ each step, fed
to the ``selection`` input ports of the blocks that use S).
"""

from __future__ import annotations

import functools
from typing import Sequence

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem_, ValueProducer
from pydrake.systems.scalar_conversion import TemplateSystem

from hybrid_drake.blocks._template import SCALAR_TYPES
from hybrid_drake.blocks.axes import task_axis_indices
from hybrid_drake.blocks.linear_blocks import LinearBlock
from hybrid_drake.blocks.pseudoinverse import product

PROJECTION_TOLERANCE = 1e-9


def _finite_matrix(name: str, value) -> np.ndarray:
    try:
        matrix = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a numeric matrix") from None
    if not np.all(np.isfinite(matrix)):
        raise ValueError(f"{name} contains NaN or infinity")
    return matrix


def selection_matrix(axes: Sequence[float], frame_rotation=None) -> np.ndarray:
    """S = R diag(s) Rᵀ: the position-controlled ``axes`` (0 or 1 each) of the
    task frame whose orientation in the world is ``frame_rotation`` (R, m x m
    orthonormal; identity by default)."""
    s = _finite_matrix("selection axes", axes)
    if s.ndim != 1 or s.size == 0:
        raise ValueError("selection axes must be a non-empty list of 0/1 values")
    if not np.all((s == 0.0) | (s == 1.0)):
        raise ValueError(f"selection axes must each be 0 or 1, got {s.tolist()}")
    m = s.size
    R = np.eye(m) if frame_rotation is None else _finite_matrix("task frame rotation", frame_rotation)
    if R.shape != (m, m):
        raise ValueError(f"task frame rotation must be {m}x{m} to match {m} selection axes, got {R.shape}")
    if not np.allclose(R.T @ R, np.eye(m), atol=1e-9):
        raise ValueError("task frame rotation is not orthonormal (RᵀR ≠ I)")
    return R @ np.diag(s) @ R.T


def task_rotation(task_axes: Sequence, R_C) -> np.ndarray:
    """R: the task rows' block of blockdiag(R_C, R_C) (rotational rows
    rotate with R_C, translational rows with R_C), m x m; float or
    AutoDiffXd entries.  Orthonormal only if R_C maps the task rows' axes
    onto themselves (all six rows; all three of a kind; or, e.g., rz, x, y
    with R_C a rotation about z)."""
    rows, columns, same_kind = _rotation_indices(tuple(task_axes))
    return np.asarray(R_C).reshape(-1)[rows * 3 + columns] * same_kind


@functools.lru_cache(maxsize=32)
def _rotation_indices(task_axes: tuple) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(row, column, same kind) index arrays of ``task_rotation``: entry
    (i, j) is R_C[row, column] where rows i and j are of the same kind
    (both rotational or both translational), else 0."""
    axes = np.array(task_axis_indices(task_axes))
    same_kind = ((axes[:, None] < 3) == (axes[None, :] < 3)).astype(float)
    return axes[:, None] % 3 + 0 * axes[None, :], axes[None, :] % 3 + 0 * axes[:, None], same_kind


def constraint_selection(task_axes: Sequence, R_C, s: Sequence[float]) -> np.ndarray:
    """S = R diag(s) Rᵀ for a constraint frame C of orientation R_C (3 x 3,
    world) and ``s`` (0/1 per task row: 1 where C's axis of that name is
    position controlled), R = ``task_rotation(task_axes, R_C)``.  A subset
    of the six rows needs an R_C that maps the rows' axes onto themselves
    (e.g. a planar arm's x, y with R_C about z); ValueError otherwise."""
    R_C = _finite_matrix("constraint frame rotation", R_C)
    if R_C.shape != (3, 3) or not np.allclose(R_C.T @ R_C, np.eye(3), atol=1e-9):
        raise ValueError("constraint frame rotation R_C must be a 3x3 orthonormal matrix")
    R = task_rotation(task_axes, R_C)
    if not np.allclose(R.T @ R, np.eye(R.shape[0]), atol=1e-9):
        raise ValueError(f"R_C does not map the task rows {list(task_axes)} onto themselves, so it gives no "
                         "selection in them; use all six rows or a rotation within the rows' axes")
    return selection_matrix(s, R)


def validate_projection(S, size: int | None = None, name: str = "S") -> np.ndarray:
    """Returns S as a float array if it is an orthogonal projection (square,
    symmetric, idempotent, finite, of ``size`` if given); raises ValueError."""
    S = _finite_matrix(name, S)
    if S.ndim != 2 or S.shape[0] != S.shape[1]:
        raise ValueError(f"{name} must be a square matrix, got shape {S.shape}")
    if size is not None and S.shape[0] != size:
        raise ValueError(f"{name} is {S.shape[0]}x{S.shape[0]} but the task space has {size} dimensions")
    if not np.allclose(S, S.T, atol=PROJECTION_TOLERANCE):
        raise ValueError(f"{name} is not symmetric, so it is not an orthogonal projection")
    if not np.allclose(S @ S, S, atol=PROJECTION_TOLERANCE):
        raise ValueError(f"{name} is not idempotent (S·S ≠ S), so it is not a projection")
    return 0.5 * (S + S.T)


def complement(S) -> np.ndarray:
    """S⊥ = I − S (Eq. 5)."""
    S = validate_projection(S)
    return np.eye(S.shape[0]) - S


def orthonormal_range(S) -> np.ndarray:
    """E with orthonormal columns such that S = E Eᵀ (m x rank S)."""
    S = validate_projection(S)
    eigenvalues, vectors = np.linalg.eigh(S)
    E = vectors[:, eigenvalues > 0.5]
    # A definite sign: each column's largest entry positive.
    signs = np.sign(E[np.argmax(np.abs(E), axis=0), np.arange(E.shape[1])]) if E.size else np.ones(0)
    return E * np.where(signs == 0, 1.0, signs)


def stacked_projection(projection, num_stacked: int) -> np.ndarray:
    """blockdiag(P, ..., P): P applied to each of ``num_stacked`` stacked
    m-vectors."""
    return np.kron(np.eye(int(num_stacked)), validate_projection(projection))


def SelectionProjection(projection, num_stacked: int = 1, name: str = "selection",
                        selection_input: bool = False):
    """Applies a projection P (S for position, S⊥ for force) to each part of a
    stacked Cartesian signal: u = [u_1; ...; u_k] ↦ [P u_1; ...; P u_k]
    (Eq. 1, x_es = S x_e; Eq. 5, f_es = S⊥ f_e).  A ``LinearBlock`` (C++);
    ``projection`` is validated by ``validate_projection``.  With
    ``selection_input`` P comes each step from an input port ``selection``
    (a moving constraint frame; ``projection`` then only gives the size):
    the Python ``InputSelectionProjection``.

    .. pydrake_system::

        name: SelectionProjection
        input_ports:
        - cartesian_signal
        - selection (optional)
        output_ports:
        - selected_cartesian_signal
    """
    P = validate_projection(projection)
    if selection_input:
        block = InputSelectionProjection(P.shape[0], num_stacked)
        block.set_name(name)
        return block
    block = LinearBlock(name, [("cartesian_signal", P.shape[0] * int(num_stacked))],
                        "selected_cartesian_signal", stacked_projection(P, num_stacked))
    block.projection = P
    return block


def apply_stacked(P, signal, num_stacked: int):
    """[P u_1; ...; P u_k] for the stacked signal [u_1; ...; u_k]."""
    return np.asarray(product(np.reshape(signal, (int(num_stacked), -1)), np.asarray(P).T)).reshape(-1)


def flat_matrix(port, context, size: int) -> np.ndarray:
    """The size x size matrix on a vector input ``port`` (row-major)."""
    return port.Eval(context).reshape(size, size)


@TemplateSystem.define("InputSelectionProjection_", T_list=SCALAR_TYPES)
def InputSelectionProjection_(T):
    class Impl(LeafSystem_[T]):
        """``SelectionProjection`` with P from an input: u = [u_1; ...; u_k]
        ↦ [P u_1; ...; P u_k] with P = ``selection`` (m x m, row-major; S or
        S⊥ of a moving constraint frame, Eqs. 1, 5).  Stateless.

        .. pydrake_system::

            name: InputSelectionProjection
            input_ports:
            - cartesian_signal
            - selection
            output_ports:
            - selected_cartesian_signal
        """

        def _construct(self, task_size: int, num_stacked: int = 1, converter=None):
            LeafSystem_[T].__init__(self, converter)
            self.task_size, self.num_stacked = int(task_size), int(num_stacked)
            self._signal = self.DeclareVectorInputPort("cartesian_signal", self.task_size * self.num_stacked)
            self._selection = self.DeclareVectorInputPort("selection", self.task_size ** 2)
            self.DeclareVectorOutputPort("selected_cartesian_signal", self.task_size * self.num_stacked, self._calc)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.task_size, other.num_stacked, converter=converter)

        def _calc(self, context, output):
            P = flat_matrix(self._selection, context, self.task_size)
            output.SetFromVector(apply_stacked(P, self._signal.Eval(context), self.num_stacked))

    return Impl


InputSelectionProjection = InputSelectionProjection_[None]


@TemplateSystem.define("ToolFrameSelection_", T_list=SCALAR_TYPES)
def ToolFrameSelection_(T):
    class Impl(LeafSystem_[T]):
        """A constraint frame that moves with the tool E: S_W = R S_E Rᵀ and
        S⊥_W = I − S_W each step, with R = ``task_rotation(task_axes, R_WE)``
        (the selection of a constraint frame, ``constraint_selection``, with
        R_C = R_WE), and R itself for the force law, whose integrator works
        in the frame's own coordinates.  Flattened row-major (m x m each).
        Stateless; it raises if R_WE turns the task rows out of themselves
        (a subset of rows whose axes the tool leaves).

        .. pydrake_system::

            name: ToolFrameSelection
            input_ports:
            - orientation
            output_ports:
            - selection
            - selection_perp
            - constraint_rotation

        Args:
            task_axes: the task rows (``task_axis_indices``).
            selection: S_E, the selection in the tool frame's axes (m x m).
        """

        def _construct(self, task_axes, selection, converter=None):
            LeafSystem_[T].__init__(self, converter)
            self.task_axes = task_axis_indices(task_axes)
            self.tool_selection = validate_projection(selection, len(self.task_axes))
            m = self.task_size = len(self.task_axes)
            self._identity = np.eye(m)
            self._orientation = self.DeclareVectorInputPort("orientation", 9)
            # R, S_W and S⊥_W from one pass, cached per context.
            self._cache = self.DeclareCacheEntry(
                "tool frame selection", ValueProducer(allocate=lambda: AbstractValue.Make(None),
                                                      calc=self._calc_frame),
                {self._orientation.ticket()})
            for index, name in enumerate(("constraint_rotation", "selection", "selection_perp")):
                self.DeclareVectorOutputPort(name, m * m, functools.partial(self._calc_output, index),
                                             {self._cache.ticket()})

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.task_axes, other.tool_selection, converter=converter)

        def frame(self, orientation) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            """(R, S_W, S⊥_W) at R_WE = ``orientation`` (row-major), flattened."""
            R = task_rotation(self.task_axes, orientation)
            if T is float and np.max(np.abs(R.T @ R - self._identity)) > 1e-6:
                raise RuntimeError(f"the tool frame turns the task rows {list(self.task_axes)} out of "
                                   "themselves; a tool-fixed constraint frame needs rows it maps onto themselves")
            S = R @ self.tool_selection @ R.T
            return R.reshape(-1), S.reshape(-1), (self._identity - S).reshape(-1)

        def _calc_frame(self, context, value):
            value.set_value(self.frame(self._orientation.Eval(context)))

        def _calc_output(self, index, context, output):
            output.SetFromVector(self._cache.Eval(context)[index])

    return Impl


ToolFrameSelection = ToolFrameSelection_[None]
