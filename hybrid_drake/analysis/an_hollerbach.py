"""An & Hollerbach's two-link example in closed form (paper Appendix B).

These are the paper's own formulas, written independently of Drake: the
Jacobian (Eq. 58), the mass matrix (Eq. 60) and the linearized closed loop
(Eq. 57).  Tests and the benchmark compare Drake's linearization with them.
"""

from __future__ import annotations

import numpy as np

L1, L2 = 0.462, 0.4445          # m
M1, M2 = 120.1, 2.104           # kg
I1, I2 = 8.095, 0.253           # kg m^2, about each link's centre of mass


def jacobian(theta1: float, theta2: float) -> np.ndarray:
    """Eq. 58: the tip's planar Jacobian."""
    s1, c1 = np.sin(theta1), np.cos(theta1)
    s12, c12 = np.sin(theta1 + theta2), np.cos(theta1 + theta2)
    return np.array([[-L1 * s1 - L2 * s12, -L2 * s12],
                     [L1 * c1 + L2 * c12, L2 * c12]])


def tip_position(theta1: float, theta2: float) -> np.ndarray:
    return np.array([L1 * np.cos(theta1) + L2 * np.cos(theta1 + theta2),
                     L1 * np.sin(theta1) + L2 * np.sin(theta1 + theta2)])


def mass_matrix(theta2: float) -> np.ndarray:
    """Eqs. 59–60."""
    c2 = np.cos(theta2)
    m11 = I1 + I2 + M2 * L1 * L2 * c2 + 0.25 * (M1 * L1**2 + M2 * L2**2) + M2 * L1**2
    m22 = I2 + 0.25 * M2 * L2**2
    m12 = I2 + 0.25 * M2 * L2**2 + 0.5 * M2 * L1 * L2 * c2
    return np.array([[m11, m12], [m12, m22]])


def joint_mapping(theta1: float, theta2: float, S, stable: bool) -> np.ndarray:
    """J⁻¹SJ (An & Hollerbach), or (SJ)⁺(SJ) (the paper's Figure 5) with
    numpy's SVD pseudoinverse."""
    J = jacobian(theta1, theta2)
    SJ = np.asarray(S) @ J
    return np.linalg.pinv(SJ) @ SJ if stable else np.linalg.solve(J, SJ)


def closed_loop_matrix(theta1: float, theta2: float, S, kp, kv, stable: bool = False) -> np.ndarray:
    """Eq. 57: [[0, I], [−M⁻¹ Kp G, −M⁻¹ Kv G]] with G the joint mapping."""
    G = joint_mapping(theta1, theta2, S, stable)
    M_inverse = np.linalg.inv(mass_matrix(theta2))
    n = G.shape[0]
    return np.block([[np.zeros((n, n)), np.eye(n)],
                     [-M_inverse @ np.diag(kp) @ G, -M_inverse @ np.diag(kv) @ G]])


def eigenvalues(theta1: float, theta2: float, S, kp, kv, stable: bool = False) -> np.ndarray:
    return np.linalg.eigvals(closed_loop_matrix(theta1, theta2, S, kp, kv, stable))
