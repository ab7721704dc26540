# Whole upper body (issue 8, beyond the paper): all 15 joints, both hands with tasks, every
# collision-geometry pair protected by SceneGraph-driven VFIs (kind: scene_collision).
# The left hand carries the cup down to the table (as in cup_on_table.yaml); the right hand
# reaches across the body to a point in front of the left hip, under the left arm: the straight
# path runs through the abdomen, and the target lies where the left forearm comes down, so
# without the collision rows the right forearm cuts through the torso and hits the left arm
# (tests/test_whole_body.py checks both). Torque variant: whole_body_torque.yaml.
#
# Frames: pelvis frame = world; +z up, +x the robot's left, -y forward. Units: m, rad, s.
name: whole_body
mode: velocity
time_step: 0.02          # 50 Hz, as the paper's velocity experiment
duration: 12.0
initial_positions:
  head_y: 0.0
  l_shoulder_y: 0.03490658503988659
  l_shoulder_x: 1.5707963267948966
  l_elbow_y: -0.03490658503988659
  r_shoulder_y: -1.5707963267948966
  r_shoulder_x: 1.45
controlled_joints: [abs_y, abs_x, abs_z, bust_y, bust_x, head_z, head_y,
                    l_shoulder_y, l_shoulder_x, l_arm_z, l_elbow_y,
                    r_shoulder_y, r_shoulder_x, r_arm_z, r_elbow_y]
table:
  pose: {xyz: [0.105, -0.38, 0.0]}
  size: [0.40, 0.30, 0.02]
cup: {frame: l_cup, base_offset: -0.05}
controller:
  eta: 0.36
  damping: 0.01
  kd: 1.5
  kp: 0.3
  vfi: {eta: 0.36, eta1: 1.5, eta2: 0.3}
  task:
    kind: multi
    tasks:
      # Left: cup base 2 cm above the table top (the cup–table pair is protected with d_safe).
      - kind: point_to_plane
        point: {frame: l_cup, p: [0.0, 0.0, -0.05]}
        plane: {frame: world, normal: [0.0, 0.0, 1.0], p: [0.0, 0.0, 0.0]}
        target_distance: 0.02
      # Right: across the body, in front of the left hip, up where the left forearm comes down.
      - kind: point_position
        point: {frame: r_hand}
        target: [0.12, -0.12, 0.06]
  constraints:
    - {kind: cone, name: cup_cone, line: {frame: l_cup, direction: [0, 0, 1]}, reference: {frame: world, direction: [0, 0, 1]}, phi_safe: 0.1}
    - {kind: joint_limits, name: joint_limits}
    # Every pair of collision geometry (robot–robot and robot–table) within 6 cm gets a row.
    - {kind: scene_collision, name: collision, influence_distance: 0.06, d_safe: 0.01}
