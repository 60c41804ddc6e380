"""Contact tasks: the environments (``scenarios``: compliant surfaces, the
tool, contact models by name), the tasks themselves (``contact_tasks``:
wall-slide, approach, stretch — references, simulation, figures of merit)
and where they are placed (``placement``: the path checked by inverse
kinematics, a user's arm's start found where it can do the task)."""

from hybrid_drake.tasks.contact_tasks import (TASK_GAINS, TASKS, Task, TaskResult, TaskSimulation,  # noqa: F401
                                              build_task_simulation, make_task, run_task, task_gains)
