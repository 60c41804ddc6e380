"""The Franka Panda model against an independent evaluation: forward
kinematics from the Panda's modified Denavit–Hartenberg table, and the mass
matrix assembled from that kinematics and the link parameters."""

import numpy as np
import pytest

from hybrid_drake.diagrams import MakeArmPlant
from hybrid_drake.models import PANDA_URL

# Modified DH (Craig): a_{i-1}, d_i, α_{i-1} — Franka's published table.
DH = [(0.0, 0.333, 0.0), (0.0, 0.0, -np.pi / 2), (0.0, 0.316, np.pi / 2), (0.0825, 0.0, np.pi / 2),
      (-0.0825, 0.384, -np.pi / 2), (0.0, 0.0, np.pi / 2), (0.088, 0.0, np.pi / 2)]
FLANGE, TOOL = 0.107, 0.10
# Published link parameters: mass (kg), centre of mass and inertia about it
# (ixx, ixy, ixz, iyy, iyz, izz; kg·m²) in the link frame, links 1 ... 7.
LINKS = [
    (2.74, (0.0, -0.0324958, -0.0675818), (0.0180416958283, 0.0, 0.0, 0.0159136071891, 0.0046758424612, 0.00620690827127)),
    (2.74, (0.0, -0.06861, 0.0322285), (0.0182856182281, 0.0, 0.0, 0.00621358421175, -0.00472844221905, 0.0161514346309)),
    (2.38, (0.0469893, 0.0316374, -0.031704), (0.00771376630908, -0.00248490625138, -0.00332147581033, 0.00989108008727,
                                               -0.00217796151484, 0.00811723558464)),
    (2.38, (-0.0360446, 0.0336853, 0.031882), (0.00799663881132, 0.00347095570217, -0.00241222942995, 0.00825390705278,
                                               0.00235774044121, 0.0102515004345)),
    (2.74, (0.0, 0.0610427, -0.104176), (0.030371374513, 6.50283587108e-07, -1.05129179916e-05, 0.0288752887402,
                                         -0.00775653445787, 0.00444134056164)),
    (1.55, (0.0510509, 0.009108, 0.0106343), (0.00303336450376, -0.000437276865508, 0.000629257294877, 0.00404479911567,
                                              0.000130472021025, 0.00558234286039)),
    (0.54, (0.0109695, 0.0107965, 0.0650411), (0.000888868887021, -0.00012239074652, 3.98699829666e-05,
                                               0.000888001373233, -9.33825115206e-05, 0.0007176834609)),
]


def inertia_matrix(ixx, ixy, ixz, iyy, iyz, izz):
    return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
LIMITS = ([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973],
          [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])


def transform(a, d, alpha, theta):
    ca, sa, ct, st = np.cos(alpha), np.sin(alpha), np.cos(theta), np.sin(theta)
    return np.array([[ct, -st, 0, a], [st * ca, ct * ca, -sa, -d * sa], [st * sa, ct * sa, ca, d * ca], [0, 0, 0, 1]])


def link_frames(q):
    """World poses of panda_link1 ... panda_link7 (the DH frames)."""
    T, frames = np.eye(4), []
    for (a, d, alpha), theta in zip(DH, q):
        T = T @ transform(a, d, alpha, theta)
        frames.append(T)
    return frames


def tool_position(q):
    return (link_frames(q)[-1] @ np.array([0.0, 0.0, FLANGE + TOOL, 1.0]))[:3]


def independent_mass_matrix(q, step=1e-7):
    """Σ_i m_i J_ciᵀJ_ci + J_ωiᵀ R_i I_i R_iᵀ J_ωi from the DH kinematics and
    the published link parameters (nothing read from Drake): J_c by central
    differences of the centres of mass, J_ω from the joint axes."""
    def centres(q):
        return [(F @ np.append(com, 1.0))[:3] for F, (_, com, _) in zip(link_frames(q), LINKS)]

    M = np.zeros((7, 7))
    frames = link_frames(q)
    axes = np.array([F[:3, 2] for F in frames])                 # joint i turns about z of frame i
    for i, (F, (mass, _, inertia)) in enumerate(zip(frames, LINKS)):
        Jc = np.zeros((3, 7))
        for j in range(i + 1):
            e = np.zeros(7)
            e[j] = step
            Jc[:, j] = (centres(q + e)[i] - centres(q - e)[i]) / (2 * step)
        Jw = np.zeros((3, 7))
        Jw[:, :i + 1] = axes[:i + 1].T
        R = F[:3, :3]
        M += mass * Jc.T @ Jc + Jw.T @ R @ inertia_matrix(*inertia) @ R.T @ Jw
    return M


@pytest.fixture(scope="module")
def panda():
    return MakeArmPlant(PANDA_URL)


def configurations(count=8):
    rng = np.random.default_rng(7)
    return rng.uniform(LIMITS[0], LIMITS[1], size=(count, 7))


def test_forward_kinematics_equals_the_dh_table(panda):
    context = panda.CreateDefaultContext()
    for q in configurations():
        panda.SetPositions(context, q)
        for i, F in enumerate(link_frames(q), start=1):
            X = panda.GetFrameByName(f"panda_link{i}").CalcPoseInWorld(context)
            np.testing.assert_allclose(X.GetAsMatrix4(), F, atol=1e-12)
        tool = panda.GetFrameByName("panda_tool").CalcPoseInWorld(context).translation()
        np.testing.assert_allclose(tool, tool_position(q), atol=1e-12)


def test_mass_matrix_equals_an_independent_assembly(panda):
    context = panda.CreateDefaultContext()
    for q in configurations(4):
        panda.SetPositions(context, q)
        np.testing.assert_allclose(panda.CalcMassMatrix(context), independent_mass_matrix(q), atol=1e-6)


def test_published_limits_and_masses(panda):
    np.testing.assert_allclose(panda.GetPositionLowerLimits(), LIMITS[0])
    np.testing.assert_allclose(panda.GetPositionUpperLimits(), LIMITS[1])
    np.testing.assert_allclose(panda.GetEffortUpperLimits(), [87, 87, 87, 87, 12, 12, 12])
    np.testing.assert_allclose(panda.GetVelocityUpperLimits(), [2.175] * 4 + [2.61] * 3)
    context = panda.CreateDefaultContext()
    masses = [panda.GetBodyByName(f"panda_link{i}").get_mass(context) for i in range(8)]
    np.testing.assert_allclose(masses, [2.92, 2.74, 2.74, 2.38, 2.38, 2.74, 1.55, 0.54])
