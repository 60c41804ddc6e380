"""The blocks of the paper's figures, one ``LeafSystem`` (or a small diagram of
Drake C++ primitives) each: selection (S, S⊥), task kinematics (x, ẋ, J), the
Jacobian mappings and their singularity policy, the null-space projections,
the summing junctions, the position and force control laws, and the wrist
force/torque sensor."""
