# Torque inputs (Sec. VI-C): second-order VFIs, eq. (2)-(4), physics by a discrete
# MultibodyPlant at 1 kHz. Everything else comes from cup_on_table.yaml.
base: cup_on_table.yaml
name: cup_on_table_torque
mode: torque
time_step: 0.001
duration: 30.0
# The simulated plant does not clamp joint positions, so the referee sees what the controller
# does (the controller plant keeps the model's limits).
plant_joint_limits: false
