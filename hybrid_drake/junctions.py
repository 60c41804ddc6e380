"""Summing junctions of the block diagrams: the errors x_d − x, θ_d − θ, f_d − f."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem_
from pydrake.systems.scalar_conversion import TemplateSystem

from hybrid_drake._template import SCALAR_TYPES, input_values


@TemplateSystem.define("ErrorJunction_", T_list=SCALAR_TYPES)
def ErrorJunction_(T):
    class Impl(LeafSystem_[T]):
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

        def _construct(self, size: int, converter=None):
            LeafSystem_[T].__init__(self, converter)
            self.size = int(size)
            self._desired = self.DeclareVectorInputPort("desired", self.size)
            self._measured = self.DeclareVectorInputPort("measured", self.size)
            self.DeclareVectorOutputPort("error", self.size, self._calc)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.size, converter=converter)

        def evaluate(self, inputs: dict, state=None) -> dict:
            return {"error": inputs["desired"] - inputs["measured"]}

        def _calc(self, context, output):
            output.SetFromVector(self.evaluate(input_values(self, context))["error"])

    return Impl


@TemplateSystem.define("ForceErrorJunction_", T_list=SCALAR_TYPES)
def ForceErrorJunction_(T):
    class Impl(LeafSystem_[T]):
        """The force path's Cartesian signals, stacked:
        [f_d; f_e; ẋ_e] = [f_d; f_d − f; −ẋ].

        f_d is the feedforward, f_e the force error of Eq. 5 and −ẋ the
        velocity error (the desired velocity of a force-controlled direction is
        zero) on which the force law adds active damping.  f is the force the
        end effector exerts on the environment, in world axes.

        .. pydrake_system::

            name: ForceErrorJunction
            input_ports:
            - desired_force
            - measured_force
            - task_state
            output_ports:
            - force_signal
        """

        def _construct(self, task_size: int, converter=None):
            LeafSystem_[T].__init__(self, converter)
            self.task_size = m = int(task_size)
            self._desired = self.DeclareVectorInputPort("desired_force", m)
            self._measured = self.DeclareVectorInputPort("measured_force", m)
            self._task_state = self.DeclareVectorInputPort("task_state", 2 * m)
            self.DeclareVectorOutputPort("force_signal", 3 * m, self._calc)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.task_size, converter=converter)

        def evaluate(self, inputs: dict, state=None) -> dict:
            f_d, f = inputs["desired_force"], inputs["measured_force"]
            xdot = inputs["task_state"][self.task_size:]
            return {"force_signal": np.concatenate([f_d, f_d - f, -xdot])}

        def _calc(self, context, output):
            output.SetFromVector(self.evaluate(input_values(self, context))["force_signal"])

    return Impl


ErrorJunction = ErrorJunction_[None]
ForceErrorJunction = ForceErrorJunction_[None]
