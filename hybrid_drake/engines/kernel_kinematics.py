"""The fused engine kernel's geometry (``hybrid_drake.engines.kernel`` runs
these functions compiled by numba or as plain Python, ``kernel.variant``):
rotation vectors (``rotation_matrix``, ``rotation_vector``), a tool-fixed
constraint frame (``tool_frame``) and the walk of an arm's kinematic tree
(``chain_kinematics``, ``task_state_of``; ``hybrid_drake.engines.chain``
builds the tree from a MultibodyPlant).
"""

from __future__ import annotations

import math

import numpy as np

from hybrid_drake.engines.kernel_linalg import _mm, _mv

def rotation_matrix(r):
    """exp([r]×), Rodrigues' formula in ``hybrid_drake.blocks.orientation``'s
    float form (the same operations, the same round-off)."""
    x, y, z = r[0], r[1], r[2]
    theta2 = x * x + y * y + z * z
    if theta2 < 1e-8:
        a, b = 1 - theta2 / 6, 0.5
    else:
        theta = math.sqrt(theta2)
        a, b = math.sin(theta) / theta, (1 - math.cos(theta)) / theta2
    xx, yy, zz, xy, xz, yz = b * x * x, b * y * y, b * z * z, b * x * y, b * x * z, b * y * z
    R = np.empty((3, 3))
    R[0, 0], R[0, 1], R[0, 2] = 1 - yy - zz, xy - a * z, xz + a * y
    R[1, 0], R[1, 1], R[1, 2] = xy + a * z, 1 - xx - zz, yz - a * x
    R[2, 0], R[2, 1], R[2, 2] = xz - a * y, yz + a * x, 1 - xx - yy
    return R


def rotation_vector(R):
    """log(R) as θ a, θ ∈ [0, π] (``hybrid_drake.blocks.orientation``'s float form)."""
    v0, v1, v2 = 0.5 * (R[2, 1] - R[1, 2]), 0.5 * (R[0, 2] - R[2, 0]), 0.5 * (R[1, 0] - R[0, 1])
    cosine = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1)
    s2 = v0 * v0 + v1 * v1 + v2 * v2
    out = np.empty(3)
    if cosine > 0:
        f = 1 + s2 / 6 if s2 < 1e-8 else math.asin(math.sqrt(s2)) / math.sqrt(s2)
    elif s2 < 1e-24:                            # θ = π: the axis from R + I = 2 a aᵀ
        k = 0
        for i in range(1, 3):
            if R[i, i] > R[k, k]:
                k = i
        scale = math.pi / math.sqrt(2 * (R[k, k] + 1))
        for i in range(3):
            out[i] = scale * (R[i, k] + (1.0 if i == k else 0.0))
        return out
    else:
        sq = math.sqrt(s2)
        f = math.atan2(sq, cosine) / sq
    out[0], out[1], out[2] = f * v0, f * v1, f * v2
    return out


def tool_frame(R_WE, axes, S, E):
    """(R, S_W, S⊥_W, E_W) of a tool-fixed constraint frame: R the task
    rows' block of blockdiag(R_WE, R_WE) (``hybrid_drake.blocks.selection.task_rotation``),
    S_W = R S_E Rᵀ, S⊥_W = I − S_W, E_W = R E_E (``ToolFrameSelection``);
    RuntimeError where R is not orthonormal (the tool turns the rows out
    of themselves)."""
    m = axes.shape[0]
    R = R_WE.reshape((3, 3))
    rotation = np.empty((m, m))
    for i in range(m):
        for j in range(m):
            same = (axes[i] < 3) == (axes[j] < 3)
            rotation[i, j] = R[axes[i] % 3, axes[j] % 3] if same else 0.0
    worst = 0.0
    RtR = _mm(rotation.T, rotation)
    for i in range(m):
        for j in range(m):
            worst = max(worst, abs(RtR[i, j] - (1.0 if i == j else 0.0)))
    if worst > 1e-6:
        raise RuntimeError("the tool frame turns the task rows out of themselves; a tool-fixed constraint "
                           "frame needs rows it maps onto themselves")
    S_W = _mm(_mm(rotation, S), rotation.T)
    return rotation, S_W, np.eye(m) - S_W, _mm(rotation, E)


