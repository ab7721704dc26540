# whole_body.yaml with torque inputs: second-order VFIs, eqs. (2)-(4), a discrete
# MultibodyPlant at 1 kHz. Everything else (tasks, constraints: cup cone, joint limits and the
# SceneGraph-driven collision rows with the finite-difference drift) comes from whole_body.yaml.
# While the robot is at rest eq. (3)'s acceleration box is almost closed; when it and the
# collision rows cannot hold together the controller drops the box for that step
# (controller.relax_eq3_on_infeasible) rather than falling back to damping.
base: whole_body.yaml
name: whole_body_torque
mode: torque
time_step: 0.001
duration: 12.0
plant_joint_limits: false
