"""Benchmark: how fast a contact task's 1 kHz loop runs, per engine, in one JSON line.

    python benchmarks/loop_speed.py --robot panda --task table-circle --scheme stable --engine fused

Prints {"robot", "task", "scheme", "engine", "sensor", "numba", "duration", "rtf", "plant_rtf", "tick_us",
"update_us", "idc_tick_us", ...}, all measured in the same run, interleaved where they are compared:

* ``rtf``: simulated seconds per wall second of the task's simulation
  (``build_task_simulation``: plant, contact, sensor, controller, true
  force, logger), timing only ``AdvanceTo``; ``rtf_with_margins`` adds the
  time to read the run's Conditions I and II (``MarginLog``: the monitor's
  margins, computed from the logged state when read);
* ``plant_rtf``: the same plant, tool and contact alone, holding the task's
  contact (``plant_alone``: the start's gravity torque plus Jᵀ f_d and a C++
  joint damping), the same duration; ``plant_contact_fraction`` checks it
  holds (the share of samples pressing above f_d / 2, an untimed run);
* ``readout_rtf`` (wrist sensor): that plant with the loop's wrist
  sensor, filter, true force and 1 ms logger (``plant_alone(readouts=True)``):
  the loop's speed with a controller that cost nothing, the bound the
  rest of the loop leaves;
* ``tick_us``: the controller's ``actuation`` output evaluated once (median,
  µs), the estimated state switched between two nearby states every tick so
  no cached value survives; ``update_us``: its periodic discrete update (the
  force law's state), likewise;
* ``idc_tick_us``: Drake's C++ ``InverseDynamicsController`` on the same arm,
  its control output evaluated the same way.

``sensing``: ``tick`` where the loop's joint-torque sensing runs inside the
fused tick (``hybrid_drake.engines.tick_sensing``; ``tick_us`` then
includes it), ``systems`` where the sensor is Drake systems.

Goals (issue 21): two-link wall-slide stable rtf ≥ plant_rtf / 3; Panda
table-circle rtf ≥ plant_rtf / 2.5 and tick_us ≤ 3 × idc_tick_us.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.analysis import Simulator
from pydrake.systems.controllers import InverseDynamicsController
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from hybrid_drake.blocks.kinematics import task_axis_indices, task_jacobian
from hybrid_drake.blocks.sensing import SENSORS, SensorOptions
from hybrid_drake.diagrams import SCHEMES, MakeArmPlant, MakeHybridController
from hybrid_drake.engines import ENGINES
from hybrid_drake.models import ROBOTS
from hybrid_drake.tasks.contact_tasks import TASKS, _touching_start, build_task_simulation, make_task, task_gains

TIME_STEP = 1e-3


def loop_seconds(task, scheme: str, engine: str, duration: float) -> tuple[float, float]:
    """(wall seconds of ``AdvanceTo(duration)`` for the task's simulation,
    wall seconds of reading its margins log afterwards: the monitor's
    Conditions, computed from the logged state when read)."""
    simulation = build_task_simulation(task, scheme, time_step=TIME_STEP, engine=engine)
    simulation.simulator.Initialize()
    start = time.perf_counter()
    simulation.simulator.AdvanceTo(duration)
    middle = time.perf_counter()
    simulation.loggers["kinematic_margins"].FindLog(simulation.simulator.get_context())
    return middle - start, time.perf_counter() - middle


def plant_alone(task, log_contact: bool = False, readouts: bool = False):
    """The task's plant, tool and contact alone, holding the task's contact:
    from the start (where the tool touches), the gravity torque plus Jᵀ f_d
    pressing, and C++ joint damping −D θ̇ (D = 2 N·m·s/rad) so the press
    settles instead of bouncing off.  ``readouts``: with the loop's
    wrist sensor and its filter, the true force and the 1 ms logger of
    [state; measured force; sensor's force; true force] — what the loop
    reads besides the controller (a controller that costs nothing).
    Returns (simulator, true-force logger or None)."""
    from pydrake.systems.primitives import Adder, LogVectorOutput, MatrixGain, Multiplexer

    from hybrid_drake.blocks.sensing import AddForceSensor
    from hybrid_drake.tasks.scenarios import SurfaceContactForce

    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, TIME_STEP)
    plant.SetUseSampledOutputPorts(False)
    task.arm.add_to(plant)
    extras = task.scenario.add_geometry(plant, scene_graph)
    plant.Finalize()
    context = plant.CreateDefaultContext()
    q_start = _touching_start(task)
    plant.SetPositions(context, q_start)
    J = task_jacobian(plant, q_start, task.arm.end_effector, task.arm.task_axes)
    torque = J.T @ (task.force * task.normal) - plant.CalcGravityGeneralizedForces(context)
    n = plant.num_velocities()
    damping = builder.AddSystem(MatrixGain(np.hstack([np.zeros((n, plant.num_positions())), -2.0 * np.eye(n)])))
    total = builder.AddSystem(Adder(2, n))
    builder.Connect(plant.get_state_output_port(), damping.get_input_port())
    builder.Connect(damping.get_output_port(), total.get_input_port(0))
    builder.Connect(builder.AddSystem(ConstantVectorSource(torque)).get_output_port(), total.get_input_port(1))
    builder.Connect(total.get_output_port(), plant.get_actuation_input_port())
    logger = None
    if log_contact or readouts:
        truth = builder.AddSystem(SurfaceContactForce(extras["tool_ids"], extras["surface_ids"].values()))
        builder.Connect(plant.get_contact_results_output_port(), truth.get_input_port())
        logger = LogVectorOutput(truth.get_output_port(), builder, TIME_STEP) if log_contact else None
    if readouts:
        sensor, sensor_filter = AddForceSensor(builder, plant, extras["tool_weld"], extras["tool_body"],
                                               task.arm.task_axes, task.scenario.sensor, TIME_STEP)
        ports = [plant.get_state_output_port(), sensor_filter.get_output_port(),
                 sensor.GetOutputPort("contact_force"), truth.get_output_port()]
        signals = builder.AddSystem(Multiplexer([port.size() for port in ports]))
        for i, port in enumerate(ports):
            builder.Connect(port, signals.get_input_port(i))
        LogVectorOutput(signals.get_output_port(), builder, TIME_STEP)
    simulator = Simulator(builder.Build())
    plant.SetPositions(plant.GetMyMutableContextFromRoot(simulator.get_mutable_context()), q_start)
    return simulator, logger


def plant_seconds(task, duration: float, readouts: bool = False) -> float:
    """Wall seconds of ``AdvanceTo(duration)`` for ``plant_alone``."""
    simulator, _ = plant_alone(task, readouts=readouts)
    simulator.Initialize()
    start = time.perf_counter()
    simulator.AdvanceTo(duration)
    return time.perf_counter() - start


def plant_contact_fraction(task, duration: float) -> float:
    """The fraction of ``plant_alone``'s 1 ms samples (after the first 0.1 s)
    at which the true force along the press direction is above f_d / 2 (an
    untimed run with a logger): the check that plant_rtf holds contact."""
    simulator, logger = plant_alone(task, log_contact=True)
    simulator.AdvanceTo(duration)
    log = logger.FindLog(simulator.get_context())
    rows = [a - 3 for a in task_axis_indices(task.arm.task_axes)]
    normal = np.zeros(3)
    for row, value in zip(rows, task.normal):
        if row >= 0:
            normal[row] = value
    pressed = normal @ log.data()
    late = log.sample_times() >= 0.1
    return float(np.mean(pressed[late] > 0.5 * task.force))


def two_states(task) -> list[np.ndarray]:
    """Two nearby states [q; v] around the task's start (seeded)."""
    rng = np.random.default_rng(20261217)
    n = len(task.q0)
    return [np.concatenate([task.q0 + 0.02 * rng.standard_normal(n), 0.1 * rng.standard_normal(n)])
            for _ in range(2)]


class Ticker:
    """Times ``evaluate(context)``, the state input switched between two
    states before each call (outside the timed region)."""

    def __init__(self, system, state_port, states, evaluate):
        self.context = system.CreateDefaultContext()
        self.state_port, self.states, self.evaluate = state_port, states, evaluate
        self.count = 0

    def run(self, ticks: int) -> np.ndarray:
        times = np.empty(ticks)
        clock = time.perf_counter
        for i in range(ticks):
            self.count += 1
            self.state_port.FixValue(self.context, self.states[self.count % 2])
            start = clock()
            self.evaluate(self.context)
            times[i] = clock() - start
        return times


def controller_tickers(task, scheme: str, engine: str, states) -> tuple[Ticker, Ticker]:
    """(actuation, discrete update) tickers of the task's controller, as
    the loop has it: the fused engine with joint-torque sensing senses
    inside its tick (``tick_sensing``), so its tick includes the sensing."""
    arm = task.arm
    plant = MakeArmPlant(arm, load=task.scenario.add_tool_load)
    sensing = sensing_of(task) if engine == "fused" else None
    controller = MakeHybridController(plant, scheme, task.selection,
                                      task_gains(arm), end_effector_frame=arm.end_effector, task_axes=arm.task_axes,
                                      time_step=TIME_STEP, posture=task.q0, engine=engine, sensing=sensing)
    system = controller.diagram
    tickers = []
    for evaluate in (system.GetOutputPort("actuation").Eval, system.EvalUniquePeriodicDiscreteUpdate):
        ticker = Ticker(system, system.GetInputPort("estimated_state"), states, evaluate)
        ticker.state_port.FixValue(ticker.context, states[0])
        task_state = system.GetOutputPort("task_state").Eval(ticker.context)
        reference = controller.position_reference
        system.GetInputPort(reference).FixValue(
            ticker.context, task_state if reference == "desired_task_state" else states[0])
        system.GetInputPort("desired_force").FixValue(ticker.context, task.force * task.normal)
        if system.HasInputPort("measured_force"):
            system.GetInputPort("measured_force").FixValue(ticker.context, 0.9 * task.force * task.normal)
        else:                                   # the joints' contact torques Jᵀ f (the tick's sensing reads them)
            J = task_jacobian(plant, states[0][:plant.num_positions()], arm.end_effector, arm.task_axes)
            system.GetInputPort("generalized_contact_forces").FixValue(ticker.context,
                                                                        -J.T @ (0.9 * task.force * task.normal))
        for name in controller.null_space_inputs:
            port = system.GetInputPort(name)
            port.FixValue(ticker.context, np.zeros(port.size()))
        for i in range(system.num_input_ports()):        # the rest (the tool's accelerations, the noise): zero
            port = system.get_input_port(i)
            if not port.HasValue(ticker.context):
                port.FixValue(ticker.context, np.zeros(port.size()))
        tickers.append(ticker)
    return tickers[0], tickers[1]


def drake_ticker(task, states) -> Ticker:
    plant = MakeArmPlant(task.arm, load=task.scenario.add_tool_load)
    n = plant.num_positions()
    system = InverseDynamicsController(plant, np.full(n, 100.0), np.full(n, 1.0), np.full(n, 20.0),
                                       has_reference_acceleration=False)
    ticker = Ticker(system, system.get_input_port_estimated_state(), states, system.get_output_port_control().Eval)
    system.get_input_port_desired_state().FixValue(ticker.context, states[0])
    return ticker


def sensing_route(task, engine: str) -> str:
    """``tick`` where the loop senses inside the fused tick, else ``systems``."""
    return "tick" if engine == "fused" and sensing_of(task) is not None else "systems"


def sensing_of(task):
    """The loop's ``tick_sensing`` (None: the sensor's systems), from the task's own simulation plant."""
    return build_task_simulation(task, "stable", time_step=TIME_STEP).closed_loop.controller_system.sensing


def numba_available() -> bool:
    """Whether the fused kernel is compiled (numba importable and not
    disabled by HYBRID_DRAKE_NUMBA=0)."""
    from hybrid_drake.engines import kernel

    return kernel.COMPILED


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robot", default="two-link", choices=list(ROBOTS))
    parser.add_argument("--task", default="wall-slide", choices=list(TASKS))
    parser.add_argument("--scheme", default="stable", choices=list(SCHEMES))
    parser.add_argument("--engine", default="fused", choices=ENGINES)
    parser.add_argument("--sensor", default=SensorOptions().kind, choices=SENSORS)
    parser.add_argument("--duration", type=float, default=2.0, help="simulated seconds per run")
    parser.add_argument("--repeats", type=int, default=2, help="interleaved rounds (the best of each is kept)")
    parser.add_argument("--ticks", type=int, default=2000, help="controller ticks per round")
    args = parser.parse_args(argv)

    task = make_task(args.task, args.robot, duration=args.duration, sensor=SensorOptions(kind=args.sensor))
    states = two_states(task)
    tick, update = controller_tickers(task, args.scheme, args.engine, states)
    idc = drake_ticker(task, states)
    for ticker in (tick, update, idc):
        ticker.run(100)                                     # warm up
    loop, plant, readout, ticks, updates, drakes = [], [], [], [], [], []
    for _ in range(args.repeats):                           # interleaved: each sees the same machine load
        loop.append(loop_seconds(task, args.scheme, args.engine, args.duration))
        plant.append(plant_seconds(task, args.duration))
        if args.sensor == "wrist":
            readout.append(plant_seconds(task, args.duration, readouts=True))
        ticks.append(tick.run(args.ticks))
        updates.append(update.run(args.ticks))
        drakes.append(idc.run(args.ticks))
    print(json.dumps({
        "robot": args.robot, "task": args.task, "scheme": args.scheme, "engine": args.engine, "sensor": args.sensor,
        "numba": numba_available(), "duration": args.duration, "sensing": sensing_route(task, args.engine),
        "rtf": round(args.duration / min(run for run, _ in loop), 3),
        "rtf_with_margins": round(args.duration / min(run + read for run, read in loop), 3),
        "plant_rtf": round(args.duration / min(plant), 3),
        "readout_rtf": round(args.duration / min(readout), 3) if readout else None,
        "tick_us": round(1e6 * float(np.median(np.concatenate(ticks))), 2),
        "update_us": round(1e6 * float(np.median(np.concatenate(updates))), 2),
        "idc_tick_us": round(1e6 * float(np.median(np.concatenate(drakes))), 2),
        "plant_contact_fraction": round(plant_contact_fraction(task, args.duration), 3),
    }))


if __name__ == "__main__":
    main()
