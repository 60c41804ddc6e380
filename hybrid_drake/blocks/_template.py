"""Shared helpers for the scalar-convertible (TemplateSystem) blocks."""

from __future__ import annotations

import numpy as np


def stacked(u, k: int, size: int):
    """Views the stacked signal ``u`` = [u_1; ...; u_k] as a k x size array."""
    return np.asarray(u).reshape(k, size)


def unstacked(rows) -> np.ndarray:
    """Flattens a k x size array back into the stacked signal."""
    return np.asarray(rows).reshape(-1)


def jacobian_matrix(flat, num_rows: int, num_columns: int):
    """The task Jacobian J from the row-major ``jacobian`` port value."""
    return np.asarray(flat).reshape(num_rows, num_columns)


# The scalar types of every block: double for simulation, AutoDiffXd for
# Linearize.  Symbolic (Expression) is left out on purpose: the blocks branch
# on numerical rank, which a symbolic scalar cannot give; Drake then assumes
# direct feedthrough where it cannot prove otherwise.
from pydrake.autodiffutils import AutoDiffXd  # noqa: E402

SCALAR_TYPES = [float, AutoDiffXd]


def input_values(system, context) -> dict:
    """Every input port's value, by port name (for a block's ``evaluate``).
    The (name, port) list is looked up once per system."""
    ports = system.__dict__.get("_named_input_ports")
    if ports is None:
        ports = [(system.get_input_port(i).get_name(), system.get_input_port(i))
                 for i in range(system.num_input_ports())]
        system._named_input_ports = ports
    return {name: port.Eval(context) for name, port in ports}
