# Three 6-joint arms (drakesync/models/ur5e.urdf: the UR5e's published DH
# parameters and masses) fully connected as in the paper's network, gravity
# on and a delay on every link (link_delays[i][j]: robot i+1's message to
# robot j+1).  The desired joint-space trajectory stays within the joints'
# ±360° and the torques within the UR5e's 150 / 28 N·m.
name: arms6
robots:
  - {name: robot1, q0: [0.4, -1.0, 0.8, -1.2, -1.3, 0.5], model: ../drakesync/models/ur5e.urdf}
  - {name: robot2, q0: [-0.3, -1.4, 1.3, -1.7, -1.8, -0.4], model: ../drakesync/models/ur5e.urdf}
  - {name: robot3, q0: [0.2, -1.1, 1.1, -1.5, -1.4, 0.3], model: ../drakesync/models/ur5e.urdf}
gains:
  kp: [18, 10, 15]
  kd: [20, 15, 25]
  lambda: 2
network:
  weights:
    - [0.0, 0.8, 0.5]
    - [0.8, 0.0, 0.2]
    - [0.5, 0.2, 0.0]
communication:
  period: 0.01
  model: paper
  link_delays:
    - [0.0, 0.20, 0.10]
    - [0.30, 0.0, 0.15]
    - [0.25, 0.10, 0.0]
trajectory:
  offset: [0.0, -1.2, 1.0, -1.4, -1.57, 0.0]
  amplitude: [0.8, 0.4, 0.5, 0.6, 0.6, 1.0]
  frequency: [0.5, 0.6, 0.7, 0.8, 0.9, 1.0]
  phase: 0
simulation:
  duration: 10