# The arm's kinematic tree for ``chain_kinematics`` (``hybrid_drake.engines.chain``
# builds it from a MultibodyPlant): per body, in topological order.
WELD, REVOLUTE, PRISMATIC = 0, 1, 2


def _axis_rotation(a, angle, R):
    """R ← R(â, angle) = I cos + sin [â]× + (1 − cos) â âᵀ (â unit)."""
    c, s = math.cos(angle), math.sin(angle)
    t = 1.0 - c
    x, y, z = a[0], a[1], a[2]
    R[0, 0], R[0, 1], R[0, 2] = c + t * x * x, t * x * y - s * z, t * x * z + s * y
    R[1, 0], R[1, 1], R[1, 2] = t * x * y + s * z, c + t * y * y, t * y * z - s * x
    R[2, 0], R[2, 1], R[2, 2] = t * x * z - s * y, t * y * z + s * x, c + t * z * z


def _compose(R_A, p_A, R_B, p_B, R_out, p_out):
    """X_out ← X_A X_B (R_out = R_A R_B, p_out = p_A + R_A p_B), in place,
    no temporary arrays (the tick's kinematics run per body, per tick)."""
    for i in range(3):
        p_out[i] = p_A[i] + R_A[i, 0] * p_B[0] + R_A[i, 1] * p_B[1] + R_A[i, 2] * p_B[2]
        for j in range(3):
            R_out[i, j] = R_A[i, 0] * R_B[0, j] + R_A[i, 1] * R_B[1, j] + R_A[i, 2] * R_B[2, j]


