"""The contact tasks' default gains: the two-link's from An & Hollerbach's
Case 2, the three-link's scaled to its inertias, uniform joint gains on
any other arm (tuned gains: ``hybrid_drake.studies.tuning``)."""

from __future__ import annotations

import dataclasses

import numpy as np

from hybrid_drake.diagrams import CASE2_KP, CASE2_KV, HybridGains, MakeArmPlant
from hybrid_drake.models import get_robot


# Position gains: 4x An & Hollerbach's Case 2 stiffness, 2x its damping (the
# Case 2 gains track the slide to about 1.7 mm against wall friction); force
# law: feedforward, PI and active damping (kd, N·s/m), the integral clamped.
TASK_GAINS = HybridGains(kp=tuple(4 * k for k in CASE2_KP), kv=tuple(2 * k for k in CASE2_KV),
                         force_kf=1.0, force_ki=20.0, force_kd=100.0, force_integral_limit=10.0,
                         force_integral_contact_fraction=0.1)
# The two-link arm's force integral.  With k_i = 20 1/s the loop sticking at
# rest against the wall's regularized friction (μ = 0.2) is weakly unstable
# at s = 200 mm (|z| 1.001317 at 1 ms, +1.316 1/s: the friction force and
# the force integral oscillating at 3.4 Hz; sliding it is stable, 0.990863).
# k_i = 10 1/s certifies the stable, generalized and operational-space
# schemes in both friction regimes, continuous and at 1 ms (stable sticking
# 0.999358, sliding 0.994816 at 1 ms; k_i = 12: 0.999788, 15: 1.000398), and
# leaves the paper's J⁻¹S and J⁻¹SJ schemes as unstable while sliding as
# before (1.0415 at 1 ms, +43.5 1/s continuous).  More active damping would
# also do at rest (kd ≥ 225 N·s/m) but not elsewhere: from kd = 200 the
# stable scheme diverges in stretch (contact force above 200 N as it
# stretches out), and kd = 300 steadies J⁻¹SJ's sliding loop at 1 ms
# (0.99927), hiding the instability the paper is about.
TWO_LINK_FORCE_KI = 10.0
ROBOT_TASK_GAINS = {
    "two-link": dataclasses.replace(TASK_GAINS, force_ki=TWO_LINK_FORCE_KI),
    "three-link": dataclasses.replace(TASK_GAINS, kp=(1500.0, 800.0, 250.0), kv=(80.0, 40.0, 12.0)),
}


# Any other arm (the Panda, a user's): uniform joint gains Kp = k I, Kv = c I.
# They keep the paper's (SJ)⁺ provably stable on any arm: Kp G and Kv G are
# then symmetric positive semidefinite (G = (SJ)⁺SJ an orthogonal
# projector), so with the environment's stiffness JᵀS⊥K_eS⊥J the loop has
# a Lyapunov function (its energy).  Other gains need not: on the Panda
# pressing on the table (table-circle's start), per-joint kp_i = M_ii ω²,
# kv_i = 2 M_ii ω (ω = 2π · 4 Hz) gives +124 1/s (continuous; +122 at 1 ms:
# M⁻¹Kp G is far from normal when the joint inertias span 1.4 to 0.0008
# kg·m²), and a computed-torque law M(θ)(ω² θ_es + 2ω θ̇_es) +45 1/s (the
# Euclidean projector and the inertia metric disagree; the dynamically
# consistent answer is the operational-space scheme).  Uniform gains give
# −0.5 1/s.  c is bounded by what a 1 kHz loop can sample on the lightest
# direction: c h / M_min ≤ 2 (Panda: 0.0008 kg·m²), k by ω_max h ≤ 0.5 there.
UNIFORM_JOINT_DAMPING_LIMIT = 0.95          # of 2 M_min / h
UNIFORM_JOINT_FREQUENCY_LIMIT = 0.5         # of 1 / h, on the lightest joint


def task_gains(robot) -> HybridGains:
    """The tasks' gains for ``robot`` (a name, ``Robot`` or model path):
    position per joint, force per direction (``ROBOT_TASK_GAINS``, else
    uniform joint gains, see above)."""
    robot = get_robot(robot)
    if robot.name in ROBOT_TASK_GAINS:
        return ROBOT_TASK_GAINS[robot.name]
    return dataclasses.replace(TASK_GAINS, **uniform_joint_gains(robot))


def uniform_joint_gains(robot, time_step: float = 1e-3) -> dict:
    """kp, kv (scalars) for ``robot`` at its start: the largest uniform gains
    its lightest joint direction samples at ``time_step`` (see above)."""
    plant = MakeArmPlant(robot)
    context = plant.CreateDefaultContext()
    if robot.start is not None:
        plant.SetPositions(context, np.asarray(robot.start))
    lightest = float(np.linalg.eigvalsh(plant.CalcMassMatrix(context)).min())
    kv = UNIFORM_JOINT_DAMPING_LIMIT * 2 * lightest / time_step
    kp = lightest * (UNIFORM_JOINT_FREQUENCY_LIMIT / time_step) ** 2
    return {"kp": kp, "kv": kv}
