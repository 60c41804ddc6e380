"""Contact tasks: their references, simulation, and figures of merit.

The tasks (``wall-slide``, ``approach``, ``stretch``, ``table-circle``,
``incline-circle``) are described in ``hybrid_drake.tasks.definitions``.
The code is split by concern: ``definitions`` (what each task is: the
surface, path, timeline and references; ``make_task``), ``gains`` (the
tasks' default gains), ``simulation`` (the closed loop as simulated:
``build_task_simulation``) and ``metrics`` (``run_task`` and the figures of
merit).  This module gathers them: ``from hybrid_drake.tasks.contact_tasks
import make_task, build_task_simulation, run_task`` keeps working.
"""

from __future__ import annotations

from hybrid_drake.tasks.definitions import (  # noqa: F401  (the tasks' interface, gathered)
    TASKS, NOMINAL_DURATION, START_DEGREES, STRETCH_BEYOND_REACH, smooth_step, Task, task_vector,
    world_direction, check_joint_limits, make_task, _touching_start)
from hybrid_drake.tasks.gains import (  # noqa: F401  (the tasks' interface, gathered)
    TASK_GAINS, ROBOT_TASK_GAINS, UNIFORM_JOINT_DAMPING_LIMIT, UNIFORM_JOINT_FREQUENCY_LIMIT, task_gains,
    uniform_joint_gains)
from hybrid_drake.tasks.simulation import (  # noqa: F401  (the tasks' interface, gathered)
    MAX_JOINT_SPEED, MONITOR_PERIOD, MAX_FORCE_FACTOR, TaskSimulation, Z_THETA_SOURCES, Z_TAU_SOURCES,
    loop_options, tool_frame_selection, LOGGED, LogRows, TaskStateLog, build_task_simulation)
from hybrid_drake.tasks.metrics import (  # noqa: F401  (the tasks' interface, gathered)
    TaskResult, LIMIT_TOLERANCE, run_task, evaluate, surface_across, MAX_EPISODES_IN_NOTE, CONTACT_MADE,
    CONTACT_GONE, CONTACT_LOSS_TIME, contact_episodes, contact_loss)
