# Carry the cup level (beyond the paper: the task kinds of README "Tasks"). Three strict
# priority levels on all 15 joints:
#   1. pose of the cup: its base to a point in front of the robot, its axis vertical (orientation
#      weights [1, 1, 0]: level, the rotation about its own axis left free);
#   2. relative_pose: the right hand held 15 cm to the cup's right and 2 cm up, at an orientation
#      relative to the cup, wherever the cup goes;
#   3. posture: the torso and the head upright.
# Every pair of collision geometry (robot-robot and robot-table) is protected by scene_collision
# rows, the cup's tilt by the paper's cone (eqs. 11-12), the joints by their limits (Sec. V).
# The right hand starts hanging beside the hip and comes up around the table's edge.
# The relative target is a collision-free configuration's (Drake InverseKinematics with a 12 mm
# minimum distance and the cup's point and axis constraints), rounded.
# Torque variant: carry_cup_level_torque.yaml. tests/test_tasks_scenario.py scores both.
#
# Frames: pelvis frame = world; +z up, +x the robot's left, -y forward. Units: m, rad, s.
name: carry_cup_level
mode: velocity
time_step: 0.02
duration: 10.0
initial_positions:
  abs_y: 0.0
  abs_x: 0.0
  abs_z: 0.0
  bust_y: 0.0
  bust_x: 0.0
  head_z: 0.0
  head_y: 0.0
  l_shoulder_y: 0.03490658503988659
  l_shoulder_x: 1.5707963267948966
  l_arm_z: 0.0
  l_elbow_y: -0.03490658503988659
  r_shoulder_y: -1.5707963267948966
  r_shoulder_x: 1.45
  r_arm_z: 0.0
  r_elbow_y: 0.0
controlled_joints: [abs_y, abs_x, abs_z, bust_y, bust_x, head_z, head_y,
                    l_shoulder_y, l_shoulder_x, l_arm_z, l_elbow_y,
                    r_shoulder_y, r_shoulder_x, r_arm_z, r_elbow_y]
table:
  pose: {xyz: [0.105, -0.38, 0.0], rpy: [0.0, 0.0, 0.0]}
  size: [0.40, 0.30, 0.02]
cup: {frame: l_cup, base_offset: -0.05}
obstacles: []
collision_protection: null       # the constraints below list their own scene_collision
plant_joint_limits: false
visualization: {publish_period: 0.03333333333333333, draw_primitives: true, color_collisions: true}
hardware: null
controller:
  constrained: true
  eta: 0.8
  damping: 0.01
  kd: 1.5
  kp: 0.3
  k: 10.0
  g_error_gain: 0.3
  vfi: {eta: 0.36, eta1: 1.5, eta2: 0.3}
  task:
    kind: priorities
    levels:
      - kind: pose
        frame: l_cup
        p: [0.0, 0.0, -0.05]                 # the cup's base
        xyz: [0.09, -0.36, 0.13]
        rpy: [0.0, 0.0, -1.5707963267948966]
        position_weights: [1.0, 1.0, 1.0]
        orientation_weights: [1.0, 1.0, 0.0]
        trajectory: null
        orientation_trajectory: null
      - kind: relative_pose
        frame: r_hand
        relative_to: l_cup
        p: [0.0, 0.0, 0.0]
        xyz: [0.0, -0.15, 0.02]
        rpy: [1.6711, 1.0598, 1.9625]
        position_weights: [1.0, 1.0, 1.0]
        orientation_weights: [0.3, 0.3, 0.3]
        trajectory: null
        orientation_trajectory: null
      - kind: posture
        positions: {abs_y: 0.0, abs_x: 0.0, abs_z: 0.0, bust_y: 0.0, bust_x: 0.0, head_z: 0.0, head_y: 0.0}
        weight: 1.0
  constraints:
    - {kind: cone, name: cup_cone, line: {frame: l_cup, direction: [0, 0, 1]}, reference: {frame: world, direction: [0, 0, 1]}, phi_safe: 0.1}
    - {kind: joint_limits, name: joint_limits}
    # Every pair of collision geometry (robot-robot and robot-table) within 6 cm gets a row.
    - {kind: scene_collision, name: collision, influence_distance: 0.06, d_safe: 0.01}
