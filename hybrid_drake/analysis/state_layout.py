"""Where each part of a closed loop's state sits in the vector the
linearization seeds.

The state the analysis seeds is the continuous state, or (a discrete loop)
every discrete group stacked in order (``stacked_state``).  ``StateLayout``
finds the plant's q and v, the force law's contact-mode logic (left out: its
rows and columns vanish in contact) and its integrator in that vector by
writing distinct markers into a scratch context (``_sentinel_indices``), and
gives the index sets every configuration's analysis uses.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

def _sentinel_indices(diagram, fill: Callable, discrete: bool) -> dict:
    """Where each part of the state sits in the stacked state vector: ``fill``
    writes distinct marker values into a scratch context and returns
    {name: markers}; the markers are then found in the stacked vector."""
    context = diagram.CreateDefaultContext()
    markers = fill(context)
    stacked = stacked_state(context, discrete)
    return {name: np.array([int(np.flatnonzero(stacked == v)[0]) for v in values]) for name, values in markers.items()}


def stacked_state(context, discrete: bool) -> np.ndarray:
    """The state the linearization seeds: the continuous state, or every
    discrete group stacked in order."""
    if not discrete:
        return context.get_continuous_state_vector().CopyToVector()
    state = context.get_discrete_state()
    return np.concatenate([state.get_vector(i).CopyToVector() for i in range(state.num_groups())])


class StateLayout:
    """The stacked state of ``closed_loop``'s diagram (``discrete``: its
    discrete groups; else its continuous state): ``markers`` {part: indices
    in the stacked state} for ``q``, ``v`` and, where the force law has them,
    ``logic`` and ``integral``; ``kept`` the stacked indices linearized (all
    but the logic); ``position_indices``, ``velocity_indices``,
    ``other_indices``, ``undriven`` (the integrator) and
    ``keep_out_of_contact`` (all but it) among the kept states;
    ``group_offsets`` the discrete groups' starts."""

    # The force law's contact mode during linearization: in contact.
    logic_state = np.array([1.0, 0.0])

    def __init__(self, closed_loop, context, discrete: bool):
        self.discrete = discrete
        if discrete:
            group_sizes = [context.get_discrete_state().get_vector(i).size()
                           for i in range(context.num_discrete_state_groups())]
            self.group_offsets = np.concatenate([[0], np.cumsum(group_sizes)]).astype(int)
        self.num_all_states = stacked_state(context, discrete).size
        if self.num_all_states == 0:
            raise ValueError("the closed loop has no state to linearize")
        self.markers = self._find(closed_loop)
        logic = self.markers.get("logic", np.zeros(0, dtype=int))
        self.kept = np.setdiff1d(np.arange(self.num_all_states), logic)
        self.num_states = self.kept.size
        self.seed_gradient = np.zeros((self.num_all_states, self.num_states))    # ∂(stacked state)/∂(kept states)
        self.seed_gradient[self.kept, np.arange(self.num_states)] = 1.0
        self.position_indices = np.searchsorted(self.kept, self.markers["q"])
        self.velocity_indices = np.searchsorted(self.kept, self.markers["v"])
        self.other_indices = np.setdiff1d(np.arange(self.num_states),
                                          np.concatenate([self.position_indices, self.velocity_indices]))
        self.has_integral = "integral" in self.markers
        if self.has_integral:
            self.undriven = np.searchsorted(self.kept, self.markers["integral"])
            self.keep_out_of_contact = np.setdiff1d(np.arange(self.num_states), self.undriven)

    def _find(self, closed_loop) -> dict:
        plant = closed_loop.plant
        law = closed_loop.controller.force_law
        n = plant.num_positions()
        law_system = closed_loop.controller_system

        def fill(context):
            plant_context = plant.GetMyMutableContextFromRoot(context)
            q, v = 1000.0 + np.arange(n), 2000.0 + np.arange(n)
            plant.SetPositionsAndVelocities(plant_context, np.concatenate([q, v]))
            markers = {"q": q, "v": v}
            law_context = law.GetMyMutableContextFromRoot(context) if law_system is not None else None
            if law_context is not None and getattr(law, "has_modes", False):
                logic = np.array([3000.0, 3001.0])
                law_context.SetDiscreteState(law._mode_group, logic)
                markers["logic"] = logic
            if law_context is not None and law.has_integral:
                integral = 4000.0 + np.arange(law.num_directions)
                if law.discrete:
                    law_context.SetDiscreteState(law._integral_group, integral)
                else:
                    law_context.SetContinuousState(integral)
                markers["integral"] = integral
            return markers

        return _sentinel_indices(closed_loop.diagram, fill, self.discrete)

    def full_state(self, state) -> np.ndarray:
        """A kept-state vector placed into the whole stacked state (logic
        states from ``logic_state``)."""
        full = np.zeros(self.num_all_states)
        if "logic" in self.markers:
            full[self.markers["logic"]] = self.logic_state
        full[self.kept] = state
        return full

    def default_state(self, q) -> np.ndarray:
        """Kept state with the plant at q, at rest, everything else zero."""
        state = np.zeros(self.num_states)
        state[self.position_indices] = q
        return state
