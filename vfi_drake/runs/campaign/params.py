"""The campaign's fixed parameters, shared by its sampling, scoring and report."""

from __future__ import annotations

#: The referee's tolerance: a margin below −TOL_M (m) or −TOL_RAD (rad) is a violation.
TOL_M = 1e-3
TOL_RAD = 1e-3
#: Constraint kinds whose margins are angles (rad), judged against TOL_RAD.
ANGLE_KINDS = ("cone", "joint_limits", "joint_bounds")
VELOCITY_DURATION_S = 5.0
TORQUE_DURATION_S = 2.0
TORQUE_TIME_STEP_S = 0.002
MAX_START_ATTEMPTS = 200
#: Points on the robot that obstacles are placed around: (frame, p in frame, body radius).
ROBOT_POINTS = {
    "l_hand": ("l_hand", (0.0, 0.0, 0.0), 0.03),
    "cup_base": ("l_cup", (0.0, 0.0, -0.05), 0.025),
    "l_elbow": ("l_elbow", (0.0, 0.0, 0.0), 0.03),
}
CUP_RADIUS = 0.025
TORSO = ("abs_y", "abs_x", "abs_z", "bust_y", "bust_x")
CUP_TOP = (0.0, 0.0, 0.03)  # in l_cup: base at −0.05, 0.08 m long
#: The envelope's scene-collision constraint: every non-filtered collision-geometry pair
#: (robot–robot, robot–table) within SCENE_INFLUENCE_M gets a VFI row keeping SCENE_D_SAFE_M.
#: At the paper's pose the closest pair (chest–right upper arm, held fixed relative to each
#: other) is 22.2 mm apart (pinned by tests/test_claims.py), so d_safe must stay below that.
SCENE_INFLUENCE_M = 0.05
SCENE_D_SAFE_M = 0.005
#: Starts must clear every scene pair by d_safe plus this much.
SCENE_START_CLEARANCE_M = 0.002
#: The referee measures scene distances up to this range (beyond: reported as this range).
SCENE_REFEREE_RANGE_M = 0.2
#: Fraction of episodes that get a moving sphere (constraint kind ``moving_sphere``).
MOVING_FRACTION = 0.35
#: Fraction of torque episodes that start moving (a random joint velocity, scaled into Lemma 1's
#: premise by PREMISE_SAFETY).
MOVING_START_FRACTION = 0.5
#: Constraint kinds of moving obstacles: outside Lemma 1, judged and reported on their own.
MOVING_KINDS = ("moving_sphere", "moving_plane")
#: A moving torque start is scaled to at most this fraction of the largest initial velocity
#: meeting Lemma 1's premise on every row (its bound ``η₁ D̃₀ ≥ 2|Ḋ₀|`` is then met with room).
PREMISE_SAFETY = 0.9
#: Episodes with a moving obstacle draw second-order gains whose slow root (the slowest decay
#: rate ``(η₁ − √(η₁² − 4η₂))/2`` eq. 6 allows) is at least this (1/s); see
#: :func:`vfi_drake.runs.campaign.sampling.sample_gains`.
MOVING_SLOW_ROOT = 1.0
#: Largest ``η₂ / (η₁²/4)`` drawn (η₁² > 4η₂ with room).
ETA2_MAX_FRACTION = 0.95

__all__ = ["ANGLE_KINDS", "CUP_RADIUS", "CUP_TOP", "ETA2_MAX_FRACTION", "MAX_START_ATTEMPTS", "MOVING_FRACTION",
           "MOVING_KINDS", "MOVING_SLOW_ROOT", "MOVING_START_FRACTION", "PREMISE_SAFETY", "ROBOT_POINTS", "SCENE_D_SAFE_M", "SCENE_INFLUENCE_M",
           "SCENE_REFEREE_RANGE_M", "SCENE_START_CLEARANCE_M", "TOL_M", "TOL_RAD", "TORQUE_DURATION_S",
           "TORQUE_TIME_STEP_S", "TORSO", "VELOCITY_DURATION_S"]
