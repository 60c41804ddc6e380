"""Force sensing inside the fused engine's tick: joint torques, and the
wrist F/T reading where the joint torques determine it.

``hybrid_drake.blocks.sensing`` wires a sensor as Drake systems: the
estimator f = −(Jᵀ)⁺ τ_c (a Python system), its filter, noise source,
dropouts and delay (C++).  The fused engine can instead compute the same
discrete signals in its one kernel call per tick (``kernel.sensor_tick``):
the plant's generalized contact forces τ_c (a C++ vector port) and the
noise sample are latched by C++ ``ZeroOrderHold``s at t_{k−1}; the tick at
t_k forms the sample at t_{k−1} from them and from P = (J(q_{k−1})ᵀ)⁺,
computed by the tick at t_{k−1} and held by another C++ hold with the
filter's outputs (and a delay's register), and steps the filter
f_m[k] = a f_m[k−1] + (1 − a) u[k−1] — the ``SensorFilter``'s own update,
which latches the estimator's output at t_{k−1} — so the controller reads
what it reads through the systems, to round-off.

The wrist reading (``wrist``) is the contact wrench −(Jᵀ)⁺ τ_c (all six
task rows on an arm of six or more joints: J = J₆ determines it) plus the
tool's inertial wrench [R (I α + ω × Iω); m R a], from three C++
``Accelerometer``s on the tool latched with τ_c (``kernel.wrist_inertial``):
the ``WristForceTorqueSensor``'s reading of the weld's reaction, to
round-off.

``TickSensing.of`` gives the description for a sampled sensor (its period
the controller's), None for what this route does not model (a continuous
or differently sampled sensor, a wrist sensor whose reading τ_c does not
determine): the loop then keeps the Python systems
(``ContactScenario.tick_sensing`` decides).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hybrid_drake.blocks.pseudoinverse import DEFAULT_RCOND
from hybrid_drake.blocks.sensing import SensorOptions, filter_pole

ACCELEROMETER_LEVER = 0.1
"""m: the wrist route's second and third accelerometers sit this far from
the tool's centre of mass along its x and y axes (their difference from
the first gives the tool's angular acceleration)."""


@dataclass(frozen=True)
class TickSensing:
    """Joint-torque sensing for ``FusedHybridController(sensing=...)``:
    the filter's pole a = e^(−h/τ_s), the bias (N, per task row), the noise's
    σ (N; the sample comes in on ``sensor_noise``), the dropouts ((start,
    end), s), the delay (periods) and the pseudoinverse's rank threshold."""

    pole: float
    bias: tuple
    noise_std: float = 0.0
    dropouts: tuple = ()
    delay_steps: int = 0
    rcond: float = DEFAULT_RCOND
    wrist: bool = False                 # the wrist reading: −(Jᵀ)⁺ τ_c plus the tool's inertial wrench
    tool_mass: float = 0.0              # kg
    tool_inertia: tuple = (0.0,) * 9    # kg·m², about the tool's centre of mass, its axes (row-major)
    lever: float = ACCELEROMETER_LEVER  # m: the accelerometers' offsets from the centre of mass

    @classmethod
    def of(cls, options: SensorOptions, period: float, controller_period: float, task_size: int, tool=None):
        """The tick's sensing for ``options`` sampled every ``period`` s, or
        None where the tick does not model it (module doc); ``tool``: (mass,
        rotational inertia 3 x 3 about its centre of mass) for the wrist
        sensor, None where its reading cannot come from vector ports."""
        if options.kind not in ("joint-torque", "wrist") or not (period > 0 and period == controller_period):
            return None
        if options.kind == "wrist" and tool is None:
            return None
        options.validate(True)
        bias = np.broadcast_to(np.asarray(options.bias, dtype=float), (task_size,))
        wrist = {} if options.kind == "joint-torque" else {
            "wrist": True, "tool_mass": float(tool[0]),
            "tool_inertia": tuple(float(x) for x in np.asarray(tool[1], dtype=float).reshape(9))}
        return cls(filter_pole(period, options.time_constant), tuple(float(b) for b in bias),
                   float(options.noise_std), tuple((float(a), float(b)) for a, b in options.dropouts),
                   int(options.delay_steps), **wrist)
