# The paper's cup-on-table experiment (Quiroz-Omaña & Adorno, RA-L 2019, Sec. VI-A), velocity
# inputs (Sec. VI-B). The torque-input variant (Sec. VI-C) is cup_on_table_torque.yaml, which
# starts from this file. `vfi-drake reproduce` runs each with controller.constrained false (QP)
# and true (CQP).
#
# Frames: pelvis frame = world; +z up, +x the robot's left, -y forward. Units: m, rad, s.
name: cup_on_table
mode: velocity
time_step: 0.02          # 50 Hz, the rate of the real robot's drivers (Sec. VI-D)
duration: 20.0
# Start: left arm held out forward, almost straight (elbow 3° from its 1° hyper-extension
# limit), cup upright. Lowering the hand with the minimum-norm joint motion (the QP) tilts the
# cup and hyper-extends the elbow; the CQP must find another way down.
initial_positions:
  head_y: 0.0
  l_shoulder_y: 0.03490658503988659
  l_shoulder_x: 1.5707963267948966
  l_elbow_y: -0.03490658503988659
  r_shoulder_y: -1.5707963267948966
  r_shoulder_x: 1.5707963267948966
# 5-DOF torso + 4-DOF left arm; head and right arm are held.
controlled_joints: [abs_y, abs_x, abs_z, bust_y, bust_x, l_shoulder_y, l_shoulder_x, l_arm_z, l_elbow_y]
table:
  pose: {xyz: [0.105, -0.38, 0.0]}
  size: [0.40, 0.30, 0.02]
cup: {frame: l_cup, base_offset: -0.05}
# The paper's experiment has exactly the 15 rows of Sec. VI-D below; SceneGraph referees every
# collision-geometry pair but no implicit scene_collision rows are added (the default for
# scenarios that do not say otherwise is a 5 mm protection of every pair).
collision_protection: null
controller:
  eta: 0.36              # eq. (1) convergence gain
  damping: 0.01          # eq. (1) λ
  kd: 1.5                # eq. (2), torque inputs
  kp: 0.3
  vfi: {eta: 0.36, eta1: 1.5, eta2: 0.3}
  # Task: the signed distance from the cup's base to the table top (x̃ = d_{p,n_π}); the cup
  # stops 5 mm above the table so that it touches without penetrating.
  task:
    kind: point_to_plane
    point: {frame: l_cup, p: [0.0, 0.0, -0.05]}
    plane: {frame: world, normal: [0.0, 0.0, 1.0], p: [0.0, 0.0, 0.0]}
    target_distance: 0.005
  constraints:
    # Eq. (11): cup axis within phi_safe of the vertical.
    - {kind: cone, name: cup_cone, line: {frame: l_cup, direction: [0, 0, 1]}, reference: {frame: world, direction: [0, 0, 1]}, phi_safe: 0.1}
    # Eq. (14): four lateral planes around the target region, normals pointing inwards.
    - {kind: plane, name: lateral_1, point: {frame: l_cup, p: [0, 0, -0.05]}, plane: {frame: world, normal: [1, 0, 0], p: [0.055, 0, 0]}, d_safe: 0.01}
    - {kind: plane, name: lateral_2, point: {frame: l_cup, p: [0, 0, -0.05]}, plane: {frame: world, normal: [-1, 0, 0], p: [0.155, 0, 0]}, d_safe: 0.01}
    - {kind: plane, name: lateral_3, point: {frame: l_cup, p: [0, 0, -0.05]}, plane: {frame: world, normal: [0, 1, 0], p: [0, -0.43, 0]}, d_safe: 0.01}
    - {kind: plane, name: lateral_4, point: {frame: l_cup, p: [0, 0, -0.05]}, plane: {frame: world, normal: [0, -1, 0], p: [0, -0.33, 0]}, d_safe: 0.01}
    # Sec. V: joint limits, one line-angle row per controlled joint.
    - {kind: joint_limits, name: joint_limits}
    # Eq. (13): torso line vs left forearm line.
    - {kind: torso_arm, name: torso_arm, d_safe: 0.07}
