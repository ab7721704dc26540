# Obstacles as scene bodies (issue 15, beyond the paper): a shelf (box), a pole (cylinder), a bar
# (capsule) and a ball (sphere) around the left hand, which is sent to a point below the shelf it
# cannot reach. Nothing names robot points: the implicit collision protection (a scene_collision
# constraint, d_safe 5 mm) keeps every robot body, and the cup, off every obstacle and off each
# other, and SceneGraph referees every pair. Run it with `vfi-drake simulate diagrams/obstacles.yaml`.
#
# Frames: pelvis frame = world; +z up, +x the robot's left, -y forward. Units: m, rad, s.
name: obstacles
mode: velocity
time_step: 0.02
duration: 6.0
initial_positions:
  head_y: 0.0
  l_shoulder_y: 0.03490658503988659
  l_shoulder_x: 1.5707963267948966
  l_elbow_y: -0.03490658503988659
  r_shoulder_y: -1.5707963267948966
  r_shoulder_x: 1.5707963267948966
controlled_joints: [abs_y, abs_x, abs_z, bust_y, bust_x, l_shoulder_y, l_shoulder_x, l_arm_z, l_elbow_y]
cup: {frame: l_cup, base_offset: -0.05}
obstacles:
  - {name: shelf, shape: {box: {size: [0.24, 0.20, 0.02]}}, pose: {xyz: [0.105, -0.40, 0.12]}}
  - {name: pole, shape: {cylinder: {radius: 0.015, length: 0.40}}, pose: {xyz: [0.20, -0.40, 0.20]}}
  - {name: bar, shape: {capsule: {radius: 0.02, length: 0.30}}, pose: {xyz: [0.105, -0.30, 0.32], rpy: [0.0, 1.5707963267948966, 0.0]}}
  - {name: ball, shape: {sphere: {radius: 0.04}}, pose: {xyz: [0.0, -0.46, 0.22]}}
controller:
  task:
    kind: point_position
    point: {frame: l_hand}
    target: [0.22, -0.40, 0.02]
  constraints:
    - {kind: joint_limits, name: joint_limits}
