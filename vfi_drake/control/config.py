"""What a user tunes in a VFI controller (scenario key ``controller``)."""

from __future__ import annotations

from dataclasses import dataclass, field

from vfi_drake.constraints.registry import ConstraintConfig
from vfi_drake.control.qp import QpConfig
from vfi_drake.control.tasks.multi import MultiTaskConfig
from vfi_drake.control.tasks.priorities import PrioritiesTaskConfig
from vfi_drake.control.tasks.registry import KINDS as SINGLE_TASK_KINDS
from vfi_drake.control.tasks.registry import LeafTaskConfig, check_kind
from vfi_drake.core.config import require, require_nonnegative, require_positive
from vfi_drake.core.vfi import VfiGains

#: What ``controller.task`` may hold: one task, several stacked with weights, or strict levels.
TaskConfig = LeafTaskConfig | MultiTaskConfig | PrioritiesTaskConfig

#: Scenario ``kind`` → config class of every task kind.
TASK_KINDS: dict[str, type] = {**SINGLE_TASK_KINDS, "multi": MultiTaskConfig, "priorities": PrioritiesTaskConfig}
check_kind(MultiTaskConfig)
check_kind(PrioritiesTaskConfig)


@dataclass
class ControllerConfig:
    """Everything a user tunes in a VFI controller (scenario key ``controller``).

    ``eta``/``damping`` are eq. (1)'s η and λ; ``kd``/``kp`` eq. (2)'s gains (``kd² − 4kp > 0``);
    ``k`` scales eq. (3)'s acceleration bounds. The paper's ``g(x̃̇) = ‖x̃̇‖`` is zero when the
    robot starts at rest, which would pin it there (``γ_l = γ_u = 0``); ``g_error_gain`` adds
    ``g_error_gain·‖x̃‖``, which also vanishes at convergence so eq. (3)'s stopping effect stays
    (0 reproduces the paper's g exactly). ``constrained: false`` is the paper's "QP" baseline: no
    VFI rows and no eq. (3) bounds. ``hold_kp``/``hold_kd`` hold the uncontrolled joints in
    torque mode.

    ``discrete_correction`` (velocity level) accounts for the command being held over a control
    period ``control_period`` (default: the scenario's ``time_step``), see
    :func:`vfi_drake.core.vfi.vfi_rhs`; the correction's curvature is evaluated at the last
    command, and the constrained velocity QP keeps the new command within
    ``max_joint_acceleration·Δt`` of it and within ``max_joint_speed`` (rad/s; default the
    model's velocity limits), as the servos do. ``curvature_at_command`` re-checks that
    curvature at the new command (one SQP step, :func:`vfi_drake.control.fallback.curvature_at_command`;
    ≈ 0.3 ms a step on the paper's workload); a command that breaks the re-checked rows is
    never sent.

    What happens when a QP has no solution is :mod:`vfi_drake.control.fallback`'s policy; these
    fields tune it. ``relax_eq3_on_infeasible`` (torque level): solve again with eq. (3)'s box
    widened to ``±max_joint_acceleration`` (rad/s²) — safety rows before the task-related
    damping bounds. ``soften_moving_on_infeasible``: when rows of moving obstacles (beyond
    Lemma 1) are among the rows, solve once more with only those rows softened at a cost of
    ``½·moving_slack_weight·Σ(s_i/‖A_i‖)²`` (:func:`vfi_drake.control.qp.solve_with_soft_rows`);
    such a step still counts as a fallback (``VfiDiagnostics.moving_softened``). At the torque
    level the static rows of that QP run ``softened_static_gain_scale`` (c) times faster, with
    gains ``(c·η₁, c²·η₂)``: the same VFIs (``η₁² > 4η₂`` is kept and Lemma 1's premise only
    gets weaker), which let the arm accelerate away from the obstacle toward a static boundary
    at c² times the rate a resting row allows. Scene-collision constraints with gains of their
    own keep them.
    """

    constrained: bool = True
    eta: float = 0.36
    damping: float = 0.01
    kd: float = 1.5
    kp: float = 0.3
    k: float = 10.0
    g_error_gain: float = 0.3
    vfi: VfiGains = field(default_factory=VfiGains)
    hold_kp: float = 400.0
    hold_kd: float = 40.0
    qp: QpConfig = field(default_factory=QpConfig)
    discrete_correction: bool = True
    curvature_at_command: bool = True
    control_period: float | None = None
    max_joint_speed: float | None = None
    relax_eq3_on_infeasible: bool = True
    max_joint_acceleration: float = 50.0
    soften_moving_on_infeasible: bool = True
    moving_slack_weight: float = 1e6
    softened_static_gain_scale: float = 2.0
    task: TaskConfig = field(default_factory=SINGLE_TASK_KINDS["point_to_plane"])
    constraints: list[ConstraintConfig] = field(default_factory=list)

    def __post_init__(self) -> None:
        require_positive("eta", self.eta)
        require_nonnegative("damping", self.damping)
        require_positive("kd", self.kd)
        require_positive("kp", self.kp)
        require(self.kd**2 - 4 * self.kp > 0, "kd", self.kd, f"kd² − 4·kp must be > 0 (kp = {self.kp})")
        require_positive("k", self.k)
        require_nonnegative("g_error_gain", self.g_error_gain)
        require_nonnegative("hold_kp", self.hold_kp)
        require_nonnegative("hold_kd", self.hold_kd)
        if self.control_period is not None:
            require_positive("control_period", self.control_period)
        if self.max_joint_speed is not None:
            require_positive("max_joint_speed", self.max_joint_speed)
        require_positive("max_joint_acceleration", self.max_joint_acceleration)
        require_positive("moving_slack_weight", self.moving_slack_weight)
        require(self.softened_static_gain_scale >= 1.0, "softened_static_gain_scale", self.softened_static_gain_scale,
                "must be >= 1 (1: the static rows keep their gains)")
        names = [c.name for c in self.constraints]
        dup = sorted({n for n in names if names.count(n) > 1})
        require(not dup, "constraints", dup, "constraint names must be unique")


__all__ = ["ControllerConfig", "TASK_KINDS", "TaskConfig"]
