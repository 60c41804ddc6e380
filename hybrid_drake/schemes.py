"""One description of each hybrid control scheme: a row of ``SCHEMES``.

A scheme is what differs between the paper's Figures 1–4 (and Khatib's
operational-space law beside them); everything else — forward kinematics,
the force error junction, the force law, gravity compensation, the torque
sum — every scheme shares.  ``hybrid_drake.diagrams.MakeHybridController``
wires the block diagram from a row, and ``hybrid_drake.engines.fused``
evaluates the same law from the same row in one system; adding a scheme is
adding a row (and, for a new kind of block, teaching both what it does).

===================  =========  ==================  =======  ===================  ========  =========
scheme               reference  position mapping    S first  force path           z inputs  torque
===================  =========  ==================  =======  ===================  ========  =========
craig-raibert (F1)   task       J⁻¹ (J_inverse)     yes      S⊥ → law → Jᵀ        —         joint PD
zhang-paul (F2)      joint      J⁻¹SJ               no       S⊥ → law → Jᵀ        —         joint PD
generalized (F3)     task       (SJ)⁺               no       law → (S⊥J)ᵀ         z_θ, z_τ  joint PD
stable (F4)          task       (SJ)⁺               no       S⊥ → law → Jᵀ        —         joint PD
operational-space    task       — (Λ S in the law)  no       S⊥ → law → the law   —         Khatib
===================  =========  ==================  =======  ===================  ========  =========
"""

from __future__ import annotations

from dataclasses import dataclass

# Force-path forms.
SELECT_THEN_LAW = "S_perp -> law -> J^T"          # Figures 1, 2, 4 (and operational-space, into its law)
LAW_THEN_MAPPING = "law -> (S_perp J)^T"          # Figure 3 (Eq. 34)
FORCE_PATHS = (SELECT_THEN_LAW, LAW_THEN_MAPPING)

# What drives a redundant arm's self-motion (``Scheme.self_motion``).
SELF_MOTION = ("z_theta", "held", "law", "reference", "undriven")

# Torque models: the joint PD law after a kinematic mapping, or Khatib's law.
JOINT_PD = "joint PD"
OPERATIONAL_SPACE = "operational space"


