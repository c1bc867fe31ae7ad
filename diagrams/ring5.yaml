# Five arms on a ring (robot k linked to k-1 and k+1) with unequal per-link
# delays: communication.link_delays[i][j] is the delay of link i+1 -> j+1
# (robot i+1's message to robot j+1), here not even symmetric.
name: ring5
robots:
  - {name: robot1, q0: [2.0, -1.0]}
  - {name: robot2, q0: [-1.5, 1.0]}
  - {name: robot3, q0: [1.0, 2.0]}
  - {name: robot4, q0: [-2.0, -2.0]}
  - {name: robot5, q0: [0.5, 1.5]}
gains:
  kp: 15
  kd: 20
  lambda: 2
network:
  weights:
    - [0.0, 0.6, 0.0, 0.0, 0.4]
    - [0.6, 0.0, 0.5, 0.0, 0.0]
    - [0.0, 0.5, 0.0, 0.7, 0.0]
    - [0.0, 0.0, 0.7, 0.0, 0.3]
    - [0.4, 0.0, 0.0, 0.3, 0.0]
communication:
  period: 0.01
  model: paper
  link_delays:
    - [0.0, 0.10, 0.0, 0.0, 0.40]
    - [0.20, 0.0, 0.30, 0.0, 0.0]
    - [0.0, 0.30, 0.0, 0.25, 0.0]
    - [0.0, 0.0, 0.15, 0.0, 0.50]
    - [0.35, 0.0, 0.0, 0.45, 0.0]
simulation:
  duration: 30
