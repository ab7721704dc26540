# whole_body.yaml with torque inputs: second-order VFIs, eqs. (2)-(4), a discrete
# MultibodyPlant at 1 kHz. Everything else comes from whole_body.yaml.
base: whole_body.yaml
name: whole_body_torque
mode: torque
time_step: 0.001
duration: 12.0
plant_joint_limits: false
controller:
  # Lists replace their base whole, so the constraints are repeated here. The collision rows use
  # the fixed-normal drift: with the (more accurate) finite-difference drift the first ~50 ms
  # are infeasible against eq. (3)'s acceleration box, which is almost closed while the robot
  # is at rest (g ≈ 0), and the controller falls back to damping (see docs/collisions.md).
  constraints:
    - {kind: cone, name: cup_cone, line: {frame: l_cup, direction: [0, 0, 1]}, reference: {frame: world, direction: [0, 0, 1]}, phi_safe: 0.1}
    - {kind: joint_limits, name: joint_limits}
    - {kind: scene_collision, name: collision, influence_distance: 0.06, d_safe: 0.01, drift: fixed_normal}
