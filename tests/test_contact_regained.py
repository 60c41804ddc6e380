"""Contact lost and regained, by the true force (Drake's contact results):
the force law re-approaches at a bounded speed after a loss, each episode
is recorded, and a run that never touches or ends out of contact says so."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from hybrid_drake.blocks.control_laws import APPROACH_SPEED, REAPPROACH_DISTANCE
from hybrid_drake.blocks.kinematics import forward_kinematics
from hybrid_drake.application.tables import task_table
from hybrid_drake.diagrams import MakeArmPlant
from hybrid_drake.tasks.contact_tasks import build_task_simulation, make_task, run_task, task_gains, world_direction


def _wall_slide_with(events, duration, **gains):
    task = make_task("wall-slide", duration=duration)
    task.scenario = dataclasses.replace(task.scenario, movable_surfaces=True)
    task.events = [(when, name, action) for when, name, action in events]
    return run_task(build_task_simulation(task, "stable", gains=dataclasses.replace(task_gains(task.arm), **gains)))


def _step_back(distance):
    """The wall retreats ``distance`` m along the press direction, and stays."""
    def action(simulation):
        scenario, plant = simulation.task.scenario, simulation.closed_loop.plant
        wall = scenario.surfaces[0]
        moved = dataclasses.replace(wall, point=wall.point + distance * wall.inward_normal)
        scenario.place_surface(plant, plant.GetMyMutableContextFromRoot(simulation.simulator.get_mutable_context()),
                               moved)
    return action


def test_a_wall_that_steps_back_is_found_again():
    """4 cm is beyond what the tool coasts after the loss: only the
    re-approach finds the wall (giving up at once never does)."""
    events = [(2.0, "wall steps back 40 mm", _step_back(0.04))]
    result = _wall_slide_with(events, 3.5)
    assert not result.diverged and result.touched and result.ends_in_contact
    ((lost, regained),) = result.contact_episodes
    assert lost == pytest.approx(2.0, abs=0.01)
    # the tool coasts ~1 cm while the law waits for the loss, then searches at the approach speed
    assert 2.0 + 0.02 / APPROACH_SPEED < regained < 2.0 + 0.05 / APPROACH_SPEED
    assert result.force_error_steady_rel < 0.05     # 2.2 %: the two-link's k_i = 10 1/s settles it in ~1 s
    assert result.to_json()["contact_episodes"] == [{"lost": lost, "regained": regained}]
    assert "regained 2." in task_table([result])[1]
    gave_up = _wall_slide_with(events, 3.5, force_reapproach_distance=0.0)
    assert gave_up.contact_episodes == [(pytest.approx(2.0, abs=0.01), None)] and not gave_up.ends_in_contact
    assert "ends out of contact" in task_table([gave_up])[1]


def test_a_wall_removed_for_0_2_s_and_put_back_records_both_times():
    def filter_wall(remove):
        def action(simulation):
            scenario = simulation.task.scenario
            change = scenario.remove_surface if remove else scenario.restore_surface
            change(simulation.closed_loop, simulation.simulator.get_mutable_context(), scenario.surfaces[0].name)
        return action

    result = _wall_slide_with([(2.0, "wall removed", filter_wall(True)), (2.2, "wall back", filter_wall(False))], 3.0)
    assert not result.diverged and result.ends_in_contact
    lost, regained = result.contact_episodes[0]
    assert lost == pytest.approx(2.0, abs=0.01) and regained == pytest.approx(2.2, abs=0.01)
    assert result.contact_lost == lost and result.contact_regained
    assert result.force_error_steady_rel < 0.05     # 4.4 % 0.8 s after: the two-link's k_i = 10 1/s


def test_approach_after_the_wall_is_gone_searches_at_the_bounded_speed_then_rests():
    """Nothing to regain: the tool moves on at the approach speed for the
    search distance, then the law gives up and the arm comes to rest."""
    task = make_task("approach")
    result = run_task(build_task_simulation(task, "stable"))
    assert not result.diverged and result.touched and not result.ends_in_contact
    assert result.events and result.events[0]["event"] == "wall removed"
    assert result.normal_force.max() > 0.9 * result.force           # it did press before the loss
    assert result.normal_force[-1] == 0.0                           # the wall is gone: no contact force at all
    assert result.contact_episodes == [(pytest.approx(2.4, abs=0.01), None)]
    assert result.contact_lost == pytest.approx(2.4, abs=0.01) and not result.contact_regained
    plant = MakeArmPlant(task.arm)
    n = world_direction(task.arm, task.normal)
    along = np.array([forward_kinematics(plant, q, task.arm.end_effector, ("x", "y", "z")) @ n
                      for q in result.joint_angles])
    speed = np.gradient(along, result.time)
    searching = (result.time > 2.7) & (result.time < 3.3)
    np.testing.assert_allclose(speed[searching], APPROACH_SPEED, rtol=0.02)
    wall = task.scenario.surfaces[0].point @ n - task.scenario.tool.radius      # the tool centre at first touch
    assert REAPPROACH_DISTANCE < along[-1] - wall < REAPPROACH_DISTANCE + 0.02
    assert result.final_joint_speed < 1e-3 and np.max(np.abs(speed[result.time > 3.8])) < 1e-3
    assert np.all(np.abs(result.joint_angles) < 2 * np.pi)
    assert "ends out of contact: lost 2.40 s after 'wall removed' at 2.4 s" in task_table([result])[1]


def test_a_run_that_never_touches_says_so():
    result = run_task(build_task_simulation(make_task("approach", duration=0.05), "stable"))
    assert not result.touched and result.contact_episodes == [] and result.contact_lost is None
    assert result.to_json()["touched"] is False
    assert task_table([result])[1].rstrip().endswith("never touched")


def test_contact_episodes_from_a_force_record():
    from hybrid_drake.tasks.contact_tasks import CONTACT_LOSS_TIME, contact_episodes

    t = np.arange(0.0, 2.0, 1e-3)
    force = np.full_like(t, 10.0)
    for start, end in ((0.3, 0.5), (0.8, 0.81), (1.2, 1.4), (1.7, 2.0)):     # 0.8–0.81: a blip, no loss
        force[(t >= start) & (t < end)] = 0.0
    force[(t >= 1.3) & (t < 1.3 + 0.5 * CONTACT_LOSS_TIME)] = 10.0           # a rebound: not regained yet
    touched, episodes = contact_episodes(t, force, 10.0)
    assert touched
    assert episodes == [(pytest.approx(0.3), pytest.approx(0.5)), (pytest.approx(1.2), pytest.approx(1.4)),
                        (pytest.approx(1.7), None)]
    assert contact_episodes(t, np.zeros_like(t), 10.0) == (False, [])
    assert contact_episodes(t, np.full_like(t, 10.0), 10.0) == (True, [])
