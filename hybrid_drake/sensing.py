"""Force sensing: the contact force at the tool, from Drake's ``ContactResults``.

``ContactForceSensor`` sums, over every contact that involves a tool geometry,
the force the tool exerts on the environment (world axes, the task rows), and
passes it through a first-order sensor filter of time constant τ_s.  The
filter is the sensor's bandwidth, and it is also what keeps the loop causal:
in a continuous plant the contact results depend directly on the actuation,
so an unfiltered force fed back to the controller would be an algebraic loop.

* ``period = 0``: continuous, ḟ_m = (f − f_m)/τ_s; scalar-convertible, for
  ``Linearize``.
* ``period = h > 0``: sampled every h seconds with optional seeded Gaussian
  noise, a constant bias and dropouts (time intervals during which the output
  holds its last value), f_m ← f_m + min(1, h/τ_s)(f + bias + noise − f_m).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import ContactResults_
from pydrake.systems.framework import LeafSystem_
from pydrake.systems.scalar_conversion import TemplateSystem

from hybrid_drake._template import SCALAR_TYPES


@dataclass
class SensorOptions:
    """Force sensor settings.  time_constant (s) > 0; noise_std (N) and bias
    (N, one per task axis or a scalar) need a sampled sensor; dropouts is a
    list of (start, end) times (s) with the output held; seed for the noise."""

    time_constant: float = 2e-3
    noise_std: float = 0.0
    bias: float | Sequence[float] = 0.0
    dropouts: Sequence[tuple[float, float]] = field(default_factory=tuple)
    seed: int = 0

    def validate(self, sampled: bool) -> None:
        if not (np.isfinite(self.time_constant) and self.time_constant > 0):
            raise ValueError(f"sensor time constant must be > 0 s, got {self.time_constant}")
        if not (np.isfinite(self.noise_std) and self.noise_std >= 0):
            raise ValueError(f"sensor noise must be >= 0 N, got {self.noise_std}")
        if not np.all(np.isfinite(np.asarray(self.bias, dtype=float))):
            raise ValueError("sensor bias must be finite")
        for start, end in self.dropouts:
            if not (0 <= start <= end):
                raise ValueError(f"sensor dropout ({start}, {end}) is not an interval of times >= 0")
        faults = self.noise_std > 0 or np.any(np.asarray(self.bias, dtype=float) != 0) or len(self.dropouts) > 0
        if faults and not sampled:
            raise ValueError("sensor noise, bias and dropouts need a sampled sensor (period > 0)")


def force_on_environment(contact_results, tool_ids, T=float) -> np.ndarray:
    """Total force (world, 3-vector) that the tool geometries exert on the
    rest of the world, from ``ContactResults``: hydroelastic ``F_Ac_W`` is
    the force on the body of ``id_M``; point-pair ``contact_force()`` the
    force on the body of ``id_B``."""
    f = np.zeros(3, dtype=object if T is not float else float)
    if T is not float:
        f[:] = [T(0.0)] * 3
    for i in range(contact_results.num_hydroelastic_contacts()):
        info = contact_results.hydroelastic_contact_info(i)
        surface = info.contact_surface()
        if surface.id_M() in tool_ids:
            f = f - info.F_Ac_W().translational()
        elif surface.id_N() in tool_ids:
            f = f + info.F_Ac_W().translational()
    for i in range(contact_results.num_point_pair_contacts()):
        info = contact_results.point_pair_contact_info(i)
        pair = info.point_pair()
        if pair.id_B in tool_ids:
            f = f - info.contact_force()
        elif pair.id_A in tool_ids:
            f = f + info.contact_force()
    return f


@TemplateSystem.define("ContactForceSensor_", T_list=SCALAR_TYPES)
def ContactForceSensor_(T):
    class Impl(LeafSystem_[T]):
        """Measured contact force at the tool (see the module doc).

        .. pydrake_system::

            name: ContactForceSensor
            input_ports:
            - contact_results
            output_ports:
            - measured_force
            - contact_force

        ``measured_force`` is the filtered (and, if sampled, faulty) force, a
        function of the sensor state only; ``contact_force`` the true force
        now, for logging.  Both are the ``task_axes`` rows of world axes.
        """

        def _construct(self, tool_geometry_ids, task_axes=(0, 1), options: SensorOptions | None = None,
                       period: float = 0.0, converter=None):
            LeafSystem_[T].__init__(self, converter)
            self.tool_geometry_ids = tuple(tool_geometry_ids)
            self.task_axes = tuple(int(a) for a in task_axes)
            self.options = options or SensorOptions()
            self.period = float(period)
            self.options.validate(self.period > 0)
            m = len(self.task_axes)
            self._bias = np.broadcast_to(np.asarray(self.options.bias, dtype=float), (m,)).copy()
            self._contact = self.DeclareAbstractInputPort("contact_results", AbstractValue.Make(ContactResults_[T]()))
            if self.period > 0:
                self._state = self.DeclareDiscreteState(m)
                # Unrestricted, as the force law's (see control_laws): sampled
                # with the plant's step, from the same contact results.
                self.DeclarePeriodicUnrestrictedUpdateEvent(self.period, 0.0, self._sample)
                self.DeclareVectorOutputPort("measured_force", m, self._output_discrete,
                                             {self.xd_ticket()})
            else:
                self.DeclareContinuousState(m)
                self.DeclareVectorOutputPort("measured_force", m, self._output_continuous,
                                             {self.xc_ticket()})
            self.DeclareVectorOutputPort("contact_force", m, self._output_contact)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.tool_geometry_ids, other.task_axes, other.options, other.period,
                            converter=converter)

        def contact_force(self, context):
            f = force_on_environment(self._contact.Eval(context), self.tool_geometry_ids, T)
            return f[list(self.task_axes)]

        def _output_contact(self, context, output):
            output.SetFromVector(self.contact_force(context))

        def _output_continuous(self, context, output):
            output.SetFromVector(context.get_continuous_state_vector().CopyToVector())

        def _output_discrete(self, context, output):
            output.SetFromVector(context.get_discrete_state_vector().CopyToVector())

        def DoCalcTimeDerivatives(self, context, derivatives):
            if self.period > 0:
                return
            measured = context.get_continuous_state_vector().CopyToVector()
            derivatives.get_mutable_vector().SetFromVector(
                (self.contact_force(context) - measured) / self.options.time_constant)

        def _sample(self, context, state):
            state.get_mutable_discrete_state().set_value(self.sample(context))

        def sample(self, context) -> np.ndarray:
            """The sensor state after one sampling period."""
            measured = context.get_discrete_state_vector().CopyToVector()
            t = context.get_time()
            if any(start <= t < end for start, end in self.options.dropouts):
                return measured                             # dropout: hold the last value
            sample = self.contact_force(context) + self._bias
            if self.options.noise_std > 0:
                step = int(round(t / self.period))
                sample = sample + np.random.default_rng([self.options.seed, step]).normal(
                    0.0, self.options.noise_std, sample.size)
            alpha = min(1.0, self.period / self.options.time_constant)
            return measured + alpha * (sample - measured)

    return Impl


ContactForceSensor = ContactForceSensor_[None]
