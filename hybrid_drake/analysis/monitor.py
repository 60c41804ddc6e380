"""Where the kinematic stability monitor used to live: it is a block, now in
``hybrid_drake.blocks.stability_monitor``; this name is kept for old imports."""

from hybrid_drake.blocks.stability_monitor import (KinematicStabilityConditions,  # noqa: F401
                                                  KinematicStabilityMonitor, kinematic_margins,
                                                  kinematic_stability_conditions)
