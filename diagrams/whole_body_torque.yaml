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
  # the hybrid drift: the finite-difference J̇_d v (which includes the normal's rotation, left out
  # by fixed_normal) wherever the witness geometry is continuous over the difference step, and the
  # fixed-normal estimate where the witness points or normal jump (flat faces, box edges), where
  # the pure finite difference blows up and makes the QP infeasible. eta1/eta2: stiffer
  # second-order gains for these rows than the controller's (1.5, 0.3): with eta2 = 0.3 a drift
  # error e shifts the distance the rows hold by e/eta2 (3 mm per 0.001 m/s²); see
  # docs/collisions.md for the measured runs.
  constraints:
    - {kind: cone, name: cup_cone, line: {frame: l_cup, direction: [0, 0, 1]}, reference: {frame: world, direction: [0, 0, 1]}, phi_safe: 0.1}
    - {kind: joint_limits, name: joint_limits}
    - {kind: scene_collision, name: collision, influence_distance: 0.06, d_safe: 0.01, drift: hybrid, eta1: 20.0, eta2: 80.0}
