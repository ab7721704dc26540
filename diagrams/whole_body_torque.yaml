# whole_body.yaml with torque inputs: second-order VFIs, eqs. (2)-(4), a discrete
# MultibodyPlant at 1 kHz. Everything else comes from whole_body.yaml.
base: whole_body.yaml
name: whole_body_torque
mode: torque
time_step: 0.001
duration: 12.0
plant_joint_limits: false