def chain_kinematics(q, parent, joint_type, coordinate, R_PF, p_PF, R_MB, p_MB, axis, mass, com, end_body, R_BE,
                     p_BE, gravity, num_joints):
    """(R_WE, p_WE, J, τ_g) of a tree of rigid bodies joined by welds,
    revolute and prismatic joints (``hybrid_drake.engines.chain``: body b's
    joint from its parent's frame F (X_PF) to its own frame M (X_BM = X_MB⁻¹),
    X_FM(q) a rotation about or a translation along F's axis â):

    * X_WB = X_WP X_PF X_FM(q) X_MB, body by body in topological order;
    * J (6 x n, [ω; v], world axes) of E's origin (X_BE on ``end_body``):
      a revolute joint's column is [â_W; â_W × (p_WE − p_WF)], a prismatic
      one's [0; â_W], for the joints between E and the world;
    * τ_g (n): the generalized force of gravity (Drake's
      ``CalcGravityGeneralizedForces``), â_W · ((c − m p_WF) × g) for a
      revolute joint and m â_W · g for a prismatic one, with m and c = Σ m p_WScm
      summed over the joint's subtree.

    tests/test_engines.py checks it against Drake's own kinematics."""
    count = parent.shape[0]
    R_W = np.empty((count, 3, 3))
    p_W = np.empty((count, 3))
    joint_axis = np.zeros((count, 3))
    joint_origin = np.empty((count, 3))
    R_WF = np.empty((3, 3))
    R_FM = np.empty((3, 3))
    R_WM = np.empty((3, 3))
    p_WM = np.empty(3)
    identity = np.eye(3)
    origin = np.zeros(3)
    for b in range(count):
        P = parent[b]
        if P < 0:
            _compose(identity, origin, R_PF[b], p_PF[b], R_WF, joint_origin[b])
        else:
            _compose(R_W[P], p_W[P], R_PF[b], p_PF[b], R_WF, joint_origin[b])
        for i in range(3):
            joint_axis[b, i] = R_WF[i, 0] * axis[b, 0] + R_WF[i, 1] * axis[b, 1] + R_WF[i, 2] * axis[b, 2]
        if joint_type[b] == REVOLUTE:
            _axis_rotation(axis[b], q[coordinate[b]], R_FM)
            _compose(R_WF, joint_origin[b], R_FM, origin, R_WM, p_WM)
        else:
            shift = q[coordinate[b]] if joint_type[b] == PRISMATIC else 0.0
            for i in range(3):
                p_WM[i] = joint_origin[b, i] + joint_axis[b, i] * shift
                for j in range(3):
                    R_WM[i, j] = R_WF[i, j]
        _compose(R_WM, p_WM, R_MB[b], p_MB[b], R_W[b], p_W[b])
    R_WE = np.empty((3, 3))
    p_WE = np.empty(3)
    _compose(R_W[end_body], p_W[end_body], R_BE, p_BE, R_WE, p_WE)
    J = np.zeros((6, num_joints))
    b = end_body
    while b >= 0:
        a = joint_axis[b]
        j = coordinate[b]
        if joint_type[b] == REVOLUTE:
            r0, r1, r2 = p_WE[0] - joint_origin[b, 0], p_WE[1] - joint_origin[b, 1], p_WE[2] - joint_origin[b, 2]
            J[0, j], J[1, j], J[2, j] = a[0], a[1], a[2]
            J[3, j], J[4, j], J[5, j] = a[1] * r2 - a[2] * r1, a[2] * r0 - a[0] * r2, a[0] * r1 - a[1] * r0
        elif joint_type[b] == PRISMATIC:
            J[3, j], J[4, j], J[5, j] = a[0], a[1], a[2]
        b = parent[b]
    subtree_mass = mass.copy()
    moment = np.empty((count, 3))            # Σ m p_WScm over each body's subtree
    for b in range(count):
        for i in range(3):
            moment[b, i] = mass[b] * (p_W[b, i] + R_W[b, i, 0] * com[b, 0] + R_W[b, i, 1] * com[b, 1]
                                      + R_W[b, i, 2] * com[b, 2])
    tau = np.zeros(num_joints)
    g0, g1, g2 = gravity[0], gravity[1], gravity[2]
    for b in range(count - 1, -1, -1):
        a = joint_axis[b]
        if joint_type[b] == REVOLUTE:
            c0 = moment[b, 0] - subtree_mass[b] * joint_origin[b, 0]
            c1 = moment[b, 1] - subtree_mass[b] * joint_origin[b, 1]
            c2 = moment[b, 2] - subtree_mass[b] * joint_origin[b, 2]
            tau[coordinate[b]] = a[0] * (c1 * g2 - c2 * g1) + a[1] * (c2 * g0 - c0 * g2) + a[2] * (c0 * g1 - c1 * g0)
        elif joint_type[b] == PRISMATIC:
            tau[coordinate[b]] = subtree_mass[b] * (a[0] * g0 + a[1] * g1 + a[2] * g2)
        P = parent[b]
        if P >= 0:
            subtree_mass[P] += subtree_mass[b]
            for i in range(3):
                moment[P, i] += moment[b, i]
    return R_WE, p_WE, J, tau


def task_state_of(R_WE, p_WE, J6, v, axes, rotational):
    """([x; ẋ], J): the task rows ``axes`` (spatial indices: 0–2 rotation,
    3–5 translation) of [r_WE; p_WE] (r the rotation vector, where a row is
    rotational) and of J, ẋ = J θ̇ (``hybrid_drake.blocks.kinematics.task_kinematics``)."""
    m = axes.shape[0]
    n = J6.shape[1]
    x6 = np.zeros(6)
    if rotational:
        x6[:3] = rotation_vector(R_WE)
    x6[3:] = p_WE
    J = np.empty((m, n))
    task_state = np.empty(2 * m)
    for i in range(m):
        J[i] = J6[axes[i]]
        task_state[i] = x6[axes[i]]
    task_state[m:] = _mv(J, v)
    return task_state, J
