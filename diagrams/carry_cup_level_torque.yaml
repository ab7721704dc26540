# carry_cup_level.yaml with torque inputs: second-order VFIs, eqs. (2)-(4), a discrete
# MultibodyPlant at 250 Hz. Everything not listed here comes from carry_cup_level.yaml.
base: carry_cup_level.yaml
name: carry_cup_level_torque
mode: torque
time_step: 0.004
duration: 10.0
plant_joint_limits: false
controller:
  # Stiffer task gains than the paper's (1.5, 0.3), which take ~15 s to converge; kd² − 4kp > 0.
  kd: 4.5
  kp: 4.0
  # Lists replace their base whole, so the constraints are repeated here; the collision rows use
  # whole_body_torque.yaml's hybrid drift and stiffer second-order gains (docs/collisions.md).
  constraints:
    - {kind: cone, name: cup_cone, line: {frame: l_cup, direction: [0, 0, 1]}, reference: {frame: world, direction: [0, 0, 1]}, phi_safe: 0.1}
    - {kind: joint_limits, name: joint_limits}
    - {kind: scene_collision, name: collision, influence_distance: 0.06, d_safe: 0.01, drift: hybrid, eta1: 20.0, eta2: 80.0}
