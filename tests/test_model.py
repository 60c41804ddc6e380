"""The An & Hollerbach arm: URDF against the paper's Eqs. 58 and 60."""

import numpy as np
import pytest

from hybrid_drake.analysis import an_hollerbach as ah
from hybrid_drake.blocks.kinematics import TaskKinematics


@pytest.mark.parametrize("theta2", np.radians([-170, -90, -30, 0, 15, 45, 80, 120, 179]))
def test_mass_matrix_is_eq60(arm_plant, theta2):
    context = arm_plant.CreateDefaultContext()
    arm_plant.SetPositions(context, [0.37, theta2])
    np.testing.assert_allclose(arm_plant.CalcMassMatrix(context), ah.mass_matrix(theta2), rtol=1e-12, atol=1e-12)


def test_gravity_does_no_work(arm_plant, rng):
    context = arm_plant.CreateDefaultContext()
    for _ in range(5):
        arm_plant.SetPositions(context, rng.uniform(-np.pi, np.pi, 2))
        np.testing.assert_allclose(arm_plant.CalcGravityGeneralizedForces(context), 0.0, atol=1e-12)


def test_kinematics_block_is_eq58_and_finite_differences(arm_plant, rng):
    block = TaskKinematics(arm_plant)
    context = block.CreateDefaultContext()
    for _ in range(10):
        q, v = rng.uniform(-np.pi, np.pi, 2), rng.normal(size=2)
        block.GetInputPort("estimated_state").FixValue(context, np.concatenate([q, v]))
        task_state = block.GetOutputPort("task_state").Eval(context)
        J = block.GetOutputPort("jacobian").Eval(context).reshape(2, 2)
        np.testing.assert_allclose(task_state[:2], ah.tip_position(*q), atol=1e-12)
        np.testing.assert_allclose(J, ah.jacobian(*q), atol=1e-12)
        np.testing.assert_allclose(task_state[2:], ah.jacobian(*q) @ v, atol=1e-12)
        h = 1e-6
        J_fd = np.column_stack([(ah.tip_position(*(q + h * e)) - ah.tip_position(*(q - h * e))) / (2 * h)
                                for e in np.eye(2)])
        np.testing.assert_allclose(J, J_fd, atol=1e-8)
