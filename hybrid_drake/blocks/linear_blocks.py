"""Linear blocks of the figures as Drake C++ primitives, with named ports.

A summing junction, a selection projection or a PD law is a constant matrix
applied to its stacked inputs, y = D [u_1; ...; u_k].  ``LinearBlock`` builds
it as a small ``Diagram`` — a ``Multiplexer`` (for several inputs) and a
``MatrixGain`` — whose ports carry the signals' names, so the figures' wiring
reads by name while each evaluation runs in C++ (scalar-convertible, no
state: its zero-order-hold discrete form is itself).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import MatrixGain, Multiplexer


def LinearBlock(name: str, inputs: Sequence[tuple[str, int]], output: str, D) -> Diagram:
    """The block ``output`` = D [inputs...] with input ports named and sized
    by ``inputs`` (a list of (name, size)).  Its ``matrix`` attribute is D."""
    D = np.atleast_2d(np.asarray(D, dtype=float))
    sizes = [int(size) for _, size in inputs]
    if D.shape[1] != sum(sizes):
        raise ValueError(f"{name}: matrix has {D.shape[1]} columns for inputs of total size {sum(sizes)}")
    builder = DiagramBuilder()
    gain = builder.AddSystem(MatrixGain(D))
    gain.set_name(f"{name}_matrix")
    if len(inputs) == 1:
        builder.ExportInput(gain.get_input_port(), inputs[0][0])
    else:
        mux = builder.AddSystem(Multiplexer(sizes))
        mux.set_name(f"{name}_stack")
        for i, (port_name, _) in enumerate(inputs):
            builder.ExportInput(mux.get_input_port(i), port_name)
        builder.Connect(mux.get_output_port(), gain.get_input_port())
    builder.ExportOutput(gain.get_output_port(), output)
    diagram = builder.Build()
    diagram.set_name(name)
    diagram.matrix = D
    return diagram


def block_matrix(diagram) -> np.ndarray:
    """D of a ``LinearBlock`` (also after scalar conversion, read from its
    MatrixGain)."""
    for system in diagram.GetSystems():
        if isinstance(system, MatrixGain) or type(system).__name__.startswith("MatrixGain"):
            return np.asarray(system.D())
    raise ValueError(f"{diagram.get_name()} is not a LinearBlock")
