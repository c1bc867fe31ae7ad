# Four 7-joint arms (drakesync/models/iiwa14*.urdf: the KUKA LBR iiwa 14's
# published kinematics and inertias) on a ring, each with another payload at
# its flange (none, 2, 5 and 9 kg: a model file per payload), gravity on and
# a delay on every link (link_delays[i][j]: robot i+1's message to robot
# j+1).  The desired joint-space trajectory stays within the joint limits
# (±170°/±120°, offset ± amplitude at most 1.7 rad on joint 4) and the
# torques within the effort limits, also under model error (mass_scale 1.3).
name: arms7
robots:
  - {name: robot1, q0: [0.9, 0.6, 0.3, -0.9, 1.0, 1.1, 1.3], model: ../drakesync/models/iiwa14.urdf}
  - {name: robot2, q0: [0.3, 1.0, 0.7, -0.5, 0.6, 1.5, 0.7], model: ../drakesync/models/iiwa14_payload_2kg.urdf}
  - {name: robot3, q0: [0.75, 0.7, 0.65, -0.8, 0.9, 1.2, 1.2], model: ../drakesync/models/iiwa14_payload_5kg.urdf}
  - {name: robot4, q0: [0.5, 0.85, 0.45, -0.6, 0.7, 1.35, 0.9], model: ../drakesync/models/iiwa14_payload_9kg.urdf}
gains:
  kp: 15
  kd: 20
  lambda: 2
network:
  weights:
    - [0.0, 0.6, 0.0, 0.4]
    - [0.6, 0.0, 0.5, 0.0]
    - [0.0, 0.5, 0.0, 0.7]
    - [0.4, 0.0, 0.7, 0.0]
communication:
  period: 0.01
  model: paper
  link_delays:
    - [0.0, 0.10, 0.0, 0.30]
    - [0.20, 0.0, 0.15, 0.0]
    - [0.0, 0.25, 0.0, 0.10]
    - [0.20, 0.0, 0.30, 0.0]
trajectory:
  offset: [0.0, 0.4, 0.0, -1.2, 0.0, 0.8, 0.0]
  amplitude: [0.6, 0.4, 0.5, 0.5, 0.8, 0.5, 1.0]
  frequency: [0.4, 0.7, 0.5, 0.8, 0.9, 1.0, 1.1]
  phase: 1.5707963267948966      # q_d = offset + amplitude cos(frequency t): at rest at t = 0
simulation:
  duration: 10
