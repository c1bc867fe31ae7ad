# The paper's section-5 simulation (Bouteraa et al. 2011, Table 1), as
# SPEC.md fixes what the paper leaves open: Λ = 2, β = K, q_d = sin t.
# Delay 0.5 s as in figure 8, the literal `paper` delay model (28)-(29).
name: paper
robots:
  - {name: robot1, q0: [2.5, 2.5]}
  - {name: robot2, q0: [-2.0, -2.0]}
  - {name: robot3, q0: [1.5, 1.5]}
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
  delay: 0.5
  period: 0.01
  model: paper
trajectory:
  amplitude: 1
  frequency: 1
  phase: 0
  offset: 0
simulation:
  duration: 30
  log_period: 0.01