@dataclass(frozen=True)
class Scheme:
    """What one scheme's controller is made of (see the module table).

    name: the scheme's name (``SCHEMES`` key).  figure: where it is drawn.
    reference: ``task`` (``desired_task_state`` [x_d; ẋ_d]) or ``joint``
    (``desired_joint_state`` [θ_d; θ̇_d]).  position_mapping: the mapping of
    ``hybrid_drake.blocks.mappings`` the position path applies (for
    operational-space, (SJ)⁺ stands for it where the analysis asks for one:
    its null space N(SJ) is the directions no motion feedback reaches, but
    the law itself maps nothing: ``position_block`` is None).
    position_block: the name of the position mapping's block.
    select_before_mapping: S is applied to the task error before the mapping
    (Figure 1's S → J⁻¹).  force_path: ``SELECT_THEN_LAW`` (S⊥ → force law →
    Jᵀ) or ``LAW_THEN_MAPPING`` (force law → (S⊥J)ᵀ).  force_mapping,
    force_block: the force path's mapping and its block (None: the torque
    model takes the force command itself).  null_space_inputs: the
    null-space input ports ([z_θ; ż_θ] at the position law, Eq. 35; z_τ at
    the torque sum, Eq. 36).  torque_model: ``JOINT_PD`` (τ = Kp θ_es +
    Kv θ̇_es, optionally through inverse dynamics) or ``OPERATIONAL_SPACE``
    (``hybrid_drake.blocks.operational_space``).  self_motion: what moves
    a redundant arm's self-motion (the directions no task row sees):
    ``z_theta`` (the null-space input's objective, Eq. 35), ``held``
    (Figure 4 has no null-space term; beyond the figure, as gravity
    compensation is, the controller's own z_θ = [θ_ref − θ; −θ̇] through
    [I − J⁺J] holds it at the posture given, the task's start, with Kp, Kv,
    so a redundant arm's free joints neither drift nor spin; given no
    posture — the paper's figures, Eq. 57 — Figure 4 is as published),
    ``law`` (the operational-space
    law's own null-space posture), ``reference`` (a joint reference holds
    every joint) or ``undriven`` (Figure 1, kept as published).
    style: how every plot draws it, (colour, line style, width, z-order).
    """

    name: str
    figure: str
    reference: str
    position_mapping: str
    position_block: str | None
    select_before_mapping: bool
    force_path: str
    force_mapping: str | None
    force_block: str | None
    null_space_inputs: tuple[str, ...]
    torque_model: str
    self_motion: str = "undriven"
    style: tuple = ("0.35", "-", 1.3, 3)

    def __post_init__(self):
        if self.reference not in ("task", "joint"):
            raise ValueError(f"scheme {self.name}: reference must be task or joint, got {self.reference!r}")
        if self.force_path not in FORCE_PATHS:
            raise ValueError(f"scheme {self.name}: unknown force path {self.force_path!r}")
        if self.torque_model not in (JOINT_PD, OPERATIONAL_SPACE):
            raise ValueError(f"scheme {self.name}: unknown torque model {self.torque_model!r}")
        if self.self_motion not in SELF_MOTION:
            raise ValueError(f"scheme {self.name}: unknown self-motion {self.self_motion!r}")

    @property
    def position_reference(self) -> str:
        """The position reference's input port."""
        return "desired_joint_state" if self.reference == "joint" else "desired_task_state"

    @property
    def operational_space(self) -> bool:
        return self.torque_model == OPERATIONAL_SPACE

    @property
    def has_z_theta(self) -> bool:
        """A null-space objective z_θ input (Eq. 35)."""
        return "z_theta" in self.null_space_inputs

    @property
    def has_z_tau(self) -> bool:
        """A null-space torque z_τ input (Eq. 36)."""
        return "z_tau" in self.null_space_inputs

    def holds_self_motion(self, num_joints: int, num_rows: int, posture) -> bool:
        """Whether the controller adds its own self-motion hold: the row says
        ``held``, the arm has self-motion (more joints than task rows) and a
        posture to hold it at is given."""
        return self.self_motion == "held" and num_joints > num_rows and posture is not None

    def __getitem__(self, index):
        """(figure, position mapping), the old tuple's reading."""
        return (self.figure, self.position_mapping)[index]


SCHEMES: dict[str, Scheme] = {scheme.name: scheme for scheme in (
    Scheme("craig-raibert", "Figure 1", "task", "jacobian_inverse", "J_inverse", True,
           SELECT_THEN_LAW, "jacobian_transpose", "J_transpose", (), JOINT_PD,
           style=("tab:red", "-", 1.3, 3)),
    Scheme("zhang-paul", "Figure 2", "joint", "zhang_paul", "J_inverse_S_J", False,
           SELECT_THEN_LAW, "jacobian_transpose", "J_transpose", (), JOINT_PD, "reference",
           style=("tab:orange", "-", 1.3, 3)),
    Scheme("generalized", "Figure 3", "task", "selected_pseudoinverse", "SJ_pseudoinverse", False,
           LAW_THEN_MAPPING, "force", "S_perp_J_transpose", ("z_theta", "z_tau"), JOINT_PD, "z_theta",
           style=("tab:green", "--", 1.4, 4)),
    Scheme("stable", "Figure 4", "task", "selected_pseudoinverse", "SJ_pseudoinverse", False,
           SELECT_THEN_LAW, "jacobian_transpose", "J_transpose", (), JOINT_PD, "held",
           style=("tab:blue", "-", 3.0, 2)),
    Scheme("operational-space", "Khatib 1987", "task", "selected_pseudoinverse", None, False,
           SELECT_THEN_LAW, None, None, (), OPERATIONAL_SPACE, "law",
           style=("tab:purple", "-", 1.3, 3)),
)}


def check_scheme(scheme: str) -> str:
    if scheme not in SCHEMES:
        raise ValueError(f"unknown scheme {scheme!r}; choose one of {', '.join(SCHEMES)}")
    return scheme


CONSTRAINT_FRAMES = ("world", "end_effector")


def check_constraint_frame(frame: str) -> str:
    """``world`` or ``end_effector`` (``end-effector`` accepted)."""
    frame = str(frame).replace("-", "_")
    if frame not in CONSTRAINT_FRAMES:
        raise ValueError(f"unknown constraint frame {frame!r}; choose world or end-effector")
    return frame
