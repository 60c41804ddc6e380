"""The redundant three-link planar arm: its model against closed-form planar
kinematics and dynamics, and the paper's Section 4 on it — without a
null-space term the redundant direction is undriven, with Figure 3's posture
z_θ it is held."""

import numpy as np
import pytest

from hybrid_drake.analysis.stability import contact_stability
from hybrid_drake.blocks.null_space import PostureObjective, posture_reference
from hybrid_drake.diagrams import MakeArmPlant
from hybrid_drake.models import THREE_LINK_URL
from hybrid_drake.tasks import build_task_simulation, make_task, run_task

LENGTHS = np.array([0.40, 0.35, 0.25])
MASSES = np.array([4.0, 3.0, 1.5])


def planar_tip(q):
    angles = np.cumsum(q)
    return np.array([LENGTHS @ np.cos(angles), LENGTHS @ np.sin(angles)])


def planar_mass_matrix(q):
    """Σ m_i J_ciᵀJ_ci + I_i J_ωiᵀJ_ωi for thin rods (COM at mid-link,
    I = m l²/12), written out independently of Drake."""
    angles = np.cumsum(q)
    M = np.zeros((3, 3))
    for i in range(3):
        Jc = np.zeros((2, 3))
        for j in range(i + 1):            # joint j moves link i's centre
            tail = sum(LENGTHS[k] * np.array([-np.sin(angles[k]), np.cos(angles[k])]) for k in range(j, i))
            Jc[:, j] = tail + 0.5 * LENGTHS[i] * np.array([-np.sin(angles[i]), np.cos(angles[i])])
        Jw = np.array([1.0 if j <= i else 0.0 for j in range(3)])
        M += MASSES[i] * Jc.T @ Jc + MASSES[i] * LENGTHS[i] ** 2 / 12 * np.outer(Jw, Jw)
    return M


def test_model_matches_planar_closed_forms():
    plant = MakeArmPlant(THREE_LINK_URL)
    context = plant.CreateDefaultContext()
    rng = np.random.default_rng(31)
    for q in rng.uniform(-2.5, 2.5, size=(10, 3)):
        plant.SetPositions(context, q)
        tip = plant.GetFrameByName("end_effector").CalcPoseInWorld(context).translation()
        np.testing.assert_allclose(tip[:2], planar_tip(q), atol=1e-12)
        np.testing.assert_allclose(plant.CalcMassMatrix(context), planar_mass_matrix(q), rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(plant.GetEffortUpperLimits(), [150.0, 100.0, 50.0])
    np.testing.assert_allclose(posture_reference(plant, np.ones(3)), 0.0)          # limits symmetric about 0


def test_posture_objective_is_a_spring_and_damper_toward_the_reference():
    reference = np.array([0.1, -0.2, 0.3])
    block = PostureObjective(reference)
    context = block.CreateDefaultContext()
    state = np.array([0.5, 0.1, -0.4, 1.0, -2.0, 3.0])
    block.GetInputPort("estimated_state").FixValue(context, state)
    np.testing.assert_allclose(block.GetOutputPort("z_theta").Eval(context),
                               np.concatenate([reference - state[:3], -state[3:]]))
    two_link = MakeArmPlant("package://hybrid_drake/two_link_an_hollerbach.urdf")
    np.testing.assert_allclose(posture_reference(two_link, [0.3, 0.4]), [0.3, 0.4])   # continuous joints


@pytest.fixture(scope="module")
def wall_slide():
    task = make_task("wall-slide", robot="three-link")
    return task, {scheme: run_task(build_task_simulation(task, scheme)) for scheme in ("stable", "generalized")}


def test_without_a_null_space_term_the_redundant_arm_drifts_off_the_wall(wall_slide):
    """Figure 4 as published (no posture: --z-theta none) leaves N(J)
    undriven and the arm drifts off the wall; the stable scheme's own hold
    (the row's, toward the start) keeps it."""
    task, results = wall_slide
    published = run_task(build_task_simulation(task, "stable", z_theta="none"))
    assert published.contact_lost is not None
    assert np.degrees(np.abs(published.joint_angles[-1] - task.q0)).max() > 20.0
    held = results["stable"]
    assert not held.diverged and held.contact_lost is None
    assert np.degrees(np.abs(held.joint_angles[-1] - task.q0)).max() < 5.0


def test_with_a_posture_the_generalized_scheme_holds_the_wall(wall_slide):
    task, results = wall_slide
    generalized = results["generalized"]
    assert not generalized.diverged and generalized.contact_lost is None
    assert generalized.force_error_steady_rel < 0.01 and generalized.tracking_rms_m < 1e-3
    np.testing.assert_allclose(generalized.joint_angles[-1], task.q0, atol=np.radians(1.0))   # back to its posture


def test_in_contact_the_posture_drives_the_null_space():
    """The 1 ms loop in contact: Figure 4 as published (no posture) has the
    null-space pair of N(J) as structural roots (z = 1: nothing drives it);
    Figure 3 with the posture, and Figure 4 with its own hold toward it,
    have none, and every root inside the unit circle."""
    task = make_task("wall-slide", robot="three-link", friction=0.0)
    published = contact_stability(task, "stable", samples=3, z_theta="none")
    held = contact_stability(task, "stable", samples=3)
    generalized = contact_stability(task, "generalized", samples=3)
    for analysis in published.analyses:
        assert analysis.num_structural == 2
        np.testing.assert_allclose(analysis.structural, 1.0, atol=1e-6)
    assert all(a.num_structural == 0 and a.stable for a in generalized.analyses + held.analyses)
